"""Rauch-Tung-Striebel smoothing of a constant-velocity filter's whole log (beyond the paper, issue 8).

A :class:`~uwbcli.algorithms.tracking.TrackingFilter` keeps, per epoch from its first fix, a ``FilterStep``
(t, dt, F, prior x/P, posterior x/P, status). The CV dynamics are linear, so the RTS backward pass over those
stored estimates is exact for the linearised filter (for a linear-Gaussian model it is the MAP of the whole
trajectory given every measurement):

    C_k   = P_k F_{k+1}^T (P^-_{k+1})^-1
    x^s_k = x_k + C_k (x^s_{k+1} - x^-_{k+1})
    P^s_k = P_k + C_k (P^s_{k+1} - P^-_{k+1}) C_k^T

starting from ``x^s_N = x_N``, ``P^s_N = P_N`` at the last epoch of a segment.

Segments: a filter that (re)initialises (its first fix, or a restart after a gap or a run of gated ranges)
starts a new continuous segment; nothing links it to what came before, so each segment is smoothed on its
own. A step starts a segment when it says so (a true ``reset`` / ``segment_start`` attribute, if the filter
stores one), or when its prior is not the previous posterior moved by its own F (``x^-_k != F_k x_{k-1}``:
an initialisation stores the new start as its prior). Epochs without a step (before the first fix) keep NaN.

Statuses: a smoothed row is re-tested against its epoch's ranges with the forward pass's test
(:func:`smoothed_statuses`): the gate, the chi-square test on the residuals (the gate's final channel
statistics, S from the smoothed position variances; on calibrated ranges with its one-range exclusion,
ekf.tested), the outvoted rule, a plausible state and, on calibrated ranges, bias states the table allows
(epochs.table_biases, at their smoothed variances); an ``ok`` row stays ``ok`` only if it passes (before,
the rows copied the forward statuses while the smoother moved the positions: a swapped-id log had 169 ``+rts``
ok fixes > 1.5 m). A forward ``suspect`` row stays ``suspect``:
the test cannot promote it (with 3 anchors and one stale, a smoothed track on the mirror image of the walk
passed it, 122 rows promoted to ``ok`` up to 11.3 m off).

Offline only: every smoothed estimate uses the epochs after it. No I/O. The backward pass over a whole history
is one kernel (:func:`rts_pass`, compiled with numba when installed). A filter's history is read as its row
arrays (``smoother_arrays()``: no per-step object, F rebuilt from dt in the kernel) and only the current P^s is
kept, so smoothing costs about the filter's own rows plus x^s and the variances (issue 14: <= 1 KB an epoch).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from uwbcli.algorithms.jit import njit
from uwbcli.algorithms.linalg import dot, spd_solve

SEGMENT_ATTRIBUTES = ("reset", "segment_start", "reinitialized")  # a step that says it starts a segment


def _history(estimator: Any) -> Sequence[Any]:
    """The filter's per-epoch steps: its ``smoother_steps()`` accessor when it has one, else ``history``."""
    accessor = getattr(estimator, "smoother_steps", None)
    if callable(accessor):
        return list(accessor())
    return list(estimator.history)


def segment_starts(steps: Sequence[Any], rtol: float = 1e-9) -> list[int]:
    """Indices of the steps that begin a continuous segment (always 0 when there is a step)."""
    starts = []
    for k, s in enumerate(steps):
        if k == 0 or any(bool(getattr(s, a, False)) for a in SEGMENT_ATTRIBUTES):
            starts.append(k)
            continue
        prev = steps[k - 1]
        expected = np.dot(s.F, prev.x)
        scale = 1.0 + float(np.max(np.abs(expected)))
        if len(s.x_prior) != len(prev.x) or float(np.max(np.abs(s.x_prior - expected))) > rtol * scale:
            starts.append(k)
    return starts


@njit
def rts_pass(dt: np.ndarray, start: np.ndarray, F: np.ndarray, x_prior: np.ndarray, P_prior: np.ndarray,
             x: np.ndarray, P: np.ndarray, xs: np.ndarray, var: np.ndarray, Ps: np.ndarray) -> None:
    """The RTS backward pass over a whole history, each segment on its own, into ``xs`` (N, n) and the
    variances of P^s ``var`` (N, 2 or n - 2: P^s[0, 0], P^s[2, 2], then, where it has the columns, the bias
    states' P^s[4 + j, 4 + j]) (and P^s itself into ``Ps`` (N, n, n) unless it is empty: (0, n, n)).

    ``start`` (N,) bool: the steps that begin a segment (the last step before one is a segment's end, where
    x^s = x, P^s = P). F[k] (or, when ``F`` is empty, the CV model's F(dt[k])) and the prior of step k are those
    of the prediction from step k-1 to k. Only the current P^s is kept: memory is the outputs.
    """
    N, n = x.shape
    full = len(Ps) > 0
    Pk = P[N - 1].copy()
    for k in range(N - 1, -1, -1):
        if k == N - 1 or start[k + 1]:  # a segment's last step: its filtered estimate
            xs[k] = x[k]
            Pk = P[k].copy()
        else:
            if len(F) > 0:
                FP = dot(F[k + 1], P[k])
            else:  # the CV model's F(dt) P_k: rows x and y gain dt times rows vx and vy (Eq. 18)
                FP = P[k].copy()
                for j in range(n):
                    FP[0, j] += dt[k + 1] * P[k, 1, j]
                    FP[2, j] += dt[k + 1] * P[k, 3, j]
            # C = P_k F^T (P^-)^-1  <=>  C^T = (P^-)^-1 F P_k  (P^- symmetric positive definite)
            C = spd_solve(P_prior[k + 1], FP).T
            xs[k] = x[k] + dot(C, xs[k + 1] - x_prior[k + 1])  # x^s_k = x_k + C_k (x^s_k+1 - x^-_k+1)
            Pn = P[k] + dot(dot(C, Pk - P_prior[k + 1]), C.T)  # P^s_k = P_k + C_k (P^s_k+1 - P^-_k+1) C_k^T
            Pk = (Pn + Pn.T) / 2
        var[k, 0] = Pk[0, 0]
        var[k, 1] = Pk[2, 2]
        for j in range(2, var.shape[1]):  # the bias states (smoothed_statuses' test of them: epochs.table_biases)
            var[k, j] = Pk[j + 2, j + 2]
        if full:
            Ps[k] = Pk


def smooth_steps(steps: Sequence[Any]) -> tuple[np.ndarray, np.ndarray]:
    """x^s (N, n) and P^s (N, n, n) of every step, each segment (see :func:`segment_starts`) on its own."""
    if not steps:
        return np.zeros((0, 0)), np.zeros((0, 0, 0))
    F = np.array([s.F for s in steps], dtype=float)
    x = np.array([s.x for s in steps], dtype=float)
    start = np.zeros(len(steps), dtype=bool)
    start[segment_starts(steps)] = True
    xs, var, Ps = np.empty_like(x), np.empty((len(x), max(x.shape[1] - 2, 2))), np.empty_like(F)
    rts_pass(np.zeros(len(steps)), start, F, np.array([s.x_prior for s in steps], dtype=float),
             np.array([s.P_prior for s in steps], dtype=float), x, np.array([s.P for s in steps], dtype=float),
             xs, var, Ps)
    return xs, Ps


def array_segment_starts(h: dict[str, np.ndarray], rtol: float = 1e-9) -> np.ndarray:
    """:func:`segment_starts` of a filter's ``smoother_arrays()`` (the CV model's F(dt)), as a bool mask."""
    x, xp, dt = h["x"], h["x_prior"], h["dt"]
    start = np.asarray(h["reset"], dtype=bool).copy()
    if len(x):
        start[0] = True
        expected = x[:-1].copy()  # F(dt_k) x_{k-1}
        expected[:, 0] += dt[1:] * x[:-1, 1]
        expected[:, 2] += dt[1:] * x[:-1, 3]
        scale = 1.0 + np.max(np.abs(expected), axis=1)
        start[1:] |= ~(np.max(np.abs(xp[1:] - expected), axis=1) <= rtol * scale)
    return start


def _smoothed(estimator: Any) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """x^s (N, n), the variances of P^s (N, n - 2: x, y, the bias states; :func:`rts_pass`) and the status of
    every history step: from the filter's ``smoother_arrays()`` when it has them (no per-step object, no F or P^s
    per step), else from its steps."""
    arrays = getattr(estimator, "smoother_arrays", None)
    if callable(arrays):
        from uwbcli.algorithms.epochs import STATUS_NAMES

        h = arrays()
        n = h["x"].shape[1]
        xs, var = np.empty_like(h["x"]), np.empty((len(h["x"]), max(n - 2, 2)))
        if len(xs):
            rts_pass(h["dt"], array_segment_starts(h), np.zeros((0, n, n)), h["x_prior"], h["P_prior"], h["x"],
                     h["P"], xs, var, np.zeros((0, n, n)))
        return xs, var, [STATUS_NAMES[s] for s in h["status"].tolist()]
    steps = _history(estimator)
    xs, Ps = smooth_steps(steps)
    n = xs.shape[1] if len(steps) else 4
    keep = [0, 2, *range(4, n)]  # x, y and the bias states
    var = Ps[:, keep, keep] if len(steps) else np.zeros((0, 2))
    return xs, var, [s.status for s in steps]


def smooth_track(estimator: Any, rows: np.ndarray | None = None, causal: dict[str, Any] | None = None
                 ) -> dict[str, Any]:
    """The smoothed track of a filter that has processed its log: the causal filter's columns, with x, y,
    vx, vy, bias... and sx, sy (from P^s) smoothed; every other column (status, rejected, ...) is the causal
    one from ``causal`` (default: the steps' statuses).

    ``rows`` (n,): for each output row the index of its history step, -1 for a row without one (before the
    first fix: NaN); default one row per step.
    """
    return _smoothed_track(estimator, rows, causal)[0]


def _smoothed_track(estimator: Any, rows: np.ndarray | None, causal: dict[str, Any] | None
                    ) -> tuple[dict[str, Any], np.ndarray]:
    """:func:`smooth_track`'s columns and, per output row, the smoothed variances of the bias states (n, biases;
    NaN without a step): what :func:`smoothed_statuses` tests the smoothed bias states with."""
    xs, var, statuses = _smoothed(estimator)
    if rows is None:
        rows = np.arange(len(xs))
    rows = np.asarray(rows, dtype=int)
    n = len(rows)
    have = rows >= 0
    bias_names = list(getattr(estimator, "bias_columns", []))
    out: dict[str, Any] = {} if causal is None else dict(causal)

    def column(values: np.ndarray) -> np.ndarray:
        col = np.full((n, *values.shape[1:]), math.nan)
        col[have] = values[rows[have]]
        return col

    if len(xs):
        out["x"], out["vx"], out["y"], out["vy"] = (column(xs[:, i]) for i in range(4))
        for k, name in enumerate(bias_names):
            out[name] = column(xs[:, 4 + k])
        out["sx"] = column(np.sqrt(np.maximum(var[:, 0], 0.0)))
        out["sy"] = column(np.sqrt(np.maximum(var[:, 1], 0.0)))
    else:
        for name in ["x", "vx", "y", "vy", *bias_names, "sx", "sy"]:
            out[name] = np.full(n, math.nan)
    if causal is None:
        out["status"] = [statuses[i] if i >= 0 else "waiting_for_fix" for i in rows.tolist()]
    keys = ["x", "y"] + list(estimator.columns)  # a causal column not given (rejected, without causal): blank
    bias_var = column(var[:, 2:2 + len(bias_names)]) if len(xs) else np.full((n, len(bias_names)), math.nan)
    return {k: out[k] if k in out else np.full(n, math.nan) for k in keys}, bias_var


def step_rows(t: np.ndarray, status: Sequence[str], steps: Sequence[Any]) -> np.ndarray:
    """For each of a log's epochs the index of its history step (-1: none, e.g. waiting for the first fix).

    The steps are in epoch order and carry each epoch's own time: they are matched in order, skipping the
    epochs still ``waiting_for_fix`` (and any whose time is not the next step's).
    """
    rows = np.full(len(t), -1, dtype=int)
    j = 0
    for i, (ti, st) in enumerate(zip(np.asarray(t, dtype=float).tolist(), status)):
        if j < len(steps) and st != "waiting_for_fix" and float(steps[j].t) == ti:
            rows[i] = j
            j += 1
    if j != len(steps):
        raise RuntimeError(f"the filter's history ({len(steps)} steps) does not match its {len(t)} epochs")
    return rows


def smooth_run(estimator: Any, t: np.ndarray, ranges: np.ndarray) -> dict[str, Any]:
    """Run a fresh filter causally over one tag's whole log (its own ``run``), then smooth it:
    :func:`smooth_track`'s columns, one row per epoch."""
    t = np.asarray(t, dtype=float)
    causal = estimator.run(t, np.asarray(ranges, dtype=float))
    arrays = getattr(estimator, "smoother_arrays", None)
    if callable(arrays):  # a fresh filter's history is its run's rows from the first fix on, in order
        rows = np.full(len(t), -1, dtype=int)
        have = np.flatnonzero(np.array(causal["status"], dtype=object) != "waiting_for_fix")
        if len(have) != len(arrays()["t"]) or not np.array_equal(t[have], arrays()["t"]):
            raise RuntimeError(f"the filter's history does not match its {len(t)} epochs")
        rows[have] = np.arange(len(have))
        for name in ("x", "vx", "y", "vy", *getattr(estimator, "bias_columns", []), "sx", "sy"):
            causal.pop(name, None)  # replaced by the smoothed ones: not held while smoothing
    else:
        rows = step_rows(t, causal["status"], _history(estimator))
    out, bias_var = _smoothed_track(estimator, rows, causal)
    if hasattr(estimator, "_model"):  # a tracking filter's range model: the rows' own statuses
        out["status"] = smoothed_statuses(estimator, out, np.asarray(ranges, dtype=float), bias_var)
    return out


def smoothed_statuses(est: Any, out: dict[str, Any], R: np.ndarray, bias_var: np.ndarray | None = None
                      ) -> list[str]:
    """The statuses of smoothed rows ``out`` (x, vx, y, vy, biases, sx, sy, status) of a tracking filter
    ``est`` on its ranges R (N, m), the smoothed bias states' variances ``bias_var`` (N, biases; None: 0): each
    ``ok`` row re-tested, ``suspect`` if it fails (module docstring)."""
    from uwbcli.algorithms.ekf import smoothed_ok
    from uwbcli.algorithms.epochs import make_scratch

    ax, ay, az2, bias_col, _, _, r2, gate2, stats, chi2 = est._model
    status = list(out["status"])
    X = np.ascontiguousarray(np.column_stack([out[c] for c in ("x", "vx", "y", "vy", *est.bias_columns)]),
                             dtype=float)
    if bias_var is None:
        bias_var = np.zeros((len(status), len(est.bias_columns)))
    var = np.ascontiguousarray(np.column_stack([np.column_stack([out["sx"], out["sy"]]) ** 2, bias_var]),
                               dtype=float)
    check = np.array([st == "ok" for st in status], dtype=bool) & np.isfinite(X).all(axis=1)
    ok = np.zeros(len(status), dtype=bool)
    smoothed_ok(check, X, var, np.ascontiguousarray(R, dtype=float), ax, ay, az2, bias_col, float(r2), float(gate2),
                stats, chi2, est.limits, make_scratch(X.shape[1], R.shape[1]), ok)
    for i in np.flatnonzero(check).tolist():
        status[i] = "ok" if ok[i] else "suspect"
    return status
