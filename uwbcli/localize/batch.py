"""Whole logs (or chunks of one) through each tag's estimator: ``run`` per tag, the rows back in input order.

:func:`run_per_tag` is the one place where a multi-tag log is split by tag and its columns put back in the
log's order; :func:`run_method` (what ``uwb bench`` times) and the chunked stream of :mod:`.run` use it.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Hashable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from uwbcli.algorithms import Estimator, Tuning
from uwbcli.algorithms.channel_sigma import add_channel_term
from uwbcli.algorithms.progress import Progress, work_of
from uwbcli.localize.methods import check_smooth, estimator_columns, estimator_tuning, memoryless, method_class
from uwbcli.localize.ranges import PreparedRanges, estimator_anchors, expand_columns, mark_replayed, prepare_ranges
from uwbcli.model import RangeTable, Site, Track, tag_rows

if TYPE_CHECKING:
    from uwbcli.model import CalibrationTable

RunFn = Callable[[Estimator, np.ndarray, np.ndarray], dict[str, Any]]


def _run(est: Estimator, t: np.ndarray, ranges: np.ndarray) -> dict[str, Any]:
    return est.run(t, ranges)


def _smooth_run(est: Estimator, t: np.ndarray, ranges: np.ndarray) -> dict[str, Any]:
    from uwbcli.algorithms.smoother import smooth_run

    return smooth_run(est, t, ranges)


def run_per_tag(t: np.ndarray, tags: Sequence[str], ranges: np.ndarray, estimator: Callable[[str], Estimator],
                run: RunFn = _run, alike: Callable[[str], Hashable] | None = None) -> dict[str, Any]:
    """Each tag's epochs (first-seen order) through ``run(estimator(tag), t, ranges)``; its output columns in
    input order: numbers as float arrays, ``status`` a list. One tag: its columns as they come.

    A memoryless method (:func:`~uwbcli.localize.methods.memoryless`: each epoch solved on its own, the same
    fix whatever epochs share its call) runs every tag's epochs in one call, on the first tag's estimator (the
    only one made): a log of many tags pays a call's and an estimator's fixed cost once, not once per tag
    (5,000 tags of one epoch each: ILS 17 s -> 0.5 s of CPU). The rows are
    the same: the statuses exactly, the numbers but for the last bits of a sum (Gauss-Newton's working set
    adds its terms in an order that depends on its size: algorithms/gauss_newton.py), below 1e-13 m. Only
    tags whose estimators are alike (``alike(tag)`` equal: a calibration table covering some tags only gives
    the others another integrity test) share one."""
    groups = list(dict.fromkeys(tags))
    if len(groups) == 1:
        return run(estimator(groups[0]), t, ranges)
    first = estimator(groups[0])
    same = alike is None or len({alike(tag) for tag in groups}) == 1
    if run is _run and memoryless(type(first)) and same:
        return run(first, t, ranges)
    n = len(tags)
    data: dict[str, Any] = {}
    for k, (tag, rows) in enumerate(tag_rows(tags).items()):
        out = run(first if k == 0 else estimator(tag), t[rows], ranges[rows])
        for c, values in out.items():
            if c == "status":
                status = data.setdefault(c, [""] * n)
                for i, s in zip(rows.tolist(), values):
                    status[i] = s
            else:
                data.setdefault(c, np.full(n, np.nan))[rows] = values
    return data


def run_method(prepared: PreparedRanges, method: str, tuning: Tuning | None = None, smooth: bool = False,
               progress: Progress | None = None) -> Track:
    """One estimator per tag, each over its whole log with ``run``; results scattered back to input order.

    ``smooth``: a filter's track is then its Rauch-Tung-Striebel smoothed one (same columns; offline, see
    :mod:`uwbcli.algorithms.smoother`); a method that is not a filter is an error
    (:class:`~uwbcli.localize.methods.SmoothNeedsFilterError`). ``progress``: a batch method's (selfcal's)
    ``(done, total, stage)`` over every tag, each tag's share by its epochs (:mod:`uwbcli.algorithms.progress`).
    """
    cls = method_class(method)
    check_smooth(method, smooth)
    estimators: list[Estimator] = []
    tags: list[str] = []
    ranges = prepared.ranges_for(cls.slant_ranges)
    ids, xy, dz = prepared.anchor_ids, prepared.anchors_xy, prepared.anchor_dz
    chosen = subset_anchors(prepared, cls, tuning)  # cost follows the anchors that ranged (.ranges)
    if chosen is not None:
        cols = [prepared.anchor_ids.index(a) for a in chosen[0]]
        ids, xy, ranges = chosen[0], xy[cols], ranges[:, cols]
        dz = dz[cols] if dz is not None else None
    work = work_of(progress if cls.family == "batch" else None)
    epochs = Counter(prepared.tags)  # first-seen order, as run_per_tag runs the tags
    per_tag = work.split(list(epochs.values()), [f"tag {g}" for g in epochs] if len(epochs) > 1 else None) \
        if cls.family == "batch" and progress is not None else iter(())

    def estimator(tag: str) -> Estimator:
        tags.append(tag)
        estimators.append(cls(xy, estimator_tuning(tuning, tag in prepared.covered), ids, anchor_dz=dz))
        estimators[-1].progress = next(per_tag, None)
        estimators[-1].tag_height = prepared.tag_height or 0.0
        if not smooth and hasattr(estimators[-1], "keep_history"):
            estimators[-1].keep_history = False  # nothing reads it: a whole log's rows are not kept twice
        return estimators[-1]

    n = len(prepared.t)
    out = run_per_tag(prepared.t, prepared.tags, ranges, estimator, _smooth_run if smooth else _run,
                      prepared.covered.__contains__) \
        if n else {}
    work.finish()
    if n:  # the reported sx, sy with the channels' unmodelled errors (Eq. 2; the rows' x, y, status as they are)
        add_channel_term(out, ranges, xy, dz, cls, tuning or Tuning(), prepared.calibrated_rows(ranges, ids),
                         prepared.tag_height, prepared.tags, carry={})
    columns = estimator_columns(estimators[0] if estimators else estimator(""))
    source = {c: c for c in columns}
    if chosen is not None:
        columns, source = expand_columns(columns, ids, prepared.anchor_ids, chosen[1])
    data: dict[str, Any] = {}
    for c in columns[2:]:  # the track's column order; a column the method left out is blank
        default: Any = [""] * n if c == "status" else np.full(n, np.nan)
        data[c] = out.get(source[c], default)
    if "status" in data:  # a replayed row's fix is not ok (ranges.mark_replayed)
        data["status"] = mark_replayed(list(data["status"]), prepared.replayed)
    data["t"] = prepared.t
    data["tag"] = list(prepared.tags)
    several = len(tags) > 1  # one estimator per tag (a memoryless method's one serves every tag: its notes too)
    notes = list(prepared.notes or []) + [f"tag {tag}: {note}" if several else note
                                          for tag, est in zip(tags, estimators) for note in est.notes]
    return Track(columns, data, prepared.missing_channels, notes)


def subset_anchors(prepared: PreparedRanges, cls: type[Estimator], tuning: Tuning | None
                   ) -> tuple[list[str], str] | None:
    """The anchors a whole log's estimators are built over (:func:`~uwbcli.localize.ranges.estimator_anchors`):
    those with a range in ``prepared``, the site box's, one stand-in; None: the whole site. Batch methods
    (selfcal) and full 3D solving (``solve_z``: coplanarity is judged on the site) always take the whole site."""
    if cls.family == "batch" or (tuning is not None and tuning.solve_z):
        return None
    ranged = np.isfinite(prepared.ranges).any(axis=0) if len(prepared.t) else np.zeros(len(prepared.anchor_ids),
                                                                                          dtype=bool)
    return estimator_anchors(prepared.anchor_ids, prepared.anchors_xy,
                             [a for a, r in zip(prepared.anchor_ids, ranged.tolist()) if r])


def localize_table(table: RangeTable, site: Site, method: str, tuning: Tuning | None = None,
                   calibration: CalibrationTable | None = None, tag_height: float | None = None,
                   smooth: bool = False, progress: Progress | None = None, source: str | None = None) -> Track:
    """A whole range table at once (vectorised where the method allows); rows in the table's order.
    ``smooth``: filters' tracks RTS-smoothed; ``progress``: a batch method's (see :func:`run_method`). The swap
    test (:mod:`.swapcheck`, unless ``tuning.integrity.swap_check`` is off) on the table's first chunk: a pair
    that looks swapped makes every ``ok`` row ``suspect``, and a note says so."""
    prepared = prepare_ranges(table, site, calibration, tag_height, source)
    track = run_method(prepared, method, tuning, smooth, progress)
    if (tuning or Tuning()).integrity.swap_check and len(track):
        from uwbcli.localize.swapwatch import check_prepared

        swap = check_prepared(prepared)
        track.data["status"] = swap.statuses(list(track.data["status"]))
        track.notes.extend(line for line in [swap.new_warning(source)] if line)
    return track
