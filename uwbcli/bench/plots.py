"""Figures like the paper's (Fig. 5-6), as PNG files: tracks, bias estimates, error CDFs, time per epoch.

matplotlib is optional (``pip install uwbcli[plot]``) and imported only here, with the Agg backend.
Every function writes one file and returns its path; :func:`write_all` writes every figure that applies.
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
DPI = 80
KIND_NAMES = {"trajectory": "truth trajectory", "path": "reference path", "points": "reference points"}


def _pyplot() -> Any:
    try:
        import matplotlib
    except ImportError:
        raise UwbError("--plot needs matplotlib: install uwbcli[plot] (pip install 'uwbcli[plot]')") from None
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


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
        for k, tag in enumerate(dict.fromkeys(tags.tolist())):
            sel = tags == tag
            ax.plot(result.truth_xy[sel, 0], result.truth_xy[sel, 1], "-", color="0.2", lw=0.9,
                    label="truth" if k == 0 else None)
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
        ax.plot(m.xy[sel, 0], m.xy[sel, 1], ".", ms=ms, color=TAG_COLOURS[k % len(TAG_COLOURS)],
                alpha=0.6, label=f"estimate {tag}" if len(tags) > 1 else "estimate")


def _title(m: MethodResult) -> str:
    rmse = m.stats.get("rmse_m", float("nan"))
    text = m.name.upper()
    return f"{text}: RMSE {rmse:.2f} m" if rmse == rmse else f"{text}: no fix"


def _save(plt: Any, fig: Any, path: str, tight: bool = False) -> str:
    """Write a figure as PNG and free it (pyplot keeps every open figure otherwise)."""
    if tight:
        fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def plot_tracks(result: BenchResult, path: str) -> str:
    """Fig. 5a-i: every method's track against the truth and the anchors, one panel each."""
    plt = _pyplot()
    methods = _order(result)
    n = len(methods)
    cols = min(3, n)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.9 * rows + 0.6), squeeze=False,
                             layout="constrained")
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
    return _save(plt, fig, path)


def plot_biases(result: BenchResult, path: str) -> str | None:
    """Fig. 5j-k: per-channel bias estimates of EKF-EC and the common bias of ILS-C / EKF-C / CKF-C, over
    time, for the first tag (None when no method estimates a bias)."""
    import numpy as np

    ec = [m for m in _order(result) if any(k.startswith("bias_") for k in m.bias)]
    common = [m for m in _order(result) if "bias" in m.bias]
    if not ec and not common:
        return None
    plt = _pyplot()
    panels = (1 if ec else 0) + (1 if common else 0)
    fig, axes = plt.subplots(panels, 1, figsize=(8, 3.2 * panels), squeeze=False)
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
        for m in common:
            sel = np.asarray(m.tags, dtype=object) == tag
            ax.plot(m.t[sel] - t0, m.bias["bias"][sel], lw=1, label=m.name.upper(),
                    alpha=0.6 if m.family != "filter" else 1.0)
        ax.set_title(f"Common bias estimate ({tag})", fontsize=10)
        ax.set_ylabel("bias (m)")
        ax.legend(fontsize=8, loc="best")
    for ax in axes[:, 0]:
        ax.grid(True, lw=0.3)
        ax.set_xlabel("time since start (s)")
    return _save(plt, fig, path, tight=True)


def plot_error_cdf(result: BenchResult, path: str) -> str:
    """Cumulative distribution of the horizontal error of every method's scored fixes (the ``ok`` ones by
    default), as a share of the matched epochs: a curve that stops below 1 is the epochs not scored."""
    import numpy as np

    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    styles = ["-", "--", "-.", ":"]
    finite_max = 0.0
    for i, m in enumerate(result.ranked()):
        use = np.isfinite(m.errors) if m.scored is None else m.scored & np.isfinite(m.errors)
        e = np.sort(m.errors[use])
        if e.size == 0:
            continue
        share = np.arange(1, e.size + 1) / max(m.errors.size, 1)
        ax.step(e, share, where="post", ls=styles[(i // 10) % 4], lw=1.4,
                label=f"{m.name.upper()} (p95 {m.stats.get('p95_m', float('nan')):.2f} m)")
        finite_max = max(finite_max, float(np.percentile(e, 99)))
    ax.axhline(0.5, color="0.6", lw=0.6, ls=":")
    ax.axhline(0.95, color="0.6", lw=0.6, ls=":")
    ax.set_xlim(0, finite_max * 1.1 if finite_max > 0 else 1.0)
    ax.set_ylim(0, 1.0)
    ax.set_xlabel("horizontal error (m)")
    ax.set_ylabel("share of scored epochs")
    kind = KIND_NAMES.get(result.truth.kind, result.truth.kind)
    ax.set_title(f"Error CDF against the {kind} ({result.truth.matched} epochs scored)", fontsize=10)
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=8, loc="lower right")
    return _save(plt, fig, path, tight=True)


def plot_timing(result: BenchResult, path: str) -> str:
    """Fig. 6: the median time per epoch of each method (bar chart, microseconds), coloured by family; a log
    axis when the slowest method is over 50x the fastest (a batch method beside vectorised ones)."""
    from matplotlib.patches import Patch

    plt = _pyplot()
    methods = _order(result)
    values = [m.stats.get("time_per_epoch_us", float("nan")) for m in methods]
    fig, ax = plt.subplots(figsize=(7.5, 4.0))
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
    ax.set_title(f"Computation time per epoch (median of {result.repeat} runs)", fontsize=10)
    families = list(dict.fromkeys(m.family for m in methods))
    ax.legend(handles=[Patch(color=FAMILY_COLOURS.get(f, "tab:gray"), label=f) for f in families], fontsize=8,
              loc="upper left")
    ax.tick_params(axis="x", labelsize=8)
    ax.grid(True, axis="y", lw=0.3)
    ax.margins(y=0.12)
    return _save(plt, fig, path, tight=True)


def write_all(result: BenchResult, directory: str) -> list[str]:
    """tracks.png, biases.png (when a method estimates a bias), error_cdf.png, time_per_epoch.png."""
    try:
        os.makedirs(directory, exist_ok=True)
    except OSError as err:
        raise UwbError(f"cannot create the plot directory: {err.strerror}", source=directory) from None
    _pyplot()
    written = [plot_tracks(result, os.path.join(directory, "tracks.png"))]
    bias = plot_biases(result, os.path.join(directory, "biases.png"))
    if bias:
        written.append(bias)
    written.append(plot_error_cdf(result, os.path.join(directory, "error_cdf.png")))
    written.append(plot_timing(result, os.path.join(directory, "time_per_epoch.png")))
    return written
