"""The localize stage without click: range epochs in, one track row per epoch out.

Per epoch: the ranges are put in the site's anchor order (NaN = no range), compensated with the
calibration table (Eq. 5) if one is given, then, when the anchors have z, reduced to horizontal ranges
``r_h = sqrt(max(r^2 - (z_a - h)^2, 0))`` with the tag height h (site ``tag_height`` or the caller's), and
handed to the tag's own estimator (created at the tag's first epoch).

A range to an anchor the site does not have is an error (:class:`UwbError` naming it): a log and a site
that disagree are almost always the wrong site file. Channels the calibration table lacks pass through
uncompensated and are listed in ``missing_channels`` (the CLI warns once per channel).

Two entry points: :func:`localize_epochs` streams (rows in input order, as soon as each epoch is done),
:func:`localize_table` does a whole :class:`RangeTable` with each estimator's vectorised ``run``
(what ``uwb bench`` times, see :func:`prepare_ranges`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import islice
from typing import Any, Iterable, Iterator

import numpy as np

from uwbcli.algorithms import METHOD_NAMES, REGISTRY, Estimator, Tuning
from uwbcli.model import CalibrationApplier, CalibrationTable
from uwbcli.errors import UwbError
from uwbcli.model import Track
from uwbcli.model import Epoch, RangeTable, Site, horizontal_ranges

BASE_COLUMNS = ["t", "tag", "x", "y"]


def method_class(method: str) -> type[Estimator]:
    try:
        return REGISTRY[method]
    except KeyError:
        raise UwbError(f"unknown method {method!r} (known: {', '.join(METHOD_NAMES)})") from None


def track_columns(method: str, site: Site, tuning: Tuning | None = None) -> list[str]:
    """The columns of a track of ``method`` on ``site``: t, tag, x, y, then the method's own (``tuning`` can
    add some: ``rejected`` with a robust loss)."""
    est = method_class(method)(site.anchor_xy(), tuning, site.anchor_ids)
    return BASE_COLUMNS + est.columns


class RangePreparer:
    """Site-ordered range arrays from epochs or tables: calibration (Eq. 5), then the horizontal reduction."""

    def __init__(self, site: Site, calibration: CalibrationTable | None = None,
                 tag_height: float | None = None) -> None:
        self.site = site
        self.anchor_ids = site.anchor_ids
        self.anchors_xy = site.anchor_xy()
        self._column = {a: j for j, a in enumerate(self.anchor_ids)}
        self.applier = CalibrationApplier(calibration, self.anchor_ids) if calibration is not None else None
        self.anchor_z: np.ndarray | None = None
        self.tag_height: float | None = None
        if site.dim == 3:
            h = tag_height if tag_height is not None else site.tag_height
            if h is None:
                raise UwbError("the site's anchors have z but no tag height is known: "
                               "add \"tag_height\" to the site file or pass --tag-height")
            self.anchor_z = site.anchor_array()[:, 2]
            self.tag_height = float(h)
        elif tag_height is not None:
            raise UwbError("a tag height needs anchors with z (the site's anchors are 2D)", field="--tag-height")

    @property
    def missing_channels(self) -> list[tuple[str, str]]:
        """(tag, anchor) channels the calibration table has no entry for, in order of discovery."""
        return list(self.applier.missing) if self.applier is not None else []

    def _finish(self, tag: str, r: np.ndarray) -> np.ndarray:
        if self.applier is not None:
            r = self.applier.apply(tag, r)  # Eq. 5, before the reduction
        if self.anchor_z is not None:
            r = horizontal_ranges(r, self.anchor_z, self.tag_height)  # type: ignore[arg-type]
        return r

    def unknown_anchor(self, anchor: str) -> UwbError:
        return UwbError(f"a range to anchor {anchor!r}, which the site does not have "
                        f"(site anchors: {', '.join(self.anchor_ids)})")

    def epoch(self, epoch: Epoch) -> np.ndarray:
        r = np.full(len(self.anchor_ids), np.nan)
        for a, value in epoch.ranges.items():
            j = self._column.get(a)
            if j is None:
                raise self.unknown_anchor(a)
            r[j] = value
        return self._finish(epoch.tag, r)

    def table(self, table: RangeTable) -> np.ndarray:
        r = np.full((len(table), len(self.anchor_ids)), np.nan)
        for k, a in enumerate(table.anchors):
            j = self._column.get(a)
            if j is None:
                if np.isfinite(table.ranges[:, k]).any():
                    raise self.unknown_anchor(a)
                continue
            r[:, j] = table.ranges[:, k]
        tags = np.array(table.tags, dtype=object)
        for tag in table.tag_ids():
            rows = tags == tag
            r[rows] = self._finish(tag, r[rows])
        return r


class Localizer:
    """Streaming localization of a multi-tag log: ``process(epoch)`` -> one output row (a dict)."""

    def __init__(self, site: Site, method: str, tuning: Tuning | None = None,
                 calibration: CalibrationTable | None = None, tag_height: float | None = None,
                 history: bool = True) -> None:
        self.method = method
        self.history = history  # False: filters keep no per-epoch history (memory stays flat on long logs)
        self.cls = method_class(method)
        self.tuning = tuning or Tuning()
        self.prepare = RangePreparer(site, calibration, tag_height)
        self.estimators: dict[str, Estimator] = {}
        self.columns = track_columns(method, site, self.tuning)
        self.count = 0
        self.fixes = 0
        self._reported = 0

    def estimator(self, tag: str) -> Estimator:
        est = self.estimators.get(tag)
        if est is None:
            est = self.estimators[tag] = self.cls(self.prepare.anchors_xy, self.tuning, self.prepare.anchor_ids)
            if not self.history and hasattr(est, "keep_history"):
                est.keep_history = False
        return est

    def process(self, epoch: Epoch) -> dict[str, Any]:
        ranges = self.prepare.epoch(epoch)
        out = self.estimator(epoch.tag).step(epoch.t, ranges)
        self.count += 1
        if out["x"] == out["x"]:
            self.fixes += 1
        return {"t": epoch.t, "tag": epoch.tag, **out}

    @property
    def missing_channels(self) -> list[tuple[str, str]]:
        return self.prepare.missing_channels

    def new_missing_channels(self) -> list[tuple[str, str]]:
        """Channels found missing from the calibration table since the last call (warn once each)."""
        missing = self.prepare.missing_channels
        new = missing[self._reported:]
        self._reported = len(missing)
        return new


def _chunk_table(block: list[Epoch]) -> RangeTable:
    """``RangeTable.from_epochs(block)`` (anchors in first-seen order, NaN where none), the ranges gathered as
    rows of floats and made an array at once instead of one numpy item assignment per range."""
    anchor_ids = list(dict.fromkeys(a for e in block for a in e.ranges))
    column = {a: j for j, a in enumerate(anchor_ids)}
    m = len(anchor_ids)
    blank = [math.nan] * m
    rows = []
    for e in block:
        row = blank.copy()
        for a, r in e.ranges.items():
            row[column[a]] = r
        rows.append(row)
    ranges = np.array(rows, dtype=float).reshape(len(block), m)
    return RangeTable(t=np.array([e.t for e in block], dtype=float), tags=[e.tag for e in block],
                      anchors=anchor_ids, ranges=ranges, points=[e.point for e in block])


def localize_chunks(epochs: Iterable[Epoch], loc: Localizer, chunk: int = 4096) -> Iterator[dict[str, Any]]:
    """Rows in input order, as :meth:`Localizer.process` gives them, but a chunk of epochs at a time through each
    tag's vectorised ``run`` (the tag's estimator carries on from one chunk to the next, so the rows are those
    of one ``run`` over the whole log). Memory is bounded by the chunk, not the log."""
    it = iter(epochs)
    while True:
        block = list(islice(it, chunk))
        if not block:
            return
        table = _chunk_table(block)
        ranges = loc.prepare.table(table)
        t = table.t
        tags = table.tags
        columns = loc.columns[2:]
        groups = list(dict.fromkeys(tags))
        if len(groups) == 1:  # one tag: its columns as they come
            out = loc.estimator(groups[0]).run(t, ranges)
            data = [out[c] if c == "status" else out[c].tolist() for c in columns]
        else:
            n = len(block)
            data = [[None] * n for _ in columns]
            for tag in groups:
                rows = [i for i, g in enumerate(tags) if g == tag]
                sel = np.array(rows)
                out = loc.estimator(tag).run(t[sel], ranges[sel])
                for col, c in zip(data, columns):
                    values = out[c]
                    for i, v in zip(rows, values if c == "status" else values.tolist()):
                        col[i] = v
        x = data[0]
        loc.count += len(block)
        loc.fixes += sum(1 for v in x if v == v)
        keys = ["t", "tag"] + columns
        for values in zip(t.tolist(), tags, *data):
            yield dict(zip(keys, values))


class _ReaderFailed:
    def __init__(self, error: BaseException) -> None:
        self.error = error


_END = object()


def localize_as_available(epochs: Iterable[Epoch], loc: Localizer, max_chunk: int = 4096
                          ) -> Iterator[dict[str, Any]]:
    """Rows in input order for a stream (stdin): a reader thread parses epochs into a queue, and each round
    takes every epoch parsed so far (up to ``max_chunk``) through :func:`localize_chunks`. A live board's epoch
    is thus localized and written as soon as it arrives, while a whole file piped in goes at the chunked,
    vectorised speed; the rows are the same either way (each tag's estimator carries on across chunks).
    An error while reading comes after the rows of every epoch read before it."""
    import queue
    import threading

    pending: "queue.Queue[Any]" = queue.Queue(maxsize=4 * max_chunk)

    def read() -> None:
        try:
            for epoch in epochs:
                pending.put(epoch)
        except BaseException as err:  # handed to the consumer, which raises it in its own thread
            pending.put(_ReaderFailed(err))
        else:
            pending.put(_END)

    threading.Thread(target=read, name="uwb-reader", daemon=True).start()
    while True:
        item = pending.get()
        block: list[Epoch] = []
        while isinstance(item, Epoch):
            block.append(item)
            if len(block) >= max_chunk:
                item = None
                break
            try:
                item = pending.get_nowait()
            except queue.Empty:
                item = None
        if block:
            yield from localize_chunks(block, loc, chunk=max_chunk)
        if isinstance(item, _ReaderFailed):
            raise item.error
        if item is _END:
            return


def localize_epochs(epochs: Iterable[Epoch], site: Site, method: str, tuning: Tuning | None = None,
                    calibration: CalibrationTable | None = None, tag_height: float | None = None
                    ) -> Iterator[dict[str, Any]]:
    """Rows (dicts with :func:`track_columns`) in input order, one per epoch, each as soon as it is done."""
    loc = Localizer(site, method, tuning, calibration, tag_height)
    for epoch in epochs:
        yield loc.process(epoch)


@dataclass
class PreparedRanges:
    """What an estimator's ``run`` needs, per tag: times and site-ordered horizontal ranges."""

    anchor_ids: list[str]
    anchors_xy: np.ndarray
    t: np.ndarray
    tags: list[str]
    ranges: np.ndarray  # (n, m), calibrated and reduced
    missing_channels: list[tuple[str, str]]

    def tag_rows(self) -> Iterator[tuple[str, np.ndarray]]:
        """(tag, indices of its epochs) in first-seen order."""
        tags = np.array(self.tags, dtype=object)
        for tag in dict.fromkeys(self.tags):
            yield tag, np.flatnonzero(tags == tag)


def prepare_ranges(table: RangeTable, site: Site, calibration: CalibrationTable | None = None,
                   tag_height: float | None = None) -> PreparedRanges:
    """Calibrate (Eq. 5) and reduce a table once, so that estimators can be run (and timed) on it."""
    prep = RangePreparer(site, calibration, tag_height)
    ranges = prep.table(table)
    return PreparedRanges(prep.anchor_ids, prep.anchors_xy, np.asarray(table.t, dtype=float), list(table.tags),
                          ranges, prep.missing_channels)


def can_smooth(method: str) -> bool:
    """Whether ``method`` keeps the per-epoch history a Rauch-Tung-Striebel smoother needs (the filters)."""
    return method_class(method).family == "filter"


def run_method(prepared: PreparedRanges, method: str, tuning: Tuning | None = None, smooth: bool = False) -> Track:
    """One estimator per tag, each over its whole log with ``run``; results scattered back to input order.

    ``smooth``: a filter's track is then its Rauch-Tung-Striebel smoothed one (same columns; offline, see
    :mod:`uwbcli.algorithms.smoother`); a method that is not a filter is an error.
    """
    cls = method_class(method)
    if smooth and not can_smooth(method):
        raise UwbError(f"--smooth needs a filter method; {method} is {cls.family}")
    n = len(prepared.t)
    columns: list[str] | None = None
    data: dict[str, Any] = {}
    for tag, rows in prepared.tag_rows():
        est = cls(prepared.anchors_xy, tuning, prepared.anchor_ids)
        if smooth:
            from uwbcli.algorithms.smoother import smooth_run

            out = smooth_run(est, prepared.t[rows], prepared.ranges[rows])
        else:
            out = est.run(prepared.t[rows], prepared.ranges[rows])
        if columns is None:
            columns = BASE_COLUMNS + est.columns
            data = {c: np.full(n, np.nan) for c in columns[2:]}
            data["status"] = [""] * n
        for c, values in out.items():
            if c == "status":
                for i, s in zip(rows.tolist(), values):
                    data["status"][i] = s
            else:
                data[c][rows] = values
    if columns is None:  # an empty log
        est = cls(prepared.anchors_xy, tuning, prepared.anchor_ids)
        columns = BASE_COLUMNS + est.columns
        data = {c: np.zeros(0) for c in columns[2:]}
        data["status"] = []
    data["t"] = prepared.t
    data["tag"] = list(prepared.tags)
    return Track(columns, data, prepared.missing_channels)


def localize_table(table: RangeTable, site: Site, method: str, tuning: Tuning | None = None,
                   calibration: CalibrationTable | None = None, tag_height: float | None = None,
                   smooth: bool = False) -> Track:
    """A whole range table at once (vectorised where the method allows); rows in the table's order.
    ``smooth``: filters' tracks RTS-smoothed (see :func:`run_method`)."""
    return run_method(prepare_ranges(table, site, calibration, tag_height), method, tuning, smooth)
