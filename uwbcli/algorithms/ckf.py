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
from uwbcli.algorithms.cv_model import cv_predict_into
from uwbcli.algorithms.ekf import gate, keep_rows, keep_rows_columns, learn, tested
from uwbcli.algorithms.epochs import (
    EpochResult,
    Limits,
    Model,
    Rows,
    Scratch,
    make_scratch,
    track_epochs,
)
from uwbcli.algorithms.jit import njit, overload
from uwbcli.algorithms.linalg import chol_lower_into, dot_into, spd_solve_into, symmetrize_into
from uwbcli.algorithms.tracking import TrackingFilter

Measurement = Callable[[np.ndarray, np.ndarray], np.ndarray]  # (points (2n, dim_x), anchor idx) -> (2n, k)


def cubature_points(x: np.ndarray, P: np.ndarray, X: np.ndarray, L: np.ndarray) -> np.ndarray:
    """The 2n points X_i = x + chol(P) xi_i, xi = sqrt(n) [I, -I] (Eq. 28), as rows of X (2n, n) (L: an (n, n)
    scratch for the factor); returns X. numpy in Python, loops compiled."""
    n = len(x)
    chol_lower_into(P, L)
    d = L.T * math.sqrt(n)  # row i: the i-th column of the factor, times sqrt(n)
    np.add(x, d, X[:n])
    np.subtract(x, d, X[n:])
    return X


@overload(cubature_points)
def _cubature_points_loops(x, P, X, L):
    def loops(x, P, X, L):
        n = len(x)
        chol_lower_into(P, L)
        c = math.sqrt(n)
        for i in range(n):
            for j in range(n):
                d = L[j, i] * c
                X[i, j] = x[j] + d
                X[n + i, j] = x[j] - d
        return X
    return loops


@njit
def point_ranges(X: np.ndarray, ax: np.ndarray, ay: np.ndarray, az2: np.ndarray, bias_col: np.ndarray,
                 Z: np.ndarray) -> np.ndarray:
    """Z_i = h(X_i) (Eq. 2, 30, 31 with the bias) into Z (2n, m): the slant range of every point to every anchor
    (az2[i]: anchor i's squared height above the tag, 0 on a 2D site); returns Z."""
    for k in range(X.shape[0]):
        for i in range(len(ax)):
            dx = X[k, 0] - ax[i]
            dy = X[k, 2] - ay[i]
            Z[k, i] = math.sqrt(dx * dx + dy * dy + az2[i])
            if bias_col[i] >= 0:
                Z[k, i] += X[k, bias_col[i]]
    return Z


@njit
def cubature_moments(x: np.ndarray, X: np.ndarray, Z: np.ndarray, r2: float, s: Scratch) -> None:
    """z^ (s.h), P_zz with R (s.S) and P_xz^T (s.HP) of the points X (2n, n) and their predictions Z (2n, m)
    (Eq. 29)."""
    w = 1.0 / X.shape[0]
    np.multiply(Z.sum(axis=0), w, s.h)  # z^ = mean Z_i
    dZ = np.subtract(Z, s.h, s.dZ)
    dX = np.subtract(X, x, s.dX)
    Pzz = np.multiply(dot_into(dZ.T, dZ, s.S), w, s.S)  # P_zz = mean (Z_i - z^)(Z_i - z^)^T + R
    for i in range(Z.shape[1]):
        Pzz[i, i] += r2
    np.multiply(dot_into(dZ.T, dX, s.HP), w, s.HP)  # P_xz^T = mean (Z_i - z^)(X_i - x^-)^T


@njit
def cubature_update(x: np.ndarray, P: np.ndarray, X: np.ndarray, Z: np.ndarray, z: np.ndarray, r2: float,
                    gate2: float, stats: np.ndarray, chi2: np.ndarray, s: Scratch) -> EpochResult:
    """The measurement update with the ranges z (NaN: none) into s.x, s.P: (used, rejected, consistent); the
    gate and the consistency test as the EKF's (:func:`~uwbcli.algorithms.ekf.gate`), on P_zz."""
    cubature_moments(x, X, Z, r2, s)
    np.subtract(z, s.h, s.y)
    k, rejected = gate(z, s.y, s.S, gate2, stats, s.kept)
    if k == 0:
        s.x[:] = x
        s.P[:] = P
        return 0, rejected, 1
    k, rejected, ok = tested(s.y, s.S, k, rejected, stats, chi2, s)
    learn(s.y, s.S, s.kept[:k], stats)
    if k < len(z):  # the rows and columns of the ranges kept
        keep_rows(s.kept, k, s.y)
        keep_rows(s.kept, k, s.HP)
        keep_rows_columns(s.kept, k, s.S)
    y, Pzz, KT = s.y[:k], s.S[:k, :k], s.KT[:k]
    spd_solve_into(Pzz, s.HP[:k], s.C[:k, :k], KT)  # Eq. 29: K = P_xz P_zz^-1, K^T = P_zz^-1 P_xz^T
    K = KT.T
    np.add(x, dot_into(K, y, s.Ky), s.x)  # Eq. 30: x = x^- + K (z - z^)
    KPK = dot_into(dot_into(K, Pzz, s.KS[:, :k]), KT, s.A)
    symmetrize_into(np.subtract(P, KPK, s.A), s.P)  # Eq. 30: P = P^- - K P_zz K^T
    return k, rejected, ok


@njit
def ckf_epoch(x: np.ndarray, P: np.ndarray, dt: float, z: np.ndarray, model: Model, s: Scratch) -> EpochResult:
    """One epoch on the range model into s (x^-, P^-, x, P): (used, rejected, consistent). Eq. 27, then
    Eq. 28-30 (31). model: see :data:`~uwbcli.algorithms.epochs.Model`."""
    ax, ay, az2, bias_col, accel_psd, bias_walk, r2, gate2, stats, chi2 = model
    cv_predict_into(x, P, dt, accel_psd, bias_walk, s.x_prior, s.P_prior, s.A)
    X = cubature_points(s.x_prior, s.P_prior, s.X, s.L)
    Z = point_ranges(X, ax, ay, az2, bias_col, s.Z)
    return cubature_update(s.x_prior, s.P_prior, X, Z, z, r2, gate2, stats, chi2, s)


@njit
def ckf_track(t: np.ndarray, R: np.ndarray, k: int, skip: int, x: np.ndarray, P: np.ndarray, clock: np.ndarray,
              model: Model, limits: Limits, out: Rows, s: Scratch) -> int:
    """:func:`~uwbcli.algorithms.epochs.track_epochs` with :func:`ckf_epoch`, compiled (numba inlines both)."""
    return track_epochs(ckf_epoch, t, R, k, skip, x, P, clock, model, limits, out, s)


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
            self.limits = self.limits[:4] + (-inf, inf, -inf, inf, inf)

    def _points_and_predictions(self, x: np.ndarray, P: np.ndarray, z: np.ndarray
                                ) -> tuple[np.ndarray, np.ndarray]:
        """X and Z of a custom measurement function (Z: 0 where z has no range)."""
        n = len(x)
        X = cubature_points(x, P, np.empty((2 * n, n)), np.empty((n, n)))
        idx = np.flatnonzero(z == z)
        Z = np.zeros((len(X), len(z)))
        if len(idx) and self.measurement is not None:
            Z[:, idx] = self.measurement(X, idx)
        return X, Z

    def _epoch(self, x: np.ndarray, P: np.ndarray, dt: float, z: np.ndarray, model: Model, s: Scratch
               ) -> EpochResult:
        if self.measurement is None:
            return ckf_epoch(x, P, dt, z, model, s)
        cv_predict_into(x, P, dt, self._q, self._w, s.x_prior, s.P_prior, s.A)
        X, Z = self._points_and_predictions(s.x_prior, s.P_prior, z)
        return cubature_update(s.x_prior, s.P_prior, X, Z, z, self.r2, self._gate2, self._stats, self._chi2, s)

    def _epochs(self, t: np.ndarray, R: np.ndarray, k: int, skip: int, out: Rows) -> int:
        if self.measurement is not None:  # a Python h: the same loop in Python
            return super()._epochs(t, R, k, skip, out)
        return ckf_track(t, R, k, skip, self._x, self._P, self._clock, self._model, self.limits, out,
                         self._scratch)

    def _innovation(self, x: np.ndarray, P: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n, m = len(x), len(z)
        s = make_scratch(n, m)
        if self.measurement is None:
            X = cubature_points(x, P, s.X, s.L)
            Z = point_ranges(X, self._ax, self._ay, self._az2, self._bias_col, s.Z)
        else:
            X, Z = self._points_and_predictions(x, P, z)
        cubature_moments(x, X, Z, self.r2, s)
        y = z - s.h
        k, _ = gate(z, y, s.S, self._gate2, self._stats, s.kept)
        kept = s.kept[:k]
        return y[kept], s.S[np.ix_(kept, kept)]


class CKFC(CKF):
    name = "ckf-c"
    summary = "CKF with one channel common bias state"
    equations = "Eq. 31"
    bias_mode = "common"
