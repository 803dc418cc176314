"""EVK1000 / TREK1000 ("DecaRangeRTLS" ARM firmware 2.x) serial reports, as tables.

Each report is one printf line ending in CRLF (65 bytes)::

    mc 07 000004b0 000008e5 00000854 00000000 2cef 15 00af89a4 t0:0   tag-anchor ranges, bias corrected
    mr 07 000003d4 00000827 0000078c 00000000 2cef 15 40514051 t0:0   raw tag-anchor ranges
    ma 0e 00000000 000006d9 0000069c 0000026b 6cbd 51 00a0641e a0:0   anchor-anchor ranges (A0 only)

Fields (see :data:`LAYOUTS` and :data:`FIELDS`): MASK (bit k = RANGEk valid), RANGE0..3 in mm (hex),
NRANGES (16-bit running count of valid ranges, restarts on reset), RSEQ (8-bit range number, gaps =
dropped reports), DEBUG (mc/ma: ms tick since boot; mr: TX then RX antenna delay), and ``cT:A``: c the role
of the reporting board (``t``/``a``), T the tag the ranges belong to, A the anchor address. So a tag board
``t0:0`` reports its own ranges (tag T0) and a board acting as anchor A0 (``a3:0``) reports the ranges of
every tag it hears (here T3): the epoch's tag is always ``T<T>``; the reporting board is ``T<T>`` for a tag
and ``A<A>`` for an anchor.

Time base of :class:`Trek1000Parser` records: ``start`` plus the mc/ma tick elapsed since the first tick
seen, in seconds (continuing across board resets and the 32-bit wrap); mr lines take the time of the mc
line before them. The recorder replaces it with host receive time when recording a live port.

Field variants handled: clone firmwares that print 8 ranges or ``ffffffff`` for an invalid range,
DISCOVERY builds with 2-digit tag ids, a trailing space or extra field after ``cT:A``.
"""

from __future__ import annotations

import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any, Literal

from uwbcli.io.devices.base import LineParser, SeqTracker
from uwbcli.io.devices.records import INFO, WARNING, AnchorRanges, DeviceLine, Record, TagRanges


@dataclass(frozen=True)
class Layout:
    """One report type: what it carries and how the firmware prints it."""

    mid: str
    kind: Literal["ranges", "raw_ranges", "anchor_ranges"]
    description: str
    printf: str
    debug: tuple[tuple[str, int], ...]  # DEBUG field split: (name, hex digits), in print order
    range_names: tuple[str | None, ...] | None = None  # None: tag to A0..A<n-1>; None entries are unused


LAYOUTS: dict[str, Layout] = {
    "mc": Layout("mc", "ranges", "tag-anchor ranges, bias corrected",
                 "mc %02x %08x %08x %08x %08x %04x %02x %08x %c%d:%d", (("tick_ms", 8),)),
    "mr": Layout("mr", "raw_ranges", "raw tag-anchor ranges",
                 "mr %02x %08x %08x %08x %08x %04x %02x %04x%04x %c%d:%d",
                 (("tx_antenna_delay", 4), ("rx_antenna_delay", 4))),
    "ma": Layout("ma", "anchor_ranges", "anchor-anchor ranges, printed by A0 only",
                 "ma %02x %08x %08x %08x %08x %04x %02x %08x a0:0", (("tick_ms", 8),),
                 range_names=(None, "A0-A1", "A0-A2", "A1-A2")),
}

# Field order of every report: (name, hex digits); "ranges" repeats RANGE_COUNTS times.
FIELDS: tuple[tuple[str, int], ...] = (("mask", 2), ("ranges", 8), ("nranges", 4), ("seq", 2), ("debug", 8))
RANGE_COUNTS = (4, 8)  # TREK1000 prints 4; some clone firmwares print 8
INVALID_RANGE = 0xFFFFFFFF  # clone firmwares: "no range"
ROLES = {"t": "tag", "a": "anchor"}
SEQ_MODULO = 256
NRANGES_MODULO = 1 << 16
TICK_MODULO = 1 << 32
TICK_SLACK_MS = 1000  # a tick going back by less than this is jitter between report types, not a reset
# A tick more than this ahead of the previous report's (of the same type) is implausible until the next report
# confirms it (a real gap: reports lost for over an hour with the board running). A corrupt top hex digit moves
# the tick by 74.6 h or more, the next one by 4.7 h or more: both caught; a real gap under an hour is taken.
TICK_JUMP_MS = 3_600_000

# Non-report lines the firmware is known to print: (reason, pattern, level, meaning)
KNOWN_LINES: tuple[tuple[str, re.Pattern[str], int, str], ...] = (
    ("stray", re.compile(r"T[0-9a-fA-F]{8} [0-9a-fA-F]{8} time [0-9a-fA-F]{8} [0-9a-fA-F]{8}\s*"), WARNING,
     "a delayed transmit failed"),
)
# Report types the firmware prints in special builds only: kept, not parsed
OTHER_MIDS = {"me": "event counters (special builds)"}

_H = "[0-9A-Fa-f]"
_ESCAPED = re.compile(r"\\x[0-9a-f]{2}")
_START = re.compile(rf"m[a-z] {_H}{{2}} ")
_REPORT = re.compile(
    rf"(?P<mid>m[a-z]) (?P<mask>{_H}{{2}})(?P<ranges>(?: {_H}{{8}})+) (?P<nranges>{_H}{{4}}) "
    rf"(?P<seq>{_H}{{2}}) (?P<debug>{_H}{{8}}) (?P<role>[ta])(?P<tag>\d{{1,3}}):(?P<anchor>\d{{1,3}})"
    rf"(?P<extra>\s.*)?",
    re.S,
)


def format_report(mid: str, ranges_mm: Sequence[int | None], *, nranges: int, seq: int, tick: int = 0,
                  antenna_delays: tuple[int, int] = (0x4051, 0x4051), role: str = "t", tag: int = 0,
                  anchor: int = 0, mask: int | None = None) -> bytes:
    """One report exactly as the firmware prints it (with CRLF): the inverse of the parser.

    ``ranges_mm`` are RANGE0..3 (None = invalid: bit clear, printed 00000000); ``mask`` overrides the mask.
    """
    layout = LAYOUTS[mid]
    values = [0 if r is None else int(r) & 0xFFFFFFFF for r in ranges_mm]
    if mask is None:
        mask = sum(1 << k for k, r in enumerate(ranges_mm) if r is not None)
    if mid == "ma":
        args: tuple[Any, ...] = (mask, *values, nranges & 0xFFFF, seq & 0xFF, tick & 0xFFFFFFFF)
    elif mid == "mr":
        args = (mask, *values, nranges & 0xFFFF, seq & 0xFF, *antenna_delays, role, tag, anchor)
    else:
        args = (mask, *values, nranges & 0xFFFF, seq & 0xFF, tick & 0xFFFFFFFF, role, tag, anchor)
    return (layout.printf % args).encode("ascii") + b"\r\n"


def _wrapped(last: int, new: int, modulo: int) -> bool:
    """A decrease that is a counter wrap (near the top to near zero), not a restart."""
    return last >= modulo * 3 // 4 and new < modulo // 4


class Trek1000Parser(LineParser):
    """TREK1000 serial stream -> :class:`TagRanges` (mc, mr), :class:`AnchorRanges` (ma), :class:`DeviceLine`.

    Counters (``self.counters``): ``mc``/``mr``/``ma`` reports, ``seq_gaps`` and ``dropped`` (mc reports
    missed, per tag), ``anchor_dropped`` (ma), ``duplicates``, ``resets`` (NRANGES or tick restarted),
    ``tick_jumps`` (a tick implausibly far ahead: warned, that report keeps the previous time),
    ``invalid_ranges`` (mask bit set but ffffffff or negative), ``garbage_bytes`` (skipped before a report),
    ``truncated``, ``malformed``, ``unknown_lines``, ``stray_lines``, ``bad_lines`` (all rejects).
    """

    name = "trek1000"

    def __init__(self, start: float = 0.0, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.start = start
        self.seq = SeqTracker(SEQ_MODULO)
        self.anchor_seq = SeqTracker(SEQ_MODULO)
        self._last_tick: dict[str, int] = {}
        self._last_nranges: dict[str, int] = {}
        self._tick_base: int | None = None
        self._suspect_tick: dict[str, int] = {}
        self._offset = 0.0
        self._elapsed = 0.0

    # -- lines -----------------------------------------------------------------------------------------
    def parse_line(self, text: str, first: bool) -> Iterator[Record]:
        split = self.split_reports(_START, text)
        if split is None:
            yield self._other(text, first)
            return
        prefix, pieces = split
        if prefix.strip():
            self.counters["garbage_bytes"] += len(_ESCAPED.sub("?", prefix))  # \xNN was one byte
            if first:
                yield self.reject(prefix, "truncated", first, note="cut line before a report")
            else:
                yield DeviceLine(prefix, "garbage", WARNING, extra={"note": "bytes skipped before a report"})
        for i, piece in enumerate(pieces):
            yield from self._report(piece.rstrip("\r\n"), first and i == 0 and not prefix.strip())

    def _other(self, text: str, first: bool) -> DeviceLine:
        for reason, pattern, level, meaning in KNOWN_LINES:
            if pattern.fullmatch(text):
                self.counters[f"{reason}_lines"] += 1
                return DeviceLine(text, reason, level, extra={"meaning": meaning})
        return self.unknown(text, first)

    def _report(self, seg: str, first: bool) -> Iterator[Record]:
        m = _REPORT.fullmatch(seg)
        mid = seg[:2]
        if m is None:
            if mid in OTHER_MIDS and not first:
                self.counters[f"{mid}_lines"] += 1
                yield DeviceLine(seg, mid, INFO, extra={"meaning": OTHER_MIDS[mid]})
            else:
                yield self.reject(seg, "malformed", first)
            return
        layout = LAYOUTS.get(mid)
        if layout is None:
            self.counters[f"{mid}_lines"] += 1
            if mid in OTHER_MIDS:
                yield DeviceLine(seg, mid, INFO, extra={"meaning": OTHER_MIDS[mid]})
            else:
                yield self.unknown(seg, first)
            return
        values = [int(tok, 16) for tok in m["ranges"].split()]
        if len(values) not in RANGE_COUNTS or (layout.range_names and len(values) != len(layout.range_names)):
            yield self.reject(seg, "malformed", first, note=f"{len(values)} range fields")
            return
        mask = int(m["mask"], 16)
        nranges = int(m["nranges"], 16)
        seq = int(m["seq"], 16)
        debug = int(m["debug"], 16)
        role = ROLES[m["role"]]
        tag_id, anchor_id = int(m["tag"]), int(m["anchor"])
        device: dict[str, Any] = {"format": self.name, "mid": mid, "mask": mask, "nranges": nranges, "seq": seq}
        shift = 32
        for name, digits in layout.debug:
            shift -= 4 * digits
            device[name] = (debug >> shift) & ((1 << (4 * digits)) - 1)
        board = f"T{tag_id}" if role == "tag" else f"A{anchor_id}"
        device.update(role=role, board=board, tag_id=tag_id, anchor_id=anchor_id)
        if m["extra"] and m["extra"].strip():
            device["extra"] = m["extra"].strip()

        names: tuple[str | None, ...] = layout.range_names or tuple(f"A{k}" for k in range(len(values)))
        ranges: dict[str, float] = {}
        invalid: dict[str, str] = {}
        for k, (anchor, value) in enumerate(zip(names, values)):
            if anchor is None or not (mask >> k) & 1:
                continue
            if value == INVALID_RANGE or value >= 0x80000000:  # "no range", or a negative corrected range
                invalid[anchor] = f"{value:08x}"
                continue
            ranges[anchor] = value / 1000.0
        if invalid:
            device["invalid_ranges"] = invalid
            self.counters["invalid_ranges"] += len(invalid)

        tick = device.get("tick_ms")
        jump = self._tick_jump(mid, tick, seg)
        if jump is not None:  # not shifted: the report keeps the time base's current time
            yield jump
            device["tick_jump"] = True
            t = self.start + self._elapsed
        else:
            notice = self._check_reset(mid, nranges, tick, seg)
            if notice is not None:
                yield notice
            t = self._time(mid, tick)
        self.counters[mid] += 1
        raw = seg.rstrip()
        if layout.kind == "anchor_ranges":
            missed = self.anchor_seq.step(board, seq)
            if missed:
                self.counters["anchor_dropped"] += missed
                device["missed_before"] = missed
            yield AnchorRanges(ranges=ranges, device=device, raw=raw, time=t)
            return
        if layout.kind == "ranges":
            before = self.seq.gaps
            missed = self.seq.step(f"T{tag_id}", seq)
            self.counters["duplicates"] = self.seq.duplicates
            if missed:
                self.counters["seq_gaps"] += self.seq.gaps - before
                self.counters["dropped"] += missed
                device["missed_before"] = missed
        yield TagRanges(kind=layout.kind, tag=f"T{tag_id}", ranges=ranges, device=device, raw=raw, time=t)

    # -- resets and time -------------------------------------------------------------------------------
    def _tick_jump(self, mid: str, tick: int | None, seg: str) -> DeviceLine | None:
        """A warning when ``tick`` is implausibly far ahead of the last plausible tick of ``mid`` (more than
        :data:`TICK_JUMP_MS`, counted modulo 2^32 so a wrap from near the top to near zero is a small step):
        the tick is not taken (neither as the time base nor as the last tick, so a later small tick is not
        mistaken for a 32-bit wrap). The next report confirms a real jump when it is close after this one."""
        last = self._last_tick.get(mid)
        if tick is None or last is None or tick <= last:
            return None
        if tick - last <= TICK_JUMP_MS:
            self._suspect_tick.pop(mid, None)
            return None
        suspect = self._suspect_tick.pop(mid, None)
        if suspect is not None and 0 <= tick - suspect <= TICK_JUMP_MS:
            return None  # two reports agree: a real jump (reports lost), taken as it is
        self._suspect_tick[mid] = tick
        self.counters["tick_jumps"] += 1
        return DeviceLine(f"implausible tick jump {last:08x} -> {tick:08x} (+{(tick - last) / 1000.0:.0f} s): "
                          "the report keeps the previous time", "tick_jump", WARNING, extra={"line": seg})

    def _check_reset(self, mid: str, nranges: int, tick: int | None, seg: str) -> DeviceLine | None:
        why = ""
        last_tick = self._last_tick.get(mid)
        if tick is not None and last_tick is not None and tick < last_tick:
            if (tick - last_tick) % TICK_MODULO <= TICK_JUMP_MS:  # a 32-bit wrap: from near the top to small
                if self._tick_base is not None and mid == "mc":
                    self._tick_base -= TICK_MODULO
            elif last_tick - tick > TICK_SLACK_MS:
                why = f"tick {last_tick:08x} -> {tick:08x}"
        last_n = self._last_nranges.get(mid)
        if not why and last_n is not None and nranges < last_n and not _wrapped(last_n, nranges, NRANGES_MODULO):
            why = f"nranges {last_n:04x} -> {nranges:04x}"
        self._last_nranges[mid] = nranges
        if tick is not None:
            self._last_tick[mid] = tick
        if not why:
            return None
        self.counters["resets"] += 1
        self.seq.clear()
        self.anchor_seq.clear()
        self._last_nranges = {mid: nranges}
        self._last_tick = {mid: tick} if tick is not None else {}
        self._suspect_tick.clear()
        self._offset = self._elapsed
        self._tick_base = 0
        return DeviceLine(f"board reset detected ({why})", "reset", WARNING, extra={"notice": True, "line": seg})

    def _time(self, mid: str, tick: int | None) -> float:
        """mc ticks drive the time base; ma lines are placed on it; mr lines take the last mc time."""
        if tick is None:
            return self.start + self._elapsed
        if self._tick_base is None:
            self._tick_base = tick
        elapsed = self._offset + (tick - self._tick_base) / 1000.0
        if mid == "mc":
            self._elapsed = elapsed
        return self.start + elapsed
