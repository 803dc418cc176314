"""ILS and ILS-C: iterative (Gauss-Newton) least squares on the ranges (paper Eq. 7-11).

ILS, Eq. 8-9: linearise ``r_i = h_i(p)`` at the nominal point p*, solve ``H dp = r~ - r*`` by least squares,
move p* by dp, repeat until the step is below ``tolerance_m`` (at most ``max_iterations``).
ILS-C, Eq. 10-11: the same with the channel common bias B as a third unknown (a column of ones in H and
``r* = h_i(p) + B``). Start: the DSRM closed-form fix (bias: the mean residual there).

True 3D (Eq. 2): with anchors above or below the tag (``anchor_dz``), ``h_i(p) = sqrt(|p - a_i|^2 + dz_i^2)``
with the known tag height, x and y unknown, B on the slant range; the methods are given the calibrated slant
ranges (``slant_ranges = True``), so nothing is clipped. ``tuning.solve_z``: full 3D, the tag height is an
unknown too (state ``[x, y, q]``, q the tag's height above the nominal one; refused when the anchors are
coplanar or an epoch has too few ranges: those epochs are ``too_few_ranges``).

Robust (by default Huber, ``tuning.robust_loss``; beyond the paper): the start is the DSRM fix and every
Gauss-Newton iterate reweights the ranges (IRLS, weights of the residuals at scale c, see
:func:`~uwbcli.algorithms.base.robust_scale_m`), up to 3 x ``max_iterations``. IRLS can settle in a wrong
local minimum that down-weights the good ranges, so the **consensus restart**: on the epochs where a range was
rejected (weight < 0.5) or the fix failed its integrity test, the robust solve is restarted from the fix of
every leave-one-out subset, and the plausible solution with the least robust cost is kept. Covariance
(H^T W H)^-1 sigma^2; column ``rejected`` = ranges with weight < 0.5. ``robust_loss="none"``: the paper's
plain least squares. Integrity: every fix is tested (chi-square of the used ranges' residuals, site box, bias
bound); a failing fix gets status ``suspect``. A whole log is solved at once: every epoch iterates in the
same arrays (:func:`gauss_newton`: the epochs still moving, anchor-major, normal equations solved in closed
form), an epoch stops moving once it has converged; the restarts run only on the epochs that need them, all
their subsets in one batch.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from uwbcli.algorithms.base import (
    STATUS_NO_CONVERGENCE,
    STATUS_OK,
    STATUS_SINGULAR,
    STATUS_TOO_FEW,
    Tuning,
    mark_suspect,
    robust_cost_function,
    robust_weight_function,
)
from uwbcli.algorithms.dsrm import _best_candidates, count_rejected, dsrm_robust, robust_columns
from uwbcli.algorithms.gauss_newton import RangeModel, gauss_newton
from uwbcli.algorithms.geometry import (
    MIN_RANGES,
    ModelFreeEstimator,
    drop_rejected,
    fix_covariance,
    leave_one_out,
    slant_dz,
)
from uwbcli.algorithms.raim import add_fault_term, ambiguous, integrity, verified
from uwbcli.errors import UwbError

ROBUST_ITERATIONS_FACTOR = 3  # IRLS converges linearly: a robust ILS may take 3 x max_iterations
AMBIGUITY_COST = 1.0  # consensus: a candidate within this Cauchy cost of the chosen fix is as good a fit
MIN_Z_SPREAD_M = 0.3  # --solve-z: the anchors' heights must spread at least this much (m), else coplanar


def model_for(anchors: np.ndarray, anchor_dz: np.ndarray | None, with_bias: bool, solve_z: bool = False
              ) -> RangeModel:
    """The :class:`RangeModel` of a site: 2D, slant ranges with a known tag height, or full 3D
    (``solve_z``; :class:`UwbError` when the anchors' heights spread less than ``MIN_Z_SPREAD_M``)."""
    anchors = np.asarray(anchors, dtype=float)[:, :2]
    if solve_z:
        dz = np.zeros(len(anchors)) if anchor_dz is None else np.asarray(anchor_dz, dtype=float)
        spread = float(dz.max() - dz.min()) if len(dz) else 0.0
        if spread < MIN_Z_SPREAD_M:
            raise UwbError(f"--solve-z needs anchors at different heights: their z spread {spread:.2f} m "
                           f"(below {MIN_Z_SPREAD_M} m: coplanar anchors cannot tell the tag's height)")
        return RangeModel(np.column_stack([anchors, dz]), None, with_bias)
    return RangeModel(anchors, slant_dz(anchor_dz), with_bias)


def min_ranges(model: RangeModel) -> int:
    """The ranges a fix needs: 3 in 2D (and with a known tag height), unknowns + 1 in full 3D (4, 5 with the
    bias: an exactly determined 3D fix has two mirror solutions and no check)."""
    return MIN_RANGES if model.npos == 2 else model.unknowns + 1


def _starts(model: RangeModel, ranges: np.ndarray, tuning: Tuning) -> np.ndarray:
    """Gauss-Newton starts (n, unknowns): the plain DSRM fix (at the nominal tag height), the bias the mean
    residual there (the robust iterations and the consensus restarts deal with outliers)."""
    anchors_xy, dz = model.anchors[:, :2], model.dz
    if model.npos == 3:
        dz = model.anchors[:, 2]
    start, _, _, _, _ = dsrm_robust(anchors_xy, ranges, tuning.replace(robust_loss="none"), dz=dz)
    if model.npos == 3:
        start = np.column_stack([start, np.zeros(len(start))])
    if model.with_bias:
        residual = RangeModel(model.anchors, model.dz, False).residuals(ranges, np.nan_to_num(start))
        with np.errstate(invalid="ignore"):
            b0 = np.nanmean(np.where(np.isfinite(ranges).any(axis=1)[:, None], residual, 0.0), axis=1)
        start = np.column_stack([start, b0])
    return start


def ils_fixes(anchors: np.ndarray, ranges: np.ndarray, tuning: Tuning, with_bias: bool,
              anchor_dz: np.ndarray | None = None, model: RangeModel | None = None) -> np.ndarray:
    """:func:`ils_robust`'s solutions alone (NaN where too few ranges), without the covariances and statuses it
    works out after them (a start that needs only the fixes: selfcal's, the doctor's residuals)."""
    return ils_robust(anchors, ranges, tuning, with_bias, anchor_dz, model, fixes_only=True)[0]


def ils_robust(anchors: np.ndarray, ranges: np.ndarray, tuning: Tuning, with_bias: bool,
               anchor_dz: np.ndarray | None = None, model: RangeModel | None = None, fixes_only: bool = False
               ) -> tuple[np.ndarray, np.ndarray, list[str], np.ndarray]:
    """ILS (or ILS-C) for every epoch: solutions (n, 2 or 3), covariances (n, k, k), statuses (``suspect``
    where the fix failed its integrity test: a filter must not start on it; ``anchor_dz``: slant ranges) and the
    final robust weights (n, m) (all 1 without a robust loss; a filter's start reads them: first_fix). The
    start is the robust DSRM fix, every Gauss-Newton iterate reweights (IRLS), the epochs with a rejected range
    or a failed integrity test are restarted from their leave-one-out fixes, and the covariance is
    (H^T W H)^-1 sigma^2. ``fixes_only``: the same solutions, the covariances NaN and no statuses
    (:func:`ils_fixes`)."""
    if model is None:
        model = model_for(anchors, anchor_dz, with_bias)
    sigma = tuning.range_sigma_m
    weight = robust_weight_function(tuning)
    valid = np.isfinite(ranges)
    start = _starts(model, ranges, tuning)
    iterations = tuning.max_iterations * (1 if weight is None else ROBUST_ITERATIONS_FACTOR)
    x, converged, solvable = gauss_newton(model, ranges, start, iterations, tuning.tolerance_m, weight)
    own_res = None if weight is None else model.residuals(ranges, x)
    w = np.ones(ranges.shape) if own_res is None or weight is None else weight(own_res)
    enough = valid.sum(axis=1) >= min_ranges(model)
    box_anchors = model.anchors[:, :2]

    def passed(xs: np.ndarray, r: np.ndarray, ws: np.ndarray, res: np.ndarray | None = None) -> np.ndarray:
        return integrity(model.anchors, r, xs, ws, model.unknowns, tuning, model.bias(xs), model.dz, box_anchors,
                         res)

    clear = np.ones(len(x), dtype=bool)
    if weight is not None and own_res is not None:
        own_passed = passed(x, ranges, w, own_res)
        need = enough & (~(own_passed & converged) | ((w < 0.5) & valid).any(axis=1))
        rows = np.flatnonzero(need & (valid.sum(axis=1) > min_ranges(model)))
        if len(rows):
            x, w, converged, solvable, amb = _consensus(model, ranges, tuning, rows, x, w, converged, solvable,
                                                       iterations, weight, passed, own_passed, own_res)
            clear = ~amb
        kept, rows = drop_rejected(ranges, w, min_ranges(model))  # rejected ranges: out, and one plain refit
        if len(rows):
            rx, rconv, rsolv = gauss_newton(model, kept, x[rows], tuning.max_iterations, tuning.tolerance_m)
            good = rsolv & rconv
            x[rows[good]], converged[rows[good]] = rx[good], True
            w[rows[good]] = np.where(np.isfinite(kept[good]), 1.0, np.minimum(w[rows[good]], 0.0))
    cov = np.full((len(x), x.shape[1], x.shape[1]), np.nan)
    if fixes_only:
        x[~enough] = np.nan
        return x, cov, [], w
    if solvable.any():
        cov[solvable] = fix_covariance(model.anchors, valid[solvable] * w[solvable], x[solvable, :model.npos],
                                       sigma, model.with_bias, model.dz)
    status = [STATUS_TOO_FEW if not e else STATUS_SINGULAR if not s else STATUS_OK if c else STATUS_NO_CONVERGENCE
              for e, s, c in zip(enough.tolist(), solvable.tolist(), converged.tolist())]
    x[~enough] = np.nan
    mark_suspect(status, ~(passed(x, ranges, w) & clear & verified(model.anchors, ranges, x, w, model.unknowns,
                                                                   tuning, model.dz)))
    return x, cov, status, w


def _consensus(model: RangeModel, ranges: np.ndarray, tuning: Tuning, rows: np.ndarray, x: np.ndarray,
               w: np.ndarray, converged: np.ndarray, solvable: np.ndarray, iterations: int,
               weight: Callable[[np.ndarray], np.ndarray], passed: Callable[..., np.ndarray], own_passed: np.ndarray,
               own_res: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The consensus restart of epochs ``rows``: from each leave-one-out subset's plain fix, the robust solve
    on all the epoch's ranges; the candidate with the least robust cost among those that pass the integrity
    test replaces the epoch's fix if it costs less (``own_passed``, ``own_res``: the own fixes' integrity test
    and residuals; ``weight``: the IRLS weights). Also returns, per epoch, whether another passing candidate
    lies far from the final fix (:func:`~uwbcli.algorithms.raim.ambiguous`)."""
    sub, epoch, _ = leave_one_out(ranges, rows, min_ranges(model))
    plain = tuning.replace(robust_loss="none")
    start = _starts(model, sub, plain)
    sfix, _, _ = gauss_newton(model, sub, start, tuning.max_iterations, tuning.tolerance_m)  # the subset's fix
    full = ranges[epoch]
    found = np.isfinite(sfix).all(axis=1)
    start = np.where(found[:, None], sfix, x[epoch])
    # a subset that over-determines its fix and is consistent on its own is a position the ranges support
    tested = np.isfinite(sub).sum(axis=1) > model.unknowns
    sub_ok = found & tested & passed(np.nan_to_num(sfix), sub, np.ones(sub.shape))
    cx, cconv, csolv = gauss_newton(model, full, start, iterations, tuning.tolerance_m, weight)
    # the subsets' own fixes are candidates too (the robust pull of a huge outlier can drag a refined one off)
    cx = np.concatenate([cx, np.where(found[:, None], sfix, np.nan)])
    cconv = np.concatenate([cconv, found])
    csolv = np.concatenate([csolv, found])
    epoch2, full = np.concatenate([epoch, epoch]), np.concatenate([full, full])
    residual = model.residuals(full, cx)  # once: the weights, the test and the cost of the candidates
    cw = weight(residual)
    cost_of = robust_cost_function(tuning)
    good = csolv & passed(cx, full, cw, residual)
    cost = np.where(good, cost_of(residual), np.inf)
    final = np.full(len(x), np.inf)  # the epochs' costs: their own fixes' until a candidate replaces one
    final[rows] = cost_of(own_res[rows])
    own = np.where(solvable[rows] & own_passed[rows], final[rows], np.inf)
    x, w, converged, solvable = x.copy(), w.copy(), converged.copy(), solvable.copy()
    i, k = _best_candidates(epoch2, cost, rows, own)
    x[i], w[i], converged[i], solvable[i], final[i] = cx[k], cw[k], cconv[k], True, cost[k]
    # ... and so is a passing candidate nearly as cheap as the chosen fix (within AMBIGUITY_COST)
    close = np.where(cost <= final[epoch2] + AMBIGUITY_COST, cost, np.inf)
    amb = ambiguous(epoch, np.nan_to_num(sfix), np.where(sub_ok, 0.0, np.inf), len(x), x, tuning) | \
        ambiguous(epoch2, np.nan_to_num(cx), close, len(x), x, tuning)
    return x, w, converged, solvable, amb


class ILS(ModelFreeEstimator):
    name = "ils"
    summary = "Iterative least squares (Gauss-Newton) on the ranges, errors ignored"
    equations = "Eq. 7-9"
    with_bias = False
    slant_ranges = True

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.model: RangeModel | None = None

    @property
    def columns(self) -> list[str]:
        cols = robust_columns(super().columns, self.tuning)
        return ["z"] + cols if self.tuning.solve_z else cols

    def range_model(self) -> RangeModel:
        """The site's range model (built at the first solve: ``solve_z`` on coplanar anchors is an error)."""
        if self.model is None:
            self.model = model_for(self.anchors, self.anchor_dz, self.with_bias, self.tuning.solve_z)
        return self.model

    def solve(self, ranges: np.ndarray) -> dict[str, Any]:
        out = self.blank(len(ranges))
        model = self.range_model()
        x, cov, status, w = ils_robust(self.anchors, ranges, self.tuning, self.with_bias, model=model)
        out["x"], out["y"] = x[:, 0], x[:, 1]
        if model.npos == 3:
            out["z"] = x[:, 2] + self.tag_height
        count_rejected(out, ranges, w)
        if self.with_bias:
            out["bias"] = x[:, model.npos]
        self.fill_sigmas(out, np.arange(len(ranges)), cov)
        add_fault_term(out, model.anchors, ranges, x, w, model.unknowns, self.tuning, model.dz)
        out["status"] = status
        return out


class ILSC(ILS):
    name = "ils-c"
    summary = "ILS with the channel common bias as a third unknown, per epoch"
    equations = "Eq. 10-11"
    with_bias = True
    extra_columns = ["bias"]
