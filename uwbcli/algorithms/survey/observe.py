"""What a survey can and cannot tell: 1-sigma ellipses, collinearity, rigidity of the anchor-anchor graph, and
the verdict.

* Ellipse of a 2x2 covariance P: semi-axes ``sqrt(eig(P))`` and the major axis's angle from +x.
* Collinear: the smallest singular value of the centred anchor positions below ``COLLINEAR_RATIO`` times the
  largest (the lateral position of a point is then weakly fixed, and a mirror image fits the ranges).
* Rigidity (anchor-anchor ranges alone, 2D): an anchor needs ranges to >= 3 others to be placed without
  ambiguity; with exactly 2 it may be reflected across the line through them (a flip ambiguity); the pairs must
  number at least ``2 m - 3`` (the unknowns after the frame) for any fit.
* Goodness of fit (:func:`misfit`): the anchor-anchor refinement's chi-square (whitened by each pair's own
  1-sigma) against the chi-square distribution of its degrees of freedom (pairs minus unknowns): above the
  ``1 - MISFIT_P`` quantile the pairs do not fit one geometry (an anchor whose ranges are biased, e.g. an
  antenna delay off, or NLOS pairs); the anchor whose ranges a bias of their own explains best (a score test,
  one more unknown per anchor in turn) is named (:func:`worst_anchor`).
* Verdict: ``observable`` when every estimated anchor's major semi-axis is below ``OBSERVABLE_SIGMA_M``,
  ``weak`` when some is above (or a warning names an ambiguity or a misfit), ``not observable`` when the
  covariance is singular or not finite.
"""

from __future__ import annotations

import numpy as np

COLLINEAR_RATIO = 0.05
OBSERVABLE_SIGMA_M = 0.10
MISFIT_P = 1e-6  # false-alarm probability of the goodness-of-fit test (docs/survey.md: its margin, measured)


def ellipse(P: np.ndarray) -> tuple[float, float, float]:
    """(major, minor, angle_deg) of the 1-sigma ellipse of a 2x2 covariance."""
    if not np.isfinite(P).all():
        return float("nan"), float("nan"), float("nan")
    w, V = np.linalg.eigh(0.5 * (P + P.T))
    w = np.maximum(w, 0.0)
    ang = float(np.degrees(np.arctan2(V[1, 1], V[0, 1])))
    ang = (ang + 90.0) % 180.0 - 90.0
    return float(np.sqrt(w[1])), float(np.sqrt(w[0])), ang


def collinear(xy: np.ndarray) -> bool:
    """True when the points lie (nearly) on one line (or there are fewer than 3)."""
    if len(xy) < 3:
        return True
    s = np.linalg.svd(xy - xy.mean(axis=0), compute_uv=False)
    return bool(s[0] == 0 or s[1] < COLLINEAR_RATIO * s[0])


def pair_degree(i: np.ndarray, j: np.ndarray, m: int) -> np.ndarray:
    """How many other anchors each anchor has a range to."""
    return np.bincount(i, minlength=m) + np.bincount(j, minlength=m)


def verdict(sigmas: list[float], warnings: list[str], ambiguous: bool) -> str:
    s = np.asarray(sigmas, dtype=float)
    if len(s) and not np.isfinite(s).all():
        return "not observable"
    if ambiguous or (len(s) and float(s.max()) > OBSERVABLE_SIGMA_M):
        return "weak"
    return "observable"


def misfit(chi2: float, dof: int) -> float | None:
    """The chi-square limit exceeded (the ``1 - MISFIT_P`` quantile for ``dof`` degrees of freedom) when the fit
    fails the test, else None (also with no redundancy: ``dof`` 0)."""
    from scipy.special import chdtri  # the chi-square's inverse survival function (scipy.stats: 0.3 s to import)

    if dof < 1:
        return None
    limit = float(chdtri(dof, MISFIT_P))
    return limit if chi2 > limit else None


def worst_anchor(i: np.ndarray, j: np.ndarray, whitened: np.ndarray, sigma: np.ndarray, J: np.ndarray,
                 m: int) -> tuple[int, float, float]:
    """The anchor whose ranges a bias of their own explains best (the score test of one more unknown, a bias on
    that anchor's pairs, at the solution of Jacobian ``J``): its index, the chi-square it removes, and that bias
    (m; ranges too long by it when positive)."""
    Q = np.linalg.qr(J)[0] if J.size else np.zeros((len(whitened), 0))
    best = (0, 0.0, 0.0)
    for k in range(m):
        c = np.where((i == k) | (j == k), 1.0 / sigma, 0.0)
        c_perp = c - Q @ (Q.T @ c)
        norm = float(c_perp @ c_perp)
        if norm <= 1e-12 * float(c @ c):
            continue  # its bias is not told from its position (too few pairs), or it has no pair
        gain = float(c_perp @ whitened) ** 2 / norm
        if gain > best[1]:
            best = (k, gain, -float(c_perp @ whitened) / norm)
    return best
