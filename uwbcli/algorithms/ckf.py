"""CKF, CKF-C: third-degree cubature Kalman filters on the constant-velocity model (paper Eq. 27-31;
Arasaratnam & Haykin 2009).

Cubature points ``xi_i = sqrt(n) [I, -I]_i``, weights 1/(2n). The time update (Eq. 27) moves the points
with the linear CV model, which the cubature rule integrates exactly: ``x = F x``, ``P = F P F^T + Q``
(:func:`~uwbcli.algorithms.cv_model.cv_predict`). The measurement update REDRAWS the points from the
predicted covariance, ``X_i = chol(P^-) xi_i + x^-`` (FilterPy's CubatureKalmanFilter reuses the propagated
points instead), then (Eq. 28-30, 31 with the common bias)

    Z_i = h(X_i),  z^ = mean Z_i,  P_zz = mean (Z_i - z^)(Z_i - z^)^T + R,  P_xz = mean (X_i - x^-)(Z_i - z^)^T
    K = P_xz P_zz^-1,  x = x^- + K (z - z^),  P = P^- - K P_zz K^T.

With gating, range i is rejected when ``(z_i - z^_i)^2 >= K^2 P_zz,ii``; the moments of the ranges kept are
the rows and columns of P_zz and P_xz that belong to them. One epoch on the range model is the kernel
:func:`ckf_epoch` (compiled with numba when installed). ``h`` is the range model (+ the common bias, Eq. 31)
unless a ``measurement(X, idx)`` function is given (tests use a linear one: the CKF must then equal a linear
Kalman filter); the same :func:`cubature_points` and :func:`cubature_update` run it.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from uwbcli.algorithms.base import Tuning
from uwbcli.algorithms.cv_model import cv_predict
from uwbcli.algorithms.ekf import consistent, gate, learn
from uwbcli.algorithms.epochs import EpochResult, Limits, Model, Rows, epoch_time, settle, wants_fix
from uwbcli.algorithms.jit import njit
from uwbcli.algorithms.linalg import chol_lower, dot, spd_solve
from uwbcli.algorithms.tracking import TrackingFilter

Measurement = Callable[[np.ndarray, np.ndarray], np.ndarray]  # (points (2n, dim_x), anchor idx) -> (2n, k)


@njit
def cubature_points(x: np.ndarray, P: np.ndarray) -> np.ndarray:
    """The 2n points X_i = x + chol(P) xi_i, xi = sqrt(n) [I, -I] (Eq. 28), as rows (2n, n)."""
    n = len(x)
    L = chol_lower(P) * math.sqrt(n)
    X = np.empty((2 * n, n))
    for i in range(n):
        X[i] = x + L[:, i]
        X[n + i] = x - L[:, i]
    return X


@njit
def point_ranges(X: np.ndarray, ax: np.ndarray, ay: np.ndarray, az2: np.ndarray, bias_col: np.ndarray
                 ) -> np.ndarray:
    """Z_i = h(X_i) (Eq. 2, 30, 31 with the bias): (2n, m), the slant range of every point to every anchor
    (az2[i]: anchor i's squared height above the tag, 0 on a 2D site)."""
    Z = np.empty((X.shape[0], len(ax)))
    for k in range(X.shape[0]):
        for i in range(len(ax)):
            dx = X[k, 0] - ax[i]
            dy = X[k, 2] - ay[i]
            Z[k, i] = math.sqrt(dx * dx + dy * dy + az2[i])
            if bias_col[i] >= 0:
                Z[k, i] += X[k, bias_col[i]]
    return Z


@njit
def cubature_moments(x: np.ndarray, X: np.ndarray, Z: np.ndarray, r2: float
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """z^, P_zz (with R) and P_xz of the points X (2n, n) and their predictions Z (2n, m) (Eq. 29)."""
    w = 1.0 / X.shape[0]
    z_hat = Z.sum(axis=0) * w  # z^ = mean Z_i
    dZ = Z - z_hat
    dX = X - x
    Pzz = dot(dZ.T, dZ) * w + r2 * np.eye(Z.shape[1])  # P_zz = mean (Z_i - z^)(Z_i - z^)^T + R
    Pxz = dot(dX.T, dZ) * w  # P_xz = mean (X_i - x^-)(Z_i - z^)^T
    return z_hat, Pzz, Pxz


@njit
def cubature_update(x: np.ndarray, P: np.ndarray, X: np.ndarray, Z: np.ndarray, z: np.ndarray, r2: float,
                    gate2: float, stats: np.ndarray, chi2: np.ndarray) -> tuple[np.ndarray, np.ndarray, int, int, int]:
    """The measurement update with the ranges z (NaN: none): (x, P, used, rejected, consistent); the gate
    and the consistency test as the EKF's (:func:`~uwbcli.algorithms.ekf.gate`), on P_zz."""
    z_hat, Pzz, Pxz = cubature_moments(x, X, Z, r2)
    y = z - z_hat
    kept, rejected = gate(z, y, Pzz, gate2, stats)
    if len(kept) == 0:
        return x, P, 0, rejected, 1
    ok = consistent(y, Pzz, kept, stats, chi2)
    learn(y, Pzz, kept, stats)
    if len(kept) < len(z):  # the rows and columns of the ranges kept
        y, Pzz, Pxz = y[kept], Pzz[kept][:, kept], Pxz[:, kept]
    K = spd_solve(Pzz, Pxz.T).T  # Eq. 29: K = P_xz P_zz^-1
    x = x + dot(K, y)  # Eq. 30: x = x^- + K (z - z^)
    P = P - dot(dot(K, Pzz), K.T)  # Eq. 30: P = P^- - K P_zz K^T
    return x, (P + P.T) / 2, len(kept), rejected, ok


@njit
def ckf_epoch(x: np.ndarray, P: np.ndarray, dt: float, z: np.ndarray, model: Model) -> EpochResult:
    """One epoch on the range model: (x^-, P^-, x, P, used, rejected, consistent). Eq. 27, then Eq. 28-30
    (31). model: see :data:`~uwbcli.algorithms.epochs.Model`."""
    ax, ay, az2, bias_col, accel_psd, bias_walk, r2, gate2, stats, chi2 = model
    x_prior, P_prior = cv_predict(x, P, dt, accel_psd, bias_walk)
    X = cubature_points(x_prior, P_prior)
    Z = point_ranges(X, ax, ay, az2, bias_col)
    x, P, used, rejected, ok = cubature_update(x_prior, P_prior, X, Z, z, r2, gate2, stats, chi2)
    return x_prior, P_prior, x, P, used, rejected, ok


@njit
def ckf_track(t: np.ndarray, R: np.ndarray, k: int, skip: int, x: np.ndarray, P: np.ndarray, clock: np.ndarray,
              model: Model, limits: Limits, out: Rows) -> int:
    """:func:`~uwbcli.algorithms.epochs.track_epochs` with :func:`ckf_epoch` (the same loop, compiled)."""
    while k < len(t):
        dt, now = epoch_time(t[k], clock, limits[3])
        if k != skip and wants_fix(R[k], now, clock, limits[0]):
            break
        settle(k, ckf_epoch(x, P, dt, R[k], model), dt, now, x, P, clock, limits, out)
        k += 1
    return k


class CKF(TrackingFilter):
    name = "ckf"
    summary = "Cubature Kalman filter (3rd degree), constant velocity, errors ignored"
    equations = "Eq. 27-30"

    def __init__(self, anchors: np.ndarray, tuning: Tuning | None = None, anchor_ids: list[str] | None = None,
                 measurement: Measurement | None = None, anchor_dz: np.ndarray | None = None) -> None:
        super().__init__(anchors, tuning, anchor_ids, anchor_dz)
        self.measurement: Measurement | None = measurement
        if measurement is not None:  # not the range model: the state is not a position on the site
            inf = math.inf
            self._limits = self._limits[:4] + (-inf, inf, -inf, inf, inf)

    def _points_and_predictions(self, x: np.ndarray, P: np.ndarray, z: np.ndarray
                                ) -> tuple[np.ndarray, np.ndarray]:
        """X and Z of a custom measurement function (Z: 0 where z has no range)."""
        X = cubature_points(x, P)
        idx = np.flatnonzero(z == z)
        Z = np.zeros((len(X), len(z)))
        if len(idx) and self.measurement is not None:
            Z[:, idx] = self.measurement(X, idx)
        return X, Z

    def _epoch(self, x: np.ndarray, P: np.ndarray, dt: float, z: np.ndarray, model: Model) -> EpochResult:
        if self.measurement is None:
            return ckf_epoch(x, P, dt, z, model)
        x_prior, P_prior = cv_predict(x, P, dt, self._q, self._w)
        X, Z = self._points_and_predictions(x_prior, P_prior, z)
        return (x_prior, P_prior) + cubature_update(x_prior, P_prior, X, Z, z, self.r2, self._gate2, self._stats,
                                                    self._chi2)

    def _epochs(self, t: np.ndarray, R: np.ndarray, k: int, skip: int, out: Rows) -> int:
        if self.measurement is not None:  # a Python h: the same loop in Python
            return super()._epochs(t, R, k, skip, out)
        return ckf_track(t, R, k, skip, self._x, self._P, self._clock, self._model, self._limits, out)

    def _innovation(self, x: np.ndarray, P: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self.measurement is None:
            X = cubature_points(x, P)
            Z = point_ranges(X, self._ax, self._ay, self._az2, self._bias_col)
        else:
            X, Z = self._points_and_predictions(x, P, z)
        z_hat, Pzz, _ = cubature_moments(x, X, Z, self.r2)
        y = z - z_hat
        kept, _ = gate(z, y, Pzz, self._gate2, self._stats)
        return y[kept], Pzz[np.ix_(kept, kept)]


class CKFC(CKF):
    name = "ckf-c"
    summary = "CKF with one channel common bias state"
    equations = "Eq. 31"
    bias_mode = "common"
