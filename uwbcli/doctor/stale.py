"""Stale repeated ranges: a logger that repeats an anchor's last range while the anchor is silent.

On one channel (one tag to one anchor, the epochs that hold a range, in file order) a run of ``k``
bit-identical values needs ``k - 1`` consecutive zero steps. At the channel's resolution ``q`` (its smallest
non-zero step) and the spread ``s`` of its steps (the median size of the non-zero steps / 0.6745: noise plus
motion), a step is zero by chance with probability about ``p = q / (sqrt(2 pi) s)`` (a normal step's density
at 0 times q), or the channel's share of zero steps if that is larger (a logger sampling faster than the
board reports holds values). The shortest run called stale is the shortest whose chance count over the channel,
``n p^(k-1)``, is below :data:`FALSE_RUNS`, and never under :data:`MIN_RUN` values. A channel whose steps are
mostly zero (a coarse or frozen output, ``p`` at least :data:`MAX_CHANCE`) cannot be judged (``min_run`` 0).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import numpy as np

MIN_RUN = 3  # at least this many identical values in a row
FALSE_RUNS = 0.01  # expected chance runs per channel at the chosen length
MAX_CHANCE = 0.5  # a zero step this likely by chance: the channel cannot be judged


@dataclass
class StaleChannel:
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
    held: list[int] = field(default_factory=list)  # the repeats (each run's first value excepted): positions
    # among the channel's ranges (stale_channel), rows of the table (stale_runs)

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
    if len(moving) < 10:
        return 0, 1.0
    q = max(float(moving.min()), 1e-9)
    spread = float(np.median(moving)) / 0.6745  # a zero-mean normal step's sigma from its median size
    p = min(1.0, q / (math.sqrt(2 * math.pi) * spread)) if spread > 0 else 1.0
    p = max(p, float((steps == 0).mean()))  # a logger that holds values (zero-order hold) repeats more often
    if p >= MAX_CHANCE:
        return 0, p
    k = MIN_RUN
    while len(values) * p ** (k - 1) >= FALSE_RUNS:
        k += 1
    return k, p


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
