"""DSRM: difference of squared range measurements, a linear closed-form fix (paper Eq. 13-15; Cho & Kim 2013).

With a reference anchor c and the other valid anchors i (Eq. 15):

    Z_i = (r_i^2 - r_c^2 + |p_c|^2 - |p_i|^2) / 2,   G row i = (p_c - p_i)^T,   G p = Z + e

The error of Z_i is ``d_i n_i - d_c n_c`` to first order (Eq. 17, E^D), so its covariance is the full

    Q = diag(d_i^2 s^2) + d_c^2 s^2 1 1^T

(d = the measured ranges standing in for the true ones). Eq. 13: p = (G^T Q^-1 G)^-1 G^T Q^-1 Z, with
covariance (G^T Q^-1 G)^-1. With this Q the fix does not depend on which anchor is the reference. Q^-1 is
taken in closed form (Sherman-Morrison), so a whole log is solved with a few einsums per anchor pattern.
Slant ranges (3D anchors, known tag height): ``r_i^2 - dz_i^2`` stands for the squared horizontal range in
Z (no clipping: a range shorter than dz is just a large residual), Q keeps the slant ranges (the noise of
r^2 is 2 r n).
Robust (by default, Cauchy; beyond the paper): 2 reweighted solves after the plain one, range i's variance
s^2 / w_i with w_i the Huber or Cauchy weight of its residual ``r_i - h_i(p)`` at the previous fix; then the
consensus restart on the epochs where a range was rejected or the fix is implausible: the robust DSRM of
every leave-one-out subset, reweighted once on all the ranges, and the plausible candidate with the least
robust cost is kept. Column ``rejected`` = ranges with weight < 0.5. Integrity: every fix is tested
(:func:`~uwbcli.algorithms.raim.integrity`); a failing one gets status ``suspect``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from uwbcli.algorithms.base import (
    STATUS_OK,
    STATUS_SINGULAR,
    Tuning,
    mark_suspect,
    robust_cost_function,
    robust_weight_function,
)
from uwbcli.algorithms.geometry import (
    MIN_RANGES,
    ModelFreeEstimator,
    drop_rejected,
    group_by_mask,
    invertible,
    leave_one_out,
    range_residuals,
    slant_dz,
)
from uwbcli.algorithms.integrity import plausible, site_box
from uwbcli.algorithms.raim import add_fault_term, ambiguous, integrity, verified
from uwbcli.algorithms.robust import REJECT_WEIGHT, reweighting_loop

_MIN_RANGE = 1e-3  # a zero range would make Q singular
_MIN_WEIGHT = 1e-6  # a robust weight of 0 would make Q singular
ROBUST_PASSES = 2  # robust DSRM: reweighted solves after the plain one


def dsrm_solve(anchors: np.ndarray, ranges: np.ndarray, sigma: float,
               reference: int | None = None, weights: np.ndarray | None = None, dz: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eq. 13 for every epoch: fixes (n, 2), covariances (n, 2, 2) and a solved flag (n,).

    ``reference``: the anchor index used as c where it has a range (default: the first valid anchor).
    ``weights`` (n, m): robust weights, range i's variance s^2 / w_i in Q (default all 1).
    ``dz`` (m,): the anchors' heights above the tag (slant ranges; ``r^2 - dz^2`` in Z).
    Epochs with fewer than 3 ranges or collinear anchors are not solved (NaN).
    """
    dz2 = np.zeros(ranges.shape[1]) if dz is None else np.asarray(dz, dtype=float) ** 2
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
        norms = np.einsum("ki,ki->k", anchors[others], anchors[others])
        Z = (ro ** 2 - dz2[others] - (rc[:, None] ** 2 - dz2[c]) + anchors[c] @ anchors[c] - norms) / 2  # Eq. 15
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


def dsrm_robust(anchors: np.ndarray, ranges: np.ndarray, tuning: Tuning, passes: int = ROBUST_PASSES,
                dz: np.ndarray | None = None, consensus: bool = True
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """DSRM reweighted ``passes`` times with the robust loss's weights of the range residuals at the
    previous fix (plain DSRM first), then (``consensus``) the leave-one-out restart where a range was rejected
    or the fix is implausible. Without a robust loss: plain DSRM. Returns fixes, covariances, solved flags and
    the final weights (n, m)."""
    sigma = tuning.range_sigma_m
    weight = robust_weight_function(tuning)
    dz = slant_dz(dz)
    Fix = tuple[np.ndarray, np.ndarray, np.ndarray]

    def reweighted(r: np.ndarray, w0: np.ndarray | None, n_passes: int) -> tuple[Fix, np.ndarray]:
        def solve(w: np.ndarray | None) -> Fix:
            return dsrm_solve(anchors, r, sigma, weights=w, dz=dz)

        def weights_at(fix: Fix) -> np.ndarray:
            assert weight is not None
            return weight(range_residuals(anchors, r, fix[0], dz=dz))

        fix, _ = reweighting_loop(solve, weights_at, w0, n_passes)
        return fix, (np.ones(r.shape) if weight is None else weights_at(fix))

    (p, cov, solved), w = reweighted(ranges, None, passes if weight is not None else 0)
    clear = np.ones(len(ranges), dtype=bool)
    if weight is None or not consensus:
        return p, cov, solved, w, clear
    p, cov, w = _refit_without_rejected(anchors, ranges, sigma, dz, p, cov, w)
    box = site_box(anchors, tuning.integrity)
    valid = np.isfinite(ranges)
    need = solved & (((w < REJECT_WEIGHT) & valid).any(axis=1) | ~plausible(p[:, 0], p[:, 1], box, tuning.integrity))
    rows = np.flatnonzero(need & (valid.sum(axis=1) > MIN_RANGES))
    if len(rows) == 0:
        return p, cov, solved, w, clear
    sub, epoch, _ = leave_one_out(ranges, rows, MIN_RANGES)
    (cp, _, cs), sw = reweighted(sub, None, passes)  # each subset's own robust fix ...
    sub_fix = cp
    full = ranges[epoch]
    w0 = weight(range_residuals(anchors, full, cp, dz=dz))
    (cp, ccov, cs2), cw = reweighted(full, w0, 0)  # ... reweighted once on all the epoch's ranges
    ok = cs & cs2
    cost_of = robust_cost_function(tuning)
    cost = np.where(ok & plausible(cp[:, 0], cp[:, 1], box, tuning.integrity),
                    cost_of(range_residuals(anchors, full, cp, dz=dz)), np.inf)
    own = np.where(plausible(p[rows, 0], p[rows, 1], box, tuning.integrity),
                   cost_of(range_residuals(anchors, ranges[rows], p[rows], dz=dz)), np.inf)
    i, k = _best_candidates(epoch, cost, rows, own)
    p[i], cov[i], w[i] = cp[k], ccov[k], cw[k]
    p, cov, w = _refit_without_rejected(anchors, ranges, sigma, dz, p, cov, w)
    sub_ok = cs & integrity(anchors, sub, np.nan_to_num(sub_fix), np.ones(sub.shape), 2, tuning, dz=dz)
    clear = ~ambiguous(epoch, np.nan_to_num(sub_fix), np.where(sub_ok, 0.0, np.inf), len(p), p, tuning)
    return p, cov, solved, w, clear


def _refit_without_rejected(anchors: np.ndarray, ranges: np.ndarray, sigma: float, dz: np.ndarray | None,
                            p: np.ndarray, cov: np.ndarray, w: np.ndarray
                            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Plain DSRM without the rejected ranges (weight < REJECT_WEIGHT) where enough remain; their weight 0."""
    kept, rows = drop_rejected(ranges, w, MIN_RANGES)
    if len(rows):
        rp, rcov, rs = dsrm_solve(anchors, kept, sigma, dz=dz)
        i = rows[rs]
        p, cov, w = p.copy(), cov.copy(), w.copy()
        p[i], cov[i] = rp[rs], rcov[rs]
        w[i] = np.where(np.isfinite(kept[rs]), 1.0, 0.0)
    return p, cov, w


def _best_candidates(epoch: np.ndarray, cost: np.ndarray, rows: np.ndarray, own: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
    """The epochs where a candidate (of ``epoch``, with ``cost``) beats the epoch's own fix (``own`` cost, per
    ``rows``), and the least-cost candidate of each (two index arrays, by epoch)."""
    order = np.lexsort((cost, epoch))
    first = np.ones(len(order), dtype=bool)
    first[1:] = epoch[order][1:] != epoch[order][:-1]
    winners = order[first]
    sorter = np.argsort(rows, kind="stable")
    own_of = own[sorter[np.searchsorted(rows, epoch[winners], sorter=sorter)]]
    winners = winners[np.isfinite(cost[winners]) & (cost[winners] < own_of)]
    return epoch[winners], winners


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

    slant_ranges = True

    def solve(self, ranges: np.ndarray) -> dict[str, Any]:
        out = self.blank(len(ranges))
        dz = slant_dz(self.anchor_dz)
        p, cov, solved, w, clear = dsrm_robust(self.anchors, ranges, self.tuning, dz=dz)
        enough = np.isfinite(ranges).sum(axis=1) >= MIN_RANGES
        out["x"], out["y"] = p[:, 0], p[:, 1]
        count_rejected(out, ranges, w)
        self.fill_sigmas(out, np.arange(len(ranges)), cov)
        add_fault_term(out, self.anchors, ranges, p, w, 2, self.tuning, dz)
        status = out["status"]
        for i in np.flatnonzero(enough).tolist():
            status[i] = STATUS_OK if solved[i] else STATUS_SINGULAR
        mark_suspect(status, ~(integrity(self.anchors, ranges, p, w, 2, self.tuning, dz=dz) & clear
                               & verified(self.anchors, ranges, p, w, 2, self.tuning, dz)))
        return out
