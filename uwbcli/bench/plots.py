"""Figures like the paper's (Fig. 5-6): tracks, bias estimates, error CDFs, error over time, time per epoch.

matplotlib is optional (``pip install uwbcli[plot]``) and imported only here. Every ``*_figure`` function
returns a :class:`matplotlib.figure.Figure` built directly (no pyplot, so the global backend and pyplot's
figure list are never touched: the figures display in a notebook and are freed like any object);
:func:`figures` gives every figure that applies, by name, and :func:`write_all` saves them as PNG, SVG or PDF.
"""

from __future__ import annotations

import math
import os
from typing import TYPE_CHECKING, Any

from uwbcli.errors import UwbError

if TYPE_CHECKING:
    from uwbcli.bench.result import BenchResult, MethodResult

PAPER_ORDER = ("ils", "ds", "dsrm", "ils-c", "ekf", "ekf-ec", "ekf-c", "ckf", "ckf-c")
TAG_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink")
FAMILY_COLOURS = {"model-free": "tab:blue", "filter": "tab:orange", "smoother": "tab:green", "batch": "tab:purple"}
DPI = 100  # --dpi's default (PNG; SVG and PDF are vector)
PLOT_FORMATS = ("png", "svg", "pdf")
LINE_STYLES = ("-", "--", "-.", ":")
KIND_NAMES = {"trajectory": "truth trajectory", "path": "reference path", "points": "reference points"}


def _figure(**kwargs: Any) -> Any:
    """A new :class:`~matplotlib.figure.Figure`, outside pyplot (no backend chosen, nothing global kept)."""
    try:
        from matplotlib.figure import Figure
    except ImportError:
        raise UwbError("--plot needs matplotlib: install uwbcli[plot] (pip install 'uwbcli[plot]')") from None
    return Figure(**kwargs)


def tag_colour(k: int) -> str:
    """The colour of the k-th tag: its truth and its estimates alike."""
    return TAG_COLOURS[k % len(TAG_COLOURS)]


def _order(result: BenchResult) -> list[MethodResult]:
    rank = {n: i for i, n in enumerate(PAPER_ORDER)}
    return sorted(result.methods, key=lambda m: rank.get(m.name, len(rank)))


def _draw_truth(ax: Any, result: BenchResult) -> None:
    if result.path_xy is not None:
        ax.plot(result.path_xy[:, 0], result.path_xy[:, 1], "-", color="0.35", lw=1.5, label="reference path")
    elif result.truth_xy is not None:
        import numpy as np

        tags = np.asarray(result.truth_tags if result.truth_tags is not None else [None] * len(result.truth_xy),
                          dtype=object)
        order = {t: k for k, t in enumerate(result.tag_list)}
        names = list(dict.fromkeys(tags.tolist()))
        for k, tag in enumerate(names):
            sel = tags == tag
            several = len(names) > 1
            ax.plot(result.truth_xy[sel, 0], result.truth_xy[sel, 1], "-", lw=1.0,
                    color=tag_colour(order.get(tag, k)) if several else "0.2",
                    label=f"truth {tag}" if several else ("truth" if k == 0 else None))
    elif result.points_xy:
        xy = list(result.points_xy.values())
        ax.plot([p[0] for p in xy], [p[1] for p in xy], "x", color="k", ms=7, mew=1.5, label="reference points")


def _draw_anchors(ax: Any, result: BenchResult, labels: bool) -> None:
    a = result.anchors
    ax.plot(a[:, 0], a[:, 1], "^", color="crimson", ms=8, mec="k", label="anchors", zorder=5)
    if labels:
        for name, (x, y) in zip(result.anchor_ids, a[:, :2]):
            ax.annotate(name, (x, y), textcoords="offset points", xytext=(4, 4), fontsize=7)


def _limits(result: BenchResult) -> tuple[float, float, float, float]:
    """The view: the anchors and the truth with a margin (estimates far outside are clipped, not zoomed)."""
    import numpy as np

    pts = [result.anchors[:, :2]]
    if result.truth_xy is not None:
        pts.append(result.truth_xy[np.isfinite(result.truth_xy).all(axis=1)])
    if result.path_xy is not None:
        pts.append(result.path_xy)
    if result.points_xy:
        pts.append(np.array([p[:2] for p in result.points_xy.values()], dtype=float))
    allp = np.concatenate(pts)
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    pad = 0.08 * max(hi - lo) + 0.3
    return lo[0] - pad, hi[0] + pad, lo[1] - pad, hi[1] + pad


def _draw_track(ax: Any, m: MethodResult, tags: list[str], ms: float) -> None:
    import numpy as np

    tag_arr = np.asarray(m.tags, dtype=object)
    for k, tag in enumerate(tags):
        sel = tag_arr == tag
        ax.plot(m.xy[sel, 0], m.xy[sel, 1], ".", ms=ms, color=tag_colour(k), alpha=0.35 if len(tags) > 1 else 0.6,
                label=f"estimate {tag}" if len(tags) > 1 else "estimate")


def _title(m: MethodResult) -> str:
    rmse = m.stats.get("rmse_m", float("nan"))
    text = m.name.upper()
    return f"{text}: RMSE {rmse:.2f} m" if rmse == rmse else f"{text}: no fix"


def tracks_figure(result: BenchResult) -> Any:
    """Fig. 5a-i: every method's track against the truth and the anchors, one panel each (one colour per tag)."""
    methods = _order(result)
    n = len(methods)
    cols = min(3, n)
    rows = math.ceil(n / cols)
    fig = _figure(figsize=(4.2 * cols, 3.9 * rows + 0.6), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False)
    x0, x1, y0, y1 = _limits(result)
    points = sum(len(m.t) for m in methods) / max(n, 1)
    ms = 2.0 if points < 2000 else 1.0
    for ax, m in zip(axes.flat, methods):
        _draw_truth(ax, result)
        _draw_track(ax, m, result.tag_list, ms)
        _draw_anchors(ax, result, labels=False)
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("equal", adjustable="box")
        ax.set_title(_title(m), fontsize=10)
        ax.set_xlabel("x (m)", fontsize=8)
        ax.set_ylabel("y (m)", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(True, lw=0.3)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    from matplotlib.lines import Line2D

    handles, labels = axes.flat[0].get_legend_handles_labels()
    handles = [Line2D([], [], ls="none", marker=".", ms=9, color=h.get_color()) if lab.startswith("estimate")
               else h for h, lab in zip(handles, labels)]
    fig.legend(handles, labels, loc="outside lower center", ncol=len(labels), fontsize=9, frameon=False)
    kind = KIND_NAMES.get(result.truth.kind, result.truth.kind)
    fig.suptitle(f"Tracks of each method against the {kind}: {os.path.basename(result.log)}",
                 fontsize=11)
    return fig


def biases_figure(result: BenchResult) -> Any | None:
    """Fig. 5j-k: per-channel bias estimates of EKF-EC and the common bias of ILS-C / EKF-C / CKF-C, over
    time, for the first tag (None when no method estimates a bias)."""
    import numpy as np

    ec = [m for m in _order(result) if any(k.startswith("bias_") for k in m.bias)]
    common = [m for m in _order(result) if "bias" in m.bias]
    if not ec and not common:
        return None
    panels = (1 if ec else 0) + (1 if common else 0)
    fig = _figure(figsize=(8, 3.2 * panels), layout="constrained")
    axes = fig.subplots(panels, 1, squeeze=False)
    tag = result.tag_list[0]
    t0 = min(float(np.nanmin(m.t)) for m in ec + common)
    k = 0
    if ec:
        ax = axes[k, 0]
        k += 1
        m = ec[0]
        sel = np.asarray(m.tags, dtype=object) == tag
        for key in sorted(kk for kk in m.bias if kk.startswith("bias_")):
            ax.plot(m.t[sel] - t0, m.bias[key][sel], lw=1, label=key[5:])
        ax.set_title(f"{m.name.upper()}: bias estimate of each channel ({tag} to each anchor)", fontsize=10)
        ax.set_ylabel("bias (m)")
        ax.legend(fontsize=7, ncol=min(8, len(m.bias)), loc="best")
    if common:
        ax = axes[k, 0]
        for i, m in enumerate(common):
            sel = np.asarray(m.tags, dtype=object) == tag
            ax.plot(m.t[sel] - t0, m.bias["bias"][sel], lw=1, label=m.name.upper(), ls=LINE_STYLES[i % 4],
                    alpha=0.6 if m.family != "filter" else 1.0)
        ax.set_title(f"Common bias estimate ({tag})", fontsize=10)
        ax.set_ylabel("bias (m)")
        ax.legend(fontsize=8, loc="best")
    for ax in axes[:, 0]:
        ax.grid(True, lw=0.3)
        ax.set_xlabel("time since start (s)")
    return fig


def _scored_errors(m: MethodResult) -> Any:
    import numpy as np

    use = np.isfinite(m.errors) if m.scored is None else m.scored & np.isfinite(m.errors)
    return use


def cdf_limit(result: BenchResult) -> float:
    """The CDF's error axis ends at 1.25 x the largest p95 among the better half of the methods (by RMSE), so
    that the methods worth comparing are spread over the axis; the worse ones run off it (marked so)."""
    import numpy as np

    p95 = [m.stats.get("p95_m", float("nan")) for m in result.ranked()]
    p95 = [v for v in p95 if v == v]
    if not p95:
        return 1.0
    best = p95[: max(1, math.ceil(len(p95) / 2))]
    limit = 1.25 * float(np.max(best))
    return limit if limit > 0 else 1.0


def error_cdf_figure(result: BenchResult) -> Any:
    """Cumulative distribution of the horizontal error of every method's scored fixes (the ``ok`` ones by
    default), as a share of the matched epochs: a curve that stops below 1 is the epochs not scored. The axis is
    :func:`cdf_limit`'s; a method whose p95 lies beyond it is labelled off-scale. Line styles cycle with the
    colours, and the better methods are drawn wider, so curves that overlap (EKF / CKF) stay apart."""
    import numpy as np

    fig = _figure(figsize=(7.5, 4.8), layout="constrained")
    ax = fig.subplots()
    limit = cdf_limit(result)
    for i, m in enumerate(result.ranked()):
        e = np.sort(m.errors[_scored_errors(m)])
        if e.size == 0:
            continue
        share = np.arange(1, e.size + 1) / max(m.errors.size, 1)
        p95 = m.stats.get("p95_m", float("nan"))
        off = " off-scale" if p95 == p95 and p95 > limit else ""
        ax.step(e, share, where="post", ls=LINE_STYLES[i % len(LINE_STYLES)], lw=max(1.0, 2.6 - 0.3 * i),
                color=f"C{i % 10}",
                label=f"{m.name.upper()} (p95 {p95:.2f} m{off})")
    ax.axhline(0.5, color="0.6", lw=0.6, ls=":")
    ax.axhline(0.95, color="0.6", lw=0.6, ls=":")
    ax.set_xlim(0, limit)
    ax.set_ylim(0, 1.0)
    ax.set_xlabel("horizontal error (m)")
    ax.set_ylabel("share of scored epochs")
    kind = KIND_NAMES.get(result.truth.kind, result.truth.kind)
    ax.set_title(f"Error CDF against the {kind} ({result.truth.matched} epochs matched)", fontsize=10)
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=8, loc="lower right")
    return fig


def error_time_figure(result: BenchResult) -> Any | None:
    """The horizontal error of each method's scored fixes over time: one panel per method (best first, each on
    its own scale up to its 99th percentile), one colour per tag. None when no method has a scored epoch."""
    import numpy as np

    ranked = [m for m in result.ranked() if m.matched is not None and _scored_errors(m).any()]
    if not ranked:
        return None
    fig = _figure(figsize=(9, 1.25 * len(ranked) + 1.0), layout="constrained")
    axes = fig.subplots(len(ranked), 1, squeeze=False, sharex=True)
    t0 = min(float(np.nanmin(m.t)) for m in ranked)
    several = len(result.tag_list) > 1
    for ax, m in zip(axes[:, 0], ranked):
        assert m.matched is not None
        tags = np.asarray(m.tags, dtype=object)[m.matched]
        use = _scored_errors(m)
        for k, tag in enumerate(result.tag_list):
            sel = use & (tags == tag)
            ax.plot(m.t[m.matched][sel] - t0, m.errors[sel], ".", ms=1.5, color=tag_colour(k),
                    label=f"tag {tag}" if several else None)
        top = float(np.percentile(m.errors[use], 99)) * 1.15
        ax.set_ylim(0, top if top > 0 else 1.0)
        ax.text(0.005, 0.95, _title(m), transform=ax.transAxes, fontsize=8, va="top",
                bbox={"fc": "white", "alpha": 0.8, "lw": 0})
        ax.tick_params(labelsize=7)
        ax.grid(True, lw=0.3)
    axes[-1, 0].set_xlabel("time since start (s)")
    fig.supylabel("horizontal error (m)", fontsize=9)
    if several:
        axes[0, 0].legend(fontsize=7, loc="upper right", markerscale=5)
    kind = KIND_NAMES.get(result.truth.kind, result.truth.kind)
    fig.suptitle(f"Horizontal error over time against the {kind} (scored fixes; each panel to its p99)",
                 fontsize=10)
    return fig


def timing_figure(result: BenchResult) -> Any:
    """Fig. 6: the median time per epoch of each method (bar chart, microseconds), coloured by family; a log
    axis when the slowest method is over 50x the fastest (a batch method beside vectorised ones)."""
    from matplotlib.patches import Patch

    methods = _order(result)
    values = [m.stats.get("time_per_epoch_us", float("nan")) for m in methods]
    fig = _figure(figsize=(7.5, 4.0), layout="constrained")
    ax = fig.subplots()
    colours = [FAMILY_COLOURS.get(m.family, "tab:gray") for m in methods]
    bars = ax.bar([m.name.upper() for m in methods], values, color=colours)
    for b, v in zip(bars, values):
        if v == v:
            ax.annotate(f"{v:.1f}" if v < 100 else f"{v:.0f}", (b.get_x() + b.get_width() / 2, b.get_height()),
                        ha="center", va="bottom", fontsize=8)
    finite = [v for v in values if v == v and v > 0]
    if finite and max(finite) > 50 * min(finite):
        ax.set_yscale("log")
    ax.set_ylabel("time per epoch (µs)")
    ax.set_title(f"Computation time per epoch (median of {result.timed_runs()} runs)", fontsize=10)
    families = list(dict.fromkeys(m.family for m in methods))
    ax.legend(handles=[Patch(color=FAMILY_COLOURS.get(f, "tab:gray"), label=f) for f in families], fontsize=8,
              loc="upper left")
    ax.tick_params(axis="x", labelsize=8)
    ax.grid(True, axis="y", lw=0.3)
    ax.margins(y=0.12)
    return fig


FIGURE_NAMES = ("tracks", "biases", "error_cdf", "error_time", "time_per_epoch")  # the file stems, in order


def figures(result: BenchResult) -> dict[str, Any]:
    """Every figure that applies, by file stem (:data:`FIGURE_NAMES`): tracks, biases (when a method estimates a
    bias), error_cdf, error_time (when epochs were matched), time_per_epoch."""
    out = dict(zip(FIGURE_NAMES, (tracks_figure(result), biases_figure(result), error_cdf_figure(result),
                                  error_time_figure(result), timing_figure(result))))
    return {name: fig for name, fig in out.items() if fig is not None}


def figure_path(directory: str, name: str, fmt: str) -> str:
    """Where :func:`write_all` saves the figure ``name``."""
    return os.path.join(directory, f"{name}.{fmt}")


def write_all(result: BenchResult, directory: str, fmt: str = "png", dpi: int = DPI) -> list[str]:
    """Save :func:`figures` in ``directory`` as ``<name>.<fmt>`` (png, svg or pdf; ``dpi`` for PNG)."""
    if fmt not in PLOT_FORMATS:
        raise UwbError(f"unknown plot format {fmt!r} (known: {', '.join(PLOT_FORMATS)})")
    _figure()  # matplotlib missing: one line before the directory is made
    try:
        os.makedirs(directory, exist_ok=True)
    except OSError as err:
        raise UwbError(f"cannot create the plot directory: {err.strerror}", source=directory) from None
    from uwbcli.io.streams import open_binary_output

    written = []
    for name, fig in figures(result).items():
        path = figure_path(directory, name, fmt)
        with open_binary_output(path) as out:
            fig.savefig(out, dpi=dpi, format=fmt)
        written.append(path)
    return written
