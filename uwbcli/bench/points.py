"""Per-point mean-position errors, the figure quoted for static tests: for each surveyed reference point a log
labels (its ``point`` column, or ``--point-from-filename``), the horizontal distance between the mean of a
method's scored fixes there and the point's surveyed coordinates (site.json ``reference_points``).

One entry per point (JSON key ``point_errors`` of each method when the truth is the reference points)::

    {"P01": {"fixes": 590, "mean_x_m": 1.012, "mean_y_m": 0.987, "surveyed_x_m": 1.0, "surveyed_y_m": 1.0,
             "error_m": 0.0178}}

A point without a scored fix has ``fixes`` 0 and null mean and error. Entries of several logs pool by
weighting each mean with its fixes (:func:`pool_point_errors`), so a pooled error is the error of the mean over
every fix at the point.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import numpy as np

PointErrors = dict[str, dict[str, Any]]  # point -> {"fixes", "mean_x_m", "mean_y_m", ..., "error_m"}


def _entry(fixes: int, sx: float, sy: float, ref: Sequence[float]) -> dict[str, Any]:
    mx, my = (sx / fixes, sy / fixes) if fixes else (None, None)
    error = math.hypot(mx - float(ref[0]), my - float(ref[1])) if mx is not None and my is not None else None
    return {"fixes": int(fixes), "mean_x_m": mx, "mean_y_m": my, "surveyed_x_m": float(ref[0]),
            "surveyed_y_m": float(ref[1]), "error_m": error}


def point_errors(xy: np.ndarray, matched: np.ndarray, scored: np.ndarray, points: Sequence[str | None],
                 reference: Mapping[str, Sequence[float]]) -> PointErrors:
    """Per labelled point (sorted by id): ``xy`` (n, 2) every epoch's fix, ``matched`` (n,) the epochs with a
    truth, ``scored`` (matched,) the fixes the figures are over, ``points`` (n,) each epoch's label."""
    import numpy as np

    idx = np.flatnonzero(np.asarray(matched, dtype=bool))
    labels = np.asarray(list(points), dtype=object)[idx]
    use = np.asarray(scored, dtype=bool)
    out: PointErrors = {}
    for p in sorted({str(p) for p in labels if p is not None}):
        at = idx[(labels == p) & use]
        fixes = xy[at]
        out[p] = _entry(len(at), float(fixes[:, 0].sum()), float(fixes[:, 1].sum()), reference[p])
    return out


def pool_point_errors(entries: Sequence[PointErrors]) -> PointErrors:
    """Several logs' entries as one: each point's mean over every fix at it (means weighted by their fixes)."""
    sums: dict[str, list[Any]] = {}
    for entry in entries:
        for p, e in entry.items():
            s = sums.setdefault(p, [0, 0.0, 0.0, (e["surveyed_x_m"], e["surveyed_y_m"])])
            if e["fixes"]:
                s[0] += e["fixes"]
                s[1] += e["mean_x_m"] * e["fixes"]
                s[2] += e["mean_y_m"] * e["fixes"]
    return {p: _entry(n, sx, sy, ref) for p, (n, sx, sy, ref) in sorted(sums.items())}


def point_table(methods: Sequence[Any]) -> tuple[list[str], list[list[str]]]:
    """Headers and rows of the terminal / markdown table: a row per method (in the order given), a column per
    point, each cell the mean-position error in metres ("-" without a fix)."""
    names = sorted({p for m in methods for p in m.point_errors})
    rows = []
    for m in methods:
        cells = []
        for p in names:
            e = m.point_errors.get(p, {}).get("error_m")
            cells.append("-" if e is None else f"{e:.3f}")
        rows.append([m.name, *cells])
    return ["method", *names], rows
