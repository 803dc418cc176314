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

from uwbcli.algorithms.jit import njit, overload
from uwbcli.algorithms.linalg import symmetrize_into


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


def transition_congruence_into(P: np.ndarray, dt: float, FPF: np.ndarray) -> np.ndarray:
    """FPF = F P F^T (Eq. 20) with F's two dt entries (Eq. 18) written out: rows x, y of P gain dt times rows vx,
    vy, then the same on the columns (the dense product's sums without the products by 0 and 1); returns
    FPF. numpy in Python, loops compiled (the same sums)."""
    FPF[:] = P
    FPF[0] += dt * P[1]
    FPF[2] += dt * P[3]
    FPF[:, 0] += FPF[:, 1] * dt
    FPF[:, 2] += FPF[:, 3] * dt
    return FPF


@overload(transition_congruence_into)
def _transition_congruence_loops(P, dt, FPF):
    def loops(P, dt, FPF):
        n = P.shape[0]
        FPF[:] = P
        for j in range(n):
            FPF[0, j] += dt * P[1, j]
            FPF[2, j] += dt * P[3, j]
        for i in range(n):
            FPF[i, 0] += FPF[i, 1] * dt
            FPF[i, 2] += FPF[i, 3] * dt
        return FPF
    return loops


@njit
def cv_predict_into(x: np.ndarray, P: np.ndarray, dt: float, accel_psd: float, bias_walk: float,
                    x_prior: np.ndarray, P_prior: np.ndarray, FPF: np.ndarray) -> None:
    """The time update (Eq. 20 / 27) into x_prior, P_prior (FPF: an (n, n) scratch), F's two dt entries (Eq. 18)
    written out: the same sums as the dense F x and F P F^T, without the products by 0 and 1."""
    n = len(x)
    x_prior[:] = x  # Eq. 20: x^- = F x: x and y gain dt times vx and vy
    x_prior[0] += dt * x[1]
    x_prior[2] += dt * x[3]
    transition_congruence_into(P, dt, FPF)  # Eq. 20: P^- = F P F^T + Q ...
    for i in (0, 2):  # ... + Q (cv_process_noise's entries)
        FPF[i, i] += accel_psd * dt ** 3 / 3.0
        FPF[i, i + 1] += accel_psd * dt ** 2 / 2.0
        FPF[i + 1, i] += accel_psd * dt ** 2 / 2.0
        FPF[i + 1, i + 1] += accel_psd * dt
    for i in range(4, n):
        FPF[i, i] += bias_walk * dt
    symmetrize_into(FPF, P_prior)


@njit
def cv_predict(x: np.ndarray, P: np.ndarray, dt: float, accel_psd: float, bias_walk: float
               ) -> tuple[np.ndarray, np.ndarray]:
    """The time update (Eq. 20 / 27): the prior x^-, P^- from the posterior x, P over dt, as new arrays."""
    x_prior, P_prior = np.empty(len(x)), np.empty(P.shape)
    cv_predict_into(x, P, dt, accel_psd, bias_walk, x_prior, P_prior, np.empty(P.shape))
    return x_prior, P_prior
