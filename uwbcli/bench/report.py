"""Bench reports: the JSON document (stable keys), a markdown table, table rows for the terminal, gates.

JSON, format ``uwb-bench/1`` (docs/bench.md)::

    {"format": "uwb-bench/1", "log": ..., "site": ..., "calibration": null | path, "tag_height": null | m,
     "epochs": n, "tags": [...], "anchors": {...},
     "truth": {"kind": "trajectory"|"path"|"points", "source": ..., "matched": k, "epochs": n,
               "tolerance_s": s | null},
     "scoring": {"fixes": "ok"|"all", "rule": ...},
     "timing": {"repeat": r, "unit": "us", "statistic": "median over repeats"},
     "crlb": {"range_sigma_m": s, "averaging": ...},
     "ranking": "rmse_m",
     "methods": [{"name": "ckf-c", "family": "filter", "epochs": .., "fix_share": .., "rmse_m": .., ...,
                  "crlb_model": "posterior:common", "statuses": {"ok": n, ...}}],
     "not_run": [{"name": "selfcal", "reason": ...}]}  # only when a method asked for cannot run on the log

Every figure of a method is a :class:`~uwbcli.bench.stats.Stat` key; NaN is written as null; then
``crlb_model`` (which bound ``crlb_rmse_m`` is, :mod:`uwbcli.bench.bounds`) and ``statuses`` (matched epochs per
track status). Optional figures
(:data:`~uwbcli.bench.stats.OPTIONAL_KEYS`): when a method reports rejected ranges (a robust loss, a gate),
every method gets a key ``rejected`` (its total, or null); when the channels' true errors are known and a method
estimates them (selfcal), every method gets ``channel_bias_max_m`` and ``channel_scale_max`` (or null); when a
method has sigma columns and the truth both axes (a trajectory, the points), every method gets
``sigma_beyond3_share`` and ``sigma_ratio_median`` (its ok fixes' errors in their own sigmas, or null).
With the reference points' truth (``truth.kind`` "points") every method also has ``point_errors``, each
labelled point's mean-position error (:mod:`uwbcli.bench.points`).
``--smooth`` rows are methods named ``<filter>+rts`` (family "smoother") with the same keys. Methods are
listed best first (by RMSE); a method that cannot run on the log (:attr:`BenchResult.not_run`) is not among
them but in ``not_run``, after ``methods`` (:data:`NOT_RUN_KEY`). Monte Carlo, format
``uwb-bench-monte-carlo/1``: the same method keys, each figure an object ``{"mean", "std", "min", "max"}`` over
the runs (a method not run: every figure null, and a warning).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from uwbcli.bench.points import point_table
from uwbcli.bench.result import REPEAT_BUDGET_S
from uwbcli.bench.stats import (
    ALL_STATS,
    CHANNEL_BIAS_MAX,
    COUNT_STATS,
    OPTIONAL_KEYS,
    OPTIONAL_LABELS,
    REJECTED,
    SIGMA_BEYOND3,
    SIGMA_RATIO_MEDIAN,
    STAT_LABELS,
    Stat,
)

if TYPE_CHECKING:
    from uwbcli.bench.result import BenchResult, MonteCarloResult

FORMAT = "uwb-bench/1"
MC_FORMAT = "uwb-bench-monte-carlo/1"
REPORT_KEYS = ("format", "log", "site", "calibration", "tag_height", "epochs", "tags", "anchors", "truth",
               "scoring", "timing", "crlb", "ranking", "methods")
NOT_RUN_KEY = "not_run"  # after REPORT_KEYS, only when some method was not run
TRUTH_KEYS = ("kind", "source", "matched", "epochs", "tolerance_s")
METHOD_KEYS = ("name", "family") + tuple(s.value for s in ALL_STATS) + ("crlb_model", "statuses")
SCORING_RULES = {
    "ok": "error figures and crlb_rmse_m over the matched fixes with status ok; suspect and other non-ok fixes "
          "are counted (suspect_fixes, other_fixes), not scored",
    "all": "error figures and crlb_rmse_m over every matched fix (finite x, y), whatever its status",
}
CRLB_AVERAGING = ("RMS over the scored fixes of the per-epoch bound of each method's own model (crlb_model); "
                  "scored fixes without a finite bound are counted in crlb_undefined")
SPREAD_KEYS = ("mean", "std", "min", "max")
MC_REPORT_KEYS = ("format", "runs", "seeds", "scenario", "timing", "ranking", "methods")

TABLE_STATS: tuple[Stat, ...] = (Stat.EPOCHS, Stat.FIX_SHARE, Stat.OK_FIXES, Stat.RMSE, Stat.MEAN, Stat.MEDIAN,
                                 Stat.P95, Stat.MAX, Stat.TIME_PER_EPOCH, Stat.CRLB)


def _clean(v: Any) -> Any:
    if isinstance(v, float) and (math.isnan(v) or math.isinf(v)):
        return None
    if isinstance(v, float) and v.is_integer() and abs(v) < 2 ** 53:
        return v
    return v


def optional_keys(methods: Sequence[Any]) -> list[str]:
    """The optional figures (:data:`OPTIONAL_KEYS`: rejected ranges, channel errors) that some method has: the
    report then has that key / column for every method (null / "-" for those without)."""
    return [k for k in OPTIONAL_KEYS if any(k in m.stats for m in methods)]


def _optional(m: Any, key: str) -> int | float | None:
    v = m.stats.get(key)
    if v is None or v != v:
        return None
    return int(v) if key == REJECTED else float(v)


def method_doc(m: Any, optional: Sequence[str] = (), with_points: bool = False) -> dict[str, Any]:
    doc: dict[str, Any] = {"name": m.name, "family": m.family}
    for s in ALL_STATS:
        v = m.stats.get(s.value, float("nan"))
        doc[s.value] = int(v) if s in COUNT_STATS and v == v else _clean(float(v))
    doc["crlb_model"] = getattr(m, "crlb_model", "") or None
    doc["statuses"] = dict(getattr(m, "statuses", {}) or {})
    for key in optional:
        doc[key] = _optional(m, key)
    if with_points:  # the reference points' truth: each point's mean-position error (bench/points.py)
        doc["point_errors"] = {p: dict(e) for p, e in m.point_errors.items()}
    return doc


def to_json(result: BenchResult) -> dict[str, Any]:
    """The report as a JSON-ready dict with the keys of :data:`REPORT_KEYS`, in that order."""
    truth = result.truth
    return {
        "format": FORMAT,
        "log": result.log,
        "site": result.site,
        "calibration": result.calibration,
        "tag_height": result.tag_height,
        "epochs": result.epochs,
        "tags": list(result.tag_list),
        "anchors": {a: [float(c) for c in xyz] for a, xyz in zip(result.anchor_ids, result.anchors)},
        "truth": {"kind": truth.kind, "source": truth.source, "matched": truth.matched, "epochs": truth.epochs,
                  "tolerance_s": truth.tolerance_s},
        "scoring": {"fixes": result.scoring, "rule": SCORING_RULES.get(result.scoring, "")},
        "timing": {"repeat": result.repeat, "runs": {m.name: len(m.times_us) for m in result.methods},
                   "unit": "us", "repeat_budget_s": REPEAT_BUDGET_S,
                   "statistic": "median over repeats of (batch run time of every tag) / epochs; a method "
                                "stops repeating once its runs took repeat_budget_s"},
        "crlb": {"range_sigma_m": result.range_sigma_m, "averaging": CRLB_AVERAGING},
        "ranking": Stat.RMSE.value,
        "methods": [method_doc(m, optional_keys(result.methods), truth.kind == "points") for m in result.ranked()],
    } | ({NOT_RUN_KEY: [{"name": n, "reason": why} for n, why in result.not_run.items()]} if result.not_run else {})


def _fmt(s: Stat, v: float | None) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    if s in COUNT_STATS:
        return str(int(v))
    if s is Stat.FIX_SHARE:
        return f"{100 * v:.1f}"
    if s is Stat.TIME_PER_EPOCH:
        return f"{v:.1f}" if v < 100 else f"{v:.0f}"
    return f"{v:.3f}"


def conditional_stats(result: BenchResult) -> list[Stat]:
    """The table's columns shown only when they say something: suspect / other non-ok fixes and fixes without a
    finite bound when some method has any, the worst ok error when it differs from ``max_m`` (``--score all``)."""
    out = []
    for s in (Stat.SUSPECT_FIXES, Stat.OTHER_FIXES, Stat.CRLB_UNDEFINED):
        if any(m.stats.get(s.value, 0.0) > 0 for m in result.methods):
            out.append(s)
    if any(m.stats.get(Stat.MAX_OK_ERROR.value) != m.stats.get(Stat.MAX.value) and
           m.stats.get(Stat.MAX_OK_ERROR.value) == m.stats.get(Stat.MAX_OK_ERROR.value) for m in result.methods):
        out.append(Stat.MAX_OK_ERROR)
    return out


def table_rows(result: BenchResult, stats: Sequence[Stat] | None = None) -> tuple[list[str], list[list[str]]]:
    """Headers and rows (strings) of the terminal table, best RMSE first (default columns: :data:`TABLE_STATS`
    and :func:`conditional_stats`)."""
    if stats is None:
        stats = list(TABLE_STATS) + conditional_stats(result)
    headers = ["method"] + [STAT_LABELS[s] for s in stats]
    rows = [[m.name] + [_fmt(s, m.stats.get(s.value)) for s in stats] for m in result.ranked()]
    for key in optional_keys(result.methods):
        headers.append(OPTIONAL_LABELS[key])
        for row, m in zip(rows, result.ranked()):
            v = _optional(m, key)
            row.append(_fmt_optional(key, v))
    rows += [[name, "not run"] + ["-"] * (len(headers) - 2) for name in result.not_run]  # why: the warnings, JSON
    return headers, rows


def _fmt_optional(key: str, v: float | None) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    if key == REJECTED:
        return str(int(v))
    if key == SIGMA_BEYOND3:  # a share, shown in % as fix %
        return f"{100 * v:.2f}"
    if key == SIGMA_RATIO_MEDIAN:
        return f"{v:.2f}"
    return f"{v:.3f}" if key == CHANNEL_BIAS_MAX else f"{v:.4f}"


def _markdown_table(headers: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join(["---"] + ["---:"] * (len(headers) - 1)) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def to_markdown(result: BenchResult) -> str:
    """A markdown report: what was scored against what, then every figure of every method."""
    t = result.truth
    tol = f", tolerance {t.tolerance_s:g} s" if t.tolerance_s is not None else ""
    lines = [
        f"# uwb bench: {result.log}",
        "",
        f"- site: `{result.site}`; anchors: {len(result.anchor_ids)}; tags: {', '.join(result.tag_list)}; "
        f"epochs: {result.epochs}",
        f"- calibration: {('`' + result.calibration + '`') if result.calibration else 'none'}; "
        f"tag height: {result.tag_height if result.tag_height is not None else 'n/a'}",
        f"- truth: {t.kind} `{t.source}`: {t.matched} of {t.epochs} epochs matched{tol}",
        f"- time per epoch: median of {result.timed_runs()} timed run(s) of {result.repeat} asked (fewer for a "
        f"method whose runs took over {REPEAT_BUDGET_S:g} s), microseconds, file I/O excluded",
        f"- scored: {SCORING_RULES.get(result.scoring, result.scoring)}",
        f"- CRLB: each method's own bound (column `bound model`), range sigma {result.range_sigma_m:g} m: "
        f"{CRLB_AVERAGING}; PCRLB: the filters' constant-velocity posterior bound (equal to CRLB for a filter "
        "with a trajectory truth)",
        "",
    ]
    stats = [s for s in ALL_STATS]
    headers, rows = table_rows(result, stats)
    headers.append("bound model")
    for row, m in zip(rows, result.ranked()):
        row.append(m.crlb_model or "-")
    for row in rows[len(result.methods):]:  # the methods not run
        row.append("-")
    lines.append(_markdown_table(headers, rows))
    if result.truth.kind == "points":
        lines += ["", "Mean-position error at each reference point (m): the distance from the mean of the scored "
                  "fixes there to the surveyed point:", "", _markdown_table(*point_table(result.ranked()))]
    if result.warnings:
        lines += ["", "Warnings:", ""] + [f"- {w}" for w in result.warnings]
    return "\n".join(lines) + "\n"


def gate_failures(result: BenchResult, gates: Sequence[tuple[str, float]]) -> list[str]:
    """One line per (method, gate) whose figure is above its limit; a missing figure (null) fails too, and so
    does every gate for a method that was not run (:attr:`BenchResult.not_run`: nothing shows it holds). An
    optional figure (rejected ranges, channel errors) is tested on the methods that report it, and fails
    only when none does."""
    out = []
    for name, limit in gates:
        out += [f"{m}: not run ({why}): {name} cannot be checked, limit {limit:g}" for m, why in result.not_run.items()]
        methods = result.methods
        if name in OPTIONAL_KEYS:
            methods = [m for m in methods if name in m.stats]
            if not methods:
                out.append(f"no method reports {name}, limit {limit:g}")
        for m in methods:
            v = m.stats.get(name, float("nan"))
            if v is None or math.isnan(v):
                out.append(f"{m.name}: {name} is not available (no fix?), limit {limit:g}")
            elif v > limit:
                out.append(f"{m.name}: {name} = {v:.4g} > {limit:g}")
    return out


# ---------------------------------------------------------------------------------------------- Monte Carlo


def spread(values: Sequence[float]) -> dict[str, float | None]:
    """mean, std (population), min, max over the runs with a value; None where no run has one."""
    import numpy as np

    v = np.asarray([x for x in values if x is not None and not math.isnan(x)], dtype=float)
    if v.size == 0:
        return {k: None for k in SPREAD_KEYS}
    return {"mean": float(v.mean()), "std": float(v.std()), "min": float(v.min()), "max": float(v.max())}


def _mc_ranked(result: MonteCarloResult) -> list[str]:
    def order(name: str) -> tuple[int, float]:
        mean = spread(result.values[name].get(Stat.RMSE.value, []))["mean"]
        return (1, 0.0) if mean is None else (0, mean)

    return sorted(result.methods, key=order)


def _mc_keys(result: MonteCarloResult) -> list[str]:
    """Every figure of the Monte Carlo methods: the :class:`Stat` keys, then the optional ones some run had."""
    present = [k for k in OPTIONAL_KEYS if any(result.values[name].get(k) for name in result.methods)]
    return [s.value for s in ALL_STATS] + present


def mc_to_json(result: MonteCarloResult) -> dict[str, Any]:
    return {
        "format": MC_FORMAT,
        "runs": result.runs,
        "seeds": list(result.seeds),
        "scenario": dict(result.scenario),
        "timing": {"repeat": result.repeat, "unit": "us"},
        "ranking": Stat.RMSE.value,
        "methods": [{"name": name, **{k: spread(result.values[name].get(k, [])) for k in _mc_keys(result)}}
                    for name in _mc_ranked(result)],
    }


MC_TABLE_STATS: tuple[Stat, ...] = (Stat.RMSE, Stat.P95, Stat.MAX, Stat.FIX_SHARE, Stat.TIME_PER_EPOCH, Stat.CRLB)


def mc_table_rows(result: MonteCarloResult,
                  stats: Sequence[Stat] = MC_TABLE_STATS) -> tuple[list[str], list[list[str]]]:
    """Rows 'mean +- std [min, max]' per figure, best mean RMSE first."""
    optional = _mc_keys(result)[len(ALL_STATS):]
    headers = ["method"] + [label + " mean±std [min, max]"
                            for label in [STAT_LABELS[s] for s in stats] + [OPTIONAL_LABELS[k] for k in optional]]
    rows = []
    for name in _mc_ranked(result):
        row = [name]
        cells = [(s.value, lambda v, s=s: _fmt(s, v)) for s in stats]
        cells += [(k, lambda v, k=k: _fmt_optional(k, v)) for k in optional]
        for key, fmt in cells:
            sp = spread(result.values[name].get(key, []))
            if sp["mean"] is None:
                row.append("-")
            else:
                row.append(f"{fmt(sp['mean'])} ± {fmt(sp['std'])} [{fmt(sp['min'])}, {fmt(sp['max'])}]")
        rows.append(row)
    return headers, rows


def mc_to_markdown(result: MonteCarloResult) -> str:
    scen = ", ".join(f"{k}={v}" for k, v in result.scenario.items())
    lines = [f"# uwb bench: Monte Carlo, {result.runs} simulated runs", "",
             f"- scenario: {scen}", f"- seeds: {', '.join(map(str, result.seeds))}", ""]
    headers, rows = mc_table_rows(result, list(ALL_STATS))
    lines.append(_markdown_table(headers, rows))
    return "\n".join(lines) + "\n"


def mc_gate_failures(result: MonteCarloResult, gates: Sequence[tuple[str, float]]) -> list[str]:
    """Gates on the mean over the runs (optional figures: on the methods that report them, as a single run's)."""
    out = []
    for key, limit in gates:
        names = result.methods
        if key in OPTIONAL_KEYS:
            names = [n for n in names if result.values[n].get(key)]
            if not names:
                out.append(f"no method reports {key}, limit {limit:g}")
        for name in names:
            mean = spread(result.values[name].get(key, []))["mean"]
            if mean is None:
                out.append(f"{name}: {key} is not available, limit {limit:g}")
            elif mean > limit:
                out.append(f"{name}: mean {key} = {mean:.4g} > {limit:g}")
    return out


def without_timings(doc: Any) -> Any:
    """A JSON report (any format) without its wall-clock figures (``time_per_epoch_us``), the only ones that
    differ between two runs of the same bench (e.g. sequential and ``--jobs``)."""
    if isinstance(doc, dict):
        return {k: without_timings(v) for k, v in doc.items() if k != Stat.TIME_PER_EPOCH.value}
    if isinstance(doc, list):
        return [without_timings(v) for v in doc]
    return doc
