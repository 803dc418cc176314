"""Pieces every model-free method shares: masks of usable ranges, batched fix covariance, the
one-epoch/many-epochs plumbing (``step`` is ``run`` on one row).

Arrays: ``anchors`` (m, 2) horizontal anchor coordinates; ``ranges`` (n, m) metres, NaN = no range;
``dz`` (m,) each anchor's height above the tag (None or zeros: a 2D site). With ``dz`` the ranges are slant
ranges, Eq. 2 with a known tag height: ``h_i(p) = sqrt(|p - a_i|^2 + dz_i^2)``. Full 3D (unknown tag height)
passes anchors (m, 3) ``[x, y, dz]`` and positions (n, 3) ``[x, y, q]`` (q: the tag's height above the
nominal one) with ``dz`` None.
"""

from __future__ import annotations

from abc import abstractmethod
from collections.abc import Iterator
from functools import lru_cache
from itertools import combinations
from typing import Any

import numpy as np

from uwbcli.algorithms.base import STATUS_OK, STATUS_TOO_FEW, Estimator, Tuning
from uwbcli.algorithms.integrity import STATUS_SUSPECT, chi2_threshold, consistent, plausible, site_box
from uwbcli.algorithms.robust import REJECT_WEIGHT

MIN_RANGES = 3  # every model-free method needs 3 ranges in 2D (2 give two mirror fixes)
MIRROR_MAX_RANGES = 4  # the mirror test (mirror_ambiguous): epochs of up to this many ranges (2 faults at once)
_EPS = 1e-12
_MIRROR_CHUNK = 1 << 16  # mirror_ambiguous: (rows, anchor pairs) elements at a time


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


def protection_level(anchors: np.ndarray, p: np.ndarray, used: np.ndarray, unknowns: int, sigma: float,
                     alpha: float, dz: np.ndarray | None = None) -> np.ndarray:
    """A horizontal protection level per epoch (n,), RAIM's slope form (Brown 1992; Walter & Enge 1995) without
    their missed-detection margin: the largest horizontal error that one range fault can cause, to first order
    and noise-free, while the test statistic stays at its threshold. With ``A = (H^T H)^-1 H^T`` over the
    ``used`` ranges and ``S = I - H A``, a fault on range i moves the fix by ``|A[:2, i]|`` per metre and the
    test statistic by ``S_ii`` per metre squared, so
    ``HPL = max_i |A[:2, i]| / sqrt(S_ii) * sigma * sqrt(chi2_isf(alpha, dof))``. inf without redundancy, and
    where a range's fault moves the fix but leaves no residual (S_ii = 0). With noise a fault of that size
    still passes the test 30-50 % of the time (dof 6 to 1); the published HPL for a missed-detection rate of
    1e-3 is 1.6-1.9x this one, which the limits it is held to (``--alert-limit``, ``--protection-limit``) were
    tuned with."""
    k = anchors.shape[1]
    _, H = jacobian(anchors, np.nan_to_num(p[:, :k]), unknowns > k, dz)
    H = H * used[..., None]
    N = np.einsum("nmi,nmj->nij", H, H)
    dof = used.sum(axis=1) - unknowns
    N, Ht = np.moveaxis(N, 0, -1), np.moveaxis(H, 0, -1)  # (u, u, n) and (m, u, n): solve_normal's layout
    slope = np.zeros(used.shape)
    a = np.empty(Ht.shape[1:])
    ok = dof > 0
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for i in range(len(Ht)):  # A's column i, N^-1 h_i, in closed form for all epochs at once
            _, well = solve_normal_into(N, Ht[i], a)  # the same N each time: its conditioning once
            if i == 0:
                ok = ok & well
            s_ii = 1.0 - np.einsum("un,un->n", Ht[i], a)
            moves = np.hypot(a[0], a[1])
            # a fault that leaves no residual (S_ii = 0) but moves the fix cannot be seen: no bound (inf)
            slope[:, i] = np.where(used[:, i] & (s_ii > 1e-9), moves / np.sqrt(np.maximum(s_ii, 1e-9)),
                                   np.where(used[:, i] & (moves > 1e-9), np.inf, 0.0))
    thresholds = np.array([0.0] + [chi2_threshold(d, alpha) for d in range(1, int(dof.max(initial=0)) + 1)])
    pbias = sigma * np.sqrt(thresholds[np.maximum(dof, 0)])
    return np.where(ok, slope.max(axis=1, initial=0.0) * pbias, np.inf)


def integrity(anchors: np.ndarray, ranges: np.ndarray, p: np.ndarray, weights: np.ndarray, unknowns: int,
              tuning: Tuning, bias: np.ndarray | None = None, dz: np.ndarray | None = None,
              box_anchors: np.ndarray | None = None, residuals: np.ndarray | None = None) -> np.ndarray:
    """Per epoch (n,): True where the fix p (n, >= 2) passes the integrity test of
    :mod:`uwbcli.algorithms.integrity`: the chi-square consistency of the post-fit residuals of the ranges
    used (robust weight >= REJECT_WEIGHT; dof = used - ``unknowns``; fewer used than the unknowns, or than
    ``MIN_RANGES`` (two ranges leave two mirror fixes), fails), and the position within the site box (of
    ``box_anchors``, default ``anchors``) and the common bias within its limit. The final status also needs
    :func:`verified`. ``residuals``: :func:`range_residuals` of these arguments when the caller has them."""
    limits = tuning.integrity
    res = range_residuals(anchors, ranges, p, bias, dz) if residuals is None else residuals
    used = np.isfinite(res) & (weights >= REJECT_WEIGHT)
    enough = used.sum(axis=1) >= max(unknowns, MIN_RANGES)
    ok = consistent(res, used, unknowns, tuning.range_sigma_m, limits) & enough
    box = site_box(anchors if box_anchors is None else box_anchors, limits)
    return ok & plausible(p[:, 0], p[:, 1], box, limits, common_bias=bias)


def verified(anchors: np.ndarray, ranges: np.ndarray, p: np.ndarray, weights: np.ndarray, unknowns: int,
             tuning: Tuning, dz: np.ndarray | None = None) -> np.ndarray:
    """Per epoch (n,): False where the ranges the fix used cannot vouch for it (RAIM, docs/algorithms.md):

    * it excluded k ranges (robust weight < REJECT_WEIGHT) and the ranges left over-determine it by fewer than
      k + 1 (to find k faults and still see one more takes 2 k + 1 spare ranges: with fewer, another choice
      of k ranges to exclude explains the epoch as well), or their protection level
      (:func:`protection_level`) is above ``alert_limit_m``;
    * it excluded none, used more than ``MIN_RANGES`` ranges, and their protection level is above
      ``protection_limit_m``: one range fault the consistency test cannot see may move it farther.

    * its epoch has three or four ranges (2D) and the fix lies beyond the line of two of the used anchors, on the
      far side from the others, by more than half the ambiguity distance (:func:`mirror_ambiguous`): a mirror
      that at most two faults in all explain (five ranges with one excluded would take three: not tested).

    A fix on three ranges that excluded nothing is not held to a protection level (one spare range at most: it
    is 2-5 m nearly everywhere, and taken at a fix metres off it did not bound the error either)."""
    valid = np.isfinite(ranges) & np.isfinite(p[:, :anchors.shape[1]]).all(axis=1)[:, None]
    used = valid & (weights >= REJECT_WEIGHT)
    excluded = (valid & ~used).sum(axis=1)
    n_used = used.sum(axis=1)
    dof = n_used - unknowns
    out = (excluded == 0) | (dof > excluded)
    rows = np.flatnonzero(out & ((excluded > 0) | ((dof > 0) & (n_used > MIN_RANGES))))
    if len(rows):
        limits = tuning.integrity
        hpl = protection_level(anchors, p[rows], used[rows], unknowns, limits.test_sigma(tuning.range_sigma_m),
                               limits.alpha, dz)
        out[rows] = hpl <= np.where(excluded[rows] > 0, limits.alert_limit_m, limits.protection_limit_m)
    if anchors.shape[1] == 2:
        few = np.flatnonzero(out & (valid.sum(axis=1) <= MIRROR_MAX_RANGES))  # a mirror of <= 2 faults in all
        out[few] = ~mirror_ambiguous(anchors, p[few], used[few], tuning)
    return out


def mirror_ambiguous(anchors: np.ndarray, p: np.ndarray, used: np.ndarray, tuning: Tuning) -> np.ndarray:
    """Per epoch (n,) of fixes p (n, >= 2) on the ``used`` ranges (n, m) of 2D ``anchors``: True where the fix
    lies beyond the line of two of the used anchors, on the far side from every other used anchor, by more than
    half the ambiguity distance (:func:`ambiguous`): its mirror image across that line is as far from those two
    anchors as the fix (slant ranges too: dz is unchanged) and nearer every other one, so the same ranges with
    a positive fault (NLOS, the common one) on each of the others explain it exactly as well. On three ranges
    that is one fault, which one spare range cannot see; on four, two at once, which two spare ranges cannot
    tell from the mirror either. A fix inside the used anchors' convex hull has no such line (only ranges too
    short, a rarer fault, would explain a mirror). Epochs with more used ranges than ``MIRROR_MAX_RANGES``
    (three faults at once or more) are not tested (False)."""
    limit = 0.5 * max(AMBIGUITY_MIN_M, AMBIGUITY_SIGMAS * tuning.integrity.test_sigma(tuning.range_sigma_m))
    lines = _anchor_lines(np.ascontiguousarray(anchors[:, :2], dtype=float).tobytes(), len(anchors))
    count = used.sum(axis=1)
    xy = np.nan_to_num(p[:, :2])
    out = (count >= MIN_RANGES) & (count <= MIRROR_MAX_RANGES)
    step = max(1, _MIRROR_CHUNK // max(len(lines[0]), 1))  # rows at a time: (rows, pairs) arrays stay small
    tested = np.flatnonzero(out)
    for a in range(0, len(tested), step):
        rows = tested[a:a + step]
        out[rows] = _beyond_a_line(xy[rows], used[rows], count[rows], limit, *lines)
    return out


def _beyond_a_line(xy: np.ndarray, used: np.ndarray, count: np.ndarray, limit: float, pair_i: np.ndarray,
                   pair_j: np.ndarray, origin: np.ndarray, t: np.ndarray, length: np.ndarray, pos: np.ndarray,
                   neg: np.ndarray) -> np.ndarray:
    """:func:`mirror_ambiguous` of fixes xy (n, 2) on ``used`` (n, m) with the site's :func:`_anchor_lines`: the
    fixes' signed distances to every pair's line (n, pairs), and whether every other used anchor is on the far
    side (by more than ``limit``) of one line of a used pair."""
    side_fix = (t[:, 0] * (xy[:, 1:2] - origin[:, 1]) - t[:, 1] * (xy[:, 0:1] - origin[:, 0])) / length
    u = used.astype(np.int64)
    far = (side_fix < -limit) * (u @ pos) + (side_fix > limit) * (u @ neg)  # used others on the far side
    return (used[:, pair_i] & used[:, pair_j] & (far == (count - 2)[:, None])).any(axis=1)


@lru_cache(maxsize=16)
def _anchor_lines(xy: bytes, m: int) -> tuple[np.ndarray, ...]:
    """Per site (the anchors' (m, 2) coordinates as bytes), the line of every anchor pair i < j for
    :func:`mirror_ambiguous`: (i, j, a_i, t = a_j - a_i, its length (at least _EPS)) and which side of it every
    other anchor lies on, as (m, pairs) 0/1 tables: positive (pos) or negative (neg) cross product (an anchor on
    the line, or of the pair: neither)."""
    anchors = np.frombuffer(xy, dtype=float).reshape(m, 2)
    pairs = np.array(list(combinations(range(m), 2)), dtype=np.int64).reshape(-1, 2)
    pair_i, pair_j = pairs[:, 0], pairs[:, 1]
    origin, t = anchors[pair_i], anchors[pair_j] - anchors[pair_i]
    length = np.maximum(np.hypot(t[:, 0], t[:, 1]), _EPS)
    side = np.sign(t[:, 0:1] * (anchors[:, 1] - origin[:, 1:2]) - t[:, 1:2] * (anchors[:, 0] - origin[:, 0:1]))
    side[np.arange(len(pairs)), pair_i] = side[np.arange(len(pairs)), pair_j] = 0.0  # (pairs, m)
    return pair_i, pair_j, origin, t, length, (side > 0).T.astype(np.int64), (side < 0).T.astype(np.int64)


AMBIGUITY_SIGMAS = 4.0  # consensus: another passing candidate this many test sigmas away (at least ...)
AMBIGUITY_MIN_M = 0.5  # ... this many metres) makes the fix ambiguous: suspect


def ambiguous(epoch: np.ndarray, cand_xy: np.ndarray, cost: np.ndarray, n: int, fix_xy: np.ndarray,
              tuning: Tuning) -> np.ndarray:
    """Per epoch (n,): True where a consensus candidate of that epoch (``epoch``, positions ``cand_xy``) with a
    finite cost (it passed the method's checks) lies farther than the ambiguity distance from the epoch's
    final fix ``fix_xy`` (n, 2): two different position sets of ranges agree, and nothing says which."""
    limit = max(AMBIGUITY_MIN_M, AMBIGUITY_SIGMAS * tuning.integrity.test_sigma(tuning.range_sigma_m))
    d = np.sqrt(((cand_xy[:, :2] - fix_xy[epoch, :2]) ** 2).sum(axis=1))
    far = np.isfinite(cost) & (d > limit)
    out = np.zeros(n, dtype=bool)
    out[epoch[far]] = True
    return out


def mark_suspect(status: list[str], passed: np.ndarray) -> None:
    """``ok`` fixes that failed their integrity test become ``suspect`` (numbers kept)."""
    for i in np.flatnonzero(~passed).tolist():
        if status[i] == STATUS_OK:
            status[i] = STATUS_SUSPECT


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
