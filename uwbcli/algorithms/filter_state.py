"""A tracking filter's state as numpy, FilterPy style: ``t``, ``x``, ``P`` (copies; assigning them sets the
state), ``y``, ``S`` (the last update's innovation and its covariance, made on first read; empty after a
predict-only epoch) and the history views. :class:`~uwbcli.algorithms.tracking.TrackingFilter` mixes it in."""

from __future__ import annotations

from abc import abstractmethod
from typing import Any

import numpy as np

from uwbcli.algorithms.epochs import T
from uwbcli.algorithms.history import FilterStep, History


class FilterState:
    """The state accessors of a tracking filter (the attributes are set by TrackingFilter.__init__)."""

    dim_x: int
    initialized: bool
    _x: np.ndarray
    _P: np.ndarray
    _clock: np.ndarray
    _last: tuple[np.ndarray, np.ndarray, np.ndarray] | None
    _y: np.ndarray
    _S: np.ndarray
    _history: History

    @abstractmethod
    def _innovation(self, x: np.ndarray, P: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(y, S) of the ranges kept by an update from the prior (x, P) with ranges z."""

    # ------------------------------------------------------------------ state as numpy (FilterPy style)
    @property
    def t(self) -> float | None:
        """The filter time (None before the first fix)."""
        return float(self._clock[T]) if self.initialized else None

    @property
    def x(self) -> np.ndarray:
        return self._x.copy()

    @x.setter
    def x(self, value: Any) -> None:
        self._x = np.array(value, dtype=float).reshape(self.dim_x)

    @property
    def P(self) -> np.ndarray:
        return self._P.copy()

    @P.setter
    def P(self, value: Any) -> None:
        P = np.array(value, dtype=float).reshape(self.dim_x, self.dim_x)
        self._P = (P + P.T) / 2

    def _make_innovation(self) -> None:
        if self._last is not None:
            self._y, self._S = self._innovation(*self._last)
            self._last = None

    @property
    def y(self) -> np.ndarray:
        self._make_innovation()
        return self._y

    @y.setter
    def y(self, value: Any) -> None:
        self._make_innovation()
        self._y = np.asarray(value, dtype=float).reshape(-1)

    @property
    def S(self) -> np.ndarray:
        self._make_innovation()
        return self._S

    @S.setter
    def S(self, value: Any) -> None:
        self._make_innovation()
        self._S = np.asarray(value, dtype=float)

    def _no_innovation(self) -> None:
        self._last, self._y, self._S = None, np.zeros(0), np.zeros((0, 0))

    # ------------------------------------------------------------------ history
    @property
    def history(self) -> list[FilterStep]:
        """One :class:`FilterStep` per epoch from the first fix on (built from the row arrays on first read)."""
        return self._history.steps()

    def smoother_arrays(self) -> dict[str, np.ndarray]:
        """The history as arrays (views, no copy): t, dt (N,), x_prior, x (N, n), P_prior, P (N, n, n), status
        codes (``epochs.STATUS_NAMES``), reset (N,) bool."""
        return self._history.arrays()

    def history_arrays(self) -> dict[str, Any]:
        """The history stacked: t, dt (N,), F, P_prior, P (N, n, n), x_prior, x (N, n), status, reset."""
        return self._history.stacked()
