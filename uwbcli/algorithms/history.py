"""A tracking filter's per-epoch history, what a Rauch-Tung-Striebel smoother needs (smoother.py).

Kept as the filter kernels' own row arrays: one chunk of views per ``run`` / ``step`` call (t, dt, x^-, P^-,
x, P, status code, reset), no per-epoch Python object, so a whole log costs its rows (about 0.5 KB an epoch
for ekf-c). :class:`FilterStep` objects are built only when asked for (``TrackingFilter.history``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from uwbcli.algorithms.cv_model import cv_transition
from uwbcli.algorithms.epochs import STATUS_NAMES
from uwbcli.model.record import Record

FIELDS = ("t", "dt", "x_prior", "P_prior", "x", "P", "status", "reset")


class FilterStep(Record):
    """One epoch of a filter: enough to run a Rauch-Tung-Striebel smoother afterwards."""

    t: float
    dt: float
    F: np.ndarray
    x_prior: np.ndarray
    P_prior: np.ndarray
    x: np.ndarray
    P: np.ndarray
    status: str
    reset: bool = False  # a (re)initialisation: starts a new continuous segment

    def __init__(self, t: float, dt: float, F: np.ndarray, x_prior: np.ndarray, P_prior: np.ndarray, x: np.ndarray,
                 P: np.ndarray, status: str, reset: bool = False) -> None:
        self.t = t
        self.dt = dt
        self.F = F
        self.x_prior = x_prior
        self.P_prior = P_prior
        self.x = x
        self.P = P
        self.status = status
        self.reset = reset


class History:
    """The chunks of row arrays of a filter with ``dim_x`` states (see the module docstring)."""

    def __init__(self, dim_x: int) -> None:
        self.dim_x = dim_x
        self._chunks: list[tuple[np.ndarray, ...]] = []
        self._steps: list[FilterStep] = []

    def append(self, *rows: np.ndarray) -> None:
        """One chunk: t, dt (k,), x^-, P^-, x, P (k, n[, n]), status codes (k,), reset (k,) bool."""
        self._chunks.append(rows)

    def arrays(self) -> dict[str, np.ndarray]:
        """The history as arrays (``FIELDS``): views of the one chunk, or the chunks concatenated once (kept
        from then on, so a second read copies nothing)."""
        n = self.dim_x
        if not self._chunks:
            return dict(zip(FIELDS, (np.zeros(0), np.zeros(0), np.zeros((0, n)), np.zeros((0, n, n)),
                                     np.zeros((0, n)), np.zeros((0, n, n)), np.zeros(0, dtype=np.int64),
                                     np.zeros(0, dtype=bool))))
        if len(self._chunks) > 1:
            self._chunks = [tuple(np.concatenate(p) for p in zip(*self._chunks))]
        return dict(zip(FIELDS, self._chunks[0]))

    def stacked(self) -> dict[str, Any]:
        """:meth:`arrays` with F (N, n, n) and the status names (``TrackingFilter.history_arrays``)."""
        h: dict[str, Any] = dict(self.arrays())
        F = np.repeat(np.eye(self.dim_x)[None], len(h["t"]), axis=0)
        F[:, 0, 1] = F[:, 2, 3] = np.where(h["reset"], 0.0, h["dt"])
        h["F"] = F
        h["status"] = [STATUS_NAMES[s] for s in h["status"].tolist()]
        return h

    def steps(self) -> list[FilterStep]:
        """One :class:`FilterStep` per epoch (built on first read; the same objects on every read)."""
        steps, h = self._steps, self.arrays()
        for k in range(len(steps), len(h["t"])):
            reset = bool(h["reset"][k])
            steps.append(FilterStep(float(h["t"][k]), float(h["dt"][k]),
                                    cv_transition(0.0 if reset else float(h["dt"][k]), self.dim_x),
                                    h["x_prior"][k], h["P_prior"][k], h["x"][k], h["P"][k],
                                    STATUS_NAMES[int(h["status"][k])], reset))
        return steps
