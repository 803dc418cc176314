"""The calibration table: each tag-anchor channel's errors of Eq. 2 and their compensation, Eq. 5.

Model: ``measured = (1 + dSF) * true + B + u`` per channel; compensation ``r = (measured - B) / (1 + dSF)``.
Fitting it is the calibrate stage's (``uwbcli.calibrate``); reading and writing it ``uwbcli.io.calibration_file``.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from uwbcli.model.ids import listed

if TYPE_CHECKING:
    import numpy as np

    from uwbcli.model.ranges import RangeTable

MODEL_TEXT = "measured = (1 + scale_factor_error) * true + bias_m"
FORMAT = "uwb-calibration/1"


@dataclass
class ErrorStats:
    mean_m: float
    std_m: float


@dataclass
class ChannelCalibration:
    """One tag-anchor channel's fitted errors, with the ranging error statistics before and after."""

    tag: str
    anchor: str
    scale_factor_error: float
    bias_m: float
    samples: int = 0
    points: int = 0
    before: ErrorStats | None = None
    after: ErrorStats | None = None
    extra: dict[str, Any] = field(default_factory=dict)  # e.g. standard errors, robust-fit details

    def compensate(self, measured: np.ndarray | float) -> np.ndarray | float:
        """Eq. (5): (measured - B) / (1 + dSF)."""
        return (measured - self.bias_m) / (1.0 + self.scale_factor_error)


@dataclass
class CalibrationTable:
    channels: list[ChannelCalibration]
    common_bias_m: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)  # e.g. "method": "least-squares" | "huber" | "walk"
    source: str | None = field(default=None, compare=False)  # the file it was read from, for an error line
    site_sha256: str | None = field(default=None, compare=False)  # the site it was fitted on (its metadata)
    site_file: str | None = field(default=None, compare=False)  # that site's file name, as recorded

    def lookup(self, tag: str, anchor: str) -> ChannelCalibration | None:
        for ch in self.channels:
            if ch.tag == tag and ch.anchor == anchor:
                return ch
        return None

    def by_channel(self) -> dict[tuple[str, str], ChannelCalibration]:
        return {(c.tag, c.anchor): c for c in self.channels}

    def covers(self, tag: str, anchors: Iterable[str]) -> bool:
        """The table has a channel of ``tag`` to every one of ``anchors`` (so all its ranges are compensated)."""
        have = {c.anchor for c in self.channels if c.tag == tag}
        return all(a in have for a in anchors)


class CalibrationApplier:
    """Applies Eq. (5) to range rows of one anchor order, remembering channels the table lacks.

    ``missing`` collects (tag, anchor) pairs passed through unchanged, so the CLI can warn once for each.
    """

    def __init__(self, table: CalibrationTable, anchors: Iterable[str]) -> None:
        import numpy as np

        self.table = table
        self.anchors = list(anchors)
        self._cache: dict[str, tuple[np.ndarray, np.ndarray, list[str]]] = {}
        self.missing: list[tuple[str, str]] = []
        self._np = np

    def _coefficients(self, tag: str) -> tuple[np.ndarray, np.ndarray, list[str]]:
        np = self._np
        hit = self._cache.get(tag)
        if hit is None:
            channels = self.table.by_channel()
            bias = np.zeros(len(self.anchors))
            scale = np.ones(len(self.anchors))
            missing = []
            for j, a in enumerate(self.anchors):
                ch = channels.get((tag, a))
                if ch is None:
                    missing.append(a)
                else:
                    bias[j] = ch.bias_m
                    scale[j] = 1.0 + ch.scale_factor_error
            hit = self._cache[tag] = (bias, scale, missing)
            self.missing.extend((tag, a) for a in missing)
        return hit

    def check_matched(self) -> None:
        """A table that matched no channel of the tags it was applied to (no tag-anchor pair in common) is
        for another tag or site: an error naming the table's channels and the log's, not a run uncompensated
        with a warning per channel. Some channels matched: :func:`missing_channels_warning`'s one line."""
        if not self._cache or any(len(m) < len(self.anchors) for *_, m in self._cache.values()):
            return
        from uwbcli.errors import UwbError

        table = self.table
        tags = list(dict.fromkeys(c.tag for c in table.channels))
        anchors = list(dict.fromkeys(c.anchor for c in table.channels))
        raise UwbError(f"matches no channel of the log: the table has tag(s) {listed(tags, 8)} with anchor(s) "
                       f"{listed(anchors, 8)}, the log has tag(s) {listed(list(self._cache), 8)} with the site's "
                       f"anchor(s) {listed(self.anchors, 8)}: a table for another tag or site?", source=table.source)

    def apply(self, tag: str, ranges: np.ndarray) -> np.ndarray:
        """Compensate one epoch (m,) or many epochs (n, m) of one tag; NaN stays NaN.

        A range shorter than its channel's bias (the tag within ~B of the anchor) would come out negative:
        it is clipped to 0.
        """
        bias, scale, _ = self._coefficients(tag)
        return self._np.maximum((ranges - bias) / scale, 0.0)  # Eq. (5); maximum keeps NaN

    def apply_table(self, table: RangeTable) -> RangeTable:
        """A copy of a whole range table with Eq. (5) applied to every epoch, tag by tag."""
        from uwbcli.model.ranges import RangeTable, tag_rows

        if list(table.anchors) != self.anchors:
            raise ValueError("the applier was built for another anchor order")
        out = table.ranges.copy()
        for tag, rows in tag_rows(table.tags).items():
            out[rows] = self.apply(tag, table.ranges[rows])
        return RangeTable(t=table.t.copy(), tags=list(table.tags), anchors=list(table.anchors), ranges=out,
                          points=list(table.points))


def missing_channels_warning(channels: list[tuple[str, str]], past: bool = False,
                             table: CalibrationTable | None = None) -> str | None:
    """One line for every channel the calibration table lacks (ranges passed through uncompensated), or
    None; ``past``: of a run that is done ("were used"); ``table``: the table, its file named in the line."""
    if not channels:
        return None
    verb = "were" if past else "are"
    names = listed([f"{tag}-{anchor}" for tag, anchor in channels], 12)
    what = f"calibration table {table.source}" if table is not None and table.source else "calibration table"
    if len(channels) == 1:
        return f"{what} has no channel {names}: its ranges {verb} used uncompensated"
    return f"{what} has no channels {names} ({len(channels)}): their ranges {verb} used uncompensated"
