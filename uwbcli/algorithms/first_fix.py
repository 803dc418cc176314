"""The fix a Kalman filter starts (and restarts) from: one epoch's ILS (ILS-C for the bias filters), only if it
passed ILS's integrity test (status ``ok``, :mod:`uwbcli.algorithms.integrity`) and the state is plausible:
a filter never starts on a bad fix.

Position covariance from ILS's (H^T H)^-1 sigma^2, velocity 0 +- ``velocity_sigma_mps``, biases from ILS-C (or
``bias_prior_m`` when given) +- ``bias_sigma_m``; with 3D anchors on the slant ranges of Eq. 2.
"""

from __future__ import annotations

import numpy as np

from uwbcli.algorithms.base import STATUS_OK, Tuning
from uwbcli.algorithms.epochs import Limits, plausible_state
from uwbcli.algorithms.geometry import MIN_RANGES
from uwbcli.algorithms.ils import ils_solve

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
    sol, cov, status = ils_solve(anchors, r, tuning, with_bias, anchor_dz)  # slant ranges, Eq. 2
    if status[0] != STATUS_OK:  # ILS's own integrity test failed (suspect), or it did not solve
        return None
    x = np.zeros(dim_x)
    P = np.zeros((dim_x, dim_x))
    x[[0, 2]] = sol[0, :2]
    P[np.ix_(POS, POS)] = cov[0, :2, :2]
    P[1, 1] = P[3, 3] = tuning.velocity_sigma_mps ** 2
    if n_bias:
        x[4:] = sol[0, 2] if with_bias else prior
        P[4:, 4:] = np.eye(n_bias) * tuning.bias_sigma_m ** 2
    if not plausible_state(x, limits[4], limits[5], limits[6], limits[7], limits[8]):
        return None
    return x, P

