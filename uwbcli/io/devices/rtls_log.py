"""DecaRangeRTLS PC application log files (``yyyyMMdd_hhmmssRTLS_log.txt``), as tables.

Every line is ``T:hhmmsszzz:TYPE:...`` (decimal fields, CRLF, time of day only)::

    T:090531087:DecaRangeRTLS:LogFile:<binary bytes>:Conf:Tag0:1:Chan2   header (may hold binary garbage)
    T:090531088:RR:0:0:760:760:229:3301                                  one tag-anchor range
    T:hhmmsszzz:RA:... / LE:... / AP:...                                 anchor-anchor, app position, anchors

RR lines of one tag that share ``seq`` form one epoch (:data:`RR_FIELDS`). Each epoch gives a
``ranges`` record (the corrected range) and a ``raw_ranges`` record (the range before correction).

Time base: Unix seconds, UTC, of ``date`` (from the file name, else given, else 1970-01-01) plus the time
of day; a time of day more than 12 h earlier than the previous one is the next day (midnight rollover).
"""

from __future__ import annotations

import calendar
import datetime as dt
import os
import re
from collections import OrderedDict
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

from uwbcli.io.devices.base import LineParser, SeqTracker
from uwbcli.io.devices.records import INFO, AnchorRanges, DeviceLine, Record, TagRanges

RR_FIELDS: tuple[str, ...] = ("tag", "anchor", "range_mm", "corrected_mm", "seq", "nranges")
# Other line types: kept verbatim on the device log, by reason
OTHER_TYPES: dict[str, str] = {
    "DecaRangeRTLS": "header",
    "RA": "anchor-anchor ranges",
    "LE": "the app's own position estimate",
    "AP": "anchor positions",
}
FILE_NAME = re.compile(r"(\d{8})_(\d{6})RTLS_log")
_LINE = re.compile(r"T:(\d{9}):([A-Za-z]+):(.*)", re.S)
_INT = re.compile(r"-?\d{1,9}")
SEQ_MODULO = 256
DAY = 86400.0
GROUP_WINDOW_S = 0.5  # an epoch of another tag older than this is complete


def date_from_filename(path: str) -> dt.date | None:
    """The date in a ``yyyyMMdd_hhmmssRTLS_log.txt`` file name, or None."""
    m = FILE_NAME.search(os.path.basename(path))
    if not m:
        return None
    try:
        return dt.datetime.strptime(m.group(1), "%Y%m%d").date()
    except ValueError:
        return None


def time_of_day(text: str) -> float | None:
    """``hhmmsszzz`` -> seconds since midnight, None if it is not a valid time."""
    hh, mm, ss, zzz = int(text[0:2]), int(text[2:4]), int(text[4:6]), int(text[6:9])
    if hh > 23 or mm > 59 or ss > 60:
        return None
    return hh * 3600 + mm * 60 + ss + zzz / 1000.0


class DayClock:
    """Times of day -> Unix seconds from ``date`` (UTC midnight), with the midnight rollover: a time of day more
    than 12 h earlier than the previous one is the next day; ``rollovers`` counts them."""

    def __init__(self, date: dt.date | None = None) -> None:
        self.day0 = float(calendar.timegm((date or dt.date(1970, 1, 1)).timetuple()))
        self.days = 0
        self.rollovers = 0
        self._last_tod: float | None = None

    def absolute(self, tod: float) -> float:
        if self._last_tod is not None and tod < self._last_tod - DAY / 2:
            self.days += 1
            self.rollovers += 1
        self._last_tod = tod
        return self.day0 + self.days * DAY + tod


@dataclass
class _Group:
    tag: int
    seq: int
    nranges: int
    time: float
    tod: str
    lines: list[str] = field(default_factory=list)
    corrected: dict[str, float] = field(default_factory=dict)
    raw: dict[str, float] = field(default_factory=dict)
    invalid: dict[str, int] = field(default_factory=dict)


class RtlsLogParser(LineParser):
    """DecaRangeRTLS log -> one :class:`TagRanges` pair (ranges + raw_ranges) per tag epoch.

    Counters: ``RR`` lines, ``epochs``, ``seq_gaps``/``dropped`` (per tag), ``duplicates`` (an anchor twice
    in one epoch), ``invalid_ranges`` (negative), ``day_rollovers``, ``malformed``, ``unknown_lines``.
    """

    name = "rtls"

    def __init__(self, date: dt.date | None = None, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.date = date or dt.date(1970, 1, 1)
        self.clock = DayClock(self.date)
        # pending epochs in creation (= time) order: the old ones are at the front, so a line costs O(1)
        self._pending: OrderedDict[int, _Group] = OrderedDict()
        self.seq = SeqTracker(SEQ_MODULO)

    def _absolute(self, tod: float) -> float:
        t = self.clock.absolute(tod)
        self.counters["day_rollovers"] = self.clock.rollovers
        return t

    def parse_line(self, text: str, first: bool) -> Iterator[Record]:
        m = _LINE.match(text)
        if m is None:
            yield self.unknown(text, first)
            return
        tod = time_of_day(m.group(1))
        kind = m.group(2)
        if tod is None:
            yield self.reject(text, "malformed", first, note="bad time of day")
            return
        if kind != "RR":
            if kind in OTHER_TYPES:
                self.counters[kind] += 1
                yield DeviceLine(text, f"rtls_{kind}", INFO, time=self._absolute(tod),
                                 extra={"meaning": OTHER_TYPES[kind]})
            else:
                yield self.unknown(text, first)
            return
        parts = m.group(3).strip().split(":")
        if len(parts) != len(RR_FIELDS) or not all(_INT.fullmatch(p) for p in parts):
            yield self.reject(text, "malformed", first, note="RR line needs 6 integer fields")
            return
        f = dict(zip(RR_FIELDS, map(int, parts)))
        t = self._absolute(tod)
        self.counters["RR"] += 1
        yield from self._flush_older(f["tag"], f["seq"], t)
        group = self._pending.get(f["tag"])
        if group is None:
            group = self._pending[f["tag"]] = _Group(f["tag"], f["seq"], f["nranges"], t, m.group(1))
        anchor = f"A{f['anchor']}"
        if anchor in group.corrected or anchor in group.invalid:
            self.counters["duplicates"] += 1
        group.lines.append(text.rstrip())
        if f["corrected_mm"] < 0:
            group.invalid[anchor] = f["corrected_mm"]
            self.counters["invalid_ranges"] += 1
        else:
            group.corrected[anchor] = f["corrected_mm"] / 1000.0
        if f["range_mm"] >= 0:
            group.raw[anchor] = f["range_mm"] / 1000.0

    def _flush_older(self, tag: int, seq: int, t: float) -> Iterator[Record]:
        """Emit the pending epochs that are complete: this tag's epoch of another seq, and every epoch of
        another tag older than the window. The pending epochs are kept in creation order (their times do not
        decrease), so the old ones are a run at the front: linear in the lines, not in lines x pending tags."""
        done: list[int] = []
        same = self._pending.get(tag)
        for other, g in self._pending.items():
            if other == tag:
                if g.seq != seq:
                    done.append(other)
                continue
            if t - g.time <= GROUP_WINDOW_S:
                break
            done.append(other)
        if same is not None and same.seq != seq and tag not in done:
            done.append(tag)
        for other in done:
            yield from self._emit(self._pending.pop(other))

    def flush_pending(self) -> Iterator[Record]:
        for tag in sorted(self._pending, key=lambda k: self._pending[k].time):
            yield from self._emit(self._pending[tag])
        self._pending.clear()

    def _emit(self, g: _Group) -> Iterator[Record]:
        name = f"T{g.tag}"
        device: dict[str, Any] = {"format": self.name, "seq": g.seq, "nranges": g.nranges, "time_of_day": g.tod}
        missed = self.seq.step(name, g.seq)
        if missed:
            self.counters["seq_gaps"] += 1
            self.counters["dropped"] += missed
            device["missed_before"] = missed
        if g.invalid:
            device["invalid_ranges"] = dict(g.invalid)
        self.counters["epochs"] += 1
        raw = "\n".join(g.lines)
        yield TagRanges("ranges", name, dict(g.corrected), device, raw, g.time)
        yield TagRanges("raw_ranges", name, dict(g.raw), dict(device), raw, g.time)


__all__ = ["RtlsLogParser", "date_from_filename", "time_of_day", "RR_FIELDS", "AnchorRanges"]
