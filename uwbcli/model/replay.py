"""Replayed blocks of ranges: a logger re-sending its buffer (or a bad splice) gives rows whose whole range
vector repeats an earlier row's, with fresh timestamps. Each row is consistent with itself, so no per-epoch
test sees it (the fixes are those of the earlier rows, metres from where the tag is now).

A row takes part when it has at least :data:`MIN_CHANNELS` ranges. Its vector (every anchor's range, NaN
included, bit for bit: equality at the resolution the device reports, TREK1000's mm or the log's digits) is
hashed (52 bits) and looked up among the tag's earlier rows of the last :data:`WINDOW_S` seconds and
:data:`MAX_AGE` rows (bounded memory: causal, so a live pipe and a whole file agree, in any chunking). One
lone equal vector is what a static tag gives by chance (measured: the module's constants); a replay is a RUN:
consecutive rows matching consecutive earlier rows at the same offset. The rows of a run from its
:data:`RUN`-th on are flagged (the first ``RUN - 1`` have passed before the run can be told from chance); a
span (:class:`ReplaySpan`) names the run's rows and the earlier rows they repeat.
"""

from __future__ import annotations

import math
import struct
from typing import TYPE_CHECKING

from uwbcli.model.record import Record

if TYPE_CHECKING:
    import numpy as np

MIN_CHANNELS = 3  # ranges a row needs to take part (fewer: equal vectors are too likely by chance)
RUN = 2  # rows in a run before its rows are flagged (module docstring: the chance of a run)
MIN_OFFSET = 2  # rows: a row equal to the one before is a stale repeat (model/stale.py), not a replay
WINDOW_S = 600.0  # seconds: how far back a row is looked up
RING = 1 << 16  # rows of each tag whose times are kept
CAUSE = "a logger re-sending its buffer or a bad splice"  # what a replayed block comes from (warning, finding)
PIECE = 4096  # rows screened at a time
PENDING = 256  # rows screened row by row before their hashes are merged into the sorted ones
FEW = 16  # a block of at most this many rows is screened row by row in plain floats
MAX_AGE = RING - PIECE  # rows: how far back a row is looked up
_PRIME = 0x100000001B3  # FNV-1a's 64-bit prime


class ReplaySpan(Record):
    """One replayed run: its rows' times, the earlier rows' they repeat, how many rows, how many flagged."""

    tag: str
    start_t: float
    end_t: float
    source_start_t: float
    source_end_t: float
    rows: int
    flagged: int

    def __init__(self, tag: str, start_t: float, end_t: float, source_start_t: float, source_end_t: float,
                 rows: int, flagged: int) -> None:
        self.tag = tag
        self.start_t = start_t
        self.end_t = end_t
        self.source_start_t = source_start_t
        self.source_end_t = source_end_t
        self.rows = rows
        self.flagged = flagged

    def describe(self, finding: bool = False) -> str:
        """``t a-b s (n rows) repeat t c-d s``; ``finding``: the doctor's sentence, which says that whole range
        vectors repeat row for row, what causes it and what localize does."""
        rows, source = (f"t {self.start_t:.3f}-{self.end_t:.3f} s ({self.rows} rows)",
                        f"t {self.source_start_t:.3f}-{self.source_end_t:.3f} s")
        if not finding:
            return f"{rows} repeat {source}"
        return (f"{rows} repeat the whole range vectors of {source}, row for row: {CAUSE} (localize marks their "
                "fixes suspect)")


class _TagState:
    """One tag's rows so far: the hashes sorted (with their rows' numbers), the latest rows' still to be merged
    (``pending``, a live run's), the times of the last :data:`RING` rows, the current run."""

    __slots__ = ("keys", "rows", "pending", "times", "hashes", "n", "run_d", "run_len", "span")

    def __init__(self) -> None:
        import numpy as np

        self.keys = np.zeros(0, dtype=np.uint64)  # sorted; equal hashes in row order (the latest last)
        self.rows = np.zeros(0, dtype=np.int64)  # each key's row (the tag's row count)
        self.pending: dict[int, int] = {}  # hash -> latest row, newer than any in ``keys``
        self.times = np.zeros(256)  # row g's time at g % len (grown up to RING rows as the tag's rows come)
        self.hashes = np.zeros(256, dtype=np.uint64)  # row g's hash, the same way
        self.n = 0  # rows seen
        self.run_d = 0  # the current run's offset (rows), 0: none
        self.run_len = 0
        self.span: ReplaySpan | None = None  # the current run's span, once flagged

    def grow(self, n: int) -> None:
        """Room in ``times`` for ``n`` more rows (while fewer than RING: no row has wrapped yet)."""
        import numpy as np

        size = len(self.times)
        while size < min(RING, self.n + n):
            size *= 2
        if size > len(self.times):
            times, hashes = np.zeros(size), np.zeros(size, dtype=np.uint64)
            times[:len(self.times)], hashes[:len(self.times)] = self.times, self.hashes
            self.times, self.hashes = times, hashes

    def merge(self, h: np.ndarray, g: np.ndarray, at: np.ndarray | None = None) -> None:
        """Hashes ``h`` (sorted, ties in row order) of rows ``g`` newer than every key, into the keys (``at``:
        their places, ``searchsorted(keys, h, "right")``); rows older than :data:`MAX_AGE` forgotten once the
        keys hold twice :data:`RING`."""
        import numpy as np

        if at is None:
            at = np.searchsorted(self.keys, h, side="right")
        pos = at + np.arange(len(h))
        old = np.ones(len(self.keys) + len(h), dtype=bool)
        old[pos] = False
        keys, rows = np.empty(len(old), dtype=np.uint64), np.empty(len(old), dtype=np.int64)
        keys[pos], rows[pos] = h, g
        keys[old], rows[old] = self.keys, self.rows
        self.keys, self.rows = keys, rows
        if len(self.keys) > 2 * RING:
            keep = self.rows >= self.n - MAX_AGE
            self.keys, self.rows = self.keys[keep], self.rows[keep]

    def flush(self) -> None:
        """The pending hashes merged into the keys."""
        if self.pending:
            import numpy as np

            h = np.fromiter(self.pending, dtype=np.uint64, count=len(self.pending))
            g = np.fromiter(self.pending.values(), dtype=np.int64, count=len(self.pending))
            order = np.argsort(h)
            self.pending = {}
            self.merge(h[order], g[order])

    def latest(self, h: int) -> int:
        """The latest row with hash ``h`` (-1: none)."""
        g = self.pending.get(h)
        if g is not None:
            return g
        import numpy as np

        i = int(np.searchsorted(self.keys, np.uint64(h), side="right")) - 1
        return int(self.rows[i]) if i >= 0 and int(self.keys[i]) == h else -1


_M64 = 0xFFFFFFFFFFFFFFFF
_TOP = _M64 ^ (PIECE - 1)  # a hash's bits: the low ones are free for a row's place in its piece (a sort key)
_WEIGHTS: dict[int, list[int]] = {}  # per column count: each column's odd 64-bit weight (splitmix64 of its index)


def _weights(m: int) -> list[int]:
    w = _WEIGHTS.get(m)
    if w is None:
        w = []
        for j in range(m):
            z = (j + 1) * 0x9E3779B97F4A7C15 & _M64
            z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9 & _M64
            z = (z ^ (z >> 27)) * 0x94D049BB133111EB & _M64
            w.append((z ^ (z >> 31)) | 1)
        _WEIGHTS[m] = w
    return w


def row_hashes(r: np.ndarray) -> np.ndarray:
    """Each row's hash of its values bit for bit (every NaN the same, -0.0 as 0.0): the weighted sum of their
    bits (mod 2^64), mixed, its low 12 bits cleared (52 bits)."""
    import numpy as np

    x = r + 0.0
    x[np.isnan(x)] = np.nan
    with np.errstate(over="ignore"):
        h = (x.view(np.uint64) * np.array(_weights(r.shape[1]), dtype=np.uint64)).sum(axis=1, dtype=np.uint64)
        h ^= h >> np.uint64(29)
        h *= np.uint64(_PRIME)
        h ^= h >> np.uint64(32)
    return h & np.uint64(_TOP)


def _hash(row: list[float]) -> int:
    """:func:`row_hashes` of one row, in plain ints."""
    bits = struct.unpack(f"<{len(row)}Q", struct.pack(f"<{len(row)}d", *[x + 0.0 if x == x else math.nan
                                                                         for x in row]))
    h = sum(b * w for b, w in zip(bits, _weights(len(row)))) & _M64
    h ^= h >> 29
    h = h * _PRIME & _M64
    return (h ^ (h >> 32)) & _TOP


class ReplayScreen:
    """Flags replayed rows as they come (the module docstring says the rule): ``screen(tags, t, r)`` on raw
    ranges (n, m) in a fixed anchor order, chunk after chunk; ``spans`` the runs found, ``flagged`` the rows."""

    def __init__(self) -> None:
        self.flagged = 0
        self.spans: list[ReplaySpan] = []
        self._state: dict[str, _TagState] = {}

    def screen(self, tags: list[str], t: np.ndarray, r: np.ndarray) -> np.ndarray | None:
        """A mask of the rows flagged as replayed (None: none)."""
        import numpy as np

        from uwbcli.model.ranges import tag_rows

        if len(r) <= FEW:  # row by row in plain floats (a live block: one row; numpy's calls cost more)
            return self._few(tags, np.asarray(t, dtype=float).tolist(), r.tolist())
        t = np.asarray(t, dtype=float)
        take = np.flatnonzero(np.isfinite(r).sum(axis=1) >= MIN_CHANNELS)
        if not len(take):
            return None
        first = tags[0]
        groups = ({first: take} if tags.count(first) == len(tags) else
                  {g: np.intersect1d(rows, take) for g, rows in tag_rows(tags).items()})
        out: np.ndarray | None = None
        for tag, rows in groups.items():
            st = self._state.get(tag)
            if st is None:
                st = self._state[tag] = _TagState()
            for s in range(0, len(rows), PIECE):
                piece = rows[s:s + PIECE]
                whole = len(piece) == len(r)  # every row (one tag, a full chunk): no copy
                flag = self._piece(tag, st, t if whole else t[piece], r if whole else r[piece])
                if flag is not None:
                    if out is None:
                        out = np.zeros(len(r), dtype=bool)
                    out[piece[flag]] = True
        return out

    def _piece(self, tag: str, st: _TagState, t: np.ndarray, r: np.ndarray) -> np.ndarray | None:
        import numpy as np

        n = len(r)
        h = row_hashes(r)
        g = st.n + np.arange(n)  # the rows' numbers
        order = np.argsort(h | np.arange(n, dtype=np.uint64))  # unique keys: equal hashes in row order
        hs = h[order]
        same = hs[1:] == hs[:-1]
        prev = np.full(n, -1, dtype=np.int64)
        prev[order[1:][same]] = g[order[:-1][same]]  # an equal row earlier in the piece
        st.flush()
        at = np.searchsorted(st.keys, hs, side="right")  # in sorted order: the keys read in order
        if len(st.keys):
            i = np.maximum(at - 1, 0)
            older = np.empty(n, dtype=np.int64)
            older[order] = np.where((at > 0) & (st.keys[i] == hs), st.rows[i], -1)
            prev = np.where(prev >= 0, prev, older)
        st.grow(n)
        size = len(st.times)
        st.times[g % size], st.hashes[g % size] = t, h
        d = np.where(prev >= 0, g - prev, 0)  # the latest equal row's offset
        d = np.where((d >= MIN_OFFSET) & (d <= MAX_AGE) & (t - st.times[(g - d) % size] <= WINDOW_S), d, 0)
        carry = st.run_d if st.run_len else 0
        while True:  # _few's rule: the offset of the row before when the row it repeats there is the same
            before = np.concatenate([[carry], d[:-1]])
            goes_on = (before > 0) & (st.hashes[(g - before) % size] == h) & (t - st.times[(g - before) % size]
                                                                             <= WINDOW_S)
            new = np.where(goes_on, before, d)
            if np.array_equal(new, d):
                break
            d = new  # each pass settles one more row of a run the latest equal rows broke (held vectors)
        valid = d > 0
        st.merge(hs, g[order], at)
        before_d = np.concatenate([[st.run_d if st.run_len else 0], d[:-1]])
        cont = valid & (d == before_d)
        k = np.arange(n)
        start = np.maximum.accumulate(np.where(cont, -1, k))
        length = np.where(start >= 0, k - np.maximum(start, 0) + 1, st.run_len + k + 1) * valid
        st.n += n
        carried = st.span if st.run_len and cont[0] else None
        st.run_d, st.run_len = int(d[-1]), int(length[-1])
        st.span = None
        flag = length >= RUN
        if not flag.any():
            return None
        self.flagged += int(flag.sum())
        ends = np.flatnonzero(flag & np.concatenate([length[1:] <= length[:-1], [True]]))
        for e in ends.tolist():  # each run's last row in the piece
            runs, off = int(length[e]), int(d[e])
            flagged = min(runs - RUN + 1, e + 1)
            if carried is not None and start[e] < 0:  # a run flagged in an earlier piece goes on
                span = carried
                span.end_t, span.rows, span.flagged = float(t[e]), runs, span.flagged + flagged
                span.source_end_t = float(st.times[(g[e] - off) % size])
            else:
                g0 = int(g[e]) - runs + 1
                span = ReplaySpan(tag, float(st.times[g0 % size]), float(t[e]),
                                  float(st.times[(g0 - off) % size]), float(st.times[(g[e] - off) % size]),
                                  runs, flagged)
                self.spans.append(span)
            if e == n - 1:
                st.span = span
        return flag

    def _few(self, tags: list[str], t: list[float], r: list[list[float]]) -> np.ndarray | None:
        """:meth:`_piece`'s rule row by row in plain floats (the same state, the same flags and spans)."""
        out = None
        for i, (tag, ti, row) in enumerate(zip(tags, t, r)):
            if sum(1 for x in row if x == x) < MIN_CHANNELS:
                continue
            st = self._state.get(tag)
            if st is None:
                st = self._state[tag] = _TagState()
            h = _hash(row)
            g = st.n
            p = st.latest(h)
            st.grow(1)
            size = len(st.times)
            st.times[g % size] = ti
            st.hashes[g % size] = h
            d = g - p if p >= 0 else 0  # the latest equal row's offset, unless the run before goes on
            if not (MIN_OFFSET <= d <= MAX_AGE and ti - st.times[(g - d) % size] <= WINDOW_S):
                d = 0
            if st.run_len and int(st.hashes[(g - st.run_d) % size]) == h and \
                    ti - st.times[(g - st.run_d) % size] <= WINDOW_S:
                d = st.run_d
            st.pending[h] = g
            st.n += 1
            if len(st.pending) >= PENDING:
                st.flush()
            cont = d and st.run_len and d == st.run_d
            length = st.run_len + 1 if cont else (1 if d else 0)
            span = st.span if cont else None
            st.run_d, st.run_len, st.span = d, length, None
            if length < RUN:
                continue
            self.flagged += 1
            src = float(st.times[(g - d) % size])
            if span is not None:
                span.end_t, span.source_end_t, span.rows, span.flagged = ti, src, length, span.flagged + 1
            else:
                g0 = g - length + 1
                span = ReplaySpan(tag, float(st.times[g0 % size]), ti, float(st.times[(g0 - d) % size]), src,
                                  length, 1)
                self.spans.append(span)
            st.span = span
            if out is None:
                import numpy as np

                out = np.zeros(len(r), dtype=bool)
            out[i] = True
        return out

    def warning(self, source: str | None = None, consequence: str = "their fixes are marked suspect") -> str:
        """The one line a run warns with, naming every span (none found: empty)."""
        if not self.spans:
            return ""
        shown = "; ".join((f"tag {s.tag}: " if len(self._state) > 1 else "") + s.describe() for s in self.spans[:5])
        more = f"; and {len(self.spans) - 5} more" if len(self.spans) > 5 else ""
        where = f"{source}: " if source else ""
        return (f"{where}replayed ranges: rows whose whole range vector repeats earlier rows' in a run ({shown}{more})"
                f": {CAUSE}; {self.flagged} row(s) flagged (each run's from its "
                f"row {RUN} on), {consequence}")
