"""DSRM: difference of squared range measurements, a linear closed-form fix (paper Eq. 13-15; Cho & Kim 2013).

With a reference anchor c and the other valid anchors i (Eq. 15):

    Z_i = (r_i^2 - r_c^2 + |p_c|^2 - |p_i|^2) / 2,   G row i = (p_c - p_i)^T,   G p = Z + e

The error of Z_i is ``d_i n_i - d_c n_c`` to first order (Eq. 17, E^D), so its covariance is the full

    Q = diag(d_i^2 s^2) + d_c^2 s^2 1 1^T

(d = the measured ranges standing in for the true ones). Eq. 13: p = (G^T Q^-1 G)^-1 G^T Q^-1 Z, with
covariance (G^T Q^-1 G)^-1. With this Q the fix does not depend on which anchor is the reference. Q^-1 is
taken in closed form (Sherman-Morrison), so a whole log is solved with a few einsums per anchor pattern.
Robust (``tuning.robust_loss``, beyond the paper): 2 reweighted solves after the plain one, range i's variance
s^2 / w_i with w_i the Huber or Cauchy weight of its residual ``r_i - |p - a_i|`` at the previous fix; column
``rejected`` = ranges with weight < 0.5.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from uwbcli.algorithms.base import STATUS_OK, STATUS_SINGULAR, Tuning, robust_weight_function
from uwbcli.algorithms.geometry import MIN_RANGES, ModelFreeEstimator, group_by_mask, invertible, unit_vectors
from uwbcli.algorithms.robust import REJECT_WEIGHT, reweighting_loop

_MIN_RANGE = 1e-3  # a zero range would make Q singular
_MIN_WEIGHT = 1e-6  # a robust weight of 0 would make Q singular
ROBUST_PASSES = 2  # robust DSRM: reweighted solves after the plain one


def dsrm_solve(anchors: np.ndarray, ranges: np.ndarray, sigma: float,
               reference: int | None = None, weights: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eq. 13 for every epoch: fixes (n, 2), covariances (n, 2, 2) and a solved flag (n,).

    ``reference``: the anchor index used as c where it has a range (default: the first valid anchor).
    ``weights`` (n, m): robust weights, range i's variance s^2 / w_i in Q (default all 1).
    Epochs with fewer than 3 ranges or collinear anchors are not solved (NaN).
    """
    n = len(ranges)
    p = np.full((n, 2), np.nan)
    cov = np.full((n, 2, 2), np.nan)
    solved = np.zeros(n, dtype=bool)
    s2 = sigma ** 2
    for idx, rows in group_by_mask(ranges):
        if len(idx) < MIN_RANGES:
            continue
        c = reference if reference is not None and reference in idx else idx[0]
        others = idx[idx != c]
        G = anchors[c] - anchors[others]  # (k, 2)
        r = ranges[rows]
        rc, ro = r[:, c], r[:, others]
        Z = (ro ** 2 - rc[:, None] ** 2 + anchors[c] @ anchors[c] - np.einsum("ki,ki->k", anchors[others],
                                                                            anchors[others])) / 2  # Eq. 15
        d_inv = 1.0 / (s2 * np.maximum(ro, _MIN_RANGE) ** 2)  # diag part of Q, inverted
        qc = s2 * np.maximum(rc, _MIN_RANGE) ** 2  # the common (reference) part of Q
        if weights is not None:
            w = np.maximum(weights[rows], _MIN_WEIGHT)
            d_inv = d_inv * w[:, others]
            qc = qc / w[:, c]
        gamma = qc / (1.0 + qc * d_inv.sum(axis=1))  # Sherman-Morrison: Q^-1 = D^-1 - gamma D^-1 1 1^T D^-1
        gd = d_inv @ G  # (n, 2): G^T D^-1 1
        A = np.einsum("ki,nk,kj->nij", G, d_inv, G) - gamma[:, None, None] * gd[:, :, None] * gd[:, None, :]
        b = np.einsum("ki,nk->ni", G, d_inv * Z) - gamma[:, None] * gd * (d_inv * Z).sum(axis=1)[:, None]
        ok = invertible(A)
        if ok.any():
            inv = np.linalg.inv(A[ok])
            cov[rows[ok]] = inv
            p[rows[ok]] = np.einsum("nij,nj->ni", inv, b[ok])  # Eq. 13
            solved[rows[ok]] = True
    return p, cov, solved


def range_residuals(anchors: np.ndarray, ranges: np.ndarray, p: np.ndarray,
                    bias: np.ndarray | None = None) -> np.ndarray:
    """r - |p - a| (- bias) for every epoch and anchor (n, m); NaN where no range or no fix."""
    rho, _ = unit_vectors(anchors, np.nan_to_num(p[:, :2]))
    res = ranges - rho - (0.0 if bias is None else bias[:, None])
    return np.where(np.isfinite(p[:, :2]).all(axis=1)[:, None], res, np.nan)


def dsrm_robust(anchors: np.ndarray, ranges: np.ndarray, tuning: Tuning, passes: int = ROBUST_PASSES
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """DSRM reweighted ``passes`` times with ``tuning.robust_loss`` weights of the range residuals at the
    previous fix (plain DSRM first). Returns fixes, covariances, solved flags and the final weights (n, m)."""
    sigma = tuning.range_sigma_m
    weight = robust_weight_function(tuning)
    Fix = tuple[np.ndarray, np.ndarray, np.ndarray]

    def solve(w: np.ndarray | None) -> Fix:
        return dsrm_solve(anchors, ranges, sigma, weights=w)

    def weights_at(fix: Fix) -> np.ndarray:
        assert weight is not None
        return weight(range_residuals(anchors, ranges, fix[0]))

    (p, cov, solved), _ = reweighting_loop(solve, weights_at, None, passes if weight is not None else 0)
    w = np.ones(ranges.shape) if weight is None else weights_at((p, cov, solved))
    return p, cov, solved, w


def robust_columns(columns: list[str], tuning: Tuning) -> list[str]:
    """A model-free method's columns with ``rejected`` before sx, sy, status when a robust loss is on."""
    if robust_weight_function(tuning) is None:
        return columns
    return columns[:-3] + ["rejected"] + columns[-3:]


def count_rejected(out: dict[str, Any], ranges: np.ndarray, weights: np.ndarray) -> None:
    """out["rejected"]: per epoch, the ranges whose weight fell below REJECT_WEIGHT (NaN: no fix)."""
    if "rejected" in out:
        n = (np.isfinite(ranges) & (weights < REJECT_WEIGHT)).sum(axis=1).astype(float)
        out["rejected"] = np.where(np.isfinite(out["x"]), n, np.nan)


class DSRM(ModelFreeEstimator):
    name = "dsrm"
    summary = "Difference of squared ranges: linear weighted least squares with the full Q (Cho & Kim 2013)"
    equations = "Eq. 13-17"

    @property
    def columns(self) -> list[str]:
        return robust_columns(super().columns, self.tuning)

    def solve(self, ranges: np.ndarray) -> dict[str, Any]:
        out = self.blank(len(ranges))
        p, cov, solved, w = dsrm_robust(self.anchors, ranges, self.tuning)
        enough = np.isfinite(ranges).sum(axis=1) >= MIN_RANGES
        out["x"], out["y"] = p[:, 0], p[:, 1]
        count_rejected(out, ranges, w)
        self.fill_sigmas(out, np.arange(len(ranges)), cov)
        status = out["status"]
        for i in np.flatnonzero(enough).tolist():
            status[i] = STATUS_OK if solved[i] else STATUS_SINGULAR
        return out
