"""The median of a set of numbers, without the import ``np.median`` makes.

``np.median``'s NaN check asks ``np.ma.isMaskedArray``, which imports ``numpy.ma`` (about 10 ms: a tenth of a
short run's start-up beyond numpy itself). :func:`median` partitions as ``np.median`` does and adds the middle
value(s) the same way (from +0, then halved), so it returns the same bits.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from numpy.typing import ArrayLike


def median(values: ArrayLike) -> float:
    """``float(np.median(values))`` of the flattened values: NaN when there is none or any is NaN."""
    import numpy as np

    a = np.asarray(values, dtype=float).ravel()
    n = a.size
    if n == 0 or np.isnan(a).any():
        return float("nan")
    half = n // 2
    if n % 2:
        return 0.0 + float(np.partition(a, half)[half])  # np.median's mean adds from +0: -0.0 gives 0.0
    part = np.partition(a, (half - 1, half))
    return float((0.0 + part[half - 1] + part[half]) / 2.0)
