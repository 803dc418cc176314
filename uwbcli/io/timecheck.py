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
- a **repeated time**: an epoch at the very time of the tag's epoch before it (every row written twice, a clock
  that did not advance);
- a **sequence wrap**: a forward gap that the report's 8-bit sequence number (TREK1000 RSEQ) hides: the time
  elapsed says the board sent a whole number of 256 reports more than the sequence step says (at the tag's
  median report period), so the reports missed are ``256 k`` more than the sequence-gap count.

"first at t=" is the time of the tag's last epoch before the anomaly (where the log breaks).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Iterator, Sequence
from typing import TYPE_CHECKING, Any

from uwbcli.model import Epoch
from uwbcli.model.ranges import epoch_seq
from uwbcli.model.record import Record

if TYPE_CHECKING:
    import numpy as np

    from uwbcli.model import RangeTable

__all__ = ["LONG_GAP_S", "SEQ_MODULO", "AnomalyCount", "TimeCheck", "epoch_seq", "table_time_warnings"]

LONG_GAP_S = 5.0  # the filters' restart limit (uwbcli.algorithms.tracking.MAX_GAP_S); a test keeps them equal
SEQ_MODULO = 256  # TREK1000 RSEQ: 8 bits
PERIOD_WINDOW = 32  # recent steps of a tag whose median is its report period


class AnomalyCount(Record):
    """How many of one kind, the largest (seconds), and where the first was (the time before it)."""

    count: int = 0
    largest_s: float = 0.0
    first_t: float | None = None
    extra: int = 0  # sequence wraps: reports missed beyond what the sequence numbers say

    def __init__(self, count: int = 0, largest_s: float = 0.0, first_t: float | None = None, extra: int = 0) -> None:
        self.count = count
        self.largest_s = largest_s
        self.first_t = first_t
        self.extra = extra

    def add(self, size_s: float, at_t: float, extra: int = 0) -> None:
        self.count += 1
        self.largest_s = max(self.largest_s, size_s)
        if self.first_t is None:
            self.first_t = at_t
        self.extra += extra

    def as_dict(self) -> dict[str, Any]:
        return {"count": self.count, "largest_s": round(self.largest_s, 6), "first_t": self.first_t}


class _TagClock(Record):
    last_t: float | None = None
    last_seq: int | None = None
    steps: deque

    def __init__(self, last_t: float | None = None, last_seq: int | None = None, steps: deque | None = None) -> None:
        self.last_t = last_t
        self.last_seq = last_seq
        self.steps = deque(maxlen=PERIOD_WINDOW) if steps is None else steps


class TimeCheck:
    """Counts the time anomalies of a stream of epochs (see the module); ``step`` one epoch at a time."""

    KINDS = ("backward_jumps", "long_gaps", "seq_wraps", "repeated_times")

    def __init__(self, long_gap_s: float = LONG_GAP_S, seq_modulo: int = SEQ_MODULO) -> None:
        self.long_gap_s = long_gap_s
        self.seq_modulo = seq_modulo
        self.backward = AnomalyCount()
        self.gaps = AnomalyCount()
        self.wraps = AnomalyCount()
        self.repeats = AnomalyCount()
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
        else:
            self.repeats.add(0.0, last_t)
        self._wrap(clock, dt, last_t, last_seq, seq)

    def _wrap(self, clock: _TagClock, dt: float, last_t: float, last_seq: int | None, seq: int | None) -> None:
        """A gap whose sequence step hides whole turns of the counter."""
        if seq is None or last_seq is None:
            return
        extra = self._hidden_reports(clock.steps, dt, last_seq, seq)
        if extra:
            self.wraps.add(dt, last_t, extra=extra)

    def _hidden_reports(self, steps: Sequence[float], dt: float, last_seq: int, seq: int) -> int:
        """The reports a step of ``dt`` s from ``last_seq`` to ``seq`` missed beyond the sequence gap (whole turns
        of the counter), judged at the tag's recent ``steps``; 0: no wrap."""
        if len(steps) < 3:
            return 0
        if dt <= (self.seq_modulo // 2 + 0.5) * min(steps):  # period >= min: by_time below the half turn
            return 0
        ordered = sorted(steps)
        period = ordered[len(ordered) // 2]
        if period <= 0:
            return 0
        by_time = round(dt / period) - 1  # reports the board sent in between, by the clock
        if by_time < self.seq_modulo // 2:
            return 0
        by_seq = (seq - last_seq - 1) % self.seq_modulo
        turns = int(round((by_time - by_seq) / self.seq_modulo))
        return turns * self.seq_modulo if turns >= 1 else 0

    def steps(self, t: np.ndarray, tags: Sequence[str], seq: np.ndarray | None = None) -> None:
        """A chunk of epochs (times, tags, sequence numbers: -1 or ``seq`` None for none), counted exactly as
        :meth:`step` on each in order counts them, but vectorised per tag (a range chunk's
        :class:`~uwbcli.model.RangeTable` ``t``, ``tags``, ``seq``)."""
        import numpy as np

        t = np.asarray(t, dtype=float)
        if not len(t):
            return
        if self.first_t is None:
            self.first_t = float(t[0])
        self.last_t = float(t[-1])
        self.min_t, self.max_t = min(self.min_t, float(t.min())), max(self.max_t, float(t.max()))
        events: dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]] = {"b": [], "g": [], "w": [],
                                                                                          "r": []}
        from uwbcli.model import tag_rows

        one = tags[0] if all(tag == tags[0] for tag in tags) else None  # the common case, without a sort
        for tag, rows in ({one: np.arange(len(t))} if one is not None else tag_rows(tags)).items():
            clock = self._clocks.get(tag)
            if clock is None:
                clock = self._clocks[tag] = _TagClock()
            self._tag_steps(clock, rows, t[rows], seq[rows] if seq is not None else None, events)
        for kind, count in (("b", self.backward), ("g", self.gaps), ("w", self.wraps), ("r", self.repeats)):
            found = events[kind]
            if not found:
                continue
            pos, size, at, extra = (np.concatenate(parts) for parts in zip(*found))
            count.count += len(pos)
            count.largest_s = max(count.largest_s, float(size.max()))
            if count.first_t is None:
                count.first_t = float(at[np.argmin(pos)])
            count.extra += int(extra.sum())

    def _tag_steps(self, clock: _TagClock, rows: np.ndarray, t: np.ndarray, seq: np.ndarray | None,
                   events: dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]]) -> None:
        """One tag's epochs of a chunk (``rows`` their places in it): events found, ``clock`` carried on."""
        import numpy as np

        prev = np.empty(len(t))
        prev[0] = clock.last_t if clock.last_t is not None else np.nan
        prev[1:] = t[:-1]
        dt = t - prev  # NaN at a tag's first epoch: no step
        back = dt < 0
        gap = dt > self.long_gap_s
        stepped = (dt > 0) & ~gap  # the steps the period is the median of
        for kind, mask in (("b", back), ("g", gap), ("r", dt == 0)):
            if mask.any():
                events[kind].append((rows[mask], np.abs(dt[mask]), prev[mask], np.zeros(int(mask.sum()), int)))
        window = list(clock.steps) + dt[stepped].tolist()
        before = len(clock.steps)
        if seq is not None and (seq >= 0).any():
            last_seq = np.empty(len(t), dtype=np.int64)
            last_seq[0] = clock.last_seq if clock.last_seq is not None else -1
            last_seq[1:] = seq[:-1]
            held = before + np.cumsum(stepped)  # the window's length (uncut) when each epoch is judged
            can = ~np.isnan(dt) & ~back & (seq >= 0) & (last_seq >= 0) & (held >= 3)
            if can.any():  # min(window) >= the running minimum of every step so far: a cheap bound first
                floor = np.minimum.accumulate(np.asarray(window))
                bound = (self.seq_modulo // 2 + 0.5) * floor[np.maximum(held - 1, 0)]
                for i in np.flatnonzero(can & (dt > bound)).tolist():
                    k = int(held[i])
                    extra = self._hidden_reports(window[max(0, k - PERIOD_WINDOW):k], float(dt[i]),
                                                 int(last_seq[i]), int(seq[i]))
                    if extra:
                        events["w"].append((rows[i:i + 1], dt[i:i + 1], prev[i:i + 1], np.array([extra])))
        clock.last_t = float(t[-1])
        clock.last_seq = int(seq[-1]) if seq is not None and seq[-1] >= 0 else None
        clock.steps.extend(window[before:][-PERIOD_WINDOW:])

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
        return bool(self.backward.count or self.gaps.count or self.wraps.count or self.repeats.count)

    def as_dict(self) -> dict[str, Any]:
        """The counts as ``uwb info --json`` and the record metadata give them."""
        out = {"backward_jumps": self.backward.as_dict(), "long_gaps": self.gaps.as_dict(),
               "seq_wraps": {**self.wraps.as_dict(), "reports_missed_beyond_seq": self.wraps.extra},
               "repeated_times": self.repeats.as_dict(), "long_gap_limit_s": self.long_gap_s,
               "in_time_order": self.in_time_order}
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
        if self.repeats.count:
            lines.append(f"{self.repeats.count} epoch(s) repeat the time of the tag's epoch before (first at "
                         f"t={self.repeats.first_t:.3f}): duplicated rows, or a clock that did not advance?")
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
        if self.repeats.count:
            parts.append(f"{self.repeats.count} repeated times")
        return ", ".join(parts)


def table_time_warnings(table: RangeTable) -> list[str]:
    """:meth:`TimeCheck.warnings` of a whole range table, its epochs in file order (bench's log, the Python
    API's)."""
    check = TimeCheck()
    check.steps(table.t, table.tags, table.seq)
    return check.warnings()
