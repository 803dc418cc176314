"""Stale repeated ranges: a logger that repeats an anchor's last range while the anchor is silent.

On one channel (one tag to one anchor, the epochs that hold a range, in file order) a run of ``k``
bit-identical values needs ``k - 1`` consecutive zero steps. At the channel's resolution ``q`` (its smallest
non-zero step) and the spread ``s`` of its steps (the median size of the non-zero steps / 0.6745: noise plus
motion), a step is zero by chance with probability about ``p = q / (sqrt(2 pi) s)`` (a normal step's density
at 0 times q), or the channel's share of zero steps if that is larger (a logger sampling faster than the
board reports holds values). The shortest run called stale is the shortest whose chance count over the channel,
``n p^(k-1)``, is below :data:`FALSE_RUNS`, and never under :data:`MIN_RUN` values. A channel whose steps are
mostly zero (a coarse or frozen output, ``p`` at least :data:`MAX_CHANCE`) cannot be judged (``min_run`` 0).

``uwb doctor`` judges each channel of a whole log (:func:`stale_runs`); ``uwb localize`` drops the stale repeats
as they come (:class:`StaleScreen`, causal, so a live pipe and a whole file agree): the same rule with the
statistics of the channel so far, each run judged with those at its first value (spread from the geometric
mean of the non-zero step sizes), and a run's values from its ``min_run``-th on dropped: a logger's repeats are
not measurements. A run is judged as if the channel had ``n_eff = max(n, HORIZON) (1 + ln(max(n, HORIZON) /
HORIZON))`` values so far, not ``n``, so that the chance runs of a whole log (a sum over its runs, each judged
as it comes) stay about :data:`FALSE_RUNS`, as the doctor's do.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator
from typing import TYPE_CHECKING, Any

from uwbcli.model.median import median
from uwbcli.model.record import Record

if TYPE_CHECKING:
    import numpy as np

MIN_RUN = 3  # at least this many identical values in a row
FALSE_RUNS = 0.01  # expected chance runs per channel at the chosen length
MAX_CHANCE = 0.5  # a zero step this likely by chance: the channel cannot be judged
MIN_STEPS = 10  # non-zero steps a channel needs before it can be judged
HORIZON = 1000.0  # values: a causal judgement is made as if the channel had at least this many (module docstring)
LOG_HALF_NORMAL = 0.6352  # sigma = exp(mean log|X| + this) for X ~ N(0, sigma^2): (gamma + log 2) / 2


class StaleChannel(Record):
    """The stale runs of one channel: how many, their ranges (epochs), the longest, the first's time."""

    tag: str
    anchor: str
    values: int  # ranges on the channel
    min_run: int  # the run length called stale here (0: the channel cannot be judged)
    runs: int = 0
    stale_ranges: int = 0  # ranges inside the runs, the first value of each excepted (it was fresh)
    longest: int = 0
    first_t: float | None = None
    chance: float = 0.0  # p, the chance of a zero step
    held: list[int]  # the repeats (each run's first value excepted): positions among the channel's ranges
    # (stale_channel), rows of the table (stale_runs)

    def __init__(self, tag: str, anchor: str, values: int, min_run: int, runs: int = 0, stale_ranges: int = 0,
                 longest: int = 0, first_t: float | None = None, chance: float = 0.0,
                 held: list[int] | None = None) -> None:
        self.tag = tag
        self.anchor = anchor
        self.values = values
        self.min_run = min_run
        self.runs = runs
        self.stale_ranges = stale_ranges
        self.longest = longest
        self.first_t = first_t
        self.chance = chance
        self.held = [] if held is None else held

    def as_dict(self) -> dict[str, Any]:
        return {"tag": self.tag, "anchor": self.anchor, "ranges": self.values, "min_run": self.min_run,
                "runs": self.runs, "stale_ranges": self.stale_ranges, "longest_run": self.longest,
                "first_t": self.first_t, "zero_step_chance": round(self.chance, 6)}


def min_stale_run(values: np.ndarray) -> tuple[int, float]:
    """The shortest run of identical values that chance does not explain on this channel, and ``p`` (see the
    module); 0 when the channel cannot be judged."""
    import numpy as np

    steps = np.diff(values)
    moving = np.abs(steps[steps != 0])
    if len(moving) < MIN_STEPS:
        return 0, 1.0
    spread = median(moving) / 0.6745  # a zero-mean normal step's sigma from its median size
    p = float(zero_step_chance(np.float64(moving.min()), np.float64(spread), np.float64((steps == 0).mean())))
    return int(stale_run_length(np.float64(len(values)), np.float64(p))), p


def zero_step_chance(q: Any, spread: Any, zero_share: Any) -> Any:
    """``p`` (arrays or numpy scalars): a step of the normal spread ``spread`` is zero at resolution ``q``, or
    the channel's share of zero steps if larger (a logger that holds values repeats more often)."""
    import numpy as np

    q = np.maximum(q, 1e-9)
    with np.errstate(divide="ignore", invalid="ignore"):
        p = np.where(spread > 0, np.minimum(1.0, q / (math.sqrt(2 * math.pi) * spread)), 1.0)
    return np.maximum(p, zero_share)


def stale_run_length(n: Any, p: Any) -> Any:
    """The shortest stale run (int64, arrays or scalars) on a channel of ``n`` values with zero-step chance
    ``p``: the smallest ``k >= MIN_RUN`` with ``n p^(k-1) < FALSE_RUNS``; 0 where ``p >= MAX_CHANCE``."""
    import numpy as np

    p = np.asarray(p, dtype=float)
    n = np.asarray(n, dtype=float)
    judged = p < MAX_CHANCE
    with np.errstate(divide="ignore", invalid="ignore"):
        need = np.log(np.maximum(n, 1.0) / FALSE_RUNS) / -np.log(np.where(judged & (p > 0), p, 0.5))
    k = np.where(p > 0, np.floor(need) + 2, MIN_RUN)  # n p^(k-1) < F  <=>  k - 1 > log(n/F) / log(1/p)
    k = np.maximum(k, MIN_RUN)
    return np.where(judged, k, 0).astype(np.int64)


def stale_channel(tag: str, anchor: str, t: np.ndarray, values: np.ndarray) -> StaleChannel:
    """The stale runs of one channel's ranges (``values`` finite, in file order, times ``t``)."""
    import numpy as np

    k, p = min_stale_run(values)
    out = StaleChannel(tag, anchor, len(values), k, chance=p)
    if k == 0 or len(values) < k:
        return out
    change = np.flatnonzero(np.diff(values) != 0) + 1
    starts = np.concatenate([[0], change])
    lengths = np.diff(np.concatenate([starts, [len(values)]]))
    long = lengths >= k
    if long.any():
        out.runs = int(long.sum())
        out.stale_ranges = int((lengths[long] - 1).sum())
        out.longest = int(lengths[long].max())
        out.first_t = float(t[starts[long][0]])
        out.held = [int(i) for a, n in zip(starts[long], lengths[long]) for i in range(a + 1, a + n)]
    return out


def channels(tags: list[str], anchors: list[str]) -> Iterator[tuple[str, np.ndarray, int, str]]:
    """Every channel of a table: (tag, the tag's rows as a mask, anchor column, anchor), tags in first-seen order."""
    import numpy as np

    tag_arr = np.array(tags, dtype=object)
    for tag in dict.fromkeys(tags):
        rows = tag_arr == tag
        for j, anchor in enumerate(anchors):
            yield tag, rows, j, anchor


def stale_runs(t: np.ndarray, tags: list[str], anchors: list[str], ranges: np.ndarray) -> list[StaleChannel]:
    """Every channel's stale runs (``ranges`` (n, m), NaN = none; rows in file order)."""
    import numpy as np

    out = []
    for tag, rows, j, anchor in channels(tags, anchors):
        col = ranges[rows, j]
        have = np.isfinite(col)
        if have.sum() >= 2:
            out.append(stale_channel(tag, anchor, t[rows][have], col[have]))
            out[-1].held = np.flatnonzero(rows)[have][out[-1].held].tolist()
    return out


class StaleScreen:
    """Drops stale repeats as they come (causal; the module docstring says the rule): ``screen(tags, r)`` on raw
    ranges (n, m) in a fixed anchor order, rows in time order, chunk after chunk (the state of each tag's
    channels carries on, so any split of a log into chunks drops the same ranges); ``dropped`` counts them."""

    # k NaN: the current run's length is not worked out yet (the statistics at its first value follow, *_at)
    FIELDS = ("last", "run", "k", "n", "zeros", "moving", "q", "slog", "n_at", "zeros_at", "moving_at", "q_at",
              "slog_at")

    def __init__(self) -> None:
        self.dropped = 0
        self._state: dict[str, list[list[float]]] = {}  # per tag and anchor: FIELDS

    def screen(self, tags: list[str], r: np.ndarray) -> np.ndarray:
        """``r`` with its stale repeats NaN (a copy if any; ``tags``: each row's tag)."""
        import numpy as np

        from uwbcli.model.ranges import tag_rows

        out = r
        first = tags[0] if len(tags) else None
        groups: dict[str, Any] = ({first: slice(None)} if first is not None and all(t == first for t in tags)
                                  else tag_rows(tags))
        for tag, rows in groups.items():
            block = r[rows]
            st = self._state.get(tag)
            if st is None:
                fresh = [math.nan, 0.0, 0.0, 0.0, 0.0, 0.0, math.inf] + [0.0] * (len(self.FIELDS) - 7)
                st = self._state[tag] = [list(fresh) for _ in range(r.shape[1])]
            drops: list[tuple[int, Any]]  # column, positions in the block
            if len(block) <= FEW:  # every channel value by value, in plain floats, one call (a live block: a row)
                drops = _screen_few(block.T.tolist(), st, range(r.shape[1]))
            else:
                have_all = np.isfinite(block)
                counts = have_all.sum(axis=0).tolist()
                few = [j for j, c in enumerate(counts) if 0 < c <= FEW]
                drops = _screen_few(block.T.tolist(), st, few) if few else []
                for j in (j for j, c in enumerate(counts) if c > FEW):  # the channel's values at once, in numpy
                    have = np.flatnonzero(have_all[:, j])
                    state = np.array(st[j])
                    drop = _screen_channel(block[have, j], state)
                    st[j] = state.tolist()
                    if drop.any():
                        drops.append((j, have[drop]))
            for j, at in drops:
                if out is r:
                    out = r.copy()
                if not isinstance(rows, slice):
                    at = rows[at]
                out[at, j] = np.nan
                self.dropped += len(at)
        return out


FEW = 16  # a channel with at most this many new values is updated value by value (a live block: one or a few)


def _screen_few(cols: list[list[float]], states: list[list[float]], channels: Iterable[int]
                ) -> list[tuple[int, list[int]]]:
    """:func:`_screen_channel`'s recurrence in plain floats, value by value (cheaper for a few values than its
    numpy form), for each of ``channels`` (column j: the values ``cols[j]``, NaN: no range, skipped; its state
    ``states[j]``, StaleScreen.FIELDS, carried on in place), in one call (a live block of one row: per channel
    the loop's body once, no call): the channels with stale repeats and their positions in ``cols[j]``."""
    drops: list[tuple[int, list[int]]] = []
    log = math.log
    for j in channels:
        v = cols[j]
        state = states[j]
        last, run, k, n, zeros, moving, q, slog, n_at, zeros_at, moving_at, q_at, slog_at = state
        held = []
        seen = False
        for i, x in enumerate(v):
            if x != x:
                continue
            seen = True
            d = x - last
            n += 1
            if d == 0:
                run += 1
                zeros += 1
            else:
                if d == d:  # a step (the first value ever: d NaN starts a run but is no step)
                    a = d if d > 0 else -d
                    moving += 1
                    if a < q:
                        q = a
                    slog += log(a)
                run = 1
                k = math.nan if moving >= MIN_STEPS else 0  # worked out once the run is long enough to matter
                n_at, zeros_at, moving_at, q_at, slog_at = n, zeros, moving, q, slog
            if run >= MIN_RUN:
                if k != k:
                    k = _run_length_at(n_at, zeros_at, moving_at, q_at, slog_at)
                if k > 0 and run >= k:
                    held.append(i)
            last = x
        if seen:
            state[:] = (last, run, k, n, zeros, moving, q, slog, n_at, zeros_at, moving_at, q_at, slog_at)
        if held:
            drops.append((j, held))
    return drops


def _run_length_at(n: float, zeros: float, moving: float, q: float, slog: float) -> int:
    """The stale run length for a run starting now (scalars: zero_step_chance and stale_run_length as
    _screen_channel applies them)."""
    spread = math.exp(slog / max(moving, 1) + LOG_HALF_NORMAL)
    q = max(q, 1e-9)
    p = min(1.0, q / (math.sqrt(2 * math.pi) * spread)) if spread > 0 else 1.0
    p = max(p, zeros / max(n - 1, 1))
    if not p < MAX_CHANCE:
        return 0
    if not p > 0:
        return MIN_RUN
    wide = max(n, HORIZON)
    n_eff = wide * (1 + math.log(wide / HORIZON))
    need = math.log(max(n_eff, 1.0) / FALSE_RUNS) / -math.log(p)
    return max(int(math.floor(need) + 2), MIN_RUN)


def _screen_channel(v: np.ndarray, state: np.ndarray) -> np.ndarray:
    """Which of a channel's next values ``v`` (finite, in order) are stale repeats; ``state`` (StaleScreen.FIELDS
    of the channel) is carried on in place."""
    import numpy as np

    if math.isnan(state[2]):
        state[2] = _run_length_at(*state[8:].tolist())
    last, run0, k0, n0, zeros0, moving0, q0, slog0 = state[:8]
    i = np.arange(len(v))
    d = np.diff(np.concatenate([[last], v]))
    change = ~(d == 0)  # the first value ever (d NaN) starts a run too
    step = change & np.isfinite(d)
    a = np.abs(np.where(step, d, 1.0))
    moving = moving0 + np.cumsum(step)
    q = np.minimum.accumulate(np.concatenate([[q0], np.where(step, a, np.inf)]))[1:]
    slog = np.add.accumulate(np.concatenate([[slog0], np.where(step, np.log(a), 0.0)]))[1:]
    start = np.maximum.accumulate(np.where(change, i, -1))
    pos = np.where(start >= 0, i - start + 1, run0 + i + 1)  # the value's place in its run
    zeros = zeros0 + np.cumsum(~change)
    n = n0 + i + 1
    with np.errstate(divide="ignore", invalid="ignore"):
        spread = np.exp(slog / np.maximum(moving, 1) + LOG_HALF_NORMAL)
        p = zero_step_chance(q, spread, zeros / np.maximum(n - 1, 1))
    wide = np.maximum(n, HORIZON)
    k_at = np.where(moving >= MIN_STEPS, stale_run_length(wide * (1 + np.log(wide / HORIZON)), p), 0)
    # a run is judged by its first value's k
    k = np.where(start >= 0, k_at[np.maximum(start, 0)], k0)
    state[:8] = (v[-1], pos[-1], k[-1], n[-1], zeros[-1], moving[-1], q[-1], slog[-1])
    drop: np.ndarray = (k > 0) & (pos >= k)
    return drop
