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

Offline only: every smoothed estimate uses the epochs after it. No I/O. The backward pass over a segment is
one kernel on the stacked arrays (:func:`rts_segment`, compiled with numba when installed).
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
def rts_segment(F: np.ndarray, x_prior: np.ndarray, P_prior: np.ndarray, x: np.ndarray, P: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """The RTS backward pass over one continuous segment.

    ``F, P_prior, P`` (N, n, n), ``x_prior, x`` (N, n): F[k] and the prior at step k are those of the
    prediction from step k-1 to k (F[0] and the prior of the first step are not used). Returns x^s (N, n) and
    P^s (N, n, n).
    """
    xs = x.copy()
    Ps = P.copy()
    for k in range(len(x) - 2, -1, -1):
        # C = P_k F^T (P^-)^-1  <=>  C^T = (P^-)^-1 F P_k  (P^- symmetric positive definite)
        C = spd_solve(P_prior[k + 1], dot(F[k + 1], P[k])).T
        xs[k] = x[k] + dot(C, xs[k + 1] - x_prior[k + 1])  # x^s_k = x_k + C_k (x^s_k+1 - x^-_k+1)
        Pk = P[k] + dot(dot(C, Ps[k + 1] - P_prior[k + 1]), C.T)  # P^s_k = P_k + C_k (P^s_k+1 - P^-_k+1) C_k^T
        Ps[k] = (Pk + Pk.T) / 2
    return xs, Ps


def smooth_steps(steps: Sequence[Any]) -> tuple[np.ndarray, np.ndarray]:
    """x^s (N, n) and P^s (N, n, n) of every step, each segment (see :func:`segment_starts`) on its own."""
    if not steps:
        return np.zeros((0, 0)), np.zeros((0, 0, 0))
    F = np.array([s.F for s in steps], dtype=float)
    x_prior = np.array([s.x_prior for s in steps], dtype=float)
    P_prior = np.array([s.P_prior for s in steps], dtype=float)
    x = np.array([s.x for s in steps], dtype=float)
    P = np.array([s.P for s in steps], dtype=float)
    xs, Ps = x.copy(), P.copy()
    bounds = segment_starts(steps) + [len(steps)]
    for a, b in zip(bounds[:-1], bounds[1:]):
        xs[a:b], Ps[a:b] = rts_segment(np.ascontiguousarray(F[a:b]), np.ascontiguousarray(x_prior[a:b]),
                                       np.ascontiguousarray(P_prior[a:b]), np.ascontiguousarray(x[a:b]),
                                       np.ascontiguousarray(P[a:b]))
    return xs, Ps


def smooth_track(estimator: Any, rows: np.ndarray | None = None, causal: dict[str, Any] | None = None
                 ) -> dict[str, Any]:
    """The smoothed track of a filter that has processed its log: the causal filter's columns, with x, y,
    vx, vy, bias... and sx, sy (from P^s) smoothed; every other column (status, rejected, ...) is the causal
    one from ``causal`` (default: the steps' statuses).

    ``rows`` (n,): for each output row the index of its history step, -1 for a row without one (before the
    first fix: NaN); default one row per step.
    """
    steps = _history(estimator)
    xs, Ps = smooth_steps(steps)
    if rows is None:
        rows = np.arange(len(steps))
    rows = np.asarray(rows, dtype=int)
    n = len(rows)
    have = rows >= 0
    bias_names = list(getattr(estimator, "bias_columns", []))
    out: dict[str, Any] = {} if causal is None else dict(causal)

    def column(values: np.ndarray) -> np.ndarray:
        col = np.full(n, math.nan)
        col[have] = values[rows[have]]
        return col

    if len(steps):
        out["x"], out["vx"], out["y"], out["vy"] = (column(xs[:, i]) for i in range(4))
        for k, name in enumerate(bias_names):
            out[name] = column(xs[:, 4 + k])
        out["sx"] = column(np.sqrt(np.maximum(Ps[:, 0, 0], 0.0)))
        out["sy"] = column(np.sqrt(np.maximum(Ps[:, 2, 2], 0.0)))
    else:
        for name in ["x", "vx", "y", "vy", *bias_names, "sx", "sy"]:
            out[name] = np.full(n, math.nan)
    if causal is None:
        out["status"] = [steps[i].status if i >= 0 else "waiting_for_fix" for i in rows.tolist()]
    keys = ["x", "y"] + list(estimator.columns)
    return {k: out[k] for k in keys}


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
    causal = estimator.run(np.asarray(t, dtype=float), np.asarray(ranges, dtype=float))
    rows = step_rows(t, causal["status"], _history(estimator))
    return smooth_track(estimator, rows, causal)
