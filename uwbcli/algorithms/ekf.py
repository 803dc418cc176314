"""EKF, EKF-EC, EKF-C: extended Kalman filters on the constant-velocity model (paper Eq. 18-26).

Measurement (Eq. 19, 24, 26): ``r_i = |p - a_i| (+ b)``, linearised at the prior:
H row i = ``[(x - x_i)/r, 0, (y - y_i)/r, 0, h_i]`` with h = [] (EKF), 1 in the common bias column (EKF-C,
Eq. 26) or in channel i's own bias column (EKF-EC, Eq. 22-24). With the ranges present (and, with gating,
kept: ``nu_i^2 < K^2 S_ii``) the update is FilterPy's ``ExtendedKalmanFilter.update``:

    S = H P H^T + R,  K = P H^T S^-1,  x = x^- + K (z - h(x^-)),  P = (I - K H) P (I - K H)^T + K R K^T

(Eq. 21, 25; the Joseph form). One epoch (predict, then update) is the kernel :func:`ekf_epoch`, compiled
with numba when it is installed (:mod:`uwbcli.algorithms.jit`); the filter class around it is
:class:`~uwbcli.algorithms.tracking.TrackingFilter`.
"""

from __future__ import annotations

import math

import numpy as np

from uwbcli.algorithms.cv_model import cv_predict
from uwbcli.algorithms.jit import njit
from uwbcli.algorithms.linalg import dot, spd_solve
from uwbcli.algorithms.epochs import EpochResult, Limits, Model, Rows, epoch_time, settle, wants_fix
from uwbcli.algorithms.tracking import TrackingFilter


@njit
def range_jacobian(x: np.ndarray, ax: np.ndarray, ay: np.ndarray, bias_col: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """h(x) and H = dh/dx for every anchor (Eq. 19, 24, 26); bias_col[i]: the state column of anchor i's
    bias (-1: none)."""
    m, n = len(ax), len(x)
    h = np.empty(m)
    H = np.zeros((m, n))
    for i in range(m):
        dx = x[0] - ax[i]
        dy = x[2] - ay[i]
        rho = max(math.sqrt(dx * dx + dy * dy), 1e-9)
        h[i] = rho
        H[i, 0] = dx / rho
        H[i, 2] = dy / rho
        if bias_col[i] >= 0:
            h[i] += x[bias_col[i]]
            H[i, bias_col[i]] = 1.0
    return h, H


@njit
def gate(z: np.ndarray, y: np.ndarray, S: np.ndarray, gate2: float) -> tuple[np.ndarray, int]:
    """(kept, rejected): the indices of the ranges present (z not NaN) whose innovation passes the gate,
    ``y_i^2 < K^2 S_ii`` (gate2 = K^2; inf: no gating), and how many present ones failed it."""
    kept = np.empty(len(z), dtype=np.int64)
    k = rejected = 0
    for i in range(len(z)):
        if z[i] == z[i]:
            if y[i] * y[i] >= gate2 * S[i, i]:
                rejected += 1
            else:
                kept[k] = i
                k += 1
    return kept[:k], rejected


@njit
def ekf_innovation(x: np.ndarray, P: np.ndarray, z: np.ndarray, ax: np.ndarray, ay: np.ndarray,
                   bias_col: np.ndarray, r2: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(y, H, S) at the prior for every anchor: y = z - h(x^-), S = H P^- H^T + R."""
    h, H = range_jacobian(x, ax, ay, bias_col)  # Eq. 19 / 24: linearised at the prior
    y = z - h
    S = dot(dot(H, P), H.T) + r2 * np.eye(len(z))
    return y, H, S


@njit
def ekf_update(x: np.ndarray, P: np.ndarray, z: np.ndarray, ax: np.ndarray, ay: np.ndarray,
               bias_col: np.ndarray, r2: float, gate2: float) -> tuple[np.ndarray, np.ndarray, int, int]:
    """The measurement update with the ranges z (one per anchor, NaN: none): (x, P, used, rejected)."""
    y, H, S = ekf_innovation(x, P, z, ax, ay, bias_col, r2)
    kept, rejected = gate(z, y, S, gate2)
    if len(kept) == 0:
        return x, P, 0, rejected
    if len(kept) < len(z):  # the rows of the ranges kept
        H, y, S = H[kept], y[kept], S[kept][:, kept]
    K = spd_solve(S, dot(H, P)).T  # Eq. 21: K = P H^T S^-1  (S and P symmetric)
    x = x + dot(K, y)  # Eq. 21: x = x^- + K (z - h(x^-))
    I_KH = np.eye(len(x)) - dot(K, H)
    P = dot(dot(I_KH, P), I_KH.T) + r2 * dot(K, K.T)  # Eq. 21, Joseph form: (I - K H) P (I - K H)^T + K R K^T
    return x, (P + P.T) / 2, len(kept), rejected


@njit
def ekf_epoch(x: np.ndarray, P: np.ndarray, dt: float, z: np.ndarray, model: Model) -> EpochResult:
    """One epoch: (x^-, P^-, x, P, used, rejected). Eq. 20 then Eq. 21 (EKF), Eq. 23 then 25 (EKF-EC).
    model: (anchor x, anchor y, bias column per anchor, accel_psd, bias_walk, R = sigma^2, gate K^2)."""
    ax, ay, bias_col, accel_psd, bias_walk, r2, gate2 = model
    x_prior, P_prior = cv_predict(x, P, dt, accel_psd, bias_walk)
    x, P, used, rejected = ekf_update(x_prior, P_prior, z, ax, ay, bias_col, r2, gate2)
    return x_prior, P_prior, x, P, used, rejected


@njit
def ekf_track(t: np.ndarray, R: np.ndarray, k: int, skip: int, x: np.ndarray, P: np.ndarray, clock: np.ndarray,
              model: Model, limits: Limits, out: Rows) -> int:
    """:func:`~uwbcli.algorithms.epochs.track_epochs` with :func:`ekf_epoch` (the same loop, compiled)."""
    while k < len(t):
        dt, now = epoch_time(t[k], clock)
        if k != skip and wants_fix(R[k], now, clock, limits[0]):
            break
        settle(k, ekf_epoch(x, P, dt, R[k], model), dt, now, x, P, clock, limits, out)
        k += 1
    return k


class EKF(TrackingFilter):
    name = "ekf"
    summary = "Extended Kalman filter, constant velocity, errors ignored"
    equations = "Eq. 18-21"

    def _epoch(self, x: np.ndarray, P: np.ndarray, dt: float, z: np.ndarray, model: Model) -> EpochResult:
        return ekf_epoch(x, P, dt, z, model)

    def _epochs(self, t: np.ndarray, R: np.ndarray, k: int, skip: int, out: Rows) -> int:
        return ekf_track(t, R, k, skip, self._x, self._P, self._clock, self._model, self._limits, out)

    def _innovation(self, x: np.ndarray, P: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        y, _, S = ekf_innovation(x, P, z, self._ax, self._ay, self._bias_col, self.r2)
        kept, _ = gate(z, y, S, self._gate2)
        return y[kept], S[np.ix_(kept, kept)]

    def jacobian(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """h(x) and H at the current state for anchors idx."""
        idx = np.asarray(idx, dtype=np.intp)
        h, H = range_jacobian(self._x, self._ax, self._ay, self._bias_col)
        return h[idx], H[idx]


class EKFEC(EKF):
    name = "ekf-ec"
    summary = "EKF with one bias state per channel (tag-anchor pair)"
    equations = "Eq. 22-25"
    bias_mode = "each"


class EKFC(EKF):
    name = "ekf-c"
    summary = "EKF with one channel common bias state"
    equations = "Eq. 26"
    bias_mode = "common"
