"""DS: the direct (Bancroft-type) closed-form solution of the range equations (paper Eq. 12; Biton et al. 1998).

The paper's DS ignores the errors of Eq. 6 (no bias unknown), so this is the bias-free form. With the
valid anchors s_i and ranges r_i, in coordinates with the first valid anchor at the origin (the
method is not translation invariant; anchoring the frame at an anchor makes it independent of the
site's own origin and rotation; the centroid would be wrong, as it makes u = 0):

    alpha_i = (|s_i|^2 - r_i^2) / 2,   u = S+ 1,   v = S+ alpha,   p = v + l u,   l = |p|^2 / 2
    |u|^2 l^2 + 2 (u.v - 1) l + |v|^2 = 0                                         (Eq. 12's quadratic)

S+ is the pseudo-inverse of the (k, 2) anchor matrix. Both roots are computed (the stable pair
``q = -(b' + sign(b') sqrt(D)) / 2``, ``l1 = q / a``, ``l2 = c / q``); a slightly negative discriminant D is
clamped to 0 (then both candidates are the double root). Here ``a = |u|^2 > 0`` always (the "a < 0 inside
the hull: one root" case belongs to the biased Lorentz form), so the choice is made by

1. the range residual ``rms(|p - s_i| - r_i)`` of the two candidates (2D with 3 or more anchors is
   over-determined by one, so the wrong root leaves a residual), unless the residuals are within
   ``range_sigma_m`` of each other; then
2. nearness to the previous fix (the previous epoch of this tag), if there is one; else the residual.

Red Sea zone (the paper's large-error region): the discriminant is near zero, so the roots merge and the
fix is ill-conditioned. Such epochs keep their fix but get status ``red_sea_zone``: D was clamped, or the
two candidates lie within ``RED_SEA_SEPARATION_SIGMAS * range_sigma_m`` of each other.

Slant ranges (3D anchors, known tag height): ``r_i^2 - dz_i^2`` replaces ``r_i^2`` in alpha (no clipping), and
the residuals are those of the slant ranges. Robust (by default, beyond the paper; ``robust_loss="none"``:
the paper's DS): DS has no iterations to reweight, so the robust loss chooses between candidates: on the
epochs where the chosen fix rejects a range (Cauchy/Huber weight < 0.5) or is implausible, both roots of
every leave-one-out subset are scored by their robust cost on all the epoch's ranges, and the plausible
candidate with the least cost is kept. Integrity as for every method: a fix that fails gets ``suspect``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from uwbcli.algorithms.base import (
    STATUS_OK,
    STATUS_SINGULAR,
    mark_suspect,
    robust_cost_function,
    robust_weight_function,
)
from uwbcli.algorithms.dsrm import _best_candidates, count_rejected, robust_columns
from uwbcli.algorithms.gauss_newton import RangeModel, gauss_newton
from uwbcli.algorithms.geometry import (
    MIN_RANGES,
    ModelFreeEstimator,
    fix_covariance,
    group_by_mask,
    leave_one_out,
    range_residuals,
    slant_dz,
)
from uwbcli.algorithms.integrity import plausible, site_box
from uwbcli.algorithms.raim import add_fault_term, ambiguous, integrity, verified
from uwbcli.algorithms.robust import REJECT_WEIGHT

STATUS_RED_SEA = "red_sea_zone"
RED_SEA_SEPARATION_SIGMAS = 4.0


def ds_candidates(anchors: np.ndarray, ranges: np.ndarray, dz: np.ndarray | None = None
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Both roots of Eq. 12 for every epoch: candidates (n, 2, 2) [epoch, root, xy], their range
    residuals (n, 2) and the discriminant (n,) before clamping. NaN where fewer than 3 ranges or collinear.
    ``dz`` (m,): the anchors' heights above the tag (slant ranges)."""
    n = len(ranges)
    dz2 = np.zeros(ranges.shape[1]) if dz is None else np.asarray(dz, dtype=float) ** 2
    cand = np.full((n, 2, 2), np.nan)
    resid = np.full((n, 2), np.nan)
    disc = np.full(n, np.nan)
    for idx, rows in group_by_mask(ranges):
        if len(idx) < MIN_RANGES:
            continue
        centre = anchors[idx[0]]
        S = anchors[idx] - centre
        if np.linalg.matrix_rank(S, tol=1e-9 * max(1.0, np.abs(S).max())) < 2:
            continue  # collinear anchors
        S_plus = np.linalg.pinv(S)  # (2, k)
        r = ranges[rows][:, idx]
        alpha = ((S ** 2).sum(axis=1) - (r ** 2 - dz2[idx])) / 2
        u = S_plus.sum(axis=1)  # S+ 1
        v = alpha @ S_plus.T  # (n, 2)
        a = u @ u
        b = 2 * (v @ u - 1)
        c = (v ** 2).sum(axis=1)
        D = b ** 2 - 4 * a * c
        disc[rows] = D
        sq = np.sqrt(np.maximum(D, 0.0))
        q = -(b + np.where(b >= 0, sq, -sq)) / 2
        with np.errstate(divide="ignore", invalid="ignore"):
            l1 = q / a
            l2 = np.where((q != 0) & (D > 0), c / q, l1)  # clamped D: the double root -b'/2a
        for k, l in enumerate((l1, l2)):
            p = v + l[:, None] * u
            cand[rows, k] = p + centre
            d = np.sqrt(((p[:, None, :] - S[None]) ** 2).sum(axis=2) + dz2[idx])
            resid[rows, k] = np.sqrt(((d - r) ** 2).mean(axis=1))
    return cand, resid, disc


def ds_covariance(anchors: np.ndarray, used: np.ndarray, p: np.ndarray, ranges: np.ndarray, sigma: float,
                  dz: np.ndarray | None = None) -> np.ndarray:
    """(n, 2, 2): the first-order covariance of Eq. 12's fixes ``p`` (n, 2) from the ranges ``used`` (n, m bool).
    In the frame of the first used anchor, Eq. 12 solves ``S p = alpha + l 1`` with ``l = |p|^2 / 2``;
    differentiating, ``(I - u p^T) dp = S+ d alpha`` with ``d alpha_i = -r_i dr_i``, so ``dp = J dr``,
    ``J = -(I - u p^T)^-1 S+ diag(r)`` and the covariance is ``sigma^2 J J^T``. It is not the least-squares
    ``(H^T H)^-1 sigma^2``: DS weights the squared-range equations alike, so its fix is no minimum-variance one
    (on the clean 4-corner sims that covariance left 4 % of calibrated ok fixes beyond 3 sigma); near the Red
    Sea zone ``I - u p^T`` is near singular and J large. NaN where fewer than 3 ranges, collinear or singular."""
    cov = np.full((len(p), 2, 2), np.nan)
    for idx, rows in group_by_mask(np.where(used, ranges, np.nan)):
        if len(idx) < MIN_RANGES:
            continue
        centre = anchors[idx[0]]
        S = anchors[idx] - centre
        if np.linalg.matrix_rank(S, tol=1e-9 * max(1.0, np.abs(S).max())) < 2:
            continue
        S_plus = np.linalg.pinv(S)  # (2, k)
        u = S_plus.sum(axis=1)  # S+ 1
        q = p[rows] - centre  # (n, 2)
        m = np.eye(2)[None] - u[None, :, None] * q[:, None, :]  # I - u p^T
        det = m[:, 0, 0] * m[:, 1, 1] - m[:, 0, 1] * m[:, 1, 0]
        adj = np.stack([np.stack([m[:, 1, 1], -m[:, 0, 1]], axis=1), np.stack([-m[:, 1, 0], m[:, 0, 0]], axis=1)],
                       axis=1)
        j = -(adj @ (S_plus[None] * ranges[rows][:, idx][:, None, :]))  # J det (n, 2, k): d alpha = -r dr, slant r
        good = np.abs(det) > 1e-12
        cov[rows[good]] = (j[good] @ np.swapaxes(j[good], 1, 2)) * (sigma / det[good])[:, None, None] ** 2
    return cov


class DS(ModelFreeEstimator):
    name = "ds"
    summary = "Direct (Bancroft-type) closed-form solution, both roots, chosen by residual then continuity"
    equations = "Eq. 12"
    slant_ranges = True

    @property
    def columns(self) -> list[str]:
        return robust_columns(super().columns, self.tuning)

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.last_fix: np.ndarray | None = None

    def solve(self, ranges: np.ndarray) -> dict[str, Any]:
        sigma = self.tuning.range_sigma_m
        out = self.blank(len(ranges))
        dz = slant_dz(self.anchor_dz)
        cand, resid, disc = ds_candidates(self.anchors, ranges, dz)
        solved = np.isfinite(resid).all(axis=1)
        pick = np.where(resid[:, 1] < resid[:, 0], 1, 0)
        ambiguous = solved & (np.abs(resid[:, 0] - resid[:, 1]) < sigma)
        chosen = cand[np.arange(len(ranges)), pick]
        last = self.last_fix
        for i in range(len(ranges)):  # continuity needs the previous choice: a short loop over the tag
            if not solved[i]:
                continue
            if ambiguous[i] and last is not None:
                near = np.argmin(((cand[i] - last) ** 2).sum(axis=1))
                chosen[i] = cand[i, near]
            last = chosen[i]
        valid = np.isfinite(ranges)
        w = np.ones(ranges.shape)
        clear = np.ones(len(ranges), dtype=bool)
        source = valid  # the ranges each fix is the root of
        weight = robust_weight_function(self.tuning)
        if weight is not None:
            chosen, w, clear, source = self._consensus(ranges, chosen, solved, dz, weight)
            last = chosen[np.flatnonzero(solved)[-1]] if solved.any() else last
        self.last_fix = None if last is None else np.array(last)
        out["x"], out["y"] = chosen[:, 0], chosen[:, 1]
        count_rejected(out, ranges, w)
        rows = np.flatnonzero(solved)
        if len(rows):
            # the response of the root to the ranges it is the root of: a leave-one-out subset's (_consensus) does
            # not move with the range it left out, whatever its weight; the whole epoch's root moves with all
            cov = ds_covariance(self.anchors, source[rows], chosen[rows], ranges[rows], sigma, dz)
            plain = ~np.isfinite(cov[:, 0, 0])  # no first-order form (collinear, singular): least squares'
            if plain.any():
                cov[plain] = fix_covariance(self.anchors, source[rows[plain]], chosen[rows[plain]], sigma, dz=dz)
            self.fill_sigmas(out, rows, cov)
            add_fault_term(out, self.anchors, ranges, chosen, w, 2, self.tuning, dz)
        separation = np.sqrt(((cand[:, 0] - cand[:, 1]) ** 2).sum(axis=1))
        red_sea = (disc < 0) | (separation < RED_SEA_SEPARATION_SIGMAS * sigma)
        status = out["status"]
        enough = valid.sum(axis=1) >= MIN_RANGES
        for i in np.flatnonzero(enough).tolist():
            status[i] = STATUS_SINGULAR if not solved[i] else STATUS_RED_SEA if red_sea[i] else STATUS_OK
        mark_suspect(status, ~(integrity(self.anchors, ranges, chosen, w, 2, self.tuning, dz=dz) & clear
                               & verified(self.anchors, ranges, chosen, w, 2, self.tuning, dz)))
        return out

    def _consensus(self, ranges: np.ndarray, chosen: np.ndarray, solved: np.ndarray, dz: np.ndarray | None,
                   weight) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Robust DS: where the chosen fix rejects a range or is implausible, the least-cost plausible root of
        the leave-one-out subsets (scored on all the epoch's ranges) if it costs less. Fixes, weights, "not
        ambiguous" per epoch (:func:`~uwbcli.algorithms.raim.ambiguous`) and the ranges each fix is the root of
        (n, m bool: the subset's where it was replaced)."""
        limits = self.tuning.integrity
        box = site_box(self.anchors, limits)
        valid = np.isfinite(ranges)
        w = weight(range_residuals(self.anchors, ranges, chosen, dz=dz))
        need = solved & (((w < REJECT_WEIGHT) & valid).any(axis=1) | ~plausible(chosen[:, 0], chosen[:, 1], box,
                                                                                limits))
        rows = np.flatnonzero(need & (valid.sum(axis=1) > MIN_RANGES))
        if len(rows) == 0:
            return chosen, w, np.ones(len(ranges), dtype=bool), valid
        sub, epoch, _ = leave_one_out(ranges, rows, MIN_RANGES)
        cand, _, _ = ds_candidates(self.anchors, sub, dz)
        cand = cand.reshape(-1, 2)  # both roots of every subset
        epoch = np.repeat(epoch, 2)
        full = ranges[epoch]
        cost_of = robust_cost_function(self.tuning)
        ok = np.isfinite(cand).all(axis=1) & plausible(cand[:, 0], cand[:, 1], box, limits)
        cost = np.where(ok, cost_of(range_residuals(self.anchors, full, np.nan_to_num(cand), dz=dz)), np.inf)
        own = np.where(plausible(chosen[rows, 0], chosen[rows, 1], box, limits),
                       cost_of(range_residuals(self.anchors, ranges[rows], chosen[rows], dz=dz)), np.inf)
        chosen = chosen.copy()
        i, k = _best_candidates(epoch, cost, rows, own)
        chosen[i] = cand[k]
        source = valid.copy()
        source[i] = np.isfinite(sub[k // 2])  # cand holds both roots of each subset
        w[i] = weight(range_residuals(self.anchors, ranges[i], cand[k], dz=dz))
        # a subset consistent on its own (it over-determines its fix by one) is a position the ranges support: its
        # least-squares fix from each root (a DS root is not one: with near-collinear anchors its residuals alone
        # can fail a subset that fits, and a mirror fix that dropped the range telling the two apart looked sure)
        subs = np.repeat(sub, 2, axis=0)
        tried = np.flatnonzero(ok)  # the roots that are positions at all (the others cannot fit)
        fix = np.zeros((len(cand), 2))
        fits = np.zeros(len(cand), dtype=bool)
        fix[tried], converged, solvable = gauss_newton(RangeModel(self.anchors, dz, False), subs[tried], cand[tried],
                                                       self.tuning.max_iterations, self.tuning.tolerance_m)
        fits[tried] = converged & solvable
        fits[fits] = integrity(self.anchors, subs[fits], fix[fits], np.ones(subs[fits].shape), 2, self.tuning, dz=dz)
        return (chosen, w, ~ambiguous(epoch, fix, np.where(fits, 0.0, np.inf), len(ranges), chosen, self.tuning),
                source)
