"""Run methods on a log, time them, and score them against truth: returns a :class:`BenchResult`.

The localization itself (calibration, Eq. 5; the horizontal reduction with the tag height; one estimator per
tag) is :mod:`uwbcli.localize`'s; the truth matching is :mod:`.truth_match`'s, the bounds :mod:`.bounds`'s,
the channel figures :mod:`.channels`'s and the timing :mod:`.timing`'s: this module puts them together
(:func:`score` one track, :func:`bench_tracks` several, :func:`run_bench` a whole log).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence
from typing import TYPE_CHECKING

from uwbcli.bench.bounds import Bounds, own_model
from uwbcli.bench.channels import channel_errors
from uwbcli.bench.crlb import bias_model_for, rms
from uwbcli.bench.points import point_errors
from uwbcli.bench.result import BenchResult, MethodResult, Progress
from uwbcli.bench.stats import (
    CHANNEL_BIAS_MAX,
    CHANNEL_SCALE_MAX,
    REJECTED,
    SCORINGS,
    Scoring,
    Stat,
    error_stats,
    sigma_ratios,
    sigma_stats,
)
from uwbcli.bench.timing import SMOOTH_SUFFIX, MethodTrack, bench_names, time_method
from uwbcli.bench.truth_match import TruthMatch, TruthSpec, match_truth
from uwbcli.errors import UwbError
from uwbcli.model.median import median

if TYPE_CHECKING:
    import numpy as np

    from uwbcli.algorithms.base import Tuning
    from uwbcli.model import CalibrationTable, RangeTable, Site

def score(track: MethodTrack, table: RangeTable, match: TruthMatch, bounds: Bounds,
          tuning: Tuning, epochs_timed: int | None = None, channels: CalibrationTable | None = None,
          applied: CalibrationTable | None = None, notes: list[str] | None = None,
          scoring: Scoring = "ok") -> MethodResult:
    """Every figure of one method's track (see :mod:`uwbcli.bench.stats`); ``notes`` gets what the report
    should warn about (channels the channel truth lacks). ``scoring``: the error figures and the bound are over
    the fixes with status ``ok`` ("ok") or over every fix ("all")."""
    import numpy as np

    from uwbcli.algorithms.base import STATUS_OK
    from uwbcli.algorithms.integrity import STATUS_SUSPECT

    if scoring not in SCORINGS:
        raise UwbError(f"scoring must be one of {', '.join(SCORINGS)}, got {scoring!r}")
    cols = track.columns
    xy = np.column_stack([np.asarray(cols["x"], dtype=float), np.asarray(cols["y"], dtype=float)])
    status = np.asarray(list(cols.get("status", [])), dtype=object)
    if status.size != len(xy):  # a track without statuses: every fix counts as ok
        status = np.full(len(xy), STATUS_OK, dtype=object)
    errors = match.errors(xy)
    st = status[match.matched]
    fixed = np.isfinite(errors)
    ok = fixed & (st == STATUS_OK)
    scored = ok if scoring == "ok" else fixed
    stats = {s.value: v for s, v in error_stats(errors, scored).items()}
    stats[Stat.OK_FIXES.value] = float(ok.sum())
    stats[Stat.SUSPECT_FIXES.value] = float((st == STATUS_SUSPECT).sum())
    stats[Stat.OTHER_FIXES.value] = float((fixed & (st != STATUS_OK) & (st != STATUS_SUSPECT)).sum())
    stats[Stat.MAX_OK_ERROR.value] = float(errors[ok].max()) if ok.any() else float("nan")
    axis = match.axis_errors(xy)
    ratio = None  # honest sigmas: the ok fixes' errors in their own sigmas (a trajectory or points truth)
    if axis is not None and "sx" in cols and "sy" in cols:
        sx, sy = (np.asarray(cols[k], dtype=float)[match.matched] for k in ("sx", "sy"))
        ratio = sigma_ratios(axis, sx, sy, ok)
        stats.update(sigma_stats(ratio))
    n = epochs_timed if epochs_timed is not None else len(table)
    per_epoch_us = [1e6 * s / n for s in track.seconds] if n else []
    stats[Stat.TIME_PER_EPOCH.value] = median(per_epoch_us) if per_epoch_us else float("nan")
    # the bound of the method's own model, over exactly the fixes its errors are scored on
    model = own_model(track.name, track.family, tuning, trajectory=bounds.has_trajectory)
    bound = bounds.own(model, tuning, xy)
    stats[Stat.CRLB.value] = rms(bound[scored])
    stats[Stat.CRLB_UNDEFINED.value] = float((scored & ~np.isfinite(bound)).sum())
    if track.family == "filter" and bounds.has_trajectory:
        post = bounds.posterior(bias_model_for(track.name), tuning)
        stats[Stat.PCRLB.value] = rms(post[scored])
    else:
        stats[Stat.PCRLB.value] = float("nan")
    if "rejected" in cols:  # robust methods: ranges rejected over the whole log
        stats[REJECTED] = float(np.nansum(np.asarray(cols["rejected"], dtype=float)))
    chan = channel_errors(cols, table, channels, applied) if channels is not None else None
    if chan is not None:
        stats[CHANNEL_BIAS_MAX], stats[CHANNEL_SCALE_MAX], lacking = chan
        if lacking and notes is not None:
            notes.append(f"{track.name}: channel(s) {', '.join(lacking)} have no true errors in the table: the "
                         f"channel figures cover the others only")
    bias_cols = {k: np.asarray(v, dtype=float) for k, v in cols.items() if k == "bias" or k.startswith("bias_")}
    counts = {str(k): int(v) for k, v in zip(*np.unique(st.astype(str), return_counts=True))} if st.size else {}
    return MethodResult(name=track.name, family=track.family, stats=stats, t=np.asarray(table.t, dtype=float),
                        tags=table.tags, xy=xy, status=list(status), errors=errors,
                        crlb=bound, bias=bias_cols, times_us=per_epoch_us, scored=scored, crlb_model=model.label,
                        statuses=counts, matched=np.asarray(match.matched, dtype=bool), sigma_ratio=ratio)


def bench_tracks(tracks: Iterable[MethodTrack], table: RangeTable, site: Site, spec: TruthSpec, *,
                 log: str, site_name: str, tuning: Tuning, repeat: int, calibration: str | None = None,
                 tag_height: float | None = None, available: np.ndarray | None = None,
                 applied: CalibrationTable | None = None, scoring: Scoring = "ok") -> BenchResult:
    """Score already computed tracks (the part of a bench that needs no estimator).

    ``available`` (n, site anchors) marks the ranges each epoch had (default: from the table). ``applied``: the
    calibration the tracks' ranges were compensated with (for the channel errors, ``spec.channels``).
    ``scoring``: which fixes are scored (:func:`score`). ``tracks`` may be a generator: each track is scored
    as it comes and its columns dropped (only its scores are kept: a bench's memory is one track at a time plus
    the scored figures, issue 14).
    """
    import numpy as np

    from uwbcli.io.site import geometry_warnings

    match, info = match_truth(spec, table, site)
    anchors = site.anchor_array()
    if available is None:
        column = {a: k for k, a in enumerate(table.anchors)}
        available = np.zeros((len(table), len(site.anchor_ids)), dtype=bool)
        for j, a in enumerate(site.anchor_ids):
            if a in column:
                available[:, j] = np.isfinite(table.ranges[:, column[a]])
    bounds = Bounds(table, anchors, available, match, tag_height if site.dim == 3 else None)
    channels = spec.channels if site.dim == 2 else None  # 3D: the methods see horizontal ranges, not Eq. 2's
    notes: list[str] = []
    methods, found, scale_columns = [], [], False
    for tr in tracks:
        methods.append(score(tr, table, match, bounds, tuning, channels=channels, applied=applied, notes=notes,
                             scoring=scoring))
        found.append(tr.notes)
        scale_columns = scale_columns or any(k.startswith("scale_") for k in tr.columns)
        tr.columns = {}  # scored: the track itself is not needed any more
    if match.kind == "points":  # static logs: the error of each point's mean position
        for m in methods:
            m.point_errors = point_errors(m.xy, match.matched, m.scored if m.scored is not None else np.zeros(0, bool),
                                          table.points, site.reference_points)
    result = BenchResult(log=log, site=site_name, truth=info, methods=methods,
                         anchors=anchors, anchor_ids=list(site.anchor_ids),
                         epochs=len(table), tag_list=table.tag_ids(), repeat=repeat,
                         range_sigma_m=tuning.range_sigma_m, calibration=calibration, tag_height=tag_height,
                         warnings=geometry_warnings(site) + list(info.notes) + notes, scoring=scoring)
    for method_notes in found:  # what each method found (selfcal's verdict), once each
        result.warnings.extend(n for n in dict.fromkeys(method_notes) if n not in result.warnings)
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
    elif spec.channels is not None and scale_columns and not any(CHANNEL_BIAS_MAX in m.stats for m in methods):
        known = ", ".join(f"{c.tag}-{c.anchor}" for c in spec.channels.channels) or "none"
        result.warnings.append(f"the channels' true errors name none of the log's channels (tags "
                               f"{', '.join(table.tag_ids())}; the table has {known}): nothing scored")
    unmatched = info.epochs - info.matched
    if unmatched:
        result.warnings.append(f"{unmatched} of {info.epochs} epochs had no truth to compare to and were not scored")
    return result


def run_bench(table: RangeTable, site: Site, spec: TruthSpec, methods: Sequence[str], *, log: str,
              site_name: str, tuning: Tuning | None = None, calibration: CalibrationTable | None = None,
              calibration_name: str | None = None, tag_height: float | None = None, repeat: int = 3,
              progress: Progress | None = None, smooth: bool = False,
              scoring: Scoring = "ok") -> BenchResult:
    """Every method on one log: localized by :mod:`uwbcli.localize` (calibration, tag height, per tag),
    timed over ``repeat`` runs, scored against ``spec``. ``progress(done, total, line)`` is called at the start
    and after each method (the line says how many timed runs it had: the time budget may stop it early).
    ``smooth``: every filter also gives a ``<name>+rts`` row, its Rauch-Tung-Striebel smoothed track.
    ``scoring``: "ok" (the fixes with status ok) or "all" (every fix)."""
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
    prepared = prepare_ranges(table, site, calibration, tag_height, log)  # the log named (many logs: which one)
    names = bench_names(methods, smooth)
    from uwbcli.localize.swapwatch import check_prepared

    swap = check_prepared(prepared) if tuning.integrity.swap_check else None  # once: a swapped pair, no ok fix

    not_run: dict[str, str] = {}
    first_error: list[UwbError] = []

    def tracks() -> Iterator[MethodTrack]:  # one at a time: each is scored before the next runs
        if progress:
            progress(0, len(names), "")
        for k, name in enumerate(names):
            base = name.removesuffix(SMOOTH_SUFFIX)
            try:
                track = time_method(prepared, base, tuning, repeat, smooth=base != name)
            except UwbError as err:  # this method cannot run on this log (selfcal on a few epochs): the others can
                not_run[name] = str(err)
                first_error.append(err)
                if progress:
                    progress(k + 1, len(names), f"{name}: not run")
                continue
            if swap is not None and "status" in track.columns:
                track.columns["status"] = swap.statuses(list(track.columns["status"]))
            runs = len(track.seconds)
            yield track
            if progress:
                progress(k + 1, len(names), f"{name}: {runs} timed run{'s' if runs != 1 else ''} "
                                            f"({sum(track.seconds):.2f} s)")
        if len(not_run) == len(names):  # no method could run: the first one's error is the command's
            raise first_error[0]

    result = bench_tracks(tracks(), table, site, spec, log=log, site_name=site_name, tuning=tuning, repeat=repeat,
                          calibration=calibration_name, tag_height=prepared.tag_height,
                          available=np.isfinite(prepared.ranges), applied=calibration, scoring=scoring)
    result.not_run = not_run
    from uwbcli.io.timecheck import table_time_warnings

    result.warnings.extend(table_time_warnings(table))  # backward jumps, long gaps, seq wraps, as localize warns
    result.warnings.extend(f"{name} not run: {why}" for name, why in not_run.items())
    from uwbcli.model.calibration import missing_channels_warning

    missing = missing_channels_warning(prepared.missing_channels, past=True, table=calibration)
    if missing:
        result.warnings.append(missing)
    swapped = swap.warning(log) if swap is not None else None
    if swapped:
        result.warnings.append(swapped)
    return result
