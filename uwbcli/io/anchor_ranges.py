"""Anchor-anchor ranges (TREK1000 ``ma`` reports, kept by ``uwb record`` on MCAP topic ``/uwb/anchor_ranges``):
one reader and one writer.

A message: ``{"t": seconds, "ranges": {"A0-A1": 5.01, "A0-A2": 6.3, "A1-A2": 3.9}, "raw": ..., "device": ...}``
(metres, keyed ``<anchor>-<anchor>``). A CSV log has no anchor-anchor ranges; an MCAP range log may hold both
topics, or only this one (``uwb simulate --anchor-ranges`` writes such a file).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from uwbcli.errors import UwbError
from uwbcli.io.epoch_fields import check_anchor_id, check_range, check_time, json_number, json_repr
from uwbcli.io.mcap_io import iter_mcap_messages
from uwbcli.io.mcap_read import describe_message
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
        """Ranges per pair, keyed ``A0-A1`` (a pair in either order is one distance: keyed as first seen)."""
        names: dict[frozenset[str], str] = {}
        out: dict[str, int] = {}
        for a, b in self.pairs:
            key = names.setdefault(frozenset((a, b)), f"{a}-{b}")
            out[key] = out.get(key, 0) + 1
        return out

    def anchors(self) -> list[str]:
        """The anchors named, in order of first appearance."""
        seen: dict[str, None] = {}
        for a, b in self.pairs:
            seen.setdefault(a, None)
            seen.setdefault(b, None)
        return list(seen)


def parse_pair(key: str, source: str) -> tuple[str, str]:
    """``<anchor>-<anchor>``: two anchor ids (the tag reader's rule, :func:`uwbcli.io.epoch_fields.check_anchor_id`),
    not the same one."""
    a, sep, b = key.partition("-")
    if not sep or not a or not b or a == b:
        raise UwbError(f"anchor-anchor range key {key!r} is not '<anchor>-<anchor>'", source=source,
                       field="ranges")
    for name in (a, b):
        check_anchor_id(name, source, None, f"anchor id in key {key!r}")
    return a, b


def report_ranges(ranges: dict[str, Any], source: str) -> list[tuple[tuple[str, str], float]]:
    """One report's ranges as (pair, metres), each value checked as the tag reader checks a range
    (:func:`uwbcli.io.epoch_fields.json_number` and ``check_range``: a JSON number, not ``true``, a string or
    NaN, finite, not negative, at most MAX_RANGE_M: one error naming the field); 0, the firmware's "no range",
    is left out. A pair given in both orders (``A0-A1`` and ``A1-A0``) is an error: two ranges of one distance
    in one report."""
    out: list[tuple[tuple[str, str], float]] = []
    seen: dict[frozenset[str], str] = {}
    for key, value in ranges.items():
        pair = parse_pair(key, source)
        other = seen.setdefault(frozenset(pair), key)
        if other != key:
            raise UwbError(f"the pair is also given as {other!r}: two ranges of one distance in one report",
                           source=source, field=f"ranges.{key}")
        field = f"ranges.{key}"
        metres = check_range(json_number(value, source, field), json_repr(value), source, None, field)
        if metres > 0:
            out.append((pair, metres))
    return out


def read_anchor_ranges(paths: Iterable[str], out: AnchorRangeLog | None = None) -> AnchorRangeLog:
    """The ``/uwb/anchor_ranges`` messages of every MCAP in ``paths`` (CSV logs contribute nothing); a bad
    message is one error naming the file, the message (index, log time) and the field."""
    out = out if out is not None else AnchorRangeLog()
    for path in paths:
        source = display_name(path)
        with open_binary_input(path) as stream:
            if not is_mcap(stream):
                continue
            for m in iter_mcap_messages(stream, source, topics=(TOPIC_ANCHOR_RANGES,)):
                if m.topic != TOPIC_ANCHOR_RANGES:
                    continue
                where = f"{source}: {describe_message(m.topic, m.index, m.log_time_ns)}"
                ranges = m.message.get("ranges") if isinstance(m.message, dict) else None
                if not isinstance(ranges, dict) or "t" not in m.message:
                    raise UwbError(f"not a {ANCHOR_RANGES_SCHEMA_NAME} message (no 't' and 'ranges' object)",
                                   source=where)
                t = json_number(m.message["t"], where, "t")
                check_time(t, json_repr(t), where, None)
                out.reports += 1
                for pair, metres in report_ranges(ranges, where):
                    out.t.append(t)
                    out.pairs.append(pair)
                    out.ranges.append(metres)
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
