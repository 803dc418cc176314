"""Ranges as the estimators see them: in the site's anchor order (NaN = no range), compensated with the
calibration table (Eq. 5) if one is given, then, when the anchors have z, reduced to horizontal ranges
``r_h = sqrt(max(r^2 - (z_a - h)^2, 0))`` with the tag height h.

A range to an anchor the site does not have is an error (:class:`UwbError` naming it): a log and a site that
disagree are almost always the wrong site file. Channels the calibration table lacks pass through
uncompensated and are listed in ``missing_channels``. A logger's stale repeats (an anchor's last range repeated
bit for bit while it is silent, beyond what chance explains: :class:`uwbcli.model.stale.StaleScreen`) are
dropped before anything else, as they come; a note says how many. A replayed block (rows whose whole range
vector repeats earlier rows' in a run: a logger re-sending its buffer, :class:`uwbcli.model.replay.ReplayScreen`)
is found on the raw ranges as they come: ``replayed`` masks the rows of the last call, whose fixes the run
marks :data:`REPLAYED` (:func:`mark_replayed`), and one note names the spans.

Cost follows the anchors that ranged, not the site's (:func:`estimator_anchors`): on a site of more than
:data:`SMALL_SITE` anchors the estimators are built over the anchors with a range in the log, plus the ones
that set the site's bounding box (the integrity box stays the site's), plus one unused anchor whose outputs
(an ``ekf-ec`` bias at its prior) stand in for every other unused anchor's columns (:func:`expand_columns`).
An anchor without any range changes no row (its states are never updated), so the rows are those of the
whole site, for any superset of the ranged anchors: the whole-file, chunked and live paths agree.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING

import numpy as np

from uwbcli.algorithms.base import mark_suspect
from uwbcli.algorithms.integrity import STATUS_SUSPECT
from uwbcli.model import Epoch, RangeTable, Site, horizontal_ranges, tag_rows
from uwbcli.model.record import Record

if TYPE_CHECKING:
    from uwbcli.model import CalibrationTable
    from uwbcli.model.replay import ReplaySpan


class RangePreparer:
    """Site-ordered range arrays from epochs or tables: calibration (Eq. 5), then the horizontal reduction."""

    def __init__(self, site: Site, calibration: CalibrationTable | None = None,
                 tag_height: float | None = None, anchors: Sequence[str] | None = None,
                 source: str | None = None, stale: bool = True) -> None:
        from uwbcli.model.stale import StaleScreen

        self.site = site
        self.source = source  # the log, named by an unknown anchor's error
        self.stale = StaleScreen() if stale else None  # drops stale repeats (``stale``: on)
        self._stale_note: int | None = None  # where in ``notes`` the count of dropped repeats is
        from uwbcli.model.replay import ReplayScreen

        self.replay = ReplayScreen()  # flags replayed rows (module docstring)
        self.replayed: np.ndarray | None = None  # the last call's rows flagged as replayed (None: none)
        self.replay_note: int | None = None  # where in ``notes`` the replay warning is
        self.most_ranges = 0  # the most ranges an epoch had (after the stale screen)
        self.anchor_ids = list(anchors) if anchors is not None else site.anchor_ids  # the estimators' anchors
        self.anchors_xy = site.anchor_xy(self.anchor_ids)
        self._column = {a: j for j, a in enumerate(self.anchor_ids)}
        self._unranged: dict[str, dict[str, int]] = {}  # per tag, the table's missing anchors not ranged yet
        self._ranged_missing: dict[tuple[str, str], None] = {}  # the table's missing channels that have ranged
        self._prepared = 0  # rows prepared so far (epoch, table)
        self._first_uncompensated: int | None = None  # the first of them with a range the table lacks
        self._covers: dict[str, bool] = {}  # per tag: covers(tag), the table's and the site's fact, found once
        self.applier = None
        if calibration is not None:
            from uwbcli.model import CalibrationApplier

            self.applier = CalibrationApplier(calibration, self.anchor_ids)
        self.tag_height = site.resolve_tag_height(tag_height)
        self.anchor_z: np.ndarray | None = (site.anchor_array(self.anchor_ids)[:, 2] if self.tag_height is not None
                                            else None)
        from uwbcli.model.scale import tag_height_warning

        note = tag_height_warning(site, self.tag_height)
        self.notes: list[str] = [note] if note else []  # inputs in the wrong unit (model/scale.py), to warn
        self._scale_checked = False
        # each anchor's height above the tag (0 on a 2D site): what a slant-range method models
        self.anchor_dz = (self.anchor_z - self.tag_height if self.anchor_z is not None and self.tag_height is not None
                          else np.zeros(len(self.anchor_ids)))

    @property
    def missing_channels(self) -> list[tuple[str, str]]:
        """(tag, anchor) channels the calibration table has no entry for and that have ranged (their ranges pass
        uncompensated; a site anchor that never ranged is not one), in the order they first ranged."""
        return list(self._ranged_missing)

    @property
    def calibrated(self) -> bool:
        """A calibration table is applied and has every channel that ranged so far (a site anchor that never
        ranged needs no entry: the swap test's "cannot tell" then names the table, not the lack of one)."""
        return self.applier is not None and not self._ranged_missing

    def calibrated_over(self, rows: int) -> bool:
        """A table is applied and the log's first ``rows`` rows prepared here have no range on a channel it lacks
        (what a test made on them was fed: the swap test's, swapwatch.py; :attr:`calibrated` over every row so
        far), the same however the rows came in blocks."""
        return self.applier is not None and (self._first_uncompensated is None or self._first_uncompensated >= rows)

    def _count_prepared(self, tags: Sequence[str], r: np.ndarray) -> None:
        """Count the rows ``r`` just prepared (of ``tags``), noting the first with an uncompensated range."""
        if self._first_uncompensated is None and self._ranged_missing:
            hit = np.flatnonzero(uncompensated(tags, np.atleast_2d(r), self.anchor_ids, self.missing_channels))
            if len(hit):
                self._first_uncompensated = self._prepared + int(hit[0])
        self._prepared += len(tags)

    def calibrated_rows(self, tags: Sequence[str], ranges: np.ndarray) -> np.ndarray | bool:
        """Per row of a block prepared here (``ranges`` in :attr:`anchor_ids` order): a table was applied and
        every range of the row was compensated (:func:`uncompensated`; the block's own missing channels are known
        once it is prepared); one bool where that holds for every row or none."""
        if self.applier is None or not self._ranged_missing:
            return self.applier is not None
        return ~uncompensated(tags, ranges, self.anchor_ids, self.missing_channels)

    def covers(self, tag: str) -> bool:
        """The calibration table has a channel of ``tag`` to every site anchor: known from the table and the site
        alone, before any range, so it is the same however a log is cut and on every path (what the integrity
        test's sigma is chosen by: localize/methods.estimator_tuning). Not :attr:`calibrated`, which follows the
        channels that ranged so far (a table lacking a channel that first ranges late read calibrated on a
        live run's first blocks, not on a file's first chunk)."""
        known = self._covers.get(tag)
        if known is None:
            known = self._covers[tag] = (self.applier is not None
                                         and self.applier.table.covers(tag, self.site.anchor_ids))
        return known

    def check_calibration(self) -> None:
        """The calibration table matched at least one channel of the tags seen (else an error: a table for
        another tag or site)."""
        if self.applier is not None:
            self.applier.check_matched()

    def column(self, anchor: str, ranged: bool = True) -> int | None:
        """The site column of ``anchor``; an anchor the site lacks is an error when it has a range (``ranged``),
        else None."""
        j = self._column.get(anchor)
        if j is None and ranged:
            if anchor in self.site.anchors:  # a subset was chosen without this anchor: a bug, said plainly
                raise RuntimeError(f"anchor {anchor!r} ranged but is not among the estimators' anchors")
            raise self.site.unknown_anchor(anchor, self.source)
        return j

    def _check_scale(self, r: np.ndarray) -> None:
        """The first ranges seen (as read) against the site's size: a log in mm or cm is one note."""
        if not self._scale_checked and np.isfinite(r).any():
            from uwbcli.model.scale import range_unit_warning

            self._scale_checked = True
            note = range_unit_warning(self.site, r, self.tag_height, self.source, self.anchor_ids)
            if note:
                self.notes.append(note)

    def _screen(self, tags: list[str], t: np.ndarray, r: np.ndarray) -> np.ndarray:
        """Raw ranges without their stale repeats, counted in a note (updated as the count grows); the most
        ranges an epoch has left counted in ``most_ranges``; the replayed rows in ``replayed`` (a note names
        the spans)."""
        self.replayed = self.replay.screen(tags, t, r) if len(r) else None
        if self.replayed is not None:
            if self.replay_note is None:
                self.replay_note = len(self.notes)
                self.notes.append("")
            self.notes[self.replay_note] = self.replay.warning(self.source)
        if self.stale is not None:
            r = self.stale.screen(tags, r)
            if self.stale.dropped:
                note = (f"{self.stale.dropped} range(s) dropped as stale repeats (bit-identical to the channel's "
                        "previous ones beyond chance so far: a logger repeating a silent anchor's last range; "
                        "`uwb doctor` lists the channels whose runs the whole log cannot call chance)")
                if self._stale_note is None:
                    self._stale_note = len(self.notes)
                    self.notes.append(note)
                else:
                    self.notes[self._stale_note] = note
        if len(r):
            self.most_ranges = max(self.most_ranges, int(np.isfinite(r).sum(axis=1).max()))
        return r

    def _finish(self, tag: str, r: np.ndarray, slant: bool) -> np.ndarray:
        if self.applier is not None:
            r = self.applier.apply(tag, r)  # Eq. 5, before the reduction
            if self._unranged.get(tag, True):  # the tag is new, or some channel it lacks has not ranged yet
                self._watch_uncalibrated(tag, r)
        if not slant:
            r = self.horizontal(r)
        return r

    def _watch_uncalibrated(self, tag: str, r: np.ndarray) -> None:
        """Note each channel of ``tag`` the table lacks that has a range in ``r`` (one epoch or many of ``tag``):
        :attr:`missing_channels` (known once the applier has seen the tag)."""
        assert self.applier is not None
        pending = self._unranged.get(tag)
        if pending is None:
            pending = self._unranged[tag] = {a: self._column[a] for t, a in self.applier.missing if t == tag}
        for anchor, col in list(pending.items()):
            if np.isfinite(r[..., col]).any():
                del pending[anchor]
                self._ranged_missing[(tag, anchor)] = None

    def horizontal(self, r: np.ndarray) -> np.ndarray:
        """Calibrated slant ranges reduced to horizontal ones (unchanged on a 2D site)."""
        if self.anchor_z is None:
            return r
        return horizontal_ranges(r, self.anchor_z, self.tag_height)  # type: ignore[arg-type]

    def epoch(self, epoch: Epoch, slant: bool = False) -> np.ndarray:
        """One epoch's ranges in site order, calibrated; reduced to horizontal unless ``slant``."""
        r = np.full(len(self.anchor_ids), np.nan)
        for a, value in epoch.ranges.items():
            r[self.column(a)] = value
        r = self._screen([epoch.tag], np.array([epoch.t], dtype=float), r[None])[0]
        if not self._scale_checked:
            self._check_scale(r)
        r = self._finish(epoch.tag, r, slant)
        self._count_prepared([epoch.tag], r)
        return r

    def table(self, table: RangeTable, slant: bool = False) -> np.ndarray:
        """A whole table's ranges in site order, calibrated; reduced to horizontal unless ``slant``."""
        r = np.full((len(table), len(self.anchor_ids)), np.nan)
        if any(a not in self.site.anchors for a in table.anchors):  # every ranged one named, not the first
            self.site.check_ranged_anchors(table.anchors, table.ranges, self.source)
        for k, a in enumerate(table.anchors):
            j = self.column(a, ranged=bool(np.isfinite(table.ranges[:, k]).any()))
            if j is not None:
                r[:, j] = table.ranges[:, k]
        r = self._screen(list(table.tags), np.asarray(table.t, dtype=float), r)
        self._check_scale(r)
        if self.applier is None:  # the reduction is the same for every tag
            r = self._finish("", r, slant)
        else:
            for tag, rows in tag_rows(table.tags).items():
                r[rows] = self._finish(tag, r[rows], slant)
        self._count_prepared(list(table.tags), r)
        return r


REPLAYED = STATUS_SUSPECT  # the status an ok fix of a replayed row takes


def mark_replayed(status: list[str], replayed: np.ndarray | None) -> list[str]:
    """``status`` with the ``ok`` of every replayed row (a mask, None: none) made :data:`REPLAYED` (a copy;
    :func:`~uwbcli.algorithms.base.mark_suspect`)."""
    if replayed is None:
        return status
    return mark_suspect(list(status), replayed)


SMALL_SITE = 16  # anchors: up to this many, estimators always take the whole site


def estimator_anchors(ids: Sequence[str], xy: np.ndarray, ranged: Iterable[str]
                      ) -> tuple[list[str], str] | None:
    """The anchors (of ``ids``, in order; ``xy`` their coordinates) estimators need when only ``ranged`` have
    ranges, and the unused anchor that stands in for the others' columns; None when the whole site is to be
    used (a small site, or little to leave out). See the module docstring."""
    ids = list(ids)
    if len(ids) <= SMALL_SITE:
        return None
    keep = set(ranged) & set(ids)
    for col in (0, 1):  # the anchors that set the site's box (integrity.site_box), a ranged one if it can
        for target in (xy[:, col].min(), xy[:, col].max()):
            at = [ids[j] for j in np.flatnonzero(xy[:, col] == target)]
            if not keep.intersection(at):
                keep.add(at[0])
    unused = [a for a in ids if a not in keep]
    if len(unused) <= 1:
        return None
    keep.add(unused[0])
    return [a for a in ids if a in keep], unused[0]


def expand_columns(columns: Sequence[str], subset: Sequence[str], full: Sequence[str], stand_in: str | None
                   ) -> tuple[list[str], dict[str, str]]:
    """The columns of a track over ``full`` anchors from those of an estimator over ``subset``: each run of
    per-anchor columns (``bias_<a>`` for every subset anchor, in order) becomes one per ``full`` anchor; also
    the source column of each (an unused anchor's is ``stand_in``'s)."""
    out: list[str] = []
    source: dict[str, str] = {}
    i, k = 0, len(subset)
    while i < len(columns):
        c = columns[i]
        if k and stand_in is not None and c.endswith("_" + subset[0]):
            prefix = c[: len(c) - len(subset[0])]
            if list(columns[i:i + k]) == [prefix + a for a in subset]:
                members = set(subset)
                for a in full:
                    out.append(prefix + a)
                    source[prefix + a] = prefix + (a if a in members else stand_in)
                i += k
                continue
        out.append(c)
        source[c] = c
        i += 1
    return out, source


def uncompensated(tags: Sequence[str], ranges: np.ndarray, anchor_ids: Sequence[str],
                  missing: Sequence[tuple[str, str]]) -> np.ndarray:
    """Per row (n,): the row has a range (``ranges`` (n, m), columns ``anchor_ids``) on a channel the calibration
    table lacks (``missing``: (tag, anchor)), so its ranges are not all compensated; a row's own fact, the same
    however the log is cut (what a fix's channel term is chosen by: channel_sigma.add_channel_term)."""
    out = np.zeros(len(ranges), dtype=bool)
    if missing and len(ranges):
        column = {a: j for j, a in enumerate(anchor_ids)}
        names = np.asarray(list(tags), dtype=object)
        for tag, anchor in missing:
            j = column.get(anchor)
            if j is not None:
                out |= (names == tag) & np.isfinite(ranges[:, j])
    return out


class PreparedRanges(Record):
    """What an estimator's ``run`` needs, per tag: times and site-ordered horizontal ranges."""

    anchor_ids: list[str]
    anchors_xy: np.ndarray
    t: np.ndarray
    tags: list[str]
    ranges: np.ndarray  # (n, m), calibrated and reduced to horizontal
    missing_channels: list[tuple[str, str]]
    tag_height: float | None = None  # the height the ranges were reduced with (None: 2D site)
    slant: np.ndarray | None = None  # (n, m), calibrated, not reduced (None: the same as ``ranges``, a 2D site)
    anchor_dz: np.ndarray | None = None  # (m,) each anchor's height above the tag (None: 0, a 2D site)
    notes: list[str] | None = None  # what looks wrong with the inputs (ranges in mm: model/scale.py), to warn
    replayed: np.ndarray | None = None  # (n,) rows flagged as replayed (None: none; model/replay.py)
    replay_spans: list[ReplaySpan] | None = None  # the replayed runs found
    replay_note: int | None = None  # where in ``notes`` the replay warning is (None: none)
    calibrated: bool = False  # a calibration table was applied, with every channel of the table (RangePreparer)
    covered: frozenset[str] = frozenset()  # the tags the table has a channel of to every site anchor (covers)
    first_uncompensated: int | None = None  # the first row with a range on a channel the table lacks (None: none)

    def __init__(self, anchor_ids: list[str], anchors_xy: np.ndarray, t: np.ndarray, tags: list[str],
                 ranges: np.ndarray, missing_channels: list[tuple[str, str]], tag_height: float | None = None,
                 slant: np.ndarray | None = None, anchor_dz: np.ndarray | None = None,
                 notes: list[str] | None = None, replayed: np.ndarray | None = None,
                 replay_spans: list[ReplaySpan] | None = None, replay_note: int | None = None,
                 calibrated: bool = False, covered: frozenset[str] = frozenset(),
                 first_uncompensated: int | None = None) -> None:
        self.anchor_ids = anchor_ids
        self.anchors_xy = anchors_xy
        self.t = t
        self.tags = tags
        self.ranges = ranges
        self.missing_channels = missing_channels
        self.tag_height = tag_height
        self.slant = slant
        self.anchor_dz = anchor_dz
        self.notes = notes
        self.replayed = replayed
        self.replay_spans = replay_spans
        self.replay_note = replay_note
        self.calibrated = calibrated
        self.covered = covered
        self.first_uncompensated = first_uncompensated

    def calibrated_over(self, rows: int) -> bool:
        """:attr:`calibrated` for the first ``rows`` epochs alone (what a test on them was fed): a table was
        applied and has every channel that ranged in them (a channel it lacks that first ranges later is not
        in them): :meth:`RangePreparer.calibrated_over`, from the row it found while preparing."""
        table = self.calibrated or bool(self.missing_channels)  # a table was applied (one lacking a channel too)
        return table and (self.first_uncompensated is None or self.first_uncompensated >= rows)

    def calibrated_rows(self, ranges: np.ndarray, anchor_ids: Sequence[str]) -> np.ndarray | bool:
        """Per row: a table was applied and every range of the row (``ranges``, columns ``anchor_ids``: the
        method's) was compensated (:func:`uncompensated`); one bool where that holds for every row or none."""
        if self.calibrated or not self.missing_channels:
            return self.calibrated
        return ~uncompensated(self.tags, ranges, anchor_ids, self.missing_channels)

    def input_notes(self) -> list[str]:
        """``notes`` but the replay warning: for a report that names the spans itself (``replay_spans``)."""
        return [note for i, note in enumerate(self.notes or []) if i != self.replay_note]

    def ranges_for(self, slant_ranges: bool) -> np.ndarray:
        """The ranges a method is given: slant ones if it models them (``Estimator.slant_ranges``)."""
        return self.slant if slant_ranges and self.slant is not None else self.ranges


def prepare_ranges(table: RangeTable, site: Site, calibration: CalibrationTable | None = None,
                   tag_height: float | None = None, source: str | None = None, stale: bool = True
                   ) -> PreparedRanges:
    """Calibrate (Eq. 5) and reduce a table once, so that estimators can be run (and timed) on it; its
    ``notes`` say what looks wrong with the inputs (model/scale.py; ``source``: the log, named in them and in
    its errors) and how many stale repeats were dropped (``stale``: on). Ranges to anchors the site lacks are an
    error naming every one of them (:meth:`~uwbcli.model.Site.check_ranged_anchors`), before any work."""
    site.check_ranged_anchors(table.anchors, table.ranges, source)
    prep = RangePreparer(site, calibration, tag_height, source=source, stale=stale)
    slant = prep.table(table, slant=True)
    prep.check_calibration()
    three_d = prep.anchor_z is not None
    return PreparedRanges(prep.anchor_ids, prep.anchors_xy, np.asarray(table.t, dtype=float), list(table.tags),
                          prep.horizontal(slant), prep.missing_channels, prep.tag_height,
                          slant if three_d else None, prep.anchor_dz if three_d else None, prep.notes,
                          prep.replayed, prep.replay.spans, prep.replay_note, prep.calibrated,
                          frozenset(tag for tag in dict.fromkeys(table.tags) if prep.covers(tag)),
                          prep._first_uncompensated)
