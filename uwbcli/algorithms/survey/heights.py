"""Anchor heights from anchor-anchor ranges, when the geometry shows them.

Anchors at about one height give pair distances whose sensitivity to a height difference dz is dz / d (a few
millimetres for 0.3 m at 5 m): the heights are then not estimable and stay given. Anchors on two levels (a
ceiling and a floor row) give distances that a plane cannot fit; then the same refinement as the horizontal
one (:func:`uwbcli.algorithms.survey.mds.refine`) runs in 3D with the unknown heights free:

    r_ij = |a_i - a_j| + b + u,   a_i = (x_i, y_i, z_i),   z_i free where not given

1. Start: classical MDS of the pair distances in 3 dimensions, moved rigidly (Kabsch) onto the horizontal
   solution and the given heights; both handedness candidates (the MDS has none) are refined.
   The ranges fix the anchors only up to a rigid motion: the frame's horizontal conditions (A0 at the origin,
   A1 on +x, or the fixed anchors) and at least 3 given heights, not in a line, set the vertical (fewer leave
   the whole constellation free to tilt: the caller checks this first).
2. The mirror images across the plane of the given anchors fit the ranges equally well: the lower chi-square
   wins when they differ by more than ``MIRROR_CHI2`` (a 4th given height off that plane decides it), else the
   candidate whose estimated heights lie nearer the given ones' range (then the lower one: anchors are inside
   the room, below a ceiling row) is kept and the ambiguity reported.
3. Verdict: the heights count as estimated when the fit is not singular and every free height's 1-sigma is
   below ``HEIGHT_SIGMA_MAX_M``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uwbcli.algorithms.survey import mds
from uwbcli.algorithms.survey.observe import OBSERVABLE_SIGMA_M, collinear

HEIGHT_SIGMA_MAX_M = OBSERVABLE_SIGMA_M  # above this 1-sigma a height is not taken as estimated (as the verdict)
MIRROR_CHI2 = 9.0  # a chi-square difference below this (3 sigma) leaves the height mirror ambiguous


@dataclass
class HeightFit:
    refined: mds.Refined  # xy: (m, 3), cov (m, 3, 3)
    sigma_z: np.ndarray  # (m,) 1-sigma of each height (0 where given)
    observable: bool  # every free height within HEIGHT_SIGMA_MAX_M
    mirror_ambiguous: bool


def sets_vertical(xy_given: np.ndarray) -> bool:
    """Do the anchors of given height (their horizontal coordinates) set the vertical: >= 3, not in a line?"""
    return len(xy_given) >= 3 and not collinear(xy_given)


def off_plane_rms(p: np.ndarray) -> float:
    """RMS distance of 3D points from their best-fitting plane."""
    return float(np.linalg.svd(p - p.mean(axis=0), compute_uv=False)[-1] / np.sqrt(len(p)))


def _aligned_start(X3: np.ndarray, target: np.ndarray, weight_z: np.ndarray) -> np.ndarray:
    """X3 moved rigidly (no reflection) onto ``target``, the z of anchors without a given height left out of the
    fit (their target z is only a guess)."""
    P = np.column_stack([X3[:, :2], X3[:, 2] * weight_z])
    Q = np.column_stack([target[:, :2], target[:, 2] * weight_z])
    R, t = mds.kabsch(P, Q, reflection=False)
    return X3 @ R.T + t


def fit_heights(xy: np.ndarray, z: np.ndarray, z_given: np.ndarray, free_xy: np.ndarray, D: np.ndarray,
                covered: np.ndarray, stats: mds.PairStats, bias: float, fit_bias: bool) -> HeightFit | None:
    """3D refinement of the ``covered`` anchors (``xy`` (m, 2) the horizontal solution, ``z`` the given heights
    with a guess where ``~z_given``; ``D`` (m, m) the pair medians completed by shortest paths). None when the
    pairs are fewer than the 3D fit's unknowns (free coordinates and the bias; e.g. 4 anchors with one pair
    missing: 5 pairs, 6 unknowns): the heights are then not determined (and least squares cannot run)."""
    m = len(xy)
    keep = covered[stats.i] & covered[stats.j]
    stats = mds.PairStats(*(getattr(stats, f)[keep] for f in ("i", "j", "d", "sigma", "noise", "count")))
    z_given = z_given | ~covered
    free = np.column_stack([free_xy & covered[:, None], ~z_given])
    if len(stats.d) < int(free.sum()) + int(fit_bias):
        return None
    X3 = np.zeros((m, 3))
    sub = np.ix_(covered, covered)
    X3[covered] = mds.classical_mds(D[sub] - bias * (D[sub] > 0), 3)[0]
    target = np.column_stack([np.nan_to_num(xy), z])
    fits = []
    for handed in (1.0, -1.0):
        start = _aligned_start(X3 * np.array([1.0, 1.0, handed]), target, z_given.astype(float))
        start[~free] = target[~free]
        fits.append(mds.refine(start, np.zeros((m, m)), stats, free, bias, fit_bias))
    a, b = sorted(fits, key=lambda f: f.chi2)
    ambiguous = b.chi2 - a.chi2 < MIRROR_CHI2 and not np.allclose(a.xy[:, 2], b.xy[:, 2], atol=HEIGHT_SIGMA_MAX_M)
    if ambiguous:
        lo, hi = float(z[z_given].min()), float(z[z_given].max())

        def outside(f: mds.Refined) -> float:
            zz = f.xy[~z_given, 2]
            return float(np.sum(np.maximum(lo - zz, 0.0) + np.maximum(zz - hi, 0.0)))

        a = min(fits, key=lambda f: (round(outside(f), 6), float(f.xy[~z_given, 2].max())))
    sigma_z = np.sqrt(np.maximum(a.cov[:, 2, 2], 0.0))
    free_z = ~z_given
    observable = bool(free_z.any() and not a.singular and np.isfinite(sigma_z[free_z]).all()
                      and float(sigma_z[free_z].max()) < HEIGHT_SIGMA_MAX_M)
    return HeightFit(a, sigma_z, observable, bool(ambiguous))
