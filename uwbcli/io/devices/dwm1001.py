"""DWM1001 / DWM1001-DEV (Qorvo PANS firmware) UART shell output: ``lec`` and ``lep``, as tables.

``lec`` on a tag prints, per location update (metres, 2 decimals; POS may be missing)::

    DIST,4,AN0,0C2B,0.00,0.00,2.10,3.02,AN1,...,AN3,...,POS,1.52,2.31,0.91,63

A ``DIST`` record is ``DIST,n`` then n blocks of :data:`ANCHOR_BLOCK`, then optionally :data:`POS_FIELDS`.
Ranges are keyed by the anchor's id as printed (e.g. ``0C2B``): name the anchors that way in the site file.
The tag itself is not named by ``lec``; it is the ``tag`` given (default ``T0``).
Expected noise: the shell echo (``dwm> lec``), fragments (``lePOS,...``), several records merged on one
line at high rates, TLV error bytes before the shell is entered.

Time base: none in the stream: ``start + index * period`` (index of the DIST record, period default 0.1 s,
the PANS default 10 Hz update rate). The recorder uses host receive time for a live port.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterator
from typing import Any

from uwbcli.io.devices.base import LineParser
from uwbcli.io.devices.records import INFO, DeviceLine, Record, TagRanges

ANCHOR_BLOCK: tuple[str, ...] = ("label", "id", "x", "y", "z", "dist")  # AN<k>,<id>,x,y,z,dist
POS_FIELDS: tuple[str, ...] = ("POS", "x", "y", "z", "qf")
MAX_ANCHORS = 64
_DIST = re.compile(r"DIST,")
_ID = re.compile(r"[0-9A-Za-z]{1,8}")
_LABEL = re.compile(r"AN\d{1,2}")


def _finite(text: str) -> float | None:
    try:
        v = float(text)
    except ValueError:
        return None
    return v if math.isfinite(v) and re.fullmatch(r"\s*-?\d+(\.\d+)?\s*", text) else None


class Dwm1001Parser(LineParser):
    """DWM1001 ``lec`` stream -> :class:`TagRanges` per DIST record; ``lep`` POS lines, shell lines -> logs.

    Counters: ``dist`` records, ``positions`` (POS-only lines), ``shell_lines``, ``fragments`` (a DIST
    record cut short: rejected; or trailing junk after a complete one: kept), ``unknown_lines``.
    """

    name = "dwm1001"

    def __init__(self, start: float = 0.0, period: float = 0.1, tag: str = "T0", **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.start = start
        self.period = period
        self.tag = tag
        self._index = 0

    def parse_line(self, text: str, first: bool) -> Iterator[Record]:
        split = self.split_reports(_DIST, text)
        if split is None:
            yield self._other(text, first)
            return
        head, pieces = split
        if head.strip() and not head.strip().startswith("dwm>"):
            self.counters["garbage_bytes"] += len(head)
        for piece in pieces:
            yield self._dist(piece.strip(), first)

    def _other(self, text: str, first: bool) -> DeviceLine:
        s = text.strip()
        if s.startswith("dwm>") or s in ("@", ""):
            self.counters["shell_lines"] += 1
            return DeviceLine(text, "shell", INFO)
        pos = s.find("POS,")
        if pos >= 0:
            fields = s[pos:].split(",")
            if len(fields) >= 5 and all(_finite(v) is not None for v in fields[-4:-1] if v) and not first:
                self.counters["positions"] += 1
                return DeviceLine(text, "position", INFO, extra={"fields": fields[1:]})
        return self.unknown(text, first)

    def _dist(self, seg: str, first: bool) -> Record:
        tokens = [t.strip() for t in seg.split(",")]
        try:
            n = int(tokens[1])
        except (IndexError, ValueError):
            return self.reject(seg, "fragments", first)
        if not 0 <= n <= MAX_ANCHORS or len(tokens) < 2 + 6 * n:
            return self.reject(seg, "fragments", first, note=f"DIST,{tokens[1]} cut short")
        ranges: dict[str, float] = {}
        anchors: dict[str, list[float]] = {}
        for k in range(n):
            block = dict(zip(ANCHOR_BLOCK, tokens[2 + 6 * k: 8 + 6 * k]))
            if not _LABEL.fullmatch(block["label"]) or not _ID.fullmatch(block["id"]):
                return self.reject(seg, "fragments", first, note=f"bad anchor block {k}")
            values = [_finite(block[f]) for f in ("x", "y", "z", "dist")]
            if any(v is None for v in values):
                return self.reject(seg, "fragments", first, note=f"bad number in anchor block {k}")
            anchor = block["id"].upper()
            anchors[anchor] = [values[0], values[1], values[2]]  # type: ignore[list-item]
            if values[3] is not None and values[3] >= 0:
                ranges[anchor] = values[3]
            else:
                self.counters["invalid_ranges"] += 1
        device: dict[str, Any] = {"format": self.name, "n": n, "anchors": anchors}
        rest = tokens[2 + 6 * n:]
        if rest and rest != [""]:
            pos = [_finite(v) for v in rest[1:5]]
            if len(rest) == 5 and rest[0] == "POS" and all(v is not None for v in pos):
                device["pos"] = pos[:3]
                device["qf"] = pos[3]
            else:
                self.counters["fragments"] += 1
                device["trailing"] = ",".join(rest)
        self.counters["dist"] += 1
        t = self.start + self._index * self.period
        self._index += 1
        return TagRanges("ranges", self.tag, ranges, device, seg, t)
