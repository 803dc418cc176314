"""ILS and ILS-C: iterative (Gauss-Newton) least squares on the ranges (paper Eq. 7-11).

ILS, Eq. 8-9: linearise ``r_i = |p - a_i|`` at the nominal point p*, solve ``H dp = r~ - r*`` by least
squares, move p* by dp, repeat until the step is below ``tolerance_m`` (at most ``max_iterations``).
ILS-C, Eq. 10-11: the same with the channel common bias B as a third unknown (a column of ones in H and
``r* = |p - a_i| + B``). Start: the DSRM closed-form fix (bias: the mean residual there).
Covariance: (H^T H)^-1 sigma^2 at the solution. Robust (``tuning.robust_loss``, beyond the paper): the start
is the robust DSRM fix and every Gauss-Newton iterate reweights the ranges (IRLS, Huber or Cauchy weights of
the residuals at scale k * sigma), up to 3 x ``max_iterations``; covariance (H^T W H)^-1 sigma^2; column
``rejected`` = ranges with weight < 0.5. A whole log is solved at once: every epoch iterates in
the same arrays (einsum normal equations), an epoch stops moving once it has converged.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from uwbcli.algorithms.base import (STATUS_NO_CONVERGENCE, STATUS_OK, STATUS_SINGULAR, STATUS_TOO_FEW, Tuning,
                                    robust_weight_function)
from uwbcli.algorithms.dsrm import count_rejected, dsrm_robust, range_residuals, robust_columns
from uwbcli.algorithms.geometry import (MIN_RANGES, ModelFreeEstimator, fix_covariance, invertible, jacobian,
                                        normal_matrix)

ROBUST_ITERATIONS_FACTOR = 3  # IRLS converges linearly: a robust ILS may take 3 x max_iterations


def gauss_newton(anchors: np.ndarray, ranges: np.ndarray, x0: np.ndarray, with_bias: bool,
                 max_iterations: int, tolerance: float, weight: Callable[[np.ndarray], np.ndarray] | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eq. 8-9 (Eq. 10-11 with bias) for every epoch from starts x0 (n, 2 or 3).

    ``weight``: robust IRLS weights of the range residuals (m), recomputed at every iterate (default: 1).

    Returns the solutions, a converged flag and a solvable flag (False: singular geometry); rows whose
    start is NaN are left NaN and unsolvable.
    """
    x = np.array(x0, dtype=float)
    valid = np.isfinite(ranges)
    r = np.where(valid, ranges, 0.0)
    active = np.isfinite(x).all(axis=1)
    solvable = active.copy()
    converged = np.zeros(len(x), dtype=bool)
    for _ in range(max_iterations):
        if not active.any():
            break
        rows = np.flatnonzero(active)
        rho, H = jacobian(anchors, x[rows, :2], with_bias)  # Eq. 8 (Eq. 10)
        predicted = rho + x[rows, 2:3] if with_bias else rho  # Eq. 9b (Eq. 11)
        w = valid[rows]
        if weight is not None:
            w = w * weight(r[rows] - predicted)
        A = normal_matrix(H, w)
        g = np.einsum("nmi,nm->ni", H, (r[rows] - predicted) * w)
        ok = invertible(A)
        solvable[rows[~ok]] = False
        active[rows[~ok]] = False
        rows, A, g = rows[ok], A[ok], g[ok]
        dx = np.linalg.solve(A, g[..., None])[..., 0]
        x[rows] += dx  # Eq. 9a
        done = np.sqrt((dx[:, :2] ** 2).sum(axis=1)) < tolerance
        converged[rows[done]] = True
        active[rows[done]] = False
    x[~solvable] = np.nan
    return x, converged, solvable


def ils_solve(anchors: np.ndarray, ranges: np.ndarray, tuning: Tuning, with_bias: bool
              ) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """ILS (or ILS-C) for every epoch: solutions (n, 2 or 3), covariances (n, k, k), statuses."""
    x, cov, status, _ = ils_robust(anchors, ranges, tuning, with_bias)
    return x, cov, status


def ils_robust(anchors: np.ndarray, ranges: np.ndarray, tuning: Tuning, with_bias: bool
               ) -> tuple[np.ndarray, np.ndarray, list[str], np.ndarray]:
    """:func:`ils_solve` plus the final robust weights (n, m) of ``tuning.robust_loss`` (all 1 without one):
    the start is then the robust DSRM fix, every Gauss-Newton iterate reweights (IRLS) and the covariance is
    (H^T W H)^-1 sigma^2."""
    sigma = tuning.range_sigma_m
    weight = robust_weight_function(tuning)
    start, _, _, _ = dsrm_robust(anchors, ranges, tuning)
    valid = np.isfinite(ranges)
    if with_bias:
        rho, _ = jacobian(anchors, np.nan_to_num(start), False)
        residual = np.where(valid, ranges - rho, np.nan)
        with np.errstate(invalid="ignore"):
            b0 = np.nanmean(np.where(valid.any(axis=1)[:, None], residual, 0.0), axis=1)
        start = np.column_stack([start, b0])
    iterations = tuning.max_iterations * (1 if weight is None else ROBUST_ITERATIONS_FACTOR)
    x, converged, solvable = gauss_newton(anchors, ranges, start, with_bias, iterations, tuning.tolerance_m, weight)
    w = np.ones(ranges.shape)
    if weight is not None:
        w = weight(range_residuals(anchors, ranges, x, x[:, 2] if with_bias else None))
    cov = np.full((len(x), x.shape[1], x.shape[1]), np.nan)
    if solvable.any():
        cov[solvable] = fix_covariance(anchors, valid[solvable] * w[solvable], x[solvable, :2], sigma, with_bias)
    enough = valid.sum(axis=1) >= MIN_RANGES
    status = [STATUS_TOO_FEW if not e else STATUS_SINGULAR if not s else STATUS_OK if c else STATUS_NO_CONVERGENCE
              for e, s, c in zip(enough.tolist(), solvable.tolist(), converged.tolist())]
    x[~enough] = np.nan
    return x, cov, status, w


class ILS(ModelFreeEstimator):
    name = "ils"
    summary = "Iterative least squares (Gauss-Newton) on the ranges, errors ignored"
    equations = "Eq. 7-9"
    with_bias = False

    @property
    def columns(self) -> list[str]:
        return robust_columns(super().columns, self.tuning)

    def solve(self, ranges: np.ndarray) -> dict[str, Any]:
        out = self.blank(len(ranges))
        x, cov, status, w = ils_robust(self.anchors, ranges, self.tuning, self.with_bias)
        out["x"], out["y"] = x[:, 0], x[:, 1]
        count_rejected(out, ranges, w)
        if self.with_bias:
            out["bias"] = x[:, 2]
        self.fill_sigmas(out, np.arange(len(ranges)), cov)
        out["status"] = status
        return out


class ILSC(ILS):
    name = "ils-c"
    summary = "ILS with the channel common bias as a third unknown, per epoch"
    equations = "Eq. 10-11"
    with_bias = True
    extra_columns = ["bias"]
