"""The constant-velocity model every filter predicts with (paper Eq. 18, 20, 23, 27).

State ``[x, vx, y, vy]`` then the bias states (none, one common bias, or one per anchor). Per axis, with the
real time step dt between epochs (logs have jitter and gaps):

    F = [[1, dt], [0, 1]]                          (Eq. 18; biases: identity, Eq. 23)
    Q = q [[dt^3/3, dt^2/2], [dt^2/2, dt]]         (white acceleration of PSD q = ``accel_psd``)
    Q_bb = bias_walk * dt                          (a random walk on each bias)

The time update (Eq. 20, 27) is ``x = F x``, ``P = F P F^T + Q``. The CKF's time update is the same: the
cubature rule integrates the linear model exactly.
"""

from __future__ import annotations

import numpy as np

from uwbcli.algorithms.jit import njit
from uwbcli.algorithms.linalg import dot


@njit
def cv_transition(dt: float, dim_x: int = 4) -> np.ndarray:
    """F(dt): constant velocity on x and y (Eq. 18), identity on the bias states (Eq. 23)."""
    F = np.eye(dim_x)
    F[0, 1] = dt
    F[2, 3] = dt
    return F


@njit
def cv_process_noise(dt: float, accel_psd: float, dim_x: int = 4, bias_walk: float = 0.0) -> np.ndarray:
    """Q(dt): white-acceleration discretisation per axis plus a random walk on each bias."""
    Q = np.zeros((dim_x, dim_x))
    for i in (0, 2):  # the x and y blocks
        Q[i, i] = accel_psd * dt ** 3 / 3.0
        Q[i, i + 1] = Q[i + 1, i] = accel_psd * dt ** 2 / 2.0
        Q[i + 1, i + 1] = accel_psd * dt
    for i in range(4, dim_x):
        Q[i, i] = bias_walk * dt
    return Q


@njit
def cv_predict(x: np.ndarray, P: np.ndarray, dt: float, accel_psd: float, bias_walk: float
               ) -> tuple[np.ndarray, np.ndarray]:
    """The time update (Eq. 20 / 27): the prior x^-, P^- from the posterior x, P over dt."""
    n = len(x)
    F = cv_transition(dt, n)
    Q = cv_process_noise(dt, accel_psd, n, bias_walk)
    x = dot(F, x)  # Eq. 20: x^- = F x
    P = dot(dot(F, P), F.T) + Q  # Eq. 20: P^- = F P F^T + Q
    return x, (P + P.T) / 2
