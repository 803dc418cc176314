"""What the calibrate stage's modules share."""

from __future__ import annotations

import math

import numpy as np

from uwbcli.errors import UwbError


def finite_or_none(value: float) -> float | None:
    """A float for the calibration table's ``extra``: None where it is not finite (JSON has no NaN)."""
    value = float(value)
    return value if math.isfinite(value) else None


def time_order_once(t: np.ndarray, ranges: np.ndarray, tag: str, source: str | None) -> np.ndarray:
    """The time order of one tag's epochs (a stable argsort of ``t``); :class:`UwbError` when two epochs are one
    (the same time and the same ranges, NaN matching NaN): one log given twice (``walk.csv`` and ``walk.mcap``),
    whose samples would count twice."""
    order = np.argsort(t, kind="stable")
    ts, rs = t[order], ranges[order]
    same = np.flatnonzero((np.diff(ts) == 0) & np.all((rs[1:] == rs[:-1]) | (np.isnan(rs[1:]) & np.isnan(rs[:-1])),
                                                         axis=1))
    if len(same):
        raise UwbError(f"tag {tag}: {len(same)} epoch(s) appear twice (first at t={ts[same[0]]:.6f}): is one "
                       f"log given twice (e.g. walk.csv and walk.mcap)?", source=source)
    return order
