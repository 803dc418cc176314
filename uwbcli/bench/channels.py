"""How well a method estimated each channel's errors (selfcal's per-channel bias and scale-factor columns)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from uwbcli.model import CalibrationTable, RangeTable


def channel_errors(columns: Mapping[str, Any], table: RangeTable, truth: CalibrationTable,
                   applied: CalibrationTable | None = None) -> tuple[float, float, list[str]] | None:
    """Worst |estimated - true| bias and scale-factor error over the channels of a track with per-channel
    ``bias_<A>`` and ``scale_<A>`` columns (selfcal), each tag's last finite row, and the estimated channels
    ``truth`` lacks ("T0-A3"); None for other tracks (or when no estimated channel is in ``truth``). With
    ``applied`` (the calibration the method's ranges were compensated with, Eq. 5) the estimate is of what was
    left, so it is composed back: ``1 + s = (1 + s_applied)(1 + s_left)``, ``B = B_applied + (1 + s_applied)
    B_left``."""
    import numpy as np

    anchors = [k[len("scale_"):] for k in columns if k.startswith("scale_") and f"bias_{k[len('scale_'):]}" in columns]
    if not anchors:
        return None
    tags = np.asarray(table.tags, dtype=object)
    worst_b = worst_s = -1.0
    lacking: list[str] = []
    for tag in dict.fromkeys(table.tags):
        rows = np.flatnonzero(tags == tag)
        for a in anchors:
            true = truth.lookup(tag, a)
            b = np.asarray(columns[f"bias_{a}"], dtype=float)[rows]
            sf = np.asarray(columns[f"scale_{a}"], dtype=float)[rows]
            ok = np.isfinite(b) & np.isfinite(sf)
            if not ok.any():
                continue
            if true is None:
                lacking.append(f"{tag}-{a}")
                continue
            est_b, est_s = float(b[ok][-1]), float(sf[ok][-1])
            done = applied.lookup(tag, a) if applied is not None else None
            if done is not None:
                est_b = done.bias_m + (1.0 + done.scale_factor_error) * est_b
                est_s = (1.0 + done.scale_factor_error) * (1.0 + est_s) - 1.0
            worst_b = max(worst_b, abs(est_b - true.bias_m))
            worst_s = max(worst_s, abs(est_s - true.scale_factor_error))
    return (worst_b, worst_s, lacking) if worst_b >= 0 else None
