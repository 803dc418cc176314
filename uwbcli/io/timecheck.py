"""Time anomalies of a range log, per tag, in file order: backward jumps, long gaps, sequence-number wraps.

One checker for every stage that reads epochs (``uwb record``, ``uwb info``, ``uwb localize``)::

    check = TimeCheck()
    for epoch in epochs:
        check.step(epoch.tag, epoch.t, epoch_seq(epoch))
    check.warnings()    # one line per kind seen, e.g. "3 backward time jump(s) (largest 109.0 s, first at t=12.0)"

What counts (each tag on its own, epochs in the order the log holds them):

- a **backward jump**: an epoch earlier than the tag's epoch before it (a spliced log, a clock stepped back);
  its size is how far back; the tag's clock then goes on from the new time;
- a **long gap**: more than :data:`LONG_GAP_S` (5 s, the filters' restart limit ``MAX_GAP_S``) from one epoch
  of the tag to the next;
- a **sequence wrap**: a forward gap that the report's 8-bit sequence number (TREK1000 RSEQ) hides: the time
  elapsed says the board sent a whole number of 256 reports more than the sequence step says (at the tag's
  median report period), so the reports missed are ``256 k`` more than the sequence-gap count.

"first at t=" is the time of the tag's last epoch before the anomaly (where the log breaks).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any

from uwbcli.model import Epoch

LONG_GAP_S = 5.0  # the filters' restart limit (uwbcli.algorithms.tracking.MAX_GAP_S); a test keeps them equal
SEQ_MODULO = 256  # TREK1000 RSEQ: 8 bits
PERIOD_WINDOW = 32  # recent steps of a tag whose median is its report period


def epoch_seq(epoch: Epoch) -> int | None:
    """The report's sequence number when the device gave one (TREK1000 ``mc``), else None."""
    device = epoch.device or {}
    seq = device.get("seq") if isinstance(device, dict) else None
    return seq if isinstance(seq, int) and not isinstance(seq, bool) else None


@dataclass
class AnomalyCount:
    """How many of one kind, the largest (seconds), and where the first was (the time before it)."""

    count: int = 0
    largest_s: float = 0.0
    first_t: float | None = None
    extra: int = 0  # sequence wraps: reports missed beyond what the sequence numbers say

    def add(self, size_s: float, at_t: float, extra: int = 0) -> None:
        self.count += 1
        self.largest_s = max(self.largest_s, size_s)
        if self.first_t is None:
            self.first_t = at_t
        self.extra += extra

    def as_dict(self) -> dict[str, Any]:
        return {"count": self.count, "largest_s": round(self.largest_s, 6), "first_t": self.first_t}


@dataclass
class _TagClock:
    last_t: float | None = None
    last_seq: int | None = None
    steps: deque = field(default_factory=lambda: deque(maxlen=PERIOD_WINDOW))

    def period(self) -> float | None:
        if len(self.steps) < 3:
            return None
        ordered = sorted(self.steps)
        return ordered[len(ordered) // 2]


class TimeCheck:
    """Counts the time anomalies of a stream of epochs (see the module); ``step`` one epoch at a time."""

    KINDS = ("backward_jumps", "long_gaps", "seq_wraps")

    def __init__(self, long_gap_s: float = LONG_GAP_S, seq_modulo: int = SEQ_MODULO) -> None:
        self.long_gap_s = long_gap_s
        self.seq_modulo = seq_modulo
        self.backward = AnomalyCount()
        self.gaps = AnomalyCount()
        self.wraps = AnomalyCount()
        self._clocks: dict[str, _TagClock] = {}
        self.first_t: float | None = None  # the log's first and last epoch time, in file order
        self.last_t: float | None = None
        self.min_t = math.inf
        self.max_t = -math.inf

    def step(self, tag: str, t: float, seq: int | None = None) -> None:
        if self.first_t is None:
            self.first_t = t
        self.last_t = t
        self.min_t, self.max_t = min(self.min_t, t), max(self.max_t, t)
        clock = self._clocks.get(tag)
        if clock is None:
            clock = self._clocks[tag] = _TagClock()
        last_t, last_seq = clock.last_t, clock.last_seq
        clock.last_t = t
        clock.last_seq = seq
        if last_t is None:
            return
        dt = t - last_t
        if dt < 0:
            self.backward.add(-dt, last_t)
            return
        if dt > self.long_gap_s:
            self.gaps.add(dt, last_t)
            self._wrap(clock, dt, last_t, last_seq, seq)
            return
        if dt > 0:
            clock.steps.append(dt)
        self._wrap(clock, dt, last_t, last_seq, seq)

    def _wrap(self, clock: _TagClock, dt: float, last_t: float, last_seq: int | None, seq: int | None) -> None:
        """A gap whose sequence step hides whole turns of the counter."""
        if seq is None or last_seq is None or len(clock.steps) < 3:
            return
        if dt <= (self.seq_modulo // 2 + 0.5) * min(clock.steps):  # period >= min: by_time below the half turn
            return
        period = clock.period()
        if period is None or period <= 0:
            return
        by_time = round(dt / period) - 1  # reports the board sent in between, by the clock
        if by_time < self.seq_modulo // 2:
            return
        by_seq = (seq - last_seq - 1) % self.seq_modulo
        turns = int(round((by_time - by_seq) / self.seq_modulo))
        if turns >= 1:
            self.wraps.add(dt, last_t, extra=turns * self.seq_modulo)

    def observe(self, epochs: Iterable[Epoch]) -> Iterator[Epoch]:
        """The epochs unchanged, each one checked on its way through."""
        for epoch in epochs:
            self.step(epoch.tag, epoch.t, epoch_seq(epoch))
            yield epoch

    @property
    def in_time_order(self) -> bool:
        """No tag's time goes back (each tag in file order)."""
        return self.backward.count == 0

    @property
    def span_s(self) -> float:
        """max(t) - min(t): the time the log covers, whatever its order (0 without epochs)."""
        return self.max_t - self.min_t if self.max_t >= self.min_t else 0.0

    def any(self) -> bool:
        return bool(self.backward.count or self.gaps.count or self.wraps.count)

    def as_dict(self) -> dict[str, Any]:
        """The counts as ``uwb info --json`` and the record metadata give them."""
        out = {"backward_jumps": self.backward.as_dict(), "long_gaps": self.gaps.as_dict(),
               "seq_wraps": {**self.wraps.as_dict(), "reports_missed_beyond_seq": self.wraps.extra},
               "long_gap_limit_s": self.long_gap_s, "in_time_order": self.in_time_order}
        return out

    def warnings(self) -> list[str]:
        """One line per kind seen (none when the log's time is clean)."""
        lines = []
        b, g, w = self.backward, self.gaps, self.wraps
        if b.count:
            lines.append(f"{b.count} backward time jump(s) (largest {b.largest_s:.1f} s, first at t={b.first_t:.3f}): "
                         "the log is not in time order (a spliced log?)")
        if g.count:
            lines.append(f"{g.count} gap(s) longer than {self.long_gap_s:g} s (largest {g.largest_s:.1f} s, "
                         f"first at t={g.first_t:.3f})")
        if w.count:
            lines.append(f"{w.count} sequence-number wrap(s) inside gaps (largest gap {w.largest_s:.1f} s, first at "
                         f"t={w.first_t:.3f}): {w.extra} more reports missed than the sequence gaps count")
        return lines

    def short(self) -> str:
        """The counts in a few words for a status line ('' when clean)."""
        parts = []
        if self.backward.count:
            parts.append(f"{self.backward.count} time jumps back")
        if self.gaps.count:
            parts.append(f"{self.gaps.count} gaps > {self.long_gap_s:g} s")
        if self.wraps.count:
            parts.append(f"{self.wraps.count} seq wraps")
        return ", ".join(parts)
