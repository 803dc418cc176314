"""`uwb plan`'s mirror test: anchors nearly in a line (:func:`uwbcli.algorithms.geometry.nearly_in_a_line`, the
test `uwb selfcal` refuses such sites by). Every position then has a mirror image across the line that fits every
range (exactly for anchors on a line, nearly for anchors near one), so no snapshot method can tell which side the
tag is; the bound the map shows is a local one (the curvature at the true position) and does not see it. The
remedy reported: the least move of one anchor straight off the line, to either side, that ends the test (which
puts the anchors 5 % of the extent off their best line; farther is better).

Plan's bound always has the tag height known (a 3D site needs ``tag_height`` or ``--tag-height``), so anchors
in one horizontal plane (all on the ceiling) give no mirror in z here; the line test is on the anchors'
horizontal positions, so 3D anchors whose plan view is a line are flagged too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from uwbcli.algorithms.geometry import line_spread, nearly_in_a_line

_BISECTIONS = 40
_STEP_M = 0.01  # the move is reported rounded up to this


@dataclass(frozen=True)
class NearLine:
    spread_m: float  # the farthest anchor's distance from the anchors' best line
    extent_m: float  # the site's extent (the larger side of the anchors' bounding box)
    move_anchor: int | None  # the anchor whose move off the line ends the ambiguity soonest (None: none does)
    move_off_m: float  # ... by at least this much (NaN with move_anchor None: fewer than 3 distinct places)

    def to_dict(self, ids: list[str]) -> dict[str, object]:
        return {"spread_m": self.spread_m, "extent_m": self.extent_m,
                "move_anchor": None if self.move_anchor is None else ids[self.move_anchor],
                "move_off_m": None if self.move_anchor is None else self.move_off_m}


def near_line(anchors: np.ndarray) -> NearLine | None:
    """None when the anchors are not nearly in a line, else how near and the least move of one anchor off it."""
    a = np.asarray(anchors, dtype=float)[:, :2]
    if not nearly_in_a_line(a):
        return None
    spread, extent = line_spread(a)
    best: tuple[float, int] | None = None
    if len(a) >= 3 and extent > 0:
        normal = np.linalg.svd(a - a.mean(axis=0), full_matrices=False)[2][-1]
        for k in range(len(a)):  # to either side: the more of the two, so the remedy needs no direction
            sides = [d for side in (1.0, -1.0) if (d := _least_move(a, k, side * normal, extent)) is not None]
            if len(sides) == 2 and (best is None or max(sides) < best[0]):
                best = (max(sides), k)
    if best is None:
        return NearLine(spread, extent, None, math.nan)
    return NearLine(spread, extent, best[1], best[0])


def _least_move(a: np.ndarray, k: int, direction: np.ndarray, extent: float) -> float | None:
    """The least distance (rounded up to 1 cm) anchor ``k`` moves along ``direction`` to leave the line test;
    None if 4 extents do not (the others at one place)."""
    def in_line(d: float) -> bool:
        moved = a.copy()
        moved[k] += d * direction
        return nearly_in_a_line(moved)

    hi = extent
    while in_line(hi):
        hi *= 2
        if hi > 4 * extent:
            return None
    lo = 0.0
    for _ in range(_BISECTIONS):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if in_line(mid) else (lo, mid)
    steps = math.ceil(hi / _STEP_M - 1e-9)
    while in_line(steps * _STEP_M):  # (at the threshold itself, the test still holds)
        steps += 1
    return round(steps * _STEP_M, 9)
