"""Robust estimation, one home: the losses, their constants, the MAD scale, the IRLS weights and the loop.

Used by the reference-point calibration's Huber fit (``uwbcli.calibrate.points``), selfcal's robust range rows
(``uwbcli.algorithms.selfcal``) and the robust model-free methods (ILS, ILS-C, DSRM via
:func:`uwbcli.algorithms.base.robust_weight_function`).

Weights of a standardised residual ``a = |e| / s`` at the loss's scale ``k`` (in the same units as ``a``):
Huber ``w = min(1, k / a)``, Cauchy ``w = 1 / (1 + (a / k)^2)``, linear ``w = 1``. IRLS: solve with weights,
recompute the weights at the solution, solve again, until the solution or the weights settle
(:func:`reweighting_loop`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Literal, TypeVar

if TYPE_CHECKING:
    import numpy as np

Loss = Literal["linear", "huber", "cauchy"]
LOSSES: tuple[Loss, ...] = ("linear", "huber", "cauchy")
ROBUST_LOSSES: tuple[Loss, ...] = ("huber", "cauchy")

MAD_TO_SIGMA = 1.4826  # 1 / Phi^-1(3/4): MAD -> sigma for Gaussian residuals
POINT_FIT_HUBER_K = 1.345  # `uwb calibrate --robust` at reference points: Huber's 95 % Gaussian efficiency
RANGE_HUBER_K = 1.5  # selfcal's range rows and the robust model-free methods: Huber corner, in range sigmas
RANGE_CAUCHY_K = 2.385  # the same for Cauchy: its scale, in range sigmas (95 % asymptotic Gaussian efficiency)
RANGE_LOSS_K: dict[Loss, float] = {"huber": RANGE_HUBER_K, "cauchy": RANGE_CAUCHY_K}
REJECT_WEIGHT = 0.5  # model-free methods: a range whose robust weight is below this counts as rejected

S = TypeVar("S")  # a solution
W = TypeVar("W")  # a weighting


def irls_weights(loss: Loss, a: np.ndarray, k: float) -> np.ndarray:
    """IRLS weights (``rho'``) of standardised residuals ``a`` (sign ignored) at scale ``k``; NaN gets 1 (Huber)."""
    import numpy as np

    a = np.abs(a)
    if loss == "huber":
        return np.fmin(k / np.maximum(a, 0.5 * k), 1.0)  # k / a exactly where a > k, else 1; NaN gives 1
    if loss == "cauchy":
        return 1.0 / (1.0 + (a / k) ** 2)
    return np.ones_like(a)


def robust_cost(loss: Loss, a: np.ndarray, k: float) -> np.ndarray:
    """The loss ``rho`` of standardised residuals ``a`` at scale ``k`` whose IRLS weights are
    :func:`irls_weights` (in units of k^2): Huber ``u^2/2`` (|u| <= 1) else ``|u| - 1/2``, Cauchy
    ``log(1 + u^2) / 2``, linear ``u^2 / 2`` with ``u = a / k``. NaN gives 0 (no range, no cost)."""
    import numpy as np

    u = np.nan_to_num(np.abs(a) / k, nan=0.0)
    if loss == "huber":
        return np.where(u <= 1.0, 0.5 * u * u, u - 0.5)
    if loss == "cauchy":
        return 0.5 * np.log1p(u * u)
    return 0.5 * u * u


def group_median(values: np.ndarray, group: np.ndarray, count: np.ndarray) -> np.ndarray:
    """Median of ``values`` within each group (``count`` samples each; a group with no sample gives NaN)."""
    import numpy as np

    order = np.lexsort((values, group))
    v = values[order]
    start = np.concatenate([[0], np.cumsum(count)[:-1]])
    lo = start + (count - 1) // 2
    hi = start + count // 2
    ok = count > 0
    out = np.full(len(count), np.nan)
    out[ok] = 0.5 * (v[lo[ok]] + v[hi[ok]])
    return out


def mad_sigma(values: np.ndarray, group: np.ndarray, count: np.ndarray) -> np.ndarray:
    """Per group, the normalised median absolute deviation ``MAD_TO_SIGMA * median(|v - median(v)|)``."""
    import numpy as np

    med = group_median(values, group, count)
    return MAD_TO_SIGMA * group_median(np.abs(values - med[group]), group, count)


def robust_scale(residuals: np.ndarray, group: np.ndarray, count: np.ndarray, n_groups: int) -> np.ndarray:
    """Per group, :func:`mad_sigma` of the residuals; where that is 0 (mostly identical residuals, e.g.
    mm-quantised ranges) their RMS instead."""
    import numpy as np

    scale = mad_sigma(residuals, group, count)
    sd = np.sqrt(np.bincount(group, residuals * residuals, n_groups) / np.maximum(count, 1))
    return np.where(scale > 0, scale, sd)


def reweighting_loop(solve: Callable[[W], S], weights_at: Callable[[S], W], weights: W, max_refits: int, *,
                     solution_settled: Callable[[S, S], bool] | None = None,
                     weights_settled: Callable[[W, W], bool] | None = None) -> tuple[S, W]:
    """Iteratively reweighted solving: ``solve(weights)``, then up to ``max_refits`` times new weights at the
    solution and a refit. Stops early when ``weights_settled(old, new)`` (tested before a refit: the refit is
    skipped) or ``solution_settled(old, new)`` (tested after one). Returns the last solution and the weights
    it was solved with."""
    solution = solve(weights)
    for _ in range(max_refits):
        new_weights = weights_at(solution)
        if weights_settled is not None and weights_settled(weights, new_weights):
            break
        weights = new_weights
        new = solve(weights)
        done = solution_settled is not None and solution_settled(solution, new)
        solution = new
        if done:
            break
    return solution, weights
