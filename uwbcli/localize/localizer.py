"""The streaming core of the localize stage: :class:`Localizer` (one estimator per tag, created at the tag's
first epoch), a chunk of epochs through it (:func:`localize_block`), and its rows one epoch at a time
(:func:`localize_epochs`) or a chunk at a time (:func:`localize_chunks`). :mod:`.run`'s :class:`LocalizeRun`
drives it over a file, a pipe or a whole table.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Iterator, Sequence
from itertools import islice
from typing import TYPE_CHECKING, Any

import numpy as np

from uwbcli.algorithms import Estimator, Tuning
from uwbcli.algorithms.channel_sigma import ChannelCarry, add_channel_term
from uwbcli.io.track import block_rows
from uwbcli.localize.batch import run_per_tag
from uwbcli.localize.methods import estimator_columns, estimator_tuning, method_class, track_columns
from uwbcli.localize.ranges import RangePreparer, estimator_anchors, expand_columns, mark_replayed
from uwbcli.model import Epoch, RangeTable, Site

if TYPE_CHECKING:
    from uwbcli.localize.swapwatch import SwapWatch
    from uwbcli.model import CalibrationTable

CHUNK = 4096  # epochs per vectorised run of the chunked and live paths


class Localizer:
    """Streaming localization of a multi-tag log: ``process(epoch)`` -> one output row (a dict)."""

    def __init__(self, site: Site, method: str, tuning: Tuning | None = None,
                 calibration: CalibrationTable | None = None, tag_height: float | None = None,
                 history: bool = True, anchors: tuple[list[str], str] | None = None) -> None:
        self.method = method
        self.history = history  # False: filters keep no per-epoch history (memory stays flat on long logs)
        self.cls = method_class(method)
        self.tuning = tuning or Tuning()
        # ``anchors``: (the estimators' anchors, the stand-in of the unused ones), from estimator_anchors
        self.prepare = RangePreparer(site, calibration, tag_height, anchors[0] if anchors is not None else None)
        self.estimators: dict[str, Estimator] = {}  # a memoryless method's serve every tag of a chunk
        self.tags: dict[str, None] = {}  # every tag seen, first-seen order
        self.carry: ChannelCarry = {}  # each tag's last channel term, for a filter's next rows (channel_term)
        probe_anchors = anchors or estimator_anchors(site.anchor_ids, site.anchor_xy(), ())
        if probe_anchors is None:
            self.columns = track_columns(method, site, self.tuning)
        else:  # the columns from a small estimator (one over 10,000 anchors takes seconds and a GB to build)
            probe = self.cls(site.anchor_xy(probe_anchors[0]), self.tuning, probe_anchors[0])
            self.columns, _ = expand_columns(estimator_columns(probe), probe_anchors[0], site.anchor_ids,
                                             probe_anchors[1])
        self.source = {c: c for c in self.columns}
        if anchors is not None:
            _, self.source = expand_columns(estimator_columns(probe), anchors[0], site.anchor_ids, anchors[1])
        self.count = 0
        self.fixes = 0
        self.statuses: dict[str, int] = {}
        self._reported = 0
        self.swap: SwapWatch | None = None  # the run's swap test (swapwatch.py), fed every block until it decides

    def estimator(self, tag: str) -> Estimator:
        est = self.estimators.get(tag)
        if est is None:
            prep = self.prepare  # the integrity test's sigma: calibrated where the table covers the tag
            est = self.estimators[tag] = self.cls(prep.anchors_xy, estimator_tuning(self.tuning, prep.covers(tag)),
                                                  prep.anchor_ids, anchor_dz=prep.anchor_dz)
            est.tag_height = self.prepare.tag_height or 0.0
            if not self.history and hasattr(est, "keep_history"):
                est.keep_history = False
        return est

    def process(self, epoch: Epoch) -> dict[str, Any]:
        ranges = self.prepare.epoch(epoch, self.cls.slant_ranges)
        out = self.channel_term(dict(self.estimator(epoch.tag).step(epoch.t, ranges)), ranges, [epoch.tag])
        if self.prepare.replayed is not None:
            out = {**out, "status": mark_replayed([out["status"]], self.prepare.replayed)[0]}
        self.tags.setdefault(epoch.tag)
        self._counted([out["x"]], [out["status"]])
        return {"t": epoch.t, "tag": epoch.tag, **{c: out[self.source[c]] for c in self.columns[2:]}}

    def channel_term(self, out: dict[str, Any], ranges: np.ndarray, tags: Sequence[str]) -> dict[str, Any]:
        """``out`` (a step's row or a run's columns, of the epochs of ``tags``) with the channels' unmodelled
        errors in its reported sx, sy (Eq. 2, :func:`~uwbcli.algorithms.channel_sigma.add_channel_term`; x, y,
        status as they are); a filter's row without a term of its own takes its tag's last, kept here from
        one chunk or epoch to the next as its estimator is."""
        prep = self.prepare
        add_channel_term(out, ranges, prep.anchors_xy, prep.anchor_dz, self.cls, self.tuning,
                         prep.calibrated_rows(tags, np.atleast_2d(ranges)), prep.tag_height, tags, self.carry)
        return out

    def _counted(self, x: Any, status: list[str]) -> None:
        self.count += len(status)
        self.fixes += int(np.count_nonzero(~np.isnan(np.asarray(x, dtype=float))))
        for s, n in Counter(status).items():
            self.statuses[s] = self.statuses.get(s, 0) + n

    @property
    def missing_channels(self) -> list[tuple[str, str]]:
        return self.prepare.missing_channels

    def new_missing_channels(self) -> list[tuple[str, str]]:
        """Channels found missing from the calibration table since the last call (warn once each)."""
        new = self.prepare.missing_channels[self._reported:]
        self._reported += len(new)
        return new


def localize_block(table: RangeTable, loc: Localizer) -> dict[str, Any]:
    """A chunk of epochs through each tag's vectorised ``run`` (each tag's estimator carries on from one chunk
    to the next): its track block, the run's columns (``t`` a float array, ``tag`` and ``status`` lists, the
    other numbers float arrays), counted into ``loc``'s counters."""
    ranges = loc.prepare.table(table, loc.cls.slant_ranges)
    if loc.swap is not None:  # before the block's rows: a file's first chunk is tested before any row
        loc.swap.feed(ranges)
    out = loc.channel_term(run_per_tag(table.t, table.tags, ranges, loc.estimator, alike=loc.prepare.covers), ranges,
                           table.tags)
    loc.tags.update(dict.fromkeys(table.tags))
    block: dict[str, Any] = {"t": np.asarray(table.t, dtype=float), "tag": list(table.tags)}
    for c in loc.columns[2:]:
        values = out[loc.source[c]]
        block[c] = list(values) if c == "status" else np.asarray(values, dtype=float)
    block["status"] = mark_replayed(block["status"], loc.prepare.replayed)
    if loc.swap is not None:
        block["status"] = loc.swap.statuses(block["status"])
    loc._counted(block[loc.columns[2]], block["status"])
    return block


def localize_chunks(epochs: Iterable[Epoch], loc: Localizer, chunk: int = CHUNK) -> Iterator[dict[str, Any]]:
    """Rows in input order, as :meth:`Localizer.process` gives them, but a chunk of epochs at a time through each
    tag's vectorised ``run`` (:func:`localize_block`: the rows are those of one ``run`` over the whole log).
    Memory is bounded by the chunk, not the log."""
    it = iter(epochs)
    while True:
        block = list(islice(it, chunk))
        if not block:
            return
        yield from block_rows(localize_block(RangeTable.from_epochs(block), loc))


def localize_epochs(epochs: Iterable[Epoch], site: Site, method: str, tuning: Tuning | None = None,
                    calibration: CalibrationTable | None = None, tag_height: float | None = None
                    ) -> Iterator[dict[str, Any]]:
    """Rows (dicts with :func:`track_columns`) in input order, one per epoch, each as soon as it is done."""
    loc = Localizer(site, method, tuning, calibration, tag_height)
    for epoch in epochs:
        yield loc.process(epoch)
