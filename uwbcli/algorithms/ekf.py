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
from uwbcli.algorithms.epochs import EpochResult, Limits, Model, Rows, epoch_time, settle, wants_fix
from uwbcli.algorithms.jit import njit
from uwbcli.algorithms.linalg import dot, spd_solve
from uwbcli.algorithms.tracking import GATE_ALPHA, GATE_CLIP, MAD_TO_SIGMA, TrackingFilter


@njit
def range_jacobian(x: np.ndarray, ax: np.ndarray, ay: np.ndarray, az2: np.ndarray, bias_col: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """h(x) and H = dh/dx for every anchor (Eq. 2, 19, 24, 26): the slant range
    sqrt((x - x_i)^2 + (y - y_i)^2 + dz_i^2) (dz_i = 0 on a 2D site: the horizontal range), + the bias;
    az2[i] = dz_i^2, bias_col[i]: the state column of anchor i's bias (-1: none)."""
    m, n = len(ax), len(x)
    h = np.empty(m)
    H = np.zeros((m, n))
    for i in range(m):
        dx = x[0] - ax[i]
        dy = x[2] - ay[i]
        rho = max(math.sqrt(dx * dx + dy * dy + az2[i]), 1e-9)
        h[i] = rho
        H[i, 0] = dx / rho
        H[i, 2] = dy / rho
        if bias_col[i] >= 0:
            h[i] += x[bias_col[i]]
            H[i, bias_col[i]] = 1.0
    return h, H


@njit
def gate_variance(S_ii: float, mad: float) -> float:
    """The variance a range's innovation is tested against: the filter's S_ii, or the channel's robust
    innovation variance (MAD_TO_SIGMA x its mean absolute deviation, squared) when that is larger."""
    s = MAD_TO_SIGMA * mad
    return max(S_ii, s * s)


@njit
def gate(z: np.ndarray, y: np.ndarray, S: np.ndarray, gate2: float, stats: np.ndarray) -> tuple[np.ndarray, int]:
    """(kept, rejected): the indices of the ranges present (z not NaN) that pass the bias-aware robust gate,
    ``(y_i - c_i)^2 < K^2 max(S_ii, s_i^2)`` (c_i, s_i: channel i's running robust centre and scale of its
    innovations, ``stats``; gate2 = K^2, inf: no gating), and how many present ones failed it."""
    kept = np.empty(len(z), dtype=np.int64)
    k = rejected = 0
    for i in range(len(z)):
        if z[i] == z[i]:
            e = y[i] - stats[0, i]
            if e * e >= gate2 * gate_variance(S[i, i], stats[1, i]):
                rejected += 1
            else:
                kept[k] = i
                k += 1
    return kept[:k], rejected


@njit
def consistent(y: np.ndarray, S: np.ndarray, kept: np.ndarray, stats: np.ndarray, chi2: np.ndarray) -> int:
    """1 when the innovations of the ranges kept pass the chi-square test (NIS): ``e^T S_r^-1 e <= chi2[k]``,
    e = y - c (the channels' robust centres), S_r = S with each diagonal raised to the channel's robust
    variance (:func:`gate_variance`), k = ranges kept; else 0."""
    k = len(kept)
    e = np.empty((k, 1))
    Sr = np.empty((k, k))
    for a in range(k):
        i = kept[a]
        e[a, 0] = y[i] - stats[0, i]
        for b in range(k):
            Sr[a, b] = S[i, kept[b]]
        Sr[a, a] = gate_variance(S[i, i], stats[1, i])
    T = 0.0
    w = spd_solve(Sr, e)
    for a in range(k):
        T += e[a, 0] * w[a, 0]
    return 1 if T <= chi2[k] else 0


@njit
def learn(y: np.ndarray, S: np.ndarray, kept: np.ndarray, stats: np.ndarray) -> None:
    """The gate's running statistics from the ranges kept (in place): per channel, centre and mean absolute
    deviation of the innovations, exponentially weighted (GATE_ALPHA), each innovation clipped to
    GATE_CLIP sigmas first (Huber): a lone range, even one that passed, moves them little."""
    for a in range(len(kept)):
        i = kept[a]
        sigma = math.sqrt(gate_variance(S[i, i], stats[1, i]))
        e = y[i] - stats[0, i]
        c = GATE_CLIP * sigma
        e = min(max(e, -c), c)
        stats[0, i] += GATE_ALPHA * e
        stats[1, i] += GATE_ALPHA * (abs(e) - stats[1, i])


@njit
def ekf_innovation(x: np.ndarray, P: np.ndarray, z: np.ndarray, ax: np.ndarray, ay: np.ndarray, az2: np.ndarray,
                   bias_col: np.ndarray, r2: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(y, H, S) at the prior for every anchor: y = z - h(x^-), S = H P^- H^T + R."""
    h, H = range_jacobian(x, ax, ay, az2, bias_col)  # Eq. 19 / 24: linearised at the prior
    y = z - h
    S = dot(dot(H, P), H.T) + r2 * np.eye(len(z))
    return y, H, S


@njit
def ekf_update(x: np.ndarray, P: np.ndarray, z: np.ndarray, model: Model
               ) -> tuple[np.ndarray, np.ndarray, int, int, int]:
    """The measurement update with the ranges z (one per anchor, NaN: none): (x, P, used, rejected,
    consistent)."""
    ax, ay, az2, bias_col, _, _, r2, gate2, stats, chi2 = model
    y, H, S = ekf_innovation(x, P, z, ax, ay, az2, bias_col, r2)
    kept, rejected = gate(z, y, S, gate2, stats)
    if len(kept) == 0:
        return x, P, 0, rejected, 1
    ok = consistent(y, S, kept, stats, chi2)
    learn(y, S, kept, stats)
    if len(kept) < len(z):  # the rows of the ranges kept
        H, y, S = H[kept], y[kept], S[kept][:, kept]
    K = spd_solve(S, dot(H, P)).T  # Eq. 21: K = P H^T S^-1  (S and P symmetric)
    x = x + dot(K, y)  # Eq. 21: x = x^- + K (z - h(x^-))
    I_KH = np.eye(len(x)) - dot(K, H)
    P = dot(dot(I_KH, P), I_KH.T) + r2 * dot(K, K.T)  # Eq. 21, Joseph form: (I - K H) P (I - K H)^T + K R K^T
    return x, (P + P.T) / 2, len(kept), rejected, ok


@njit
def ekf_epoch(x: np.ndarray, P: np.ndarray, dt: float, z: np.ndarray, model: Model) -> EpochResult:
    """One epoch: (x^-, P^-, x, P, used, rejected, consistent). Eq. 20 then Eq. 21 (EKF), Eq. 23 then 25
    (EKF-EC). model: see :data:`~uwbcli.algorithms.epochs.Model`."""
    accel_psd, bias_walk = model[4], model[5]
    x_prior, P_prior = cv_predict(x, P, dt, accel_psd, bias_walk)
    x, P, used, rejected, ok = ekf_update(x_prior, P_prior, z, model)
    return x_prior, P_prior, x, P, used, rejected, ok


@njit
def ekf_track(t: np.ndarray, R: np.ndarray, k: int, skip: int, x: np.ndarray, P: np.ndarray, clock: np.ndarray,
              model: Model, limits: Limits, out: Rows) -> int:
    """:func:`~uwbcli.algorithms.epochs.track_epochs` with :func:`ekf_epoch` (the same loop, compiled)."""
    while k < len(t):
        dt, now = epoch_time(t[k], clock, limits[3])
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
        y, _, S = ekf_innovation(x, P, z, self._ax, self._ay, self._az2, self._bias_col, self.r2)
        kept, _ = gate(z, y, S, self._gate2, self._stats)
        return y[kept], S[np.ix_(kept, kept)]

    def jacobian(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """h(x) and H at the current state for anchors idx."""
        idx = np.asarray(idx, dtype=np.intp)
        h, H = range_jacobian(self._x, self._ax, self._ay, self._az2, self._bias_col)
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
