"""What the Kalman filters share: the bias states, the first fix, the restarts, innovation gating, history.

State (paper Eq. 18, 22, 26): ``[x, vx, y, vy]``, then no bias (EKF, CKF), one channel common bias
(-C, Eq. 26) or one bias per anchor of the site (-EC, Eq. 22). The filters keep the full state (the
error-state form of Eq. 18-21 with the correction folded in at once is the same filter). The model and the
time update are in :mod:`uwbcli.algorithms.cv_model`; a subclass (ekf.py, ckf.py) gives ``_epoch``, one
predict + measurement update on float64 arrays (``ekf_epoch``, ``ckf_epoch``), and ``_innovation``. Around
it, one code path for every epoch (``step`` is ``run`` on one epoch): the kernels of
:mod:`uwbcli.algorithms.epochs` run the epochs of a log through the state machine below until one wants a
fresh fix, which ``TrackingFilter._track`` takes (ILS, in Python):

Initialisation: at the first epoch whose fix passes its integrity test (:mod:`uwbcli.algorithms.first_fix`).
Before it rows are NaN with status ``waiting_for_fix``; an epoch with no range only predicts (``predicted``).

Re-initialisation (status ``reinitialised``): the same first fix is taken again, at the first epoch it passes,

* after a gap: more than ``MAX_GAP_S`` (5 s) since the last measurement update. Over a long gap the CV
  model extrapolates the last velocity estimate (0.1-0.3 m/s of noise at a standstill: 60-200 m after
  6-14 minutes) and its covariance grows as q dt^3/3 (1e6-1e8 m^2), so the first update is linearised tens
  or hundreds of metres from the tag, where one EKF/CKF step cannot come back and the bias state absorbs
  the rest (the ~50 m RMSE of ``ekf-c`` on samples/lias/static-ranges.csv). Reference-point sessions,
  a tag switched off, a lost radio: a fresh fix is right there.
* with gating (on by default, ``Tuning.gate_sigma = K``, default 4; ``GATE_OFF`` switches it off): a range
  is rejected when its innovation, centred on its channel's running robust centre, exceeds K times the larger
  of sqrt(S_ii) and the channel's robust scale (so a constant channel bias is not an outlier, a 4 m jump is;
  ekf.py ``gate``). An epoch whose ranges were all rejected only predicts (status ``gated``). After more than
  ``GATE_RESET_EPOCHS`` (10) epochs in a row in which most ranges were rejected (or inconsistent), or more
  than ``GATE_RESET_S`` (2 s) since the first of them, the filter restarts at the next fix that passes.
* after a time jump (an epoch more than ``MAX_BACK_S`` before the filter's time: a spliced log), or when the
  state is implausible (off the site's box, a bias beyond ``max_bias_m``): status ``suspect`` until then.
  On calibrated ranges a bias state beyond what the table allows (``epochs.table_biases``) makes the epoch
  ``suspect`` without a restart.

An epoch without a spare range (one or two ranges kept) is ``ok`` only within ``epochs.COAST_S`` of the track's
last verified epoch (``ok``, with a spare range) and only while no epoch with ranges has failed since
(``epochs.coasting``).

History: every epoch from the first fix on appends a :class:`FilterStep` (t, dt, F, prior and posterior
x/P, status, reset), what a Rauch-Tung-Striebel smoother needs; a (re)initialisation stores the new start
as its prior with F = I and ``reset = True``. The steps are kept as the kernels' own row arrays (one
chunk of views per ``run``/``step``, no per-epoch Python object: about 0.5 KB an epoch for ekf-c) and become
``FilterStep`` objects only when ``history`` is read (the same objects on every read); ``history_arrays()``
gives them stacked, ``smoother_arrays()`` without F (what the smoother reads). ``keep_history = False``
(streaming ``uwb localize``) keeps none. ``x, P``, ``y, S`` and the history views, FilterPy style, are
:class:`~uwbcli.algorithms.filter_state.FilterState`'s.
"""

from __future__ import annotations

import math
from abc import abstractmethod
from typing import Any, ClassVar, Literal

import numpy as np

from uwbcli.algorithms.base import STATUS_OK, Estimator, Tuning
from uwbcli.algorithms.cv_model import cv_predict, cv_process_noise, cv_transition
from uwbcli.algorithms.epochs import (
    CLOCK_SIZE,
    CONFIRM_EPOCHS,
    GATED_SINCE,
    OK,
    PROBATION,
    REINIT,
    RESTART,
    STATUS_GATED,
    STATUS_NAMES,
    STATUS_REINIT,
    STATUS_SUSPECT,
    SUSPECT,
    VERIFIED,
    WAITING,
    EpochResult,
    Limits,
    Model,
    Rows,
    Scratch,
    contradicts,
    epoch_time,
    make_scratch,
    track_epochs,
)
from uwbcli.algorithms.filter_state import FilterState
from uwbcli.algorithms.first_fix import StartScan, first_fix
from uwbcli.algorithms.history import FilterStep, History
from uwbcli.algorithms.integrity import chi2_threshold, site_box
from uwbcli.algorithms.jit import note_epochs, plain

__all__ = ["BiasMode", "FilterStep", "TrackingFilter", "STATUS_GATED", "STATUS_REINIT", "STATUS_SUSPECT", "MAX_GAP_S",
           "MAX_BACK_S", "GATE_RESET_EPOCHS", "GATE_RESET_S", "DEFAULT_GATE_SIGMA", "GATE_OFF"]

BiasMode = Literal["none", "common", "each"]  # no bias, one common bias (-C), one per anchor (-EC)
MAX_GAP_S = 5.0  # more than this since the last update: restart from the next solvable epoch
MAX_BACK_S = 1.0  # an epoch more than this before the filter time is a time jump (spliced log): restart
GATE_RESET_EPOCHS = 10  # more than this many all-rejected epochs in a row: restart
GATE_RESET_S = 2.0  # or all-rejected for more than this long
# The default innovation gate (Tuning.gate_sigma = None): K, in robust sigmas of each channel's innovations
DEFAULT_GATE_SIGMA = 4.0
GATE_OFF = math.inf  # Tuning.gate_sigma = GATE_OFF (``--gate off``): no gate
GATE_ALPHA = 0.02  # weight of one kept range in its channel's running centre and scale (~50 ranges, 5 s at 10 Hz)
GATE_CLIP = 2.5  # an innovation enters those statistics clipped to this many sigmas (Huber)
GATE_SCALE0_M = 0.3  # each channel's robust sigma before it has seen a range (m)
MAD_TO_SIGMA = math.sqrt(math.pi / 2)  # sigma / mean absolute deviation of a normal distribution
RUN_BLOCK = 4096  # epochs per kernel call of a run without history (its per-epoch P rows are not kept)

class TrackingFilter(FilterState, Estimator):
    """A constant-velocity filter on ranges; subclasses implement ``_epoch`` and ``_innovation`` (and, compiled,
    ``_epochs``)."""

    family = "filter"
    slant_ranges = True  # the range model is the slant range of Eq. 2 with each anchor's height above the tag
    bias_mode: ClassVar[BiasMode] = "none"
    max_gap_s: ClassVar[float] = MAX_GAP_S
    gate_reset_epochs: ClassVar[int] = GATE_RESET_EPOCHS
    gate_reset_s: ClassVar[float] = GATE_RESET_S

    def __init__(self, anchors: np.ndarray, tuning: Tuning | None = None,
                 anchor_ids: list[str] | None = None, anchor_dz: np.ndarray | None = None) -> None:
        super().__init__(anchors, tuning, anchor_ids, anchor_dz)
        m = len(self.anchors)
        self.n_bias: int = {"none": 0, "common": 1, "each": m}[self.bias_mode]
        self.dim_x: int = 4 + self.n_bias
        # the state column of each anchor's bias (-1: none), what the kernels' range model adds
        self._bias_col = np.array([4] * m if self.bias_mode == "common" else
                                  list(range(4, 4 + m)) if self.bias_mode == "each" else [-1] * m, dtype=np.int64)
        self._ax = np.ascontiguousarray(self.anchors[:, 0], dtype=float)
        self._ay = np.ascontiguousarray(self.anchors[:, 1], dtype=float)
        self._az2 = np.ascontiguousarray(self.anchor_dz, dtype=float) ** 2  # 0 on a 2D site
        self.r2: float = float(self.tuning.range_sigma_m) ** 2
        self._q = float(self.tuning.accel_psd)
        self._w = float(self.tuning.bias_walk)
        gate = self.tuning.gate_sigma
        # the gate is always on (DEFAULT_GATE_SIGMA) unless gate_sigma = inf; the rejected column comes with an
        # explicit finite K (--gate K)
        self.gate_sigma: float = DEFAULT_GATE_SIGMA if gate is None else float(gate)
        self.gating = gate is not None and math.isfinite(float(gate))
        self._gate2 = self.gate_sigma ** 2
        # the gate's running per-channel statistics: robust centre and mean absolute deviation of the innovations
        limits = self.tuning.integrity
        self._stats = np.zeros((5, m))
        self._stats[1] = GATE_SCALE0_M / MAD_TO_SIGMA
        # on calibrated ranges, the error variance the table left per channel (the consistency test's); -1: none
        left = limits.calibrated_sigma_m
        self._stats[2] = -1.0 if left is None else float(left) ** 2
        # and the variance a bias state may hold about zero (epochs.table_biases); -1: no test
        self._stats[3] = -1.0 if left is None else limits.bias_state_sigma() ** 2
        # and on uncalibrated ranges, for a filter that estimates no channel error (EKF, CKF: Eq. 18-21, 27-30,
        # the errors ignored), the cap on the channel's running robust variance in the consistency test: the
        # model-free methods' sigma floor, S_ii - R + test_sigma^2 (integrity.IntegrityLimits.test_sigma), which
        # f = test_sigma^2 - R adds to S_ii (ekf.consistent); -1: no cap (the bias filters) or calibrated (row 2)
        floor = limits.test_sigma(self.tuning.range_sigma_m) ** 2 - self.r2
        self._stats[4] = max(floor, 0.0) if left is None and self.bias_mode == "none" else -1.0
        self._chi2 = np.array([chi2_threshold(d, limits.alpha) for d in range(m + 1)])
        self.site_box = site_box(self.anchors, limits)
        # what the epoch kernels (and first_fix) take: the model, the limits of the restarts and of a plausible state
        self._model: Model = (self._ax, self._ay, self._az2, self._bias_col, self._q, self._w, self.r2, self._gate2,
                              self._stats, self._chi2)
        self.limits: Limits = (float(self.max_gap_s), float(self.gate_reset_epochs), float(self.gate_reset_s),
                               float(MAX_BACK_S), *self.site_box, float(limits.max_bias_m))
        self._x = np.zeros(self.dim_x)
        self._P = np.eye(self.dim_x)
        self._clock = np.zeros(CLOCK_SIZE)  # epochs.T, T_UPDATE, ...: the kernels' clock
        self._scratch = make_scratch(self.dim_x, m)  # what an epoch works in (epochs.Scratch)
        self._last: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # (x^-, P^-, z) of the last update
        self._y: np.ndarray = np.zeros(0)
        self._S: np.ndarray = np.zeros((0, 0))
        self.initialized = False
        self.keep_history = True
        self._history = History(self.dim_x)  # the rows from the first fix on (history.py)
        self.rejected = 0  # ranges rejected at the last epoch
        self.rejected_total = 0  # and since the start

    # ------------------------------------------------------------------ what a filter provides
    @abstractmethod
    def _epoch(self, x: np.ndarray, P: np.ndarray, dt: float, z: np.ndarray, model: Model, s: Scratch
               ) -> EpochResult:
        """Predict over dt, then update with the ranges z (one per anchor, NaN: none; gated when on): x^-, P^-,
        x, P into s; returns (used, rejected, consistent)."""

    def _epochs(self, t: np.ndarray, R: np.ndarray, k: int, skip: int, out: Rows) -> int:
        """:func:`track_epochs` with this filter's ``_epoch`` (the compiled filters run their kernel)."""
        return plain(track_epochs)(self._epoch, t, R, k, skip, self._x, self._P, self._clock, self._model,
                                   self.limits, out, self._scratch)

    # ------------------------------------------------------------------ model pieces
    @property
    def bias_columns(self) -> list[str]:
        if self.bias_mode == "common":
            return ["bias"]
        if self.bias_mode == "each":
            return [f"bias_{a}" for a in self.anchor_ids]
        return []

    @property
    def columns(self) -> list[str]:
        return ["vx", "vy"] + self.bias_columns + ["sx", "sy"] + (["rejected"] if self.gating else []) + ["status"]

    def range_model(self, X: np.ndarray, idx: np.ndarray) -> np.ndarray:
        """Predicted ranges to anchors ``idx`` for states X (k, dim_x): the slant range
        sqrt(|p - a|^2 + dz^2) (+ bias), Eq. 2, 19/24/31 (dz = 0 on a 2D site)."""
        dx = X[:, 0, None] - self._ax[idx]
        dy = X[:, 2, None] - self._ay[idx]
        rho = np.sqrt(dx * dx + dy * dy + self._az2[idx])
        cols = self._bias_col[idx]
        h: np.ndarray = rho + np.where(cols >= 0, X[:, np.maximum(cols, 0)], 0.0)
        return h

    def transition(self, dt: float) -> np.ndarray:
        """:func:`~uwbcli.algorithms.cv_model.cv_transition` for this filter's state."""
        return cv_transition(float(dt), self.dim_x)

    def process_noise(self, dt: float) -> np.ndarray:
        """:func:`~uwbcli.algorithms.cv_model.cv_process_noise` for this filter's state and tuning."""
        return cv_process_noise(float(dt), self._q, self.dim_x, self._w)

    def initialize(self, t: float, x: np.ndarray, P: np.ndarray, status: str = STATUS_OK, dt: float = 0.0) -> None:
        """Start (or restart) the filter at time t with state x and covariance P."""
        self._start(t, x, P)
        if self.keep_history:
            xs, Ps = self._x.copy()[None], self._P.copy()[None]
            self._history.append(np.array([float(t)]), np.array([float(dt)]), xs, Ps, xs, Ps,
                                 np.array([STATUS_NAMES.index(status)], dtype=np.int64), np.ones(1, dtype=bool))

    def _start(self, t: float, x: np.ndarray, P: np.ndarray, probation: float = 0.0) -> None:
        """(Re)start at t from (x, P); ``probation``: the clean epochs the track needs before it is ok (a start
        from a log's fix: CONFIRM_EPOCHS; a state the caller gives: none)."""
        self.x = x
        self.P = P
        self._clock[:5] = (t, t, 0.0, self._clock[GATED_SINCE], 0.0)  # the epoch interval is the log's: kept
        self._clock[PROBATION] = probation
        self._clock[VERIFIED] = t  # the start's fix passed its integrity test (epochs.coasting)
        self.initialized = True
        self._no_innovation()

    def first_fix(self, ranges: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """The initial state and covariance from one epoch (:func:`~uwbcli.algorithms.first_fix.first_fix`);
        None if unsolvable or if the fix fails its integrity test: a filter never starts on a bad fix."""
        return first_fix(np.asarray(ranges, dtype=float), self.anchors, self.anchor_dz, self.tuning, self.n_bias,
                         self.dim_x, self.limits)

    # ------------------------------------------------------------------ FilterPy-style calls
    def predict(self, dt: float) -> np.ndarray:
        """Time update over dt (Eq. 20 / Eq. 27): x = F x, P = F P F^T + Q. Returns F."""
        self._x, self._P = cv_predict(self._x, self._P, float(dt), self._q, self._w)
        return self.transition(dt)

    def update(self, idx: np.ndarray, z: np.ndarray) -> None:
        """Measurement update with ranges z to anchors idx (gated when on); sets x, P, y, S."""
        r = np.full(len(self.anchors), math.nan)
        r[np.asarray(idx, dtype=np.intp)] = np.asarray(z, dtype=float)
        s = self._scratch
        used, self.rejected, _ = self._epoch(self._x, self._P, 0.0, r, self._model, s)
        self._x, self._P = s.x.copy(), s.P.copy()
        self._no_innovation()
        if used:
            self._last = (s.x_prior.copy(), s.P_prior.copy(), r)

    # ------------------------------------------------------------------ epochs
    def _track(self, t: np.ndarray, R: np.ndarray) -> Rows:
        """Every epoch of a log: the kernel's runs of epochs (``_epochs``) and, between them, the epochs that
        want a fresh fix (before the first one, after a gap, after a diverged gated run). Returns the rows
        (status codes, rejected, dt, x^-, P^-, x, P), NaN where waiting for the first fix."""
        N, n = len(t), self.dim_x
        note_epochs(N)  # a long enough run compiles the kernels first (jit.py)
        out = (np.full(N, WAITING, dtype=np.int64), np.zeros(N, dtype=np.int64), np.zeros(N),
               np.full((N, n), math.nan), np.full((N, n, n), math.nan), np.full((N, n), math.nan),
               np.full((N, n, n), math.nan))
        status, rejected, dt_out, xp_out, Pp_out, x_out, P_out = out
        reset = np.zeros(N, dtype=bool)
        k, skip = 0, -1
        pending: tuple[np.ndarray, np.ndarray] | None = None  # the start the scan found at epoch skip
        scan = StartScan(R, self)
        while k < N:
            if self.initialized:
                stop = self._epochs(t, R, k, skip, out)
                self._keep(t, R, out, k, stop)
                k, skip, pending = stop, -1, pending if stop == skip else None
                if k == N:
                    break
            if not self.initialized:  # the first epoch with a fix (tried in batches); the ones before it wait
                k, start = scan.next_start(k)
                if start is not None:
                    self._start(t[k], *start, probation=CONFIRM_EPOCHS)
                    status[k], x_out[k], P_out[k], xp_out[k], Pp_out[k], reset[k] = (SUSPECT, self._x, self._P,
                                                                                     self._x, self._P, True)
                k += 1
                continue
            start = self.first_fix(R[k]) if pending is None else pending  # the scan's: first_fix's, bit for bit
            dt, now = epoch_time(t[k], self._clock, self.limits[3])
            k_sigma = min(self.gate_sigma, DEFAULT_GATE_SIGMA)
            if start is not None and contradicts(start, now, self._x, self._P, self._clock, self.max_gap_s, k_sigma):
                start = pending = None  # the track goes on (suspect), the next fix is tried
            if start is not None:
                self.rejected = 0
                self._start(now, *start, probation=CONFIRM_EPOCHS)
                status[k], rejected[k], dt_out[k], x_out[k], P_out[k] = REINIT, 0, dt, self._x, self._P
                xp_out[k], Pp_out[k], reset[k] = self._x, self._P, True
                k += 1
            else:  # not solvable: carry on filtering, restart at the next epoch with a fix (screened in batches)
                self._clock[RESTART] = max(self._clock[RESTART], 1.0)
                skip, pending = scan.next_start(k + 1)
        if self.keep_history:  # the rows from the first fix on are the history (views: nothing copied)
            k0 = int(np.argmax(status != WAITING)) if self.initialized else N
            if k0 < N:
                self._history.append(t[k0:].copy(), dt_out[k0:], xp_out[k0:], Pp_out[k0:], x_out[k0:], P_out[k0:],
                                     status[k0:], reset[k0:])
        return out

    def _keep(self, t: np.ndarray, R: np.ndarray, out: Rows, a: int, b: int) -> None:
        """After the kernel ran epochs a..b-1: rejected counts, the last update's innovation."""
        if b <= a:
            return
        status, rejected, _, x_prior, P_prior, _, _ = out
        self.rejected = int(rejected[b - 1])
        self.rejected_total += int(rejected[a:b].sum())
        self._no_innovation()
        if status[b - 1] == OK:
            self._last = (x_prior[b - 1], P_prior[b - 1], R[b - 1].copy())

    def step(self, t: float, ranges: np.ndarray) -> dict[str, Any]:
        status = self._track(np.array([float(t)]), _ranges(ranges).reshape(1, -1))[0][0]
        return self.row(STATUS_NAMES[status], blank=status == WAITING)

    def run(self, t: np.ndarray, ranges: np.ndarray) -> dict[str, Any]:
        """A whole log of one tag (the same epochs as ``step`` in a loop), as columns."""
        t = np.ascontiguousarray(t, dtype=float)
        R, N = _ranges(ranges).reshape(len(t), len(self.anchors)), len(t)
        status, rejected = np.empty(N, dtype=np.int64), np.empty(N, dtype=np.int64)
        X, var = np.empty((N, self.dim_x)), np.empty((N, 2))
        # without history, in blocks (the same rows: run is step in a loop): no P^-, P rows for the whole log
        step = N if self.keep_history else RUN_BLOCK
        for a in range(0, N, max(step, 1)):
            rows = self._track(t[a:a + step], R[a:a + step])
            b = a + len(rows[0])
            status[a:b], rejected[a:b], X[a:b], var[a:b] = rows[0], rows[1], rows[5], rows[6][:, [0, 2], [0, 2]]
        names = ["x", "vx", "y", "vy"] + self.bias_columns
        out: dict[str, Any] = {name: X[:, i].copy() for i, name in enumerate(names)}
        out["sx"], out["sy"] = np.sqrt(var[:, 0]), np.sqrt(var[:, 1])
        if self.gating:
            out["rejected"] = np.where(status == WAITING, math.nan, rejected.astype(float))
        out["status"] = [STATUS_NAMES[s] for s in status.tolist()]
        return {k: out[k] for k in ["x", "y"] + self.columns}

    def row(self, status: str, blank: bool = False) -> dict[str, Any]:
        nan = math.nan
        x = [nan] * self.dim_x if blank else self._x.tolist()
        out: dict[str, Any] = {"x": x[0], "y": x[2], "vx": x[1], "vy": x[3]}
        for k, name in enumerate(self.bias_columns):
            out[name] = x[4 + k]
        out["sx"] = nan if blank else math.sqrt(self._P[0, 0])
        out["sy"] = nan if blank else math.sqrt(self._P[2, 2])
        if self.gating:
            out["rejected"] = nan if blank else float(self.rejected)
        out["status"] = status
        return out


def _ranges(ranges: Any) -> np.ndarray:
    """Ranges as a writable C-contiguous float64 array (one kernel signature for every caller)."""
    R = np.ascontiguousarray(ranges, dtype=float)
    return R if R.flags.writeable else R.copy()
