"""What a survey can and cannot tell: 1-sigma ellipses, collinearity, rigidity of the anchor-anchor graph, and
the verdict.

* Ellipse of a 2x2 covariance P: semi-axes ``sqrt(eig(P))`` and the major axis's angle from +x.
* Collinear: the smallest singular value of the centred anchor positions below ``COLLINEAR_RATIO`` times the
  largest (the lateral position of a point is then weakly fixed, and a mirror image fits the ranges).
* Rigidity (anchor-anchor ranges alone, 2D): an anchor needs ranges to >= 3 others to be placed without
  ambiguity; with exactly 2 it may be reflected across the line through them (a flip ambiguity); the pairs must
  number at least ``2 m - 3`` (the unknowns after the frame) for any fit.
* Verdict: ``observable`` when every estimated anchor's major semi-axis is below ``OBSERVABLE_SIGMA_M``,
  ``weak`` when some is above (or a warning names an ambiguity), ``not observable`` when the covariance is
  singular or not finite.
"""

from __future__ import annotations

import numpy as np

COLLINEAR_RATIO = 0.05
OBSERVABLE_SIGMA_M = 0.10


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
