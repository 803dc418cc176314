"""The rules for an epoch's fields, in one home: the CSV and the MCAP range-log readers both check them here.

- ``t``: a finite number of seconds, |t| <= ``MAX_TIME_S``.
- ``tag``: an id (:func:`uwbcli.model.check_id`: 1-32 of ``A-Z a-z 0-9 _ . -``; surrounding blanks dropped).
- a range: a finite, non-negative number of metres up to ``MAX_RANGE_M``; its anchor an id, not a reserved
  column name.
- ``point``: a string or nothing (blank = nothing); ``raw``: a string or nothing; ``device``: an object.

In MCAP a number must be a JSON number (not ``true``, not a string, not NaN / Infinity, which Python's JSON
accepts). Errors name where: a CSV's line and column, or an MCAP message's topic, index and log time.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

from uwbcli.errors import UwbError
from uwbcli.model import RESERVED_ANCHOR_IDS, Epoch, check_id
from uwbcli.model.ids import id_problem

RESERVED_COLUMNS = RESERVED_ANCHOR_IDS
MAX_RANGE_M = 1e6  # a range above this is no UWB range (and its square would be near overflow)
MAX_TIME_S = 1e10  # |t| in seconds: Unix time to the year 2286 (MCAP log times are 64-bit nanoseconds)
_KNOWN_IDS: set[str] = set()  # ids already checked (a log has few tags and anchors; bounded below)


def check_finite(value: float, shown: str, source: str | None, line: int | None, field: str) -> float:
    if not math.isfinite(value):
        raise UwbError(f"{shown} is not a finite number", source=source, line=line, field=field)
    return value


def check_time(value: float, shown: str, source: str | None, line: int | None) -> float:
    """A time in seconds: finite (checked by the caller) and |t| <= MAX_TIME_S."""
    if abs(value) > MAX_TIME_S:
        raise UwbError(f"time {shown} is out of range (|t| <= {MAX_TIME_S:g} s)", source=source, line=line,
                       field="t")
    return value


def check_range(value: float, shown: str, source: str | None, line: int | None, field: str) -> float:
    """A range in metres: finite (checked by the caller for CSV cells), not negative, at most MAX_RANGE_M."""
    if value < 0:
        raise UwbError(f"range {shown} is negative", source=source, line=line, field=field)
    if value > MAX_RANGE_M:
        raise UwbError(f"range {shown} is out of range (at most {MAX_RANGE_M:g} m)", source=source, line=line,
                       field=field)
    return value


def _remember(value: str) -> None:
    if len(_KNOWN_IDS) < 4096:
        _KNOWN_IDS.add(value)


def check_tag(value: str, source: str | None, line: int | None) -> str:
    """A tag id: blanks around it dropped, then the id rule of :func:`uwbcli.model.check_id`."""
    tag = value.strip()
    if tag in _KNOWN_IDS:
        return tag
    if not tag:
        raise UwbError("empty tag", source=source, line=line, field="tag")
    check_id(tag, "tag", source=source, line=line, field="tag")
    _remember(tag)
    return tag


def check_anchor_id(name: str, source: str | None, line: int | None, what: str = "anchor column name") -> str:
    """An anchor id: not empty, not a reserved column name, and the id rule."""
    if name in _KNOWN_IDS:
        return name
    if not name or name in RESERVED_COLUMNS:
        raise UwbError(f"bad {what} {name!r}", source=source, line=line)
    problem = id_problem(name, "anchor")
    if problem:
        raise UwbError(f"bad {what}: {problem}", source=source, line=line)
    _remember(name)
    return name


def json_number(value: Any, source: str | None, field: str) -> float:
    """A finite float from a JSON value: numbers only (``true`` and ``"1.5"`` are not numbers here)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise UwbError(f"{json_repr(value)} is not a number", source=source, field=field)
    try:
        number = float(value)
    except OverflowError:
        raise UwbError(f"{json_repr(value)} is too large", source=source, field=field) from None
    return check_finite(number, json_repr(value), source, None, field)


def json_repr(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def epoch_from_message(msg: Any, where: str | Callable[[], str], schema: str, log_time_ns: int | None = None) -> Epoch:
    """An :class:`Epoch` from a ``uwb.Ranges`` message, every field checked; ``where`` names the message
    (``walk.mcap: message 3 on /uwb/ranges (log time 1.000000000 s)``), or makes that name on an error."""
    try:
        return _epoch(msg, schema, log_time_ns)
    except UwbError as err:
        raise UwbError(err.message, source=where() if callable(where) else where, field=err.field) from None


def _epoch(msg: Any, schema: str, log_time_ns: int | None) -> Epoch:
    where = None
    if not isinstance(msg, Mapping):
        raise UwbError(f"not a {schema} message (a JSON {type(msg).__name__}, not an object)", source=where)
    for key in ("t", "tag", "ranges"):
        if key not in msg:
            raise UwbError(f"not a {schema} message: no {key!r}", source=where)
    t = msg["t"]
    if type(t) is not float or not math.isfinite(t):
        t = json_number(t, where, "t")
    if abs(t) > MAX_TIME_S:
        check_time(t, json_repr(t), where, None)
    tag = msg["tag"]
    if not isinstance(tag, str):
        raise UwbError(f"{json_repr(tag)} is not a string", source=where, field="tag")
    tag = check_tag(tag, where, None)
    raw_ranges = msg["ranges"]
    if not isinstance(raw_ranges, Mapping):
        raise UwbError(f"{json_repr(raw_ranges)} is not an object of ranges", source=where, field="ranges")
    ranges: dict[str, float] = {}
    isfinite = math.isfinite
    for anchor, value in raw_ranges.items():
        if anchor not in _KNOWN_IDS:
            check_anchor_id(anchor, where, None, "anchor id")
        if type(value) is float and isfinite(value) and 0 <= value <= MAX_RANGE_M:  # the fast path: a good range
            ranges[anchor] = value
            continue
        field = f"ranges.{anchor}"
        ranges[anchor] = check_range(json_number(value, where, field), json_repr(value), where, None, field)
    point = msg.get("point")
    if point is not None and not isinstance(point, str):
        raise UwbError(f"{json_repr(point)} is not a string", source=where, field="point")
    raw = msg.get("raw")
    if raw is not None and not isinstance(raw, str):
        raise UwbError(f"{json_repr(raw)} is not a string", source=where, field="raw")
    device = msg.get("device")
    if device is not None and not isinstance(device, Mapping):
        raise UwbError(f"{json_repr(device)} is not an object", source=where, field="device")
    return Epoch(t=t, tag=tag, ranges=ranges, point=(point.strip() or None) if point is not None else None,
                 raw=raw or None, device=dict(device) if device is not None else None, log_time_ns=log_time_ns)
