"""Run methods on a log, time them, and score them against truth: returns a :class:`BenchResult`.

The localization itself (calibration, Eq. 5; the horizontal reduction with the tag height; one estimator per
tag) is :mod:`uwbcli.localize`'s; this module only times it and scores its output.

Timing: each method's batch run over every tag is timed ``repeat`` times (``time.perf_counter``, no file
I/O inside); time per epoch = (sum of the per-tag run times) / epochs, and the report gives the median over
the repeats, in microseconds. A method stops repeating once its runs have taken ``REPEAT_BUDGET_S`` seconds
(the report's ``timing.runs`` per method says how many were made).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable, Mapping, Sequence

from uwbcli.bench.crlb import bias_model_for, crlb_epochs, posterior_crlb, rms
from uwbcli.bench.result import REPEAT_BUDGET_S, BenchResult, MethodResult, MonteCarloResult, TruthInfo
from uwbcli.bench.stats import CHANNEL_BIAS_MAX, CHANNEL_SCALE_MAX, REJECTED, Stat, error_stats
from uwbcli.bench.truth_match import TruthMatch, match_path, match_points, match_trajectory
from uwbcli.errors import UwbError

SMOOTH_SUFFIX = "+rts"  # a filter's smoothed row in a bench: "ckf-c+rts"

if TYPE_CHECKING:
    import numpy as np

    from uwbcli.algorithms.base import Tuning
    from uwbcli.model import CalibrationTable
    from uwbcli.io.truth import TruthTrajectory
    from uwbcli.model import RangeTable, Site


@dataclass
class TruthSpec:
    """What to score against: a trajectory, a path polyline, or (neither) the log's reference points."""

    trajectory: "TruthTrajectory | None" = None
    path: "np.ndarray | None" = None
    path_source: str | None = None
    tolerance_s: float | None = None
    channels: "CalibrationTable | None" = None  # the channels' true errors (methods that estimate them: scored)


@dataclass
class MethodTrack:
    """One method's output over the whole log (log order), and the time of each repeat (seconds)."""

    name: str
    family: str
    columns: dict[str, Any]  # "x", "y", "status", bias columns, ...
    seconds: list[float] = field(default_factory=list)


def _match(spec: TruthSpec, table: "RangeTable", site: "Site") -> tuple[TruthMatch, TruthInfo]:
    n = len(table)
    if spec.trajectory is not None:
        m = match_trajectory(spec.trajectory, table.t, table.tags, spec.tolerance_s)
        info = TruthInfo("trajectory", spec.trajectory.source, m.count, n, m.tolerance_s, list(spec.trajectory.notes))
    elif spec.path is not None:
        m = match_path(spec.path, n)
        info = TruthInfo("path", spec.path_source, m.count, n)
    else:
        m = match_points(site, table.points)
        info = TruthInfo("points", "site reference points", m.count, n)
    return m, info


class _Bounds:
    """The Cramer-Rao bounds of the scored epochs, computed once per bias model (and per filter tuning)."""

    def __init__(self, table: "RangeTable", anchors: "np.ndarray", available: "np.ndarray", match: TruthMatch,
                 tag_height: float | None) -> None:
        import numpy as np

        self.anchors = anchors
        self.available = available[match.matched]
        self.tag_height = tag_height if self.anchors.shape[1] == 3 else None
        self.match = match
        self.t = table.t[match.matched]
        self.tags = np.asarray(table.tags, dtype=object)[match.matched]
        self._cache: dict[tuple, "np.ndarray"] = {}

    def snapshot(self, bias: str, sigma: float, bias_sigma: float, est_xy: "np.ndarray") -> "np.ndarray":
        key = ("snap", bias, sigma, bias_sigma)
        if self.match.kind != "path" and key in self._cache:
            return self._cache[key]
        ref = self.match.reference_xy(est_xy)
        out = crlb_epochs(ref, self.anchors, sigma, bias, tag_height=self.tag_height, bias_sigma_m=bias_sigma,
                          available=self.available)
        self._cache[key] = out
        return out

    def posterior(self, bias: str, tuning: "Tuning") -> float:
        """RMS of the CV posterior bound along each tag's truth (trajectory truth only, else NaN)."""
        import numpy as np

        if self.match.kind != "trajectory":
            return float("nan")
        key = ("post", bias, tuning.range_sigma_m, tuning.accel_psd, tuning.velocity_sigma_mps,
               tuning.bias_sigma_m, tuning.bias_walk)
        if key not in self._cache:
            ref = self.match.xy[self.match.matched]
            parts = []
            for tag in dict.fromkeys(self.tags):
                sel = self.tags == tag
                parts.append(posterior_crlb(self.t[sel], ref[sel], self.anchors, tuning.range_sigma_m, bias,
                                            accel_psd=tuning.accel_psd, tag_height=self.tag_height,
                                            velocity_sigma_mps=tuning.velocity_sigma_mps,
                                            bias_sigma_m=tuning.bias_sigma_m, bias_walk=tuning.bias_walk,
                                            available=self.available[sel]))
            self._cache[key] = np.concatenate(parts) if parts else np.array([])
        return rms(self._cache[key])


def channel_errors(columns: Mapping[str, Any], table: "RangeTable", truth: "CalibrationTable",
                   applied: "CalibrationTable | None" = None) -> tuple[float, float, list[str]] | None:
    """Worst |estimated - true| bias and scale-factor error over the channels of a track with per-channel
    ``bias_<A>`` and ``scale_<A>`` columns (selfcal), each tag's last finite row, and the estimated channels
    ``truth`` lacks ("T0-A3"); None for other tracks (or when no estimated channel is in ``truth``). With
    ``applied`` (the calibration the method's ranges were compensated with, Eq. 5) the estimate is of what was
    left, so it is composed back: ``1 + s = (1 + s_applied)(1 + s_left)``, ``B = B_applied + (1 + s_applied)
    B_left``."""
    import numpy as np

    anchors = [k[len("scale_"):] for k in columns if k.startswith("scale_") and f"bias_{k[len('scale_'):]}" in columns]
    if not anchors:
        return None
    tags = np.asarray(table.tags, dtype=object)
    worst_b = worst_s = -1.0
    lacking: list[str] = []
    for tag in dict.fromkeys(table.tags):
        rows = np.flatnonzero(tags == tag)
        for a in anchors:
            true = truth.lookup(tag, a)
            b = np.asarray(columns[f"bias_{a}"], dtype=float)[rows]
            sf = np.asarray(columns[f"scale_{a}"], dtype=float)[rows]
            ok = np.isfinite(b) & np.isfinite(sf)
            if not ok.any():
                continue
            if true is None:
                lacking.append(f"{tag}-{a}")
                continue
            est_b, est_s = float(b[ok][-1]), float(sf[ok][-1])
            done = applied.lookup(tag, a) if applied is not None else None
            if done is not None:
                est_b = done.bias_m + (1.0 + done.scale_factor_error) * est_b
                est_s = (1.0 + done.scale_factor_error) * (1.0 + est_s) - 1.0
            worst_b = max(worst_b, abs(est_b - true.bias_m))
            worst_s = max(worst_s, abs(est_s - true.scale_factor_error))
    return (worst_b, worst_s, lacking) if worst_b >= 0 else None


def score(track: MethodTrack, table: "RangeTable", match: TruthMatch, bounds: _Bounds,
          tuning: "Tuning", epochs_timed: int | None = None, channels: "CalibrationTable | None" = None,
          applied: "CalibrationTable | None" = None, notes: list[str] | None = None) -> MethodResult:
    """Every figure of one method's track (see :mod:`uwbcli.bench.stats`); ``notes`` gets what the report
    should warn about (channels the channel truth lacks)."""
    import numpy as np

    cols = track.columns
    xy = np.column_stack([np.asarray(cols["x"], dtype=float), np.asarray(cols["y"], dtype=float)])
    errors = match.errors(xy)
    stats = {s.value: v for s, v in error_stats(errors).items()}
    n = epochs_timed if epochs_timed is not None else len(table)
    per_epoch_us = [1e6 * s / n for s in track.seconds] if n else []
    stats[Stat.TIME_PER_EPOCH.value] = float(np.median(per_epoch_us)) if per_epoch_us else float("nan")
    bias = bias_model_for(track.name.removesuffix(SMOOTH_SUFFIX))
    # the snapshot bound with per-channel biases rests on their prior alone (J is singular without it), which a
    # filter soon leaves behind: -ec methods get the known-bias bound (the limit once the biases converged)
    # and their per-channel model only in the posterior bound
    snap_bias = "common" if bias == "common" else "none"
    bound = bounds.snapshot(snap_bias, tuning.range_sigma_m, tuning.bias_sigma_m, xy)
    stats[Stat.CRLB.value] = rms(bound)
    stats[Stat.PCRLB.value] = bounds.posterior(bias, tuning) if track.family == "filter" else float("nan")
    if "rejected" in cols:  # robust methods: ranges rejected over the whole log
        stats[REJECTED] = float(np.nansum(np.asarray(cols["rejected"], dtype=float)))
    chan = channel_errors(cols, table, channels, applied) if channels is not None else None
    if chan is not None:
        stats[CHANNEL_BIAS_MAX], stats[CHANNEL_SCALE_MAX], lacking = chan
        if lacking and notes is not None:
            notes.append(f"{track.name}: channel(s) {', '.join(lacking)} have no true errors in the table: the "
                         f"channel figures cover the others only")
    bias_cols = {k: np.asarray(v, dtype=float) for k, v in cols.items() if k == "bias" or k.startswith("bias_")}
    return MethodResult(name=track.name, family=track.family, stats=stats, t=np.asarray(table.t, dtype=float),
                        tags=list(table.tags), xy=xy, status=list(cols.get("status", [])), errors=errors,
                        crlb=bound, bias=bias_cols, times_us=per_epoch_us)


def bench_tracks(tracks: Sequence[MethodTrack], table: "RangeTable", site: "Site", spec: TruthSpec, *,
                 log: str, site_name: str, tuning: "Tuning", repeat: int, calibration: str | None = None,
                 tag_height: float | None = None, available: "np.ndarray | None" = None,
                 applied: "CalibrationTable | None" = None) -> BenchResult:
    """Score already computed tracks (the part of a bench that needs no estimator).

    ``available`` (n, site anchors) marks the ranges each epoch had (default: from the table). ``applied``: the
    calibration the tracks' ranges were compensated with (for the channel errors, ``spec.channels``).
    """
    import numpy as np

    match, info = _match(spec, table, site)
    anchors = site.anchor_array()
    if available is None:
        column = {a: k for k, a in enumerate(table.anchors)}
        available = np.zeros((len(table), len(site.anchor_ids)), dtype=bool)
        for j, a in enumerate(site.anchor_ids):
            if a in column:
                available[:, j] = np.isfinite(table.ranges[:, column[a]])
    bounds = _Bounds(table, anchors, available, match, tag_height if site.dim == 3 else None)
    channels = spec.channels if site.dim == 2 else None  # 3D: the methods see horizontal ranges, not Eq. 2's
    notes: list[str] = []
    methods = [score(tr, table, match, bounds, tuning, channels=channels, applied=applied, notes=notes)
               for tr in tracks]
    result = BenchResult(log=log, site=site_name, truth=info, methods=methods,
                         anchors=anchors, anchor_ids=list(site.anchor_ids),
                         epochs=len(table), tag_list=table.tag_ids(), repeat=repeat,
                         range_sigma_m=tuning.range_sigma_m, calibration=calibration, tag_height=tag_height,
                         warnings=list(info.notes) + notes)
    if spec.trajectory is not None:
        ts, tg, xs = [], [], []
        for tag, (t, xyz) in spec.trajectory.tracks.items():
            ts.append(t)
            tg.extend([tag] * len(t))
            xs.append(xyz[:, :2])
        result.truth_t, result.truth_tags, result.truth_xy = np.concatenate(ts), tg, np.concatenate(xs)
    elif spec.path is not None:
        result.path_xy = spec.path
    else:
        used = {p for p in table.points if p is not None}
        result.points_xy = {p: c for p, c in site.reference_points.items() if p in used}
    if spec.channels is not None and site.dim != 2:
        result.warnings.append("the channels' true errors are not scored on a 3D site: the methods estimate the "
                               "errors of the horizontal ranges, not of Eq. 2's raw ones")
    elif spec.channels is not None and any(any(k.startswith("scale_") for k in tr.columns) for tr in tracks) \
            and not any(CHANNEL_BIAS_MAX in m.stats for m in methods):
        known = ", ".join(f"{c.tag}-{c.anchor}" for c in spec.channels.channels) or "none"
        result.warnings.append(f"the channels' true errors name none of the log's channels (tags "
                               f"{', '.join(table.tag_ids())}; the table has {known}): nothing scored")
    unmatched = info.epochs - info.matched
    if unmatched:
        result.warnings.append(f"{unmatched} of {info.epochs} epochs had no truth to compare to and were not scored")
    return result


def time_method(prepared: Any, method: str, tuning: "Tuning", repeat: int, smooth: bool = False) -> MethodTrack:
    """Run ``method`` on prepared ranges ``repeat`` times (a fresh estimator per tag each time), timing each
    whole run with ``perf_counter``; the last run's output is kept (the methods are deterministic).
    ``smooth``: the filter and its RTS pass, named ``<method>+rts``, family "smoother"."""
    import time

    from uwbcli.localize import method_class, run_method

    family = "smoother" if smooth else method_class(method).family
    seconds = []
    track = None
    for _ in range(max(1, repeat)):
        start = time.perf_counter()
        track = run_method(prepared, method, tuning, smooth=smooth)
        seconds.append(time.perf_counter() - start)
        if sum(seconds) > REPEAT_BUDGET_S:  # a slow method (selfcal on a long log): its spread is small anyway
            break
    assert track is not None
    return MethodTrack(method + SMOOTH_SUFFIX if smooth else method, family, dict(track.data), seconds)


def bench_names(methods: Sequence[str], smooth: bool) -> list[str]:
    """The rows a bench gives: every method, each filter followed by its ``+rts`` row when ``smooth``."""
    from uwbcli.localize import can_smooth

    out = []
    for name in methods:
        out.append(name)
        if smooth and can_smooth(name):
            out.append(name + SMOOTH_SUFFIX)
    return out


def run_bench(table: "RangeTable", site: "Site", spec: TruthSpec, methods: Sequence[str], *, log: str,
              site_name: str, tuning: "Tuning | None" = None, calibration: "CalibrationTable | None" = None,
              calibration_name: str | None = None, tag_height: float | None = None, repeat: int = 3,
              progress: Callable[[str], None] | None = None, smooth: bool = False) -> BenchResult:
    """Every method on one log: localized by :mod:`uwbcli.localize` (calibration, tag height, per tag),
    timed over ``repeat`` runs, scored against ``spec``. ``progress`` gets one line per method.
    ``smooth``: every filter also gives a ``<name>+rts`` row, its Rauch-Tung-Striebel smoothed track."""
    import numpy as np

    from uwbcli.algorithms.base import Tuning
    from uwbcli.localize import method_class, prepare_ranges

    tuning = tuning or Tuning()
    for name in methods:
        method_class(name)  # unknown names fail before any work
    if len(table) == 0:
        raise UwbError("the log has no epochs", source=log)
    if repeat < 1:
        raise UwbError(f"--repeat must be at least 1, got {repeat}")
    prepared = prepare_ranges(table, site, calibration, tag_height)
    height = tag_height if tag_height is not None else site.tag_height
    tracks = []
    for name in bench_names(methods, smooth):
        if progress:
            progress(f"running {name} ({repeat} repeat(s))")
        base = name.removesuffix(SMOOTH_SUFFIX)
        tracks.append(time_method(prepared, base, tuning, repeat, smooth=base != name))
    result = bench_tracks(tracks, table, site, spec, log=log, site_name=site_name, tuning=tuning, repeat=repeat,
                          calibration=calibration_name, tag_height=height if site.dim == 3 else None,
                          available=np.isfinite(prepared.ranges), applied=calibration)
    for tag, anchor in prepared.missing_channels:
        result.warnings.append(f"calibration table has no channel {tag}-{anchor}: its ranges were used "
                               "uncompensated")
    return result


def run_monte_carlo(scenario_for_seed: "Callable[[int], Any]", seeds: Sequence[int], methods: Sequence[str], *,
                    tuning: "Tuning | None" = None, repeat: int = 1, scenario_info: Mapping[str, Any] | None = None,
                    progress: Callable[[str], None] | None = None, smooth: bool = False) -> MonteCarloResult:
    """Simulate the scenario once per seed (``uwbcli.simulate.simulate_walk``), bench every method against
    the simulation's own truth, and collect every figure per run."""
    import numpy as np

    from uwbcli.io.truth import TruthTrajectory
    from uwbcli.model import RangeTable
    from uwbcli.simulate import simulate_walk

    names = bench_names(methods, smooth)
    values: dict[str, dict[str, list[float]]] = {m: {s.value: [] for s in Stat} for m in names}
    warnings: list[str] = []
    for k, seed in enumerate(seeds):
        if progress:
            progress(f"run {k + 1}/{len(seeds)} (seed {seed})")
        scn = scenario_for_seed(seed)
        sim = simulate_walk(scn)
        table = RangeTable.from_epochs(sim.epochs, sim.site.anchor_ids)
        tags = np.asarray(sim.truth_tag, dtype=object)
        tracks = {g: (sim.truth_t[tags == g], sim.truth_xyz[tags == g]) for g in dict.fromkeys(sim.truth_tag)}
        truth = TruthTrajectory(source=f"simulation (seed {seed})", tracks=tracks, dim=sim.truth_xyz.shape[1],
                                rows=len(sim.truth_t))
        spec = TruthSpec(trajectory=truth, channels=sim.errors_table())
        result = run_bench(table, sim.site, spec, methods, log=f"seed {seed}", site_name="simulated", tuning=tuning,
                           tag_height=scn.tag_height, repeat=repeat, smooth=smooth)
        for m in result.methods:
            for key, v in m.stats.items():
                values[m.name].setdefault(key, []).append(v)
        warnings.extend(w for w in result.warnings if w not in warnings)
    return MonteCarloResult(runs=len(seeds), seeds=list(seeds), methods=names, values=values,
                            scenario=dict(scenario_info or {}), repeat=repeat, warnings=warnings)
