"""`uwb plan`'s numbers: the position Cramér-Rao bound (and GDOP) over a room for a set of anchors, what-if
changes, and a greedy placement of new anchors.

The bound is bench's (:func:`uwbcli.bench.crlb.crlb_epochs`, one function for both): at each cell centre p,
``J = sum_i h_i h_i^T / s^2`` with ``h_i = u_i`` (bias "none"), ``[u_i, 1]`` ("common") or ``[u_i, e_i]``
("per_channel", with a bias prior), ``bound = sqrt(trace(position block of J^-1))`` (m, horizontal RMS).
GDOP is the bound in units of the range sigma, ``bound / s``. A cell where the anchors cannot fix the tag
(J singular) is NaN: counted as "no fix", never averaged.

Greedy placement (:func:`greedy`): of the candidate positions, add the one that leaves the anchors not nearly in
a line (:func:`uwbcli.algorithms.geometry.nearly_in_a_line`: a mirror image of every position, which the local
bound does not see; ``mirror.py``), then gives the fewest no-fix cells, then the lowest mean bound; repeat for
the next anchor (a greedy choice, not the best set: a standard approximation for sensor placement, cf. Krause et
al. 2008).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from uwbcli.algorithms.geometry import nearly_in_a_line
from uwbcli.bench.crlb import BiasModel, crlb_epochs
from uwbcli.errors import UwbError

MIN_SEPARATION_M = 0.5  # a suggested anchor is at least this far from every other
MAX_CELLS = 4_000_000  # a map of at most 2,000 x 2,000 cells (64 MB of cell centres)
BLOCK_ELEMENTS = 1 << 22  # the bound is computed over blocks of cells whose arrays hold about this many floats
MAX_WORK = 1 << 32  # floats through the bound in one run (cells x anchors x unknowns): memory is bounded by the
WORK_RATE = 1e7  # blocks, so this bounds time only: about 10 M floats a second here, so about 7 minutes at most


@dataclass(frozen=True)
class BoundModel:
    sigma_m: float = 0.1
    bias: BiasModel = "none"
    bias_sigma_m: float = 0.5
    tag_height: float | None = None  # 3D anchors: the tag's height


@dataclass
class Grid:
    x: np.ndarray  # cell centres along x (nx,)
    y: np.ndarray  # (ny,)

    @property
    def points(self) -> np.ndarray:
        X, Y = np.meshgrid(self.x, self.y)
        return np.column_stack([X.ravel(), Y.ravel()])


def room_grid(x0: float, y0: float, x1: float, y1: float, cell: float) -> Grid:
    nx = max(1, int(round((x1 - x0) / cell)))
    ny = max(1, int(round((y1 - y0) / cell)))
    if nx * ny > MAX_CELLS:
        raise UwbError(f"the map would have {nx * ny:,} cells ({nx:,} x {ny:,} of {cell:g} m over "
                       f"{x1 - x0:g} x {y1 - y0:g} m): at most {MAX_CELLS:,}; give a larger --cell or a smaller "
                       "--room", field="--cell")
    return Grid(x0 + (np.arange(nx) + 0.5) * (x1 - x0) / nx, y0 + (np.arange(ny) + 0.5) * (y1 - y0) / ny)


def bound_size(anchors: int, bias: BiasModel) -> int:
    """Floats the bound's arrays hold per point: the measurement rows and the information matrix."""
    k = {"none": 2, "common": 3}.get(bias, 2 + anchors)
    return anchors * k + k * k


def check_work(points: int, anchors: int, bias: BiasModel, maps: int = 1) -> None:
    """Refuse (one line) a bound too large to compute: ``maps`` maps of ``points`` points and ``anchors`` anchors."""
    per_point = bound_size(anchors, bias)
    if per_point > BLOCK_ELEMENTS or maps * points * per_point > MAX_WORK:
        what = f"{maps:,} maps of " if maps > 1 else ""
        minutes = maps * points * per_point / WORK_RATE / 60
        raise UwbError(f"the bound over {what}{points:,} points with {anchors:,} anchors (bias {bias}) is too much "
                       f"to compute ({maps * points * per_point:,} numbers, about {minutes:,.0f} min; at most "
                       f"{MAX_WORK:,}): give a larger --cell, fewer anchors, candidates or --suggest, or another "
                       "--bias")


def bound_at(points: np.ndarray, anchors: np.ndarray, model: BoundModel) -> np.ndarray:
    """The bound (m) at each point: bench's ``crlb_epochs`` with every anchor ranging, over blocks of points
    (each point's bound is its own: the blocks give the same numbers, in bounded memory)."""
    th = model.tag_height if anchors.shape[1] == 3 else None
    step = max(1, BLOCK_ELEMENTS // bound_size(len(anchors), model.bias))
    parts = [crlb_epochs(points[i:i + step], anchors, model.sigma_m, model.bias, tag_height=th,
                         bias_sigma_m=model.bias_sigma_m) for i in range(0, len(points), step)]
    return parts[0] if len(parts) == 1 else np.concatenate(parts)


@dataclass
class MapSummary:
    mean_m: float
    p95_m: float
    worst_m: float
    worst_xy: tuple[float, float]
    no_fix_share: float
    mean_gdop: float
    mirror_ambiguous: bool = False  # the anchors are nearly in a line: the bound hides a mirror image (mirror.py)

    def to_dict(self) -> dict[str, object]:
        return {"mean_m": self.mean_m, "p95_m": self.p95_m, "worst_m": self.worst_m,
                "worst_xy": list(self.worst_xy), "no_fix_share": self.no_fix_share, "mean_gdop": self.mean_gdop,
                "mirror_ambiguous": self.mirror_ambiguous}


def summarise(points: np.ndarray, bound: np.ndarray, sigma: float) -> MapSummary:
    ok = np.isfinite(bound)
    if not ok.any():
        nan = float("nan")
        return MapSummary(nan, nan, nan, (nan, nan), 1.0, nan)
    b = bound[ok]
    k = int(np.argmax(np.where(ok, bound, -np.inf)))
    return MapSummary(float(b.mean()), float(np.percentile(b, 95)), float(b.max()),
                      (float(points[k, 0]), float(points[k, 1])), float(1.0 - ok.mean()), float(b.mean() / sigma))


def _score(bound: np.ndarray, anchors: np.ndarray) -> tuple[bool, int, float]:
    ok = np.isfinite(bound)
    return nearly_in_a_line(anchors), int((~ok).sum()), float(bound[ok].mean()) if ok.any() else float("inf")


@dataclass
class Suggestion:
    position: tuple[float, ...]
    mean_m: float
    no_fix_share: float
    label: str = ""
    mirror_ambiguous: bool = False  # the anchors with this one (and the ones before) still nearly in a line


@dataclass
class GreedyResult:
    picks: list[Suggestion] = field(default_factory=list)


def greedy(points: np.ndarray, anchors: np.ndarray, candidates: np.ndarray, count: int, model: BoundModel,
           labels: list[str] | None = None) -> GreedyResult:
    """Add ``count`` anchors one at a time, each the candidate that lowers the map's (anchors nearly in a line,
    no-fix cells, mean bound) most given the ones already added."""
    out = GreedyResult()
    current = anchors.copy()
    left = list(range(len(candidates)))

    def apart(c: int) -> bool:  # a candidate on top of an anchor only doubles its ranges: not a new anchor
        return bool(np.min(np.linalg.norm(current[:, :2] - candidates[c, :2], axis=1)) >= MIN_SEPARATION_M)

    for _ in range(min(count, len(candidates))):
        best: tuple[tuple[bool, int, float], int, np.ndarray] | None = None
        for c in [c for c in left if apart(c)]:
            layout = np.vstack([current, candidates[c]])
            s = _score(bound_at(points, layout, model), layout)
            if best is None or s < best[0]:
                best = (s, c, layout)
        if best is None:
            break
        (line, nofix, mean), c, current = best
        left.remove(c)
        out.picks.append(Suggestion(tuple(float(v) for v in candidates[c]), mean, nofix / len(points),
                                    labels[c] if labels else f"N{len(out.picks) + 1}", line))
    return out


def wall_candidates(x0: float, y0: float, x1: float, y1: float, step: float, z: float | None) -> np.ndarray:
    """Candidate anchor positions every ``step`` metres along the room's walls (where anchors are mounted)."""
    xs = np.linspace(x0, x1, max(2, int(round((x1 - x0) / step)) + 1))
    ys = np.linspace(y0, y1, max(2, int(round((y1 - y0) / step)) + 1))
    pts = [(x, y0) for x in xs] + [(x, y1) for x in xs] + [(x0, y) for y in ys[1:-1]] + [(x1, y) for y in ys[1:-1]]
    arr = np.array(pts, dtype=float)
    return arr if z is None else np.column_stack([arr, np.full(len(arr), z)])
