"""What a device parser yields: ranges of one tag, anchor-anchor ranges, or a device line kept verbatim.

Parsers never raise on input bytes: anything they cannot use becomes a :class:`DeviceLine` (kept for
``/uwb/device_log``) and is counted in the parser's ``counters``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal, Union

# The line formats a parser exists for (``make_parser``, ``uwb record --format``)
DeviceFormat = Literal["trek1000", "rtls", "dwm1001", "ros", "table"]

# What a tag report carries: bias-corrected ranges (``/uwb/ranges``) or raw ones (``/uwb/raw_ranges``)
ReportKind = Literal["ranges", "raw_ranges"]

# foxglove.Log levels
DEBUG, INFO, WARNING, ERROR = 1, 2, 3, 4


@dataclass
class TagRanges:
    """One report of one tag's ranges (metres by anchor id; an anchor without a valid range is absent).

    ``kind`` is ``"ranges"`` (bias-corrected: ``/uwb/ranges``) or ``"raw_ranges"`` (``/uwb/raw_ranges``).
    ``time`` is the parser's own time base in seconds (see each parser), None when the input has none.
    """

    kind: ReportKind
    tag: str
    ranges: dict[str, float]
    device: dict[str, Any]
    raw: str
    time: float | None = None


@dataclass
class AnchorRanges:
    """Anchor-anchor ranges in metres, keyed ``"A0-A1"`` (TREK1000 ``ma`` lines)."""

    ranges: dict[str, float]
    device: dict[str, Any]
    raw: str
    time: float | None = None


@dataclass
class DeviceLine:
    """A line that is not a range report, kept verbatim: a known status line, an unknown or bad line.

    ``reason`` says which (``"unknown"``, ``"truncated"``, ``"malformed"``, ``"stray"``, ``"header"``,
    ``"shell"``, ``"reset"`` ...); ``bad`` is True for lines counted as rejects.
    """

    text: str
    reason: str
    level: int = INFO
    bad: bool = False
    time: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)


Record = Union[TagRanges, AnchorRanges, DeviceLine]  # noqa: UP007 (a runtime alias: X | Y needs 3.10 types)
