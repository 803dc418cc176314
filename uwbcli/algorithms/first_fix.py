"""The fix a Kalman filter starts (and restarts) from: one epoch's ILS (ILS-C for the bias filters), only if it
passes its integrity test (:mod:`uwbcli.algorithms.integrity`): a filter never starts on a bad fix.

Position covariance from ILS's (H^T H)^-1 sigma^2, velocity 0 +- ``velocity_sigma_mps``, biases from ILS-C (or
``bias_prior_m`` when given) +- ``bias_sigma_m``. With 3D anchors the bias is that of the slant ranges: their
median residual at the fix.
"""

from __future__ import annotations

import numpy as np

from uwbcli.algorithms.base import STATUS_OK, Tuning
from uwbcli.algorithms.epochs import Limits, plausible_state
from uwbcli.algorithms.geometry import MIN_RANGES
from uwbcli.algorithms.ils import ils_solve
from uwbcli.algorithms.integrity import consistent

POS = (0, 2)  # indices of x and y in the state


def first_fix(ranges: np.ndarray, anchors: np.ndarray, anchor_dz: np.ndarray, tuning: Tuning, n_bias: int,
              dim_x: int, limits: Limits) -> tuple[np.ndarray, np.ndarray] | None:
    """(x, P) of a filter started at this epoch's ranges (m,) (slant ranges; NaN = none), or None when ILS
    cannot solve, its fix fails the consistency test, or the state is not plausible (``limits``: the filter's)."""
    if np.count_nonzero(np.isfinite(ranges)) < MIN_RANGES:
        return None
    prior = tuning.bias_prior_m
    with_bias = n_bias > 0 and prior is None
    r = ranges[None, :] if prior is None or n_bias == 0 else ranges[None, :] - prior
    az2 = np.asarray(anchor_dz, dtype=float) ** 2
    three_d = bool(np.any(az2 > 0))
    if three_d:  # ILS models horizontal ranges: reduce the slant ones for the first fix
        from uwbcli.model import horizontal_ranges

        r = horizontal_ranges(r, anchor_dz, 0.0)
    sol, cov, status = ils_solve(anchors, r, tuning, with_bias)
    if status[0] != STATUS_OK or not fix_passes(r[0], sol[0], anchors, with_bias, tuning):
        return None
    x = np.zeros(dim_x)
    P = np.zeros((dim_x, dim_x))
    x[[0, 2]] = sol[0, :2]
    P[np.ix_(POS, POS)] = cov[0, :2, :2]
    P[1, 1] = P[3, 3] = tuning.velocity_sigma_mps ** 2
    if n_bias:
        if with_bias and three_d:  # the bias on the slant ranges: their median residual at the fix
            slant = np.sqrt((sol[0, 0] - anchors[:, 0]) ** 2 + (sol[0, 1] - anchors[:, 1]) ** 2 + az2)
            x[4:] = float(np.nanmedian(ranges - slant))
        else:
            x[4:] = sol[0, 2] if with_bias else prior
        P[4:, 4:] = np.eye(n_bias) * tuning.bias_sigma_m ** 2
    if not plausible_state(x, limits[4], limits[5], limits[6], limits[7], limits[8]):
        return None
    return x, P


def fix_passes(r: np.ndarray, sol: np.ndarray, anchors: np.ndarray, with_bias: bool, tuning: Tuning) -> bool:
    """The consistency part of a first fix's integrity test: its post-fit residuals against the test sigma
    (chi-square, :func:`~uwbcli.algorithms.integrity.consistent`); the plausibility part is
    :func:`~uwbcli.algorithms.epochs.plausible_state` on the state."""
    used = np.isfinite(r)
    rho = np.hypot(sol[0] - anchors[:, 0], sol[1] - anchors[:, 1])
    residual = np.where(used, r - rho - (sol[2] if with_bias else 0.0), 0.0)
    return bool(consistent(residual[None], used[None], 3 if with_bias else 2, tuning.range_sigma_m,
                           tuning.integrity)[0])
