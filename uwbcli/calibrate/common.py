"""What the calibrate stage's modules share."""

from __future__ import annotations

import math


def finite_or_none(value: float) -> float | None:
    """A float for the calibration table's ``extra``: None where it is not finite (JSON has no NaN)."""
    value = float(value)
    return value if math.isfinite(value) else None
