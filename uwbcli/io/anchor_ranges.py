"""Anchor-anchor ranges (TREK1000 ``ma`` reports, kept by ``uwb record`` on MCAP topic ``/uwb/anchor_ranges``):
one reader and one writer.

A message: ``{"t": seconds, "ranges": {"A0-A1": 5.01, "A0-A2": 6.3, "A1-A2": 3.9}, "raw": ..., "device": ...}``
(metres, keyed ``<anchor>-<anchor>``). A CSV log has no anchor-anchor ranges; an MCAP range log may hold both
topics, or only this one (``uwb simulate --anchor-ranges`` writes such a file).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from uwbcli.errors import UwbError
from uwbcli.io.mcap_io import iter_mcap_messages
from uwbcli.io.schemas import ANCHOR_RANGES_SCHEMA_NAME, TOPIC_ANCHOR_RANGES
from uwbcli.io.streams import display_name, is_mcap, open_binary_input, open_binary_output

if TYPE_CHECKING:
    from uwbcli.io.mcap_write_fast import Compression


@dataclass
class AnchorRangeLog:
    """Every anchor-anchor range of one or more logs, one row per range (time order within each file)."""

    t: list[float] = field(default_factory=list)
    pairs: list[tuple[str, str]] = field(default_factory=list)
    ranges: list[float] = field(default_factory=list)
    reports: int = 0  # messages read

    def counts(self) -> dict[str, int]:
        """Ranges per pair, keyed ``A0-A1``."""
        out: dict[str, int] = {}
        for a, b in self.pairs:
            out[f"{a}-{b}"] = out.get(f"{a}-{b}", 0) + 1
        return out

    def anchors(self) -> list[str]:
        """The anchors named, in order of first appearance."""
        seen: dict[str, None] = {}
        for a, b in self.pairs:
            seen.setdefault(a, None)
            seen.setdefault(b, None)
        return list(seen)


def parse_pair(key: str, source: str) -> tuple[str, str]:
    a, sep, b = key.partition("-")
    if not sep or not a or not b or a == b:
        raise UwbError(f"anchor-anchor range key {key!r} is not '<anchor>-<anchor>'", source=source,
                       field=TOPIC_ANCHOR_RANGES)
    return a, b


def read_anchor_ranges(paths: Iterable[str], out: AnchorRangeLog | None = None) -> AnchorRangeLog:
    """The ``/uwb/anchor_ranges`` messages of every MCAP in ``paths`` (CSV logs contribute nothing)."""
    out = out if out is not None else AnchorRangeLog()
    for path in paths:
        source = display_name(path)
        with open_binary_input(path) as stream:
            if not is_mcap(stream):
                continue
            for m in iter_mcap_messages(stream, source, topics=(TOPIC_ANCHOR_RANGES,)):
                if m.topic != TOPIC_ANCHOR_RANGES:
                    continue
                ranges = m.message.get("ranges") if isinstance(m.message, dict) else None
                t = m.message.get("t") if isinstance(m.message, dict) else None
                if not isinstance(ranges, dict) or not isinstance(t, (int, float)):
                    raise UwbError(f"message {out.reports + 1} on {TOPIC_ANCHOR_RANGES} is not a "
                                   f"{ANCHOR_RANGES_SCHEMA_NAME} message", source=source)
                out.reports += 1
                for key, value in ranges.items():
                    if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                        continue  # an invalid range (the firmware prints 0)
                    out.t.append(float(t))
                    out.pairs.append(parse_pair(key, source))
                    out.ranges.append(float(value))
    return out


def write_anchor_ranges(reports: Iterable[tuple[float, dict[str, float]]], path: str,
                        compression: Compression = "zstd") -> int:
    """An MCAP holding only ``/uwb/anchor_ranges`` (one message per report, chunks ``compression``'s); returns
    the count written."""
    from uwbcli.io.mcap_io import McapJsonWriter

    count = 0
    with open_binary_output(path) as stream:
        writer = McapJsonWriter(stream, compression=compression)
        for t, ranges in reports:
            msg: dict[str, Any] = {"t": t, "ranges": ranges}
            writer.write(TOPIC_ANCHOR_RANGES, ANCHOR_RANGES_SCHEMA_NAME, msg, log_time_ns=int(round(t * 1e9)))
            count += 1
        writer.finish()
    return count
