"""Any logger's table of ranges: one epoch a line, columns split by a delimiter, roles given by ``columns``.

    TableParser(columns="time,tag,A0,A1,A2,A3", delimiter="tab", time_format="hhmmssmmm", units="mm",
                date=dt.date(2024, 5, 2))

reads a TREK1000 lab logger's ``HHMMSSmmm<TAB>tag<TAB>r0<TAB>r1<TAB>r2<TAB>r3`` lines (millimetres).

- ``columns``: the role of each column, in order, comma-separated: ``time``, ``tag``, an anchor id (``A0``)
  for a range column, ``-`` for a column to skip; columns past the list are ignored. With a header line,
  ``ROLE=NAME`` picks the column named NAME (``time=stamp,tag=id,A0=r0``); ``ROLE=3`` the third column
  (1-based). Without a ``tag`` column every epoch is tag ``T0``; a numeric tag ``3`` is ``T3``.
- ``delimiter``: ``tab``, ``comma``, ``space`` (any run of blanks), ``semicolon`` or ``auto`` (the first line
  with a tab is tab-separated, else comma, else semicolon, else blanks).
- ``time_format``: ``hhmmssmmm`` (time of day: ``date``, default 1970-01-01, plus the time; a time more than
  12 h earlier than the previous one is the next day), ``s`` (seconds), ``ms`` (milliseconds), or ``iso``
  (ISO 8601; UTC when it names no zone). ``start`` is added to ``s`` and ``ms`` times.
- ``units``: ``mm`` or ``m``. An empty cell, ``nan``, ``-``, a range <= 0 or one of :data:`MAX_RANGE_M` or
  more (``4294967295`` mm: a logger's invalid marker) is no range (the numbers counted ``invalid_ranges``);
  so are the range cells a short line lacks (a missing time or tag cell is a bad line).

A line that is not an epoch (a header, a comment starting ``#``) is kept verbatim; a line with a bad field is
rejected (``malformed``) and :attr:`TableParser.first_problem` names its line and field.
"""

from __future__ import annotations

import datetime as dt
import math
import re
from collections.abc import Iterator
from typing import Any

from uwbcli.errors import UwbError
from uwbcli.io.devices.base import LineParser
from uwbcli.io.devices.records import INFO, DeviceLine, Record, TagRanges
from uwbcli.io.devices.rtls_log import DayClock, time_of_day
from uwbcli.model.numbers import iso_seconds

DELIMITERS = {"tab": "\t", "comma": ",", "semicolon": ";", "space": None}
DELIMITER_NAMES = (*DELIMITERS, "auto")
TIME_FORMATS = ("hhmmssmmm", "s", "ms", "iso")
UNITS = {"mm": 1000.0, "m": 1.0}  # divisors to metres (5600 / 1000 is 5.6 exactly, 5600 * 0.001 is not)
DEFAULT_COLUMNS = "time,tag,A0,A1,A2,A3"
_ANCHOR = re.compile(r"[A-Za-z][A-Za-z0-9_.-]{0,31}")
_NO_RANGE = {"", "nan", "NaN", "-", "NA", "null", "None"}
MAX_ABS_TIME = 1e11
MAX_RANGE_M = 1e5  # beyond this a range is a logger's invalid marker (0xffffffff mm is 4295 km)


def _number(text: str) -> float:
    """A finite decimal, or ValueError naming the text."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value) or "_" in text:
        raise ValueError(f"{text[:30]!r} is not a finite number")
    return value


def parse_columns(spec: str) -> list[tuple[str, str | None]]:
    """``columns`` as (role, column name or 1-based index or None for 'by position')."""
    out: list[tuple[str, str | None]] = []
    for k, item in enumerate(p.strip() for p in spec.split(",")):
        role, _, where = item.partition("=")
        role = role.strip()
        if role != "-" and role not in ("time", "tag") and not _ANCHOR.fullmatch(role):
            raise UwbError(f"--columns: item {k + 1} {item[:40]!r}: expected time, tag, an anchor id or -")
        out.append((role, where.strip() or None if "=" in item else None))
    roles = [r for r, _ in out if r != "-"]
    if "time" not in roles:
        raise UwbError("--columns: no time column")
    if not any(r not in ("time", "tag") for r in roles):
        raise UwbError("--columns: no anchor range column")
    dup = next((r for r in roles if roles.count(r) > 1), None)
    if dup:
        raise UwbError(f"--columns: {dup} given twice")
    return out


class TableParser(LineParser):
    """A delimited table, one epoch a line (see the module). Counters: ``epochs``, ``header``, ``comments``,
    ``malformed``, ``invalid_ranges``, ``day_rollovers``."""

    name = "table"

    def __init__(self, columns: str | None = None, delimiter: str = "auto", time_format: str = "hhmmssmmm",
                 units: str = "mm", date: dt.date | None = None, start: float = 0.0, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        if delimiter not in DELIMITER_NAMES:
            raise UwbError(f"--delimiter {delimiter!r}: expected one of {', '.join(DELIMITER_NAMES)}")
        if time_format not in TIME_FORMATS:
            raise UwbError(f"--time-format {time_format!r}: expected one of {', '.join(TIME_FORMATS)}")
        if units not in UNITS:
            raise UwbError(f"--units {units!r}: expected mm or m")
        self.spec = parse_columns(columns or DEFAULT_COLUMNS)
        self.by_name = any(w is not None for _, w in self.spec)
        self.delimiter = delimiter
        self.time_format = time_format
        self.divisor = UNITS[units]
        self.start = start
        self.clock = DayClock(date)
        self._index: dict[str, int] | None = None if self.by_name else {
            role: k for k, (role, _) in enumerate(self.spec) if role != "-"}
        self.first_problem = ""

    # -- fields -----------------------------------------------------------------------------------------
    def _split(self, text: str) -> list[str]:
        if self.delimiter == "auto":
            self.delimiter = next((n for n in ("tab", "comma", "semicolon") if str(DELIMITERS[n]) in text), "space")
        sep = DELIMITERS[self.delimiter]
        return [c.strip() for c in (text.split(sep) if sep else text.split())]

    def _header(self, cells: list[str]) -> bool:
        """Resolve ``ROLE=NAME`` columns from a header line; True if ``cells`` was the header."""
        names = {c: k for k, c in enumerate(cells)}
        index: dict[str, int] = {}
        for role, where in self.spec:
            if role == "-":
                continue
            if where is not None and where.isdigit():
                index[role] = int(where) - 1
            elif where is not None and where in names:
                index[role] = names[where]
            elif where is None and role in names:
                index[role] = names[role]
            else:
                return False
        self._index = index
        return True

    def _time(self, text: str) -> float:
        if self.time_format == "hhmmssmmm":
            tod = time_of_day(text) if re.fullmatch(r"\d{9}", text) else None
            if tod is None:
                raise ValueError(f"{text[:30]!r} is not a time of day HHMMSSmmm")
            t = self.clock.absolute(tod)
            self.counters["day_rollovers"] = self.clock.rollovers
            return t
        if self.time_format == "iso":
            try:
                return iso_seconds(text)
            except ValueError:
                raise ValueError(f"{text[:30]!r} is not an ISO 8601 time") from None
        value = _number(text)
        if abs(value) > MAX_ABS_TIME * (1000 if self.time_format == "ms" else 1):
            raise ValueError(f"{text[:30]!r} is out of range")
        return self.start + (value / 1000.0 if self.time_format == "ms" else value)

    def _range(self, text: str) -> float | None:
        if text in _NO_RANGE:
            return None
        value = _number(text) / self.divisor
        if not 0 < value < MAX_RANGE_M:  # 0 or negative: the logger's "no range"; a huge one: 0xffffffff
            self.counters["invalid_ranges"] += 1
            return None
        return value

    @staticmethod
    def _tag(text: str) -> str:
        if text.isdigit():
            return f"T{int(text)}"
        if not _ANCHOR.fullmatch(text):
            raise ValueError(f"{text[:30]!r} is not a tag id")
        return text

    # -- lines ------------------------------------------------------------------------------------------
    def parse_line(self, text: str, first: bool) -> Iterator[Record]:
        line = text.strip()
        if line.startswith("#"):
            self.counters["comments"] += 1
            yield DeviceLine(line, "comment", INFO)
            return
        cells = self._split(line)
        if self._index is None or (self.line_number == 1 and self.by_name):
            if self._header(cells):
                self.counters["header"] += 1
                yield DeviceLine(line, "header", INFO)
                return
            if self._index is None:
                yield self._bad(line, first, "header", "no header line names the --columns")
                return
        index = self._index
        field = "time"
        try:
            t = self._time(cells[index["time"]])
            field = "tag"
            tag = self._tag(cells[index["tag"]]) if "tag" in index else "T0"
            ranges: dict[str, float] = {}
            for role, k in index.items():
                if role in ("time", "tag"):
                    continue
                field = role
                r = self._range(cells[k]) if k < len(cells) else None
                if r is not None:
                    ranges[role] = r
        except IndexError:
            yield self._bad(line, first, field, f"missing (the line has {len(cells)} columns)")
            return
        except ValueError as err:
            if self.line_number == 1 and field == "time":  # a header the columns do not name
                self.counters["header"] += 1
                yield DeviceLine(line, "header", INFO)
                return
            yield self._bad(line, first, field, str(err))
            return
        self.counters["epochs"] += 1
        yield TagRanges("ranges", tag, ranges, {"format": self.name, "line": self.line_number}, line, t)

    def _bad(self, line: str, first: bool, field: str, why: str) -> DeviceLine:
        note = f"line {self.line_number}, field {field}: {why}"
        if not self.first_problem:
            self.first_problem = note
        return self.reject(line, "malformed", False, note=note)
