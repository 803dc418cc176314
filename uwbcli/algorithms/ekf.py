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

from uwbcli.algorithms.cv_model import cv_predict_into
from uwbcli.algorithms.epochs import (
    POSITION_DOF,
    EpochResult,
    Limits,
    Model,
    Rows,
    Scratch,
    make_scratch,
    outvoted,
    plausible_state,
    table_biases,
    track_epochs,
)
from uwbcli.algorithms.jit import njit, overload
from uwbcli.algorithms.linalg import dot_into, spd_solve_into, symmetrize_into
from uwbcli.algorithms.tracking import GATE_ALPHA, GATE_CLIP, MAD_TO_SIGMA, TrackingFilter


@njit
def range_jacobian(x: np.ndarray, ax: np.ndarray, ay: np.ndarray, az2: np.ndarray, bias_col: np.ndarray,
                   h: np.ndarray, H: np.ndarray) -> None:
    """h(x) (m,) and H = dh/dx (m, n) for every anchor, into h and H (Eq. 2, 19, 24, 26): the slant range
    sqrt((x - x_i)^2 + (y - y_i)^2 + dz_i^2) (dz_i = 0 on a 2D site: the horizontal range), + the bias;
    az2[i] = dz_i^2, bias_col[i]: the state column of anchor i's bias (-1: none)."""
    H[:] = 0.0
    for i in range(len(ax)):
        dx = x[0] - ax[i]
        dy = x[2] - ay[i]
        rho = max(math.sqrt(dx * dx + dy * dy + az2[i]), 1e-9)
        h[i] = rho
        H[i, 0] = dx / rho
        H[i, 2] = dy / rho
        if bias_col[i] >= 0:
            h[i] += x[bias_col[i]]
            H[i, bias_col[i]] = 1.0


@njit
def gate_variance(S_ii: float, mad: float) -> float:
    """The variance a range's innovation is tested against: the filter's S_ii, or the channel's robust
    innovation variance (MAD_TO_SIGMA x its mean absolute deviation, squared) when that is larger."""
    s = MAD_TO_SIGMA * mad
    return max(S_ii, s * s)


@njit
def gate(z: np.ndarray, y: np.ndarray, S: np.ndarray, gate2: float, stats: np.ndarray, kept: np.ndarray
         ) -> tuple[int, int]:
    """(k, rejected): kept[:k] are the indices of the ranges present (z not NaN) that pass the bias-aware
    robust gate, ``(y_i - c_i)^2 < K^2 max(S_ii, s_i^2)`` (c_i, s_i: channel i's running robust centre and
    scale of its innovations, ``stats``; gate2 = K^2, inf: no gating); rejected: how many present ones failed."""
    k = rejected = 0
    for i in range(len(z)):
        if z[i] == z[i]:
            e = y[i] - stats[0, i]
            if e * e >= gate2 * gate_variance(S[i, i], stats[1, i]):
                rejected += 1
            else:
                kept[k] = i
                k += 1
    return k, rejected


@njit
def consistent(y: np.ndarray, S: np.ndarray, k: int, stats: np.ndarray, chi2: np.ndarray, s: Scratch) -> int:
    """1 when the innovations of the k ranges kept (s.kept[:k]) pass the chi-square test (NIS):
    ``e^T S_r^-1 e <= chi2[k]``; else 0. On uncalibrated ranges e = y - c (the channels' robust centres), S_r = S
    with each diagonal raised to the channel's robust variance (:func:`gate_variance`): the bias filters' floor;
    for the filters that estimate no channel error (EKF, CKF, Eq. 18-21, 27-30: stats[4, i] >= 0) that variance is
    at most S_ii + f, f = test_sigma^2 - R: the model-free methods' 0.25 m floor in place of R. Their robust scale
    learns the faults it should find: NLOS ranges the gate kept enter it at up to GATE_CLIP sigmas, which on the
    paper's 3 anchors with 20 % NLOS grew it from 0.21-0.37 m (clean walk) to 0.5-0.76 m, so one range 2.3 m long
    passed (T 11.3, chi2[3] 16.3) and, their gain ~0.45 (P 0.09 m, R 0.1 m), dragged the state 1.1 m, whose next
    ranges passed about it: ok fixes 2-3.4 m off at sigma 0.6 m. A quiet channel keeps its tighter scale, and a
    clean raw walk's innovations pass the cap. On
    calibrated ranges (stats[2, i] = s_c^2 >= 0, the variance the table left) e = y and S_r = S + s_c^2 I, the
    model-free methods' sqrt(range_sigma^2 + s_c^2) (integrity.IntegrityLimits.test_sigma). e and S_r stay in
    s.e, s.Sr (:func:`exclude_one` reads them)."""
    kept, e, Sr = s.kept, s.e[:k], s.Sr[:k, :k]
    for a in range(k):
        i = kept[a]
        calibrated = stats[2, i] >= 0.0
        e[a, 0] = y[i] if calibrated else y[i] - stats[0, i]
        for b in range(k):
            Sr[a, b] = S[i, kept[b]]
        if calibrated:
            Sr[a, a] = S[i, i] + stats[2, i]
        elif stats[4, i] >= 0.0:  # errors ignored (Eq. 21, 30): the robust scale, at most the floor
            Sr[a, a] = min(gate_variance(S[i, i], stats[1, i]), S[i, i] + stats[4, i])
        else:
            Sr[a, a] = gate_variance(S[i, i], stats[1, i])
    T = 0.0
    w = spd_solve_into(Sr, e, s.C[:k, :k], s.w[:k])
    for a in range(k):
        T += e[a, 0] * w[a, 0]
    return 1 if T <= chi2[k] else 0


@njit
def exclude_one(k: int, s: Scratch) -> int:
    """Drop from s.kept[:k] the range whose innovation is largest in its own sigmas, e_a^2 / S_r,aa (of the last
    :func:`consistent`: s.e, s.Sr); returns k - 1 (s.kept stays increasing)."""
    worst, big = 0, -1.0
    for a in range(k):
        v = s.e[a, 0] * s.e[a, 0] / s.Sr[a, a]
        if v > big:
            worst, big = a, v
    for a in range(worst, k - 1):
        s.kept[a] = s.kept[a + 1]
    return k - 1


@njit
def tested(y: np.ndarray, S: np.ndarray, k: int, rejected: int, stats: np.ndarray, chi2: np.ndarray, s: Scratch
           ) -> tuple[int, int, int]:
    """(k, rejected, consistent): the consistency test of the k ranges the gate kept (:func:`consistent`) and, on
    calibrated ranges, fault detection and exclusion as the model-free methods' RAIM: an epoch that fails
    drops its range of the largest normalised innovation (:func:`exclude_one`, counted as rejected) and is tested
    again, once, and only while a spare range is left (more than POSITION_DOF kept)."""
    ok = consistent(y, S, k, stats, chi2, s)
    # stats[2, 0] stands for the whole epoch: the calibrated flag row is filled for every channel at once
    if not ok and stats[2, 0] >= 0.0 and k - 1 > POSITION_DOF:
        k = exclude_one(k, s)
        ok = consistent(y, S, k, stats, chi2, s)
        rejected += 1
    return k, rejected, ok


@njit
def smoothed_ok(check: np.ndarray, X: np.ndarray, var: np.ndarray, R: np.ndarray, ax: np.ndarray, ay: np.ndarray,
                az2: np.ndarray, bias_col: np.ndarray, r2: float, gate2: float, stats: np.ndarray, chi2: np.ndarray,
                limits: Limits, s: Scratch, ok: np.ndarray) -> None:
    """Each smoothed row i with ``check[i]`` re-tested as an update at it would be (smoother.smoothed_statuses):
    ok[i] when some ranges at X[i] (variances var[i]: x, y, then the bias states) pass the gate, the NIS test
    (:func:`tested`, the forward update's: on calibrated ranges with its one-range exclusion), outvote the ones
    rejected, the state is plausible and its bias states are ones the calibration table allows
    (epochs.table_biases, at their smoothed variances: a forward-ok row whose smoothed bias state took in a
    blocked anchor's excess is not ok). S = H P H^T + r2 I with P = diag(var[i]) on x and y only."""
    h, H, S, P = s.h, s.H, s.S, s.P
    m = len(ax)
    y = np.empty(m)
    for i in range(len(check)):
        if not check[i]:
            continue
        x = X[i]
        z = R[i]
        range_jacobian(x, ax, ay, az2, bias_col, h, H)
        for a in range(m):
            y[a] = z[a] - h[a]
            ha0 = H[a, 0] * var[i, 0]
            ha2 = H[a, 2] * var[i, 1]
            for b in range(m):
                S[a, b] = ha0 * H[b, 0] + ha2 * H[b, 2]
            S[a, a] += r2
        k, rejected = gate(z, y, S, gate2, stats, s.kept)
        passed = 0
        if k > 0:
            k, rejected, passed = tested(y, S, k, rejected, stats, chi2, s)
        for c in range(4, len(x)):  # only the bias diagonal: all that table_biases reads of P
            P[c, c] = var[i, c - 2]
        ok[i] = (passed == 1 and not outvoted(k, rejected)
                 and plausible_state(x, limits[4], limits[5], limits[6], limits[7], limits[8])
                 and table_biases(x, P, bias_col, stats, chi2))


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


def keep_rows(kept: np.ndarray, k: int, B: np.ndarray) -> None:
    """The rows (entries of a vector) of the k ranges kept, moved to the front of B in place (kept is
    increasing: a row is read before it is overwritten). numpy in Python, a loop compiled."""
    B[:k] = B[kept[:k]]


@overload(keep_rows)
def _keep_rows_loop(kept, k, B):
    def loop(kept, k, B):
        for a in range(k):
            B[a] = B[kept[a]]
    return loop


def keep_rows_columns(kept: np.ndarray, k: int, S: np.ndarray) -> None:
    """The rows and columns of the k ranges kept, moved to the top left of S in place."""
    S[:k, :k] = S[np.ix_(kept[:k], kept[:k])]


@overload(keep_rows_columns)
def _keep_rows_columns_loops(kept, k, S):
    def loops(kept, k, S):
        for a in range(k):
            i = kept[a]
            for b in range(k):
                S[a, b] = S[i, kept[b]]
    return loops


@njit
def ekf_innovation(x: np.ndarray, P: np.ndarray, z: np.ndarray, ax: np.ndarray, ay: np.ndarray, az2: np.ndarray,
                   bias_col: np.ndarray, r2: float, s: Scratch) -> None:
    """s.y, s.H, s.HP, s.S at the prior for every anchor: y = z - h(x^-), H P^-, S = H P^- H^T + R."""
    range_jacobian(x, ax, ay, az2, bias_col, s.h, s.H)  # Eq. 19 / 24: linearised at the prior
    np.subtract(z, s.h, s.y)
    dot_into(s.H, P, s.HP)
    dot_into(s.HP, s.H.T, s.S)
    for i in range(len(z)):
        s.S[i, i] += r2


@njit
def ekf_update(x: np.ndarray, P: np.ndarray, z: np.ndarray, model: Model, s: Scratch) -> EpochResult:
    """The measurement update with the ranges z (one per anchor, NaN: none) into s.x, s.P: (used, rejected,
    consistent)."""
    ax, ay, az2, bias_col, _, _, r2, gate2, stats, chi2 = model
    ekf_innovation(x, P, z, ax, ay, az2, bias_col, r2, s)
    k, rejected = gate(z, s.y, s.S, gate2, stats, s.kept)
    if k == 0:
        s.x[:] = x
        s.P[:] = P
        return 0, rejected, 1
    k, rejected, ok = tested(s.y, s.S, k, rejected, stats, chi2, s)
    learn(s.y, s.S, s.kept[:k], stats)
    if k < len(z):  # the rows of the ranges kept
        keep_rows(s.kept, k, s.y)
        keep_rows(s.kept, k, s.H)
        keep_rows(s.kept, k, s.HP)
        keep_rows_columns(s.kept, k, s.S)
    y, H, S, KT = s.y[:k], s.H[:k], s.S[:k, :k], s.KT[:k]
    spd_solve_into(S, s.HP[:k], s.C[:k, :k], KT)  # Eq. 21: K = P H^T S^-1, K^T = S^-1 H P (S, P symmetric)
    K = KT.T
    np.add(x, dot_into(K, y, s.Ky), s.x)  # Eq. 21: x = x^- + K (z - h(x^-))
    I_KH = np.subtract(s.I, dot_into(K, H, s.A), s.A)
    dot_into(dot_into(I_KH, P, s.B), I_KH.T, s.Pn)  # Eq. 21, Joseph form: (I - K H) P (I - K H)^T + K R K^T
    np.add(s.Pn, np.multiply(r2, dot_into(K, KT, s.B), s.B), s.Pn)
    symmetrize_into(s.Pn, s.P)
    return k, rejected, ok


@njit
def ekf_epoch(x: np.ndarray, P: np.ndarray, dt: float, z: np.ndarray, model: Model, s: Scratch) -> EpochResult:
    """One epoch into s (x^-, P^-, x, P): (used, rejected, consistent). Eq. 20 then Eq. 21 (EKF), Eq. 23 then
    25 (EKF-EC). model: see :data:`~uwbcli.algorithms.epochs.Model`."""
    cv_predict_into(x, P, dt, model[4], model[5], s.x_prior, s.P_prior, s.A)
    return ekf_update(s.x_prior, s.P_prior, z, model, s)


@njit
def ekf_track(t: np.ndarray, R: np.ndarray, k: int, skip: int, x: np.ndarray, P: np.ndarray, clock: np.ndarray,
              model: Model, limits: Limits, out: Rows, s: Scratch) -> int:
    """:func:`~uwbcli.algorithms.epochs.track_epochs` with :func:`ekf_epoch`, compiled (numba inlines both)."""
    return track_epochs(ekf_epoch, t, R, k, skip, x, P, clock, model, limits, out, s)


class EKF(TrackingFilter):
    name = "ekf"
    summary = "Extended Kalman filter, constant velocity, errors ignored"
    equations = "Eq. 18-21"

    def _epoch(self, x: np.ndarray, P: np.ndarray, dt: float, z: np.ndarray, model: Model, s: Scratch
               ) -> EpochResult:
        return ekf_epoch(x, P, dt, z, model, s)

    def _epochs(self, t: np.ndarray, R: np.ndarray, k: int, skip: int, out: Rows) -> int:
        return ekf_track(t, R, k, skip, self._x, self._P, self._clock, self._model, self.limits, out,
                         self._scratch)

    def _innovation(self, x: np.ndarray, P: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s = make_scratch(self.dim_x, len(z))
        ekf_innovation(x, P, z, self._ax, self._ay, self._az2, self._bias_col, self.r2, s)
        k, _ = gate(z, s.y, s.S, self._gate2, self._stats, s.kept)
        kept = s.kept[:k]
        return s.y[kept], s.S[np.ix_(kept, kept)]

    def jacobian(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """h(x) and H at the current state for anchors idx."""
        idx = np.asarray(idx, dtype=np.intp)
        h, H = np.empty(len(self._ax)), np.empty((len(self._ax), self.dim_x))
        range_jacobian(self._x, self._ax, self._ay, self._az2, self._bias_col, h, H)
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
