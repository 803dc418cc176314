"""The fix a Kalman filter starts (and restarts) from: one epoch's ILS (ILS-C for the bias filters), only if it
passed ILS's integrity test (status ``ok``, :mod:`uwbcli.algorithms.integrity`) and the state is plausible:
a filter never starts on a bad fix.

Position covariance from ILS's (H^T H)^-1 sigma^2, velocity 0 +- ``velocity_sigma_mps``, biases from ILS-C (or
``bias_prior_m`` when given) +- ``bias_sigma_m``; with 3D anchors on the slant ranges of Eq. 2. On calibrated
ranges (a table covering the tag: ``IntegrityLimits.calibrated_sigma_m`` set) a common bias state (ekf-c, ckf-c)
starts at 0, what Eq. 5 leaves, from plain ILS's fix (:func:`bias_prior`): ILS-C's common-bias unknown costs the
spare range an exclusion needs (5 anchors, one blocked: ILS-C's fix excluding it keeps one spare range, not the
two RAIM asks, so ekf-c and ckf-c never started, 600 of 600 epochs ``waiting_for_fix``, while ekf was ``ok`` 596;
now 596 ``ok``, worst 0.22 m). ekf-ec's per-channel states keep ILS-C's start: at 0 its calibrated sweep moved the
wrong way (an anchor misplaced by 0.58 m: ``ok`` 1250 -> 1787, 38 -> 42 % beyond 3 sigma; 5 anchors, 20 % NLOS:
0.9 -> 1.5 %), and where the zero start pays, a blocked anchor fails its bias-state test (epochs.table_biases).
On calibrated ranges ekf-ec's covariance is that fix's joint one, the bias states correlated with the position
(:func:`channel_start_covariance`).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from uwbcli.algorithms.base import STATUS_OK, Tuning
from uwbcli.algorithms.epochs import Limits, plausible_state
from uwbcli.algorithms.geometry import MIN_RANGES, jacobian
from uwbcli.algorithms.ils import ils_robust

POS = (0, 2)  # indices of x and y in the state
FIRST_BLOCK = 8  # first_fix_scan: the epochs of its first batched attempt; each further block twice as many ...
MAX_BLOCK = 128  # ... up to this many


class Starts(Protocol):
    """What :func:`first_fix_scan` reads of a filter (tracking.TrackingFilter): :func:`first_fix`'s arguments."""

    anchors: np.ndarray
    anchor_dz: np.ndarray
    tuning: Tuning
    n_bias: int
    dim_x: int
    limits: Limits


def first_fix(ranges: np.ndarray, anchors: np.ndarray, anchor_dz: np.ndarray, tuning: Tuning, n_bias: int,
              dim_x: int, limits: Limits) -> tuple[np.ndarray, np.ndarray] | None:
    """(x, P) of a filter started at this epoch's ranges (m,) (slant ranges; NaN = none), or None when ILS
    cannot solve, its fix fails the consistency test, or the state is not plausible (``limits``: the filter's)."""
    return _first_fixes(ranges[None, :], anchors, anchor_dz, tuning, n_bias, dim_x, limits)[1]


def first_fix_scan(R: np.ndarray, k: int, est: Starts) -> tuple[int, tuple[np.ndarray, np.ndarray] | None]:
    """The first epoch from ``k`` on of the ranges R (N, m) whose :func:`first_fix` for the filter ``est`` (its
    anchors, anchor_dz, tuning, n_bias, dim_x and limits) is not None, and that start: (epoch, (x, P)), or
    (N, None) when none has one (one :class:`StartScan`'s first answer)."""
    return StartScan(R, est).next_start(k)


class StartScan:
    """:func:`first_fix_scan` over one log's ranges R (N, m), asked again and again (a filter's restarts, the
    fixes it refused: tracking.TrackingFilter._track). The epochs are tried in blocks (``FIRST_BLOCK`` epochs,
    doubling up to ``MAX_BLOCK``), each block one batched ILS solve (a filter on an uncalibrated log may wait for
    tens of epochs, each attempt a whole robust ILS with its restarts), and the scan keeps the last block's
    epochs that gave a start: a refused fix's next try reads them instead of solving the rows again. A batch is
    the screen, not the start: the robust solve of a row in a batch can differ from its solve alone in the last
    bits (1e-15), so the epoch it finds is solved again alone and the start is that solve's, exactly
    :func:`first_fix`'s (if that solve, against all odds, has no start, the scan goes on after it)."""

    def __init__(self, R: np.ndarray, est: Starts) -> None:
        self._R = R
        self._args = (est.anchors, est.anchor_dz, est.tuning, est.n_bias, est.dim_x, est.limits)
        self._begin = self._end = 0  # the last screened block: epochs begin..end-1 ...
        self._found: list[int] = []  # ... and those of them that gave a start in the batch

    def next_start(self, k: int) -> tuple[int, tuple[np.ndarray, np.ndarray] | None]:
        """(epoch, start) of the first epoch from ``k`` on with a start, (N, None) when none has one."""
        R, block = self._R, FIRST_BLOCK
        while k < len(R):
            if not self._begin <= k < self._end:  # screen the next block
                self._found = [k + j for j in _first_fixes(R[k:k + block], *self._args, every=True)[0]]
                self._begin, self._end, block = k, k + block, min(2 * block, MAX_BLOCK)
            for j in (j for j in self._found if j >= k):
                start = first_fix(R[j], *self._args)
                if start is not None:
                    return j, start
            k = max(k, self._end)
        return len(R), None


def _first_fixes(ranges: np.ndarray, anchors: np.ndarray, anchor_dz: np.ndarray, tuning: Tuning, n_bias: int,
                 dim_x: int, limits: Limits, every: bool = False
                 ) -> tuple[list[int], tuple[np.ndarray, np.ndarray] | None]:
    """The rows of ``ranges`` (n, m) that give a start, the first one only unless ``every``, and the first's
    start (([], None) when none does)."""
    rows = np.flatnonzero(np.count_nonzero(np.isfinite(ranges), axis=1) >= MIN_RANGES)
    if len(rows) == 0:
        return [], None
    prior = bias_prior(tuning, n_bias)
    with_bias = n_bias > 0 and prior is None
    # on calibrated ranges, the sigma of each channel's error the table left (channel_start_covariance)
    table_left = tuning.integrity.calibrated_sigma_m
    r = ranges[rows] if prior is None or n_bias == 0 else ranges[rows] - prior
    sol, cov, status, w = ils_robust(anchors, r, tuning, with_bias, anchor_dz)  # slant ranges, Eq. 2
    found: list[int] = []
    first = None
    for i in range(len(rows)):
        if status[i] == STATUS_OK:  # else ILS's own integrity test failed (suspect), or it did not solve
            start = _start(sol[i], cov[i], tuning, n_bias, with_bias, dim_x, limits)
            if start is not None and with_bias and n_bias == len(anchors) and table_left is not None:
                weights = np.where(np.isfinite(r[i]), w[i], 0.0)  # ILS-C's final ones: its cov's W
                start[1][:] = channel_start_covariance(sol[i], cov[i], weights, anchors, anchor_dz,
                                                       tuning.range_sigma_m, table_left, tuning.velocity_sigma_mps)
            if start is not None:
                found.append(int(rows[i]))
                first = start if first is None else first
                if not every:
                    break
    return found, first


def channel_start_covariance(sol: np.ndarray, cov: np.ndarray, weights: np.ndarray, anchors: np.ndarray,
                             anchor_dz: np.ndarray, sigma_r: float, sigma_d: float, velocity_sigma: float
                             ) -> np.ndarray:
    """The covariance of a per-channel bias filter's start (EKF-EC, Eq. 22) from ILS-C's fix (x, y, c) on
    calibrated ranges with ILS-C's final robust ``weights`` (m,; 0: no range, or a rejected one): every bias
    state starts at the common c, and each channel's own bias is b_i = c + d_i, d_i ~ N(0, sigma_d^2) what the
    table left (``IntegrityLimits.calibrated_sigma_m``: channel_sigma.channel_sigmas' bias sigma). ILS-C's fix
    is the weighted least-squares L (z - rho), L = (H^T W H)^-1 H^T W over the unknowns x, y, c (Eq. 10; its
    IRLS weights held at the fix), so its error is L (n + d) and the state's error e = (e_p, 1 e_c - d):

        P = [[C_pp, C_pc 1^T], [1 C_cp, C_cc 1 1^T]] + sigma_d^2 M_d M_d^T,  M_d = [L_p; 1 L_c - I]

    (C = sigma_r^2 (H^T W H)^-1, ILS-C's noise covariance; a down-weighted range moves the fix by its weight,
    a rejected one not at all: with the plain (H^T H)^-1 H^T beside it, L H was not I).
    tests/algorithms/test_channel_start.py checks P against an independent solve, symmetric positive definite.
    The start before (_start: each bias state 0.5 m about c, independent of the position) let the bias states,
    free of the fix, keep its position error: calibrated
    sweep (3 seeds), 4 corners with an anchor misplaced 42 -> 30 % of ok fixes beyond 3 sigma, 5 anchors with 20 %
    NLOS 1537 -> 1625 ok; LIAS dynamic calibrated ekf-ec RMSE 0.071 -> 0.062 m (fast), 0.081 -> 0.066 m (mid).
    Not on raw ranges: there sigma_d is the spread of uncalibrated channels, scale-factor errors with it (LIAS:
    dSF up to 0.067, 0.3-0.6 m over the walk) that the bias states must follow, and the stiffer start cost LIAS
    raw ekf-ec 0.081 -> 0.087 m (fast; 0.13 m spread, Table 1's) though it took 4 corners, 30 % dropouts, 20 %
    NLOS (seed 1) from 4.1 to 0 % beyond 3 sigma."""
    m, n = len(anchors), 4 + len(anchors)
    _, H = jacobian(anchors, sol[None, :2], True, anchor_dz)  # (1, m, 3): [u_x, u_y, 1] per anchor (Eq. 10)
    used = np.flatnonzero(weights > 0)
    L = cov @ (H[0, used] * weights[used, None]).T / sigma_r ** 2  # (3, k): (H^T W H)^-1 H^T W
    bias = np.arange(4, n)
    E = np.zeros((n, 3))  # the state's error per unit error of the fix's (x, y, c)
    E[POS, [0, 1]] = 1.0
    E[bias, 2] = 1.0
    Md = np.zeros((n, m))
    Md[np.ix_(np.array(POS), used)] = L[:2]
    Md[np.ix_(bias, used)] = L[2]
    Md[bias, bias - 4] -= 1.0
    P = E @ cov @ E.T + sigma_d ** 2 * Md @ Md.T
    P[1, 1] = P[3, 3] = velocity_sigma ** 2  # velocity: 0 +- velocity_sigma_mps, as every start
    return P


def bias_prior(tuning: Tuning, n_bias: int) -> float | None:
    """The bias states' start (m), or None for ILS-C's estimate at the first fix: ``bias_prior_m`` when given,
    else for one common bias state (``n_bias`` 1) 0 on calibrated ranges (the table took the biases out: Eq. 5;
    module text), else None; None without bias states."""
    if n_bias == 0:
        return None
    if tuning.bias_prior_m is not None:
        return float(tuning.bias_prior_m)
    return 0.0 if n_bias == 1 and tuning.integrity.calibrated_sigma_m is not None else None


def _start(sol: np.ndarray, cov: np.ndarray, tuning: Tuning, n_bias: int, with_bias: bool, dim_x: int,
           limits: Limits) -> tuple[np.ndarray, np.ndarray] | None:
    """The filter state (x, P) of one ILS fix ``sol`` with covariance ``cov``, or None if not plausible."""
    prior = bias_prior(tuning, n_bias)
    x = np.zeros(dim_x)
    P = np.zeros((dim_x, dim_x))
    x[[0, 2]] = sol[:2]
    P[np.ix_(POS, POS)] = cov[:2, :2]
    P[1, 1] = P[3, 3] = tuning.velocity_sigma_mps ** 2
    if n_bias:
        x[4:] = sol[2] if with_bias else prior
        P[4:, 4:] = np.eye(n_bias) * tuning.bias_sigma_m ** 2
    if not plausible_state(x, limits[4], limits[5], limits[6], limits[7], limits[8]):
        return None
    return x, P

