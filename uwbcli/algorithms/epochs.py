"""One epoch of a tracking filter after its first fix: the clock, the restart and gating state machine
(:mod:`uwbcli.algorithms.tracking` describes it), and the loop over a log's epochs.

``track_epochs(epoch, ...)`` runs epochs through a filter's ``epoch(x, P, dt, z, model, s)`` (predict +
update, ekf.py / ckf.py, into the filter's :class:`Scratch` ``s``) until one wants a fresh fix (the first fix
and the restarts are ILS, in Python: ``TrackingFilter._track``). It is a kernel: ekf.py and ckf.py compile it
with their epoch as ``ekf_track`` and ``ckf_track`` (``track_epochs(ekf_epoch, ...)``: numba inlines it there
with its epoch kernel, a constant, so those kernels take no function argument and are cached and exported ahead
of time as before); a Python ``epoch`` (a CKF's custom measurement) runs it as plain Python
(:func:`uwbcli.algorithms.jit.plain`).
"""

from __future__ import annotations

from collections import namedtuple
from collections.abc import Callable

import numpy as np

from uwbcli.algorithms.base import STATUS_OK, STATUS_PREDICTED, STATUS_WAITING
from uwbcli.algorithms.integrity import STATUS_SUSPECT  # a fix that failed its integrity test
from uwbcli.algorithms.jit import njit

POSITION_DOF = 2  # unknowns of a position: after the gate excluded ranges, the kept ones' redundancy beyond
# these must outnumber the excluded ones for the exclusion to be vouched for (settle)
STATUS_GATED = "gated"  # every range of the epoch was rejected by the innovation gate: predicted only
STATUS_REINIT = "reinitialised"  # restarted from a fresh fix (a gap, a time jump, a diverged or implausible state)
EpochResult = tuple[int, int, int]  # used, rejected, consistent (1: the ranges used pass the chi-square test on
# their innovations, or none was used); x^-, P^-, x, P are in the Scratch
# What the epoch kernels take: anchor x, anchor y, each anchor's squared height above the tag (0: 2D), bias column
# per anchor (-1: none), accel_psd, bias_walk, R = sigma^2, the gate K^2 (inf: none), the gate's running
# per-channel statistics (5, m) (row 0: robust centre of the innovations, row 1: their mean absolute
# deviation about it, the kernels update both in place; row 2: on calibrated ranges the error variance the table
# left, -1 on uncalibrated ones: ekf.consistent; row 3: on calibrated ranges the variance a bias state may hold
# about zero, -1 on uncalibrated ones: table_biases; row 4: on uncalibrated ranges, for a filter without bias
# states, f: the consistency test's robust variance is at most S_ii + f (the sigma floor), -1 otherwise), the
# chi-square thresholds by degrees of freedom (m + 1,)
Model = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float, float, float, float, np.ndarray, np.ndarray]
# max_gap_s, gate_reset_epochs, gate_reset_s, max_back_s, then the plausible state: x_min, x_max, y_min, y_max
# (integrity.site_box) and max |bias| (m)
Limits = tuple[float, float, float, float, float, float, float, float, float]
Rows = tuple[np.ndarray, ...]  # per epoch: status code, rejected, dt, x^-, P^-, x, P
# The filter's clock, one float64 array the kernels keep up to date: the filter time, the time of the last
# measurement update, the epochs in a row with most ranges rejected (or failing the consistency test) and the
# time of the first of them, whether a restart is pending (1.0), and the tag's running epoch interval (s; 0:
# none yet), the yardstick of a gap (:func:`wide_prior`); the clean epochs a restarted track still needs before
# it is ok (:data:`CONFIRM_EPOCHS`), the time a restart was asked for by the gate (LOST) and whether the last epoch
# with ranges kept more of them than it rejected (1.0; :func:`contradicts`), and the time of the last verified
# epoch (ok, with a spare range: :func:`coasting`).
T, T_UPDATE, GATED_RUN, GATED_SINCE, RESTART, INTERVAL, PROBATION, LOST_SINCE, HELD, VERIFIED = range(10)
CLOCK_SIZE = 10
LOST = 2.0  # clock[RESTART] when the gate asked for the restart (the track's own ranges outvoted or rejected it)
CONFIRM_EPOCHS = 3  # a restarted track is ok from its CONFIRM_EPOCHS-th clean epoch on (settle: the probation)
COAST_S = 1.0  # an ok epoch without a spare range (1-2 kept) is ok at most this long after the last verified one
CONTRADICTED_WAIT_S = 30.0  # a gate-asked restart refuses fixes that contradict the track for at most this long
# Epoch statuses as the kernels write them (int64 codes of STATUS_NAMES)
OK, PREDICTED, GATED, REINIT, WAITING, SUSPECT = 0, 1, 2, 3, 4, 5
STATUS_NAMES = (STATUS_OK, STATUS_PREDICTED, STATUS_GATED, STATUS_REINIT, STATUS_WAITING, STATUS_SUSPECT)


# The arrays an epoch works in (n states, m anchors), allocated once per filter (:func:`make_scratch`), so
# that an epoch allocates nothing; every field a float64 array (kept: int64). The epoch's result: x^-, P^- (the
# prior) and x, P (the posterior). collections' namedtuple, which the kernels (and numba) take as they took the
# typing.NamedTuple class: typing's made each field's string annotation a ForwardRef, compiled at import (2 M
# instructions of every filter run's start).
Scratch = namedtuple("Scratch", [
    "x_prior",  # (n,)
    "P_prior",  # (n, n)
    "x",  # (n,)
    "P",  # (n, n)
    "h",  # (m,) h(x^-) (EKF), z^ (CKF)
    "y",  # (m,) the innovations z - h(x^-), z - z^
    "H",  # (m, n) the Jacobian (EKF)
    "HP",  # (m, n) H P^- (EKF), P_xz^T (CKF)
    "S",  # (m, m) S (EKF), P_zz (CKF)
    "kept",  # (m,) int64: the ranges the gate kept
    "e",  # (m, 1) the consistency test's innovations about the channels' centres
    "Sr",  # (m, m) and their covariance
    "w",  # (m, 1) Sr^-1 e
    "C",  # (m, m) a Cholesky factor
    "KT",  # (m, n) the gain, transposed
    "KS",  # (n, m) K P_zz (CKF)
    "Ky",  # (n,) K y
    "A",  # (n, n) three products
    "B",  # (n, n)
    "Pn",  # (n, n)
    "I",  # (n, n) the identity
    "X",  # (2n, n) the cubature points (CKF)
    "Z",  # (2n, m) their ranges
    "dX",  # (2n, n) about x^-
    "dZ",  # (2n, m) about z^
    "L",  # (n, n) chol(P^-)
])


def make_scratch(n: int, m: int) -> Scratch:
    """A :class:`Scratch` for n states and m anchors."""
    f = np.zeros
    return Scratch(f(n), f((n, n)), f(n), f((n, n)), f(m), f(m), f((m, n)), f((m, n)), f((m, m)),
                   np.zeros(m, dtype=np.int64), f((m, 1)), f((m, m)), f((m, 1)), f((m, m)), f((m, n)), f((n, m)),
                   f(n), f((n, n)), f((n, n)), f((n, n)), np.eye(n), f((2 * n, n)), f((2 * n, m)), f((2 * n, n)),
                   f((2 * n, m)), f((n, n)))


@njit
def epoch_time(t: float, clock: np.ndarray, max_back_s: float) -> tuple[float, float]:
    """(dt, now): the time step to an epoch at t and the filter time after it. An out-of-order epoch (at most
    max_back_s before the filter time) does not run time backwards: dt = 0. A jump back by more (a spliced
    log) sets the clock to t and asks for a restart from a fresh fix."""
    if t < clock[T]:
        if t < clock[T] - max_back_s:
            clock[RESTART] = 1.0
            return 0.0, t
        return 0.0, clock[T]
    return t - clock[T], t


@njit
def wants_fix(z: np.ndarray, now: float, clock: np.ndarray, max_gap_s: float) -> bool:
    """Whether the epoch should restart from a fresh fix: a restart is pending, or it has ranges and the last
    update is more than max_gap_s ago."""
    if clock[RESTART]:
        return True
    if now - clock[T_UPDATE] > max_gap_s:
        for v in z:
            if v == v:
                return True
    return False


MAX_PRIOR_SIGMA_M = 1.5  # a prior position sigma above this (a gap shorter than max_gap_s): restart from a fix
GAP_INTERVALS = 3.0  # a time step of more than this many of the tag's running epoch intervals is a gap


@njit
def wide_prior(z: np.ndarray, now: float, clock: np.ndarray, P: np.ndarray, accel_psd: float) -> bool:
    """Whether the epoch has ranges and its predicted position sigma (x or y) exceeds MAX_PRIOR_SIGMA_M: one
    update from such a prior is linearised metres from the tag, and the CKF's cubature points (+-2 sigma) span
    so much of the range function's curvature that its P_zz passes a wrong re-acquisition (a 4.1 s gap on four
    corner anchors: prior sigma 3.6 m, the EKF's NIS 132 fails, the CKF's 15.6 passes, 3.3 m off). Only after a
    gap (dt more than GAP_INTERVALS of the tag's running epoch interval): a logger that is slow but regular (one
    epoch every 2 s: a prior sigma of 1.6 m at every epoch) is tracked, not restarted at every epoch. Or when
    the state's own (posterior) position sigma exceeds it, gap or not: the track is already lost (updates on two
    ranges while a third anchor was stale let a CKF's sigma grow to 5.4 m, then one update of three ranges
    collapsed it to 0.07 m 6-11 m off, ok)."""
    dt = now - clock[T]
    if dt <= 0.0:
        return False
    gap = dt > GAP_INTERVALS * clock[INTERVAL] > 0.0
    limit = MAX_PRIOR_SIGMA_M * MAX_PRIOR_SIGMA_M
    for i in (0, 2):
        if P[i, i] > limit or gap and (P[i, i] + 2.0 * dt * P[i, i + 1] + dt * dt * P[i + 1, i + 1]
                                        + accel_psd * dt ** 3 / 3.0 > limit):
            for v in z:
                if v == v:
                    return True
            return False
    return False


def contradicts(start: tuple[np.ndarray, np.ndarray], now: float, x: np.ndarray, P: np.ndarray, clock: np.ndarray,
                max_gap_s: float, k_sigma: float) -> bool:
    """Whether the start (x0, P0) of a restart the gate asked for (clock[RESTART] == LOST) contradicts the track it
    would replace: its position further from the track's (extrapolated to now) than MAX_PRIOR_SIGMA_M + k_sigma
    combined position sigmas, while that track still holds its ranges (its last epoch kept more than it rejected,
    its last update within max_gap_s: not a track whose every range fails the gate) and for at most
    CONTRADICTED_WAIT_S since the restart was asked for. One of the two is then wrong and the ranges cannot say which:
    on three anchors one range NLOS by 3-6 m kept the track right (suspect, the gate rejecting it) until the
    restart, whose fix was the mirror image the three ranges fit (7.3 m off, then ok for 7 s). The track goes on
    (suspect) and the next fix is tried. Only a confirmed track (its probation over: CONFIRM_EPOCHS clean epochs
    since its start) is worth keeping: a first fix 4.5 m off on three anchors, its track never confirmed, must
    yield to the next fix."""
    if (clock[RESTART] != LOST or clock[PROBATION] > 0.0 or not clock[HELD] or now - clock[T_UPDATE] > max_gap_s
            or now - clock[LOST_SINCE] > CONTRADICTED_WAIT_S):
        return False
    x0, P0 = start
    dt = max(now - clock[T], 0.0)
    d = np.hypot(x0[0] - x[0] - x[1] * dt, x0[2] - x[2] - x[3] * dt)
    sigma = np.sqrt(P0[0, 0] + P0[2, 2] + P[0, 0] + P[2, 2])
    return bool(d > MAX_PRIOR_SIGMA_M + k_sigma * sigma)


@njit
def plausible_state(x: np.ndarray, x_min: float, x_max: float, y_min: float, y_max: float, max_bias: float
                    ) -> bool:
    """Whether a state is plausible: the position within the site's box (integrity.site_box) and every bias
    state within max_bias (integrity.IntegrityLimits.max_bias_m)."""
    if not (x_min <= x[0] <= x_max and y_min <= x[2] <= y_max):
        return False
    for i in range(4, len(x)):
        if not abs(x[i]) <= max_bias:
            return False
    return True


@njit
def table_biases(x: np.ndarray, P: np.ndarray, bias_col: np.ndarray, stats: np.ndarray, chi2: np.ndarray) -> bool:
    """Whether every bias state b is one the calibration table allows: on calibrated ranges (stats[3, i] = s_b^2
    >= 0) ``b^2 <= chi2[1] (P_bb + s_b^2)``, the zero-bias test of ILS-C's common bias (integrity.zero_bias) at
    s_b = hypot(s_c, drift) (integrity.IntegrityLimits.bias_state_sigma: what the table leaves and how far a
    channel moves between sessions). The table took the channels' biases out, so a bias state beyond it is a
    range fault the state absorbed (EKF-EC, a blocked anchor: A1's state at 0.9-1.5 m, fixes beside it ok 0.5-0.8
    m off); lias-static's table on the dynamic sessions leaves ekf-ec's states up to 0.26 m, within 0.37 m.
    Uncalibrated (stats[3] = -1) every state passes."""
    for i in range(len(bias_col)):
        c = bias_col[i]
        if c >= 0 and stats[3, i] >= 0.0 and x[c] * x[c] > chi2[1] * (P[c, c] + stats[3, i]):
            return False
    return True


@njit
def outvoted(used: int, rejected: int) -> bool:
    """Whether the ranges an update kept cannot outvote those the gate rejected (:func:`settle`)."""
    return rejected > 0 and used - POSITION_DOF <= rejected


@njit
def coasting(status: int, own: int, used: int, rejected: int, now: float, clock: np.ndarray) -> int:
    """An epoch's status after the coasting rule (own: its status before the probation): an ok epoch without a
    spare range (one or two ranges kept, none or some rejected: nothing in the epoch can show a fault, the prior
    alone vouches for it) is ok only within COAST_S of the track's last verified epoch (ok, with a spare range), the
    time clock[VERIFIED] this keeps, and only while no epoch with ranges failed since (own not ok: suspect or
    gated), which ends the coast. Three anchors, A0's range frozen for 20 s and dropped as stale (`--seed 2
    --stale A0:20:20`): the filter ran on A1 and A2 alone, ok for 20 s, their uncalibrated biases 1.2 m off at
    once, then across their line on the mirror side, 3.6 m off (ekf, ckf; ekf-c 2.4 m). A failed epoch within the
    second (`--seed 4 --dropout 0.2 --nlos-rate 0.05`, 74.3 s verified, two three-range epochs suspect): the one-
    and two-range epochs after it were ok 4.3 m off."""
    if own == OK and used > POSITION_DOF:
        clock[VERIFIED] = now
    elif own != OK and used + rejected > 0:
        clock[VERIFIED] = -np.inf  # a failed epoch with ranges: no coasting until the next verified one
    elif status == OK and now - clock[VERIFIED] > COAST_S:
        return SUSPECT
    return status


@njit
def settle(k: int, result: EpochResult, dt: float, now: float, x: np.ndarray, P: np.ndarray, clock: np.ndarray,
           model: Model, limits: Limits, out: Rows, s: Scratch) -> None:
    """Epoch k's filter result (used, rejected, consistent; x^-, P^-, x, P in ``s``) into the state (x, P,
    clock: the gating state machine) and row k of ``out`` (status, rejected, dt, x^-, P^-, x, P)."""
    used, rejected, consistent = result
    _, gate_reset_epochs, gate_reset_s, _, x_min, x_max, y_min, y_max, max_bias = limits
    stale = clock[RESTART] != 0.0  # a fresh fix was wanted and failed: the state is not to be trusted
    clock[T] = now
    if dt > 0.0:  # the running epoch interval: a gap counts as GAP_INTERVALS intervals (a slower logger is learnt)
        step = min(dt, GAP_INTERVALS * clock[INTERVAL])
        clock[INTERVAL] = dt if clock[INTERVAL] == 0.0 else 0.9 * clock[INTERVAL] + 0.1 * step
    # the gate excluded ranges and the ranges kept cannot outvote them: their redundancy for a position
    # (used - 2) is no more than the excluded count, so which side is faulty is the prior's guess, not the
    # epoch's: two kept leave two mirror positions (a filter locked on the mirror image, the model-free methods'
    # verifiability rule, geometry.verified); three kept of four, one NLOS anchor that dragged the state first
    # and a good one rejected (2-3 m off, sx 0.07 m); three of six kept after a gap, all agreeing with a wrong
    # state. Such an epoch is suspect, and a run of them restarts the filter.
    unverified = outvoted(used, rejected)
    if used + rejected == 0:
        status = PREDICTED
    elif used:
        status = OK if consistent and not stale and not unverified else SUSPECT
        clock[T_UPDATE] = now
    else:
        status = GATED  # every range rejected: predicted only
    if not plausible_state(s.x, x_min, x_max, y_min, y_max, max_bias):
        status = SUSPECT if status != PREDICTED else status
        clock[RESTART] = 1.0  # off the site, or a bias no UWB channel has: restart at the next fix that passes
    elif status == OK and not table_biases(s.x, s.P, model[3], model[8], model[9]):
        # a bias state the calibration table does not allow: suspect, but no restart and no step of the gate's run
        # (which asks for one): a restart starts the bias states over, and on LIAS a table from another session
        # made the smoother worse for it (a zero-bias test that restarted: ekf-ec+rts 0.049 -> 0.080 m). As any
        # suspect epoch with ranges it ends a coast (coasting) and counts as faulted in a probation (below)
        status = SUSPECT
    if used + rejected:
        clock[HELD] = 1.0 if used > rejected else 0.0
    own = status
    # an update whose ranges failed the consistency test moved the state anyway: it opens a probation as a restart
    # does (`--anchors 4 --layout corners --dropout 0.3 --nlos-rate 0.2 --nlos-mean 2`, seed 1: two NLOS ranges of
    # three, inconsistent, dragged the track 1.5 m; three ranges of the next epochs fit the dragged state, one
    # NLOS by 6 m: ok 5.4 m off, ekf and ckf)
    if (clock[PROBATION] > 0.0 or (used and not consistent)) and used + rejected:
        # a restarted track on probation (CONFIRM_EPOCHS): its start was one epoch's fix, which a fault its one or
        # two spare ranges could not show may have placed metres off (a 2.4 m spike on one of four ranges passed
        # ILS's test: ekf 2.9 m off, ok at the next epochs, those of two or three ranges that the gate kept around
        # the wrong state). It is ok once its clean epochs (ok, with a spare range) outnumber its faulted ones
        # (suspect, gated) by CONFIRM_EPOCHS: M of N, a noisy but right track confirms in a few more epochs, a wrong
        # one whose ranges disagree every other epoch never does; an ok epoch of two ranges proves nothing (not
        # counted), a faulted one of any size counts.
        if status == OK and used > POSITION_DOF:
            clock[PROBATION] -= 1.0
        elif status != OK:
            clock[PROBATION] = min(clock[PROBATION] + 1.0, CONFIRM_EPOCHS)
        if clock[PROBATION] > 0.0 and status == OK:
            status = SUSPECT
    status = coasting(status, own, used, rejected, now, clock)  # no spare range: ok only shortly after a verified epoch
    if rejected or not consistent:
        if 2 * rejected > used + rejected or not consistent or unverified:  # most rejected, inconsistent: lost?
            if clock[GATED_RUN] == 0:
                clock[GATED_SINCE] = now
            clock[GATED_RUN] += 1
            if (clock[GATED_RUN] > gate_reset_epochs or now - clock[GATED_SINCE] > gate_reset_s) and not clock[RESTART]:
                clock[RESTART] = LOST
                clock[LOST_SINCE] = now
        else:
            clock[GATED_RUN] = 0
    elif used:
        clock[GATED_RUN] = 0
    x[:] = s.x
    P[:] = s.P
    status_out, rejected_out, dt_out, x_prior_out, P_prior_out, x_out, P_out = out
    status_out[k] = status
    rejected_out[k] = rejected
    dt_out[k] = dt
    x_prior_out[k] = s.x_prior
    P_prior_out[k] = s.P_prior
    x_out[k] = s.x
    P_out[k] = s.P


@njit
def track_epochs(epoch: Callable[..., EpochResult], t: np.ndarray, R: np.ndarray, k: int, skip: int,
                 x: np.ndarray, P: np.ndarray, clock: np.ndarray, model: Model, limits: Limits,
                 out: Rows, s: Scratch) -> int:
    """Epochs k, k+1, ... of a log (t, R: one range per anchor, NaN: none) through ``epoch(x, P, dt, z, model,
    s)`` until one wants a fresh fix (the epochs before ``skip`` are not asked: none has one); returns that
    epoch's index (len(t): none). ``ekf_track`` and ``ckf_track`` are this loop with their epoch, compiled."""
    while k < len(t):
        dt, now = epoch_time(t[k], clock, limits[3])
        if k >= skip and (wants_fix(R[k], now, clock, limits[0]) or wide_prior(R[k], now, clock, P, model[4])):
            break
        settle(k, epoch(x, P, dt, R[k], model, s), dt, now, x, P, clock, model, limits, out, s)
        k += 1
    return k
