"""Pieces every model-free method shares: masks of usable ranges, distances, the Jacobian and the small
normal-equation solves, batched fix covariance, the one-epoch/many-epochs plumbing (``step`` is ``run`` on one
row). The integrity test of their fixes and the status it gives are :mod:`uwbcli.algorithms.raim`'s.

Arrays: ``anchors`` (m, 2) horizontal anchor coordinates; ``ranges`` (n, m) metres, NaN = no range;
``dz`` (m,) each anchor's height above the tag (None or zeros: a 2D site). With ``dz`` the ranges are slant
ranges, Eq. 2 with a known tag height: ``h_i(p) = sqrt(|p - a_i|^2 + dz_i^2)``. Full 3D (unknown tag height)
passes anchors (m, 3) ``[x, y, dz]`` and positions (n, 3) ``[x, y, q]`` (q: the tag's height above the
nominal one) with ``dz`` None.
"""

from __future__ import annotations

from abc import abstractmethod
from collections.abc import Iterator
from typing import Any

import numpy as np

from uwbcli.algorithms.base import STATUS_TOO_FEW, Estimator
from uwbcli.algorithms.robust import REJECT_WEIGHT

MIN_RANGES = 3  # every model-free method needs 3 ranges in 2D (2 give two mirror fixes)
NEAR_LINE_SHARE = 0.05  # anchors whose spread across their best line is at most this share of the site's extent
# are nearly in a line (nearly_in_a_line: selfcal gives no ok row there, plan warns and flags the layout)
_EPS = 1e-12


def line_spread(anchors: np.ndarray) -> tuple[float, float]:
    """The anchors' horizontal spread across their best line (total least squares: the farthest anchor's
    distance from it, m) and the site's extent (the larger side of their bounding box, m)."""
    a = np.asarray(anchors, dtype=float)[:, :2]
    extent = float(np.ptp(a, axis=0).max()) if len(a) else 0.0
    if len(a) < 3:
        return 0.0, extent
    centred = a - a.mean(axis=0)
    normal = np.linalg.svd(centred, full_matrices=False)[2][-1]  # across the best line
    return float(np.abs(centred @ normal).max()), extent


def nearly_in_a_line(anchors: np.ndarray) -> bool:
    """Whether every anchor lies within ``NEAR_LINE_SHARE`` of the site's extent of one line (a corridor, one
    wall; horizontal coordinates, so 3D anchors whose plan view is a line too). Then the ranges hardly tell which
    side of it the tag is, and near it not how far: every position has a mirror image across the line that fits
    every range. selfcal's fit carried the red team's tracks to the wrong side with channel errors that fit them
    (4 anchors along 24 m: `ok` rows 3.8 m off; 20 m of wall, anchors up to 0.5 m off its line: 9 m off; on the
    exact line 1.5 m, the covariance failed); the snapshot methods give no `ok` fix there either; `uwb plan`'s
    bound, a local one, does not see it (plan warns, ``uwbcli/plan/mirror.py``). Fewer than 3 anchors: True."""
    spread, extent = line_spread(anchors)
    return len(anchors) < 3 or spread <= NEAR_LINE_SHARE * extent


def group_by_mask(ranges: np.ndarray) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """Epochs grouped by which anchors they have: yields (anchor indices, epoch indices) per pattern.

    A log has few patterns (usually one), so a closed-form solver can be set up once per pattern.
    """
    valid = np.isfinite(ranges)
    n, m = valid.shape
    if n == 0:
        return
    if n == 1 or valid.all():  # one pattern: the common case, and every live step
        yield np.flatnonzero(valid[0]), np.arange(n)
        return
    if m < 63:  # a pattern as an integer: a 1-D unique is much faster than unique rows
        uniq, inverse = np.unique(valid @ (1 << np.arange(m, dtype=np.int64)), return_inverse=True)
        patterns = ((uniq[:, None] >> np.arange(m)) & 1).astype(bool)
    else:
        patterns, inverse = np.unique(valid, axis=0, return_inverse=True)
    inverse = np.asarray(inverse).reshape(-1)
    for g, pattern in enumerate(patterns):
        yield np.flatnonzero(pattern), np.flatnonzero(inverse == g)


def slant_dz(dz: np.ndarray | None) -> np.ndarray | None:
    """``dz`` if any anchor is above or below the tag, else None (the 2D formulas, exactly as before)."""
    return None if dz is None or not np.any(np.asarray(dz)) else np.asarray(dz, dtype=float)


def _offsets_and_distances(anchors: np.ndarray, p: np.ndarray, dz: np.ndarray | None
                           ) -> tuple[np.ndarray, np.ndarray]:
    d = p[:, None, :] - anchors[None, :, :]
    rho2 = np.einsum("nmi,nmi->nm", d, d)
    if dz is not None:
        rho2 = rho2 + dz[None, :] ** 2
    return d, np.maximum(np.sqrt(rho2), 1e-9)


def distances(anchors: np.ndarray, p: np.ndarray, dz: np.ndarray | None = None) -> np.ndarray:
    """Distances (n, m) (slant ones with ``dz``) from each anchor to each position p (n, d): h_i(p) of Eq. 2."""
    return _offsets_and_distances(anchors, p, dz)[1]


def unit_vectors(anchors: np.ndarray, p: np.ndarray, dz: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`distances` (n, m) and their gradients in p (n, m, d) from each anchor to each position p (n, d):
    ``(p - a_i) / h_i`` (a unit vector in 2D)."""
    d, rho = _offsets_and_distances(anchors, p, dz)
    return rho, d / rho[..., None]


def range_residuals(anchors: np.ndarray, ranges: np.ndarray, p: np.ndarray,
                    bias: np.ndarray | None = None, dz: np.ndarray | None = None) -> np.ndarray:
    """r - h(p) (- bias) for every epoch and anchor (n, m); NaN where no range or no fix. ``p`` (n, >= d):
    its first ``anchors.shape[1]`` columns are the position."""
    k = anchors.shape[1]
    res = ranges - distances(anchors, np.nan_to_num(p[:, :k]), dz) - (0.0 if bias is None else bias[:, None])
    return np.where(np.isfinite(p[:, :k]).all(axis=1)[:, None], res, np.nan)


def jacobian(anchors: np.ndarray, p: np.ndarray, with_bias: bool, dz: np.ndarray | None = None
             ) -> tuple[np.ndarray, np.ndarray]:
    """Predicted distances (n, m) and the range Jacobian H (n, m, d or d + 1) of Eq. 8 (Eq. 10 with bias)."""
    rho, u = unit_vectors(anchors, p, dz)
    if with_bias:
        u = np.concatenate([u, np.ones(u.shape[:2] + (1,))], axis=2)
    return rho, u


def normal_matrix(H: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Sum over valid ranges of h h^T: (n, k, k)."""
    Hw = H * valid[..., None]
    return np.einsum("nmi,nmj->nij", Hw, H)


def invertible(A: np.ndarray) -> np.ndarray:
    """Which of the (n, k, k) normal matrices are well enough conditioned to solve (bool (n,))."""
    if len(A) == 0:
        return np.zeros(0, dtype=bool)
    scale = np.einsum("nii->n", A) + _EPS
    det = np.linalg.det(A)
    return np.isfinite(det) & (np.abs(det) > 1e-8 * scale ** A.shape[1])


_CONDITION = np.array(1e-8)  # the constants of the small solves as 0-d arrays: a Python float operand costs
_EPS_0D = np.array(_EPS)  # numpy more (its conversion) than the operation on a few hundred epochs


def well_conditioned(det: np.ndarray, trace: np.ndarray, k: int) -> np.ndarray:
    """The test of :func:`invertible` from a normal matrix's determinant and trace (k unknowns)."""
    scale = trace + _EPS_0D
    power = scale * scale if k == 2 else scale ** np.array(float(k))
    return np.isfinite(det) & (np.abs(det) > _CONDITION * power)


def solve_normal(A: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The normal equations ``A dx = g`` of many epochs at once, A (k, k, n) symmetric and g (k, n): Cramer's
    rule for k <= 3 (a few elementwise operations, where a batched LAPACK solve of 2 x 2 systems costs far more
    in overhead), a batched solve beyond. Returns dx (k, n) and, per epoch, whether A passed the conditioning
    test of :func:`invertible` (dx is not meaningful where it did not)."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        return solve_normal_into(A, g, np.empty(g.shape))


def solve_normal_into(A: np.ndarray, g: np.ndarray, dx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`solve_normal` into ``dx`` (k, n), under the caller's ``np.errstate`` (singular epochs divide by
    zero)."""
    k = len(g)
    if k == 2:  # dx = [d g0 - b g1, a g1 - b g0] / det, det = a d - b b
        a, b, d = A[0, 0], A[0, 1], A[1, 1]
        det, t = a * d, b * b
        np.subtract(det, t, out=det)
        np.multiply(A[[1, 0], [1, 0]], g, out=dx)  # [d g0, a g1]
        np.subtract(dx, np.multiply(b, g[::-1]), out=dx)  # - [b g1, b g0]
        np.divide(dx, det, out=dx)
        return dx, well_conditioned(det, np.add(a, d, out=t), 2)
    if k == 3:
        (a, b, c), (_, d, e), (_, _, f) = A
        c00, c01, c02 = d * f - e * e, c * e - b * f, b * e - c * d  # the cofactors (symmetric)
        c11, c12, c22 = a * f - c * c, b * c - a * e, a * d - b * b
        det = a * c00 + b * c01 + c * c02
        dx[0], dx[1], dx[2] = (c00 * g[0] + c01 * g[1] + c02 * g[2], c01 * g[0] + c11 * g[1] + c12 * g[2],
                               c02 * g[0] + c12 * g[1] + c22 * g[2])
        np.divide(dx, det, out=dx)
        return dx, well_conditioned(det, a + d + f, 3)
    M = np.moveaxis(A, -1, 0).copy()
    ok = invertible(M)
    M[~ok] = np.eye(k)
    dx[...] = np.linalg.solve(M, g.T[..., None])[..., 0].T
    return dx, ok


def fix_covariance(anchors: np.ndarray, valid: np.ndarray, p: np.ndarray, sigma: float,
                   with_bias: bool = False, dz: np.ndarray | None = None) -> np.ndarray:
    """(H^T H)^-1 sigma^2 at fixes p (n, d): the fix covariance (n, k, k); NaN where singular. ``valid`` may
    be weights (H^T W H)."""
    _, H = jacobian(anchors, p, with_bias, dz)
    A = normal_matrix(H, valid)
    ok = invertible(A)
    cov = np.full(A.shape, np.nan)
    if ok.any():
        cov[ok] = np.linalg.inv(A[ok]) * sigma ** 2
    return cov


def leave_one_out(ranges: np.ndarray, rows: np.ndarray, min_kept: int
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The leave-one-out subsets of epochs ``rows``: for every range of those epochs that has at least
    ``min_kept`` others, the epoch's ranges without it. Returns the subsets (K, m), their epoch (K,) and the
    anchor left out (K,)."""
    valid = np.isfinite(ranges[rows])
    e, j = np.nonzero(valid)
    keep = valid.sum(axis=1)[e] - 1 >= min_kept
    e, j = e[keep], j[keep]
    sub = ranges[rows[e]].copy()
    sub[np.arange(len(e)), j] = np.nan
    return sub, rows[e], j


def drop_rejected(ranges: np.ndarray, weights: np.ndarray, min_kept: int) -> tuple[np.ndarray, np.ndarray]:
    """The final refit's ranges: those with a robust weight below REJECT_WEIGHT removed (NaN), on the epochs
    (returned) that keep at least ``min_kept`` ranges: a rejected range then moves the fix not at all."""
    valid = np.isfinite(ranges)
    rejected = valid & (weights < REJECT_WEIGHT)
    rows = np.flatnonzero(rejected.any(axis=1) & ((valid & ~rejected).sum(axis=1) >= min_kept))
    kept = ranges[rows].copy()
    kept[rejected[rows]] = np.nan
    return kept, rows


class ModelFreeEstimator(Estimator):
    """A method that solves each epoch on its own: ``solve`` does many epochs at once (vectorised);
    ``step`` is ``solve`` on one row and ``run`` is ``solve`` on all rows."""

    family = "model-free"
    extra_columns: list[str] = []

    @property
    def columns(self) -> list[str]:
        return list(self.extra_columns) + ["sx", "sy", "status"]

    @abstractmethod
    def solve(self, ranges: np.ndarray) -> dict[str, Any]:
        """Fixes for ranges (n, m): {"x", "y", *columns} as arrays ("status" as a list)."""

    def step(self, t: float, ranges: np.ndarray) -> dict[str, Any]:
        out = self.solve(np.asarray(ranges, dtype=float)[None, :])
        return {k: (v[0] if k == "status" else float(v[0])) for k, v in out.items()}

    def run(self, t: np.ndarray, ranges: np.ndarray) -> dict[str, Any]:
        return self.solve(np.asarray(ranges, dtype=float))

    def blank(self, n: int) -> dict[str, Any]:
        """An output of n epochs, all NaN, status "too_few_ranges" until a solver fills it."""
        out: dict[str, Any] = {k: np.full(n, np.nan) for k in ["x", "y"] + self.columns[:-1]}
        out["status"] = [STATUS_TOO_FEW] * n
        return out

    def fill_sigmas(self, out: dict[str, Any], idx: np.ndarray, cov: np.ndarray) -> None:
        """sx, sy from the position block of a (n, k, k) covariance."""
        out["sx"][idx] = np.sqrt(cov[:, 0, 0])
        out["sy"][idx] = np.sqrt(cov[:, 1, 1])
