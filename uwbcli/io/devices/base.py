"""What every line-oriented device parser shares: framing, counters, the no-raise guarantee, sequence gaps."""

from __future__ import annotations

import re
from collections import Counter
from collections.abc import Callable, Iterable, Iterator

from uwbcli.io.devices.framing import MAX_LINE, LineFramer, decode_line
from uwbcli.io.devices.records import WARNING, DeviceLine, Record


class LineParser:
    """Feed bytes, get records. Subclasses implement :meth:`parse_line` for one complete line.

    - ``feed(chunk)`` yields the records of every line the chunk completes; ``b""`` means "no data yet".
    - ``finish()`` yields what is still held (a partial line, pending epochs) at the end of the input.
    - ``reopen()`` tells the parser the stream restarted (port reopened): the partial line is dropped
      (counted ``truncated``) and the next line may be truncated too.
    - ``counters`` counts lines, records and every kind of reject. Nothing here raises on any byte sequence:
      an unexpected exception while parsing a line is caught and counted as ``parser_errors``.
    """

    name = "lines"

    def __init__(self, max_line: int = MAX_LINE) -> None:
        self.framer = LineFramer(max_line)
        self.counters: Counter[str] = Counter()
        self.line_number = 0
        self._first_line = True

    # -- streaming ---------------------------------------------------------------------------------------
    def feed(self, chunk: bytes) -> Iterator[Record]:
        self.counters["bytes"] += len(chunk)
        for raw in self.framer.feed(chunk):
            yield from self._line(raw)
        self.counters["overlong_lines"] = self.framer.overlong

    def finish(self) -> Iterator[Record]:
        yield from self._cut_tail("end of input inside a line")
        yield from self._safe(self.flush_pending)

    def starts_at_line_start(self) -> None:
        """Say the stream begins at a line start (not a port opened mid-line): its first line is judged
        like any other instead of being expected to be cut."""
        self._first_line = False

    def reopen(self) -> Iterator[Record]:
        yield from self._cut_tail("port lost inside a line")
        self._first_line = True

    def _cut_tail(self, note: str) -> Iterator[Record]:
        """The partial line the framer holds, if any, as a truncated line (counted)."""
        tail = self.framer.flush()
        if tail:
            self.counters["truncated"] += 1
            self.counters["bad_lines"] += 1
            yield DeviceLine(decode_line(tail), "truncated", WARNING, bad=True, extra={"note": note})

    # -- per line --------------------------------------------------------------------------------------
    def _line(self, raw: bytes) -> Iterator[Record]:
        self.line_number += 1
        self.counters["lines"] += 1
        first, self._first_line = self._first_line, False
        text = decode_line(raw)
        if not text.strip():
            self.counters["blank_lines"] += 1
            return
        try:
            records = list(self.parse_line(text, first))
        except Exception as err:  # the guarantee: a parser bug costs one line, never the recording
            self.counters["parser_errors"] += 1
            self.counters["bad_lines"] += 1
            records = [DeviceLine(text, "parser_error", WARNING, bad=True, extra={"error": repr(err)})]
        yield from records

    def _safe(self, fn: Callable[[], Iterable[Record]]) -> Iterator[Record]:
        try:
            records = list(fn())
        except Exception as err:
            self.counters["parser_errors"] += 1
            records = [DeviceLine("", "parser_error", WARNING, bad=True, extra={"error": repr(err)})]
        yield from records

    def reject(self, text: str, reason: str, first: bool, **extra: object) -> DeviceLine:
        """A line that looks like a report but is not one: counted; the first line after opening is
        expected to be cut and counts as ``truncated`` rather than ``malformed``."""
        if first and reason == "malformed":
            reason = "truncated"
        self.counters[reason] += 1
        self.counters["bad_lines"] += 1
        return DeviceLine(text, reason, WARNING, bad=True, extra=dict(extra))

    def unknown(self, text: str, first: bool) -> DeviceLine:
        if first:
            return self.reject(text, "truncated", first)
        self.counters["unknown_lines"] += 1
        self.counters["bad_lines"] += 1
        return DeviceLine(text, "unknown", WARNING, bad=True)

    @staticmethod
    def split_reports(start: re.Pattern[str], text: str) -> tuple[str, list[str]] | None:
        """A line cut where ``start`` matches (where a report begins: a merged line holds several): the text
        before the first report and each report's piece; None when no report begins in the line."""
        starts = [m.start() for m in start.finditer(text)]
        if not starts:
            return None
        bounds = starts + [len(text)]
        return text[: starts[0]], [text[a:b] for a, b in zip(bounds, bounds[1:])]

    def parse_line(self, text: str, first: bool) -> Iterator[Record]:  # pragma: no cover - abstract
        raise NotImplementedError

    def flush_pending(self) -> Iterator[Record]:
        """Records held back waiting for more lines (RTLS epochs); none by default."""
        return iter(())


class SeqTracker:
    """Sequence-number gaps per stream key: a wrapping counter (8 bits for TREK1000 RSEQ).

    ``step(key, seq)`` returns how many reports were missed since the last one of that key (0 when in
    order); a repeat counts as a duplicate. ``clear()`` forgets every key (after a board reset).
    """

    def __init__(self, modulo: int = 256) -> None:
        self.modulo = modulo
        self._last: dict[object, int] = {}
        self.gaps = 0
        self.missed = 0
        self.duplicates = 0

    def step(self, key: object, seq: int) -> int:
        last = self._last.get(key)
        self._last[key] = seq
        if last is None:
            return 0
        delta = (seq - last) % self.modulo
        if delta == 0:
            self.duplicates += 1
            return 0
        missed = delta - 1
        if missed:
            self.gaps += 1
            self.missed += missed
        return missed

    def clear(self) -> None:
        self._last.clear()
