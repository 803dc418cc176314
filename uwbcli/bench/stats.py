"""Horizontal error statistics, named in one place (as evo's ``StatisticsType``) so every report agrees.

Definitions (``e`` = horizontal errors, metres, of the scored epochs that have a fix):

* ``rmse_m`` = sqrt(mean(e^2)); ``mean_m``, ``median_m``, ``std_m`` (population), ``max_m`` as usual;
* ``p95_m`` = the 95th percentile of e (numpy's linear interpolation between order statistics);
* ``cep50_m`` / ``cep95_m``: circular error probable, the radius of the circle around the truth holding
  50 % / 95 % of the fixes, i.e. the 50th / 95th percentile of e (so ``cep50_m == median_m`` and
  ``cep95_m == p95_m`` by definition; both names are kept because both are in common use);
* ``epochs`` = epochs scored (estimates with a truth to compare to); ``fix_share`` = share of those with a
  fix (finite x and y); the error statistics are over the fixes only.
"""

from __future__ import annotations

from enum import Enum
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np


class Stat(str, Enum):
    """Every per-method figure of a bench report; the value is the stable JSON key."""

    EPOCHS = "epochs"
    FIX_SHARE = "fix_share"
    RMSE = "rmse_m"
    MEAN = "mean_m"
    MEDIAN = "median_m"
    STD = "std_m"
    P95 = "p95_m"
    MAX = "max_m"
    CEP50 = "cep50_m"
    CEP95 = "cep95_m"
    TIME_PER_EPOCH = "time_per_epoch_us"
    CRLB = "crlb_rmse_m"
    PCRLB = "pcrlb_rmse_m"

    def __str__(self) -> str:
        return self.value


# the statistics computed from the errors alone (error_stats); the others come from timing and the bound
ERROR_STATS: tuple[Stat, ...] = (Stat.EPOCHS, Stat.FIX_SHARE, Stat.RMSE, Stat.MEAN, Stat.MEDIAN, Stat.STD,
                                 Stat.P95, Stat.MAX, Stat.CEP50, Stat.CEP95)
ALL_STATS: tuple[Stat, ...] = tuple(Stat)
# optional per-method figures: in a report only when some method has them (then every method gets the key)
REJECTED = "rejected"  # ranges a robust method or a gated filter rejected over the log
CHANNEL_BIAS_MAX = "channel_bias_max_m"  # |estimated - true| bias, worst channel (needs the channels' truth)
CHANNEL_SCALE_MAX = "channel_scale_max"  # |estimated - true| scale-factor error, worst channel
OPTIONAL_KEYS: tuple[str, ...] = (REJECTED, CHANNEL_BIAS_MAX, CHANNEL_SCALE_MAX)
OPTIONAL_LABELS: dict[str, str] = {REJECTED: "rejected", CHANNEL_BIAS_MAX: "chan B err m",
                                   CHANNEL_SCALE_MAX: "chan dSF err"}
# the figures a --fail-above gate may test (any numeric per-method figure)
GATEABLE: tuple[str, ...] = tuple(s.value for s in Stat) + OPTIONAL_KEYS

STAT_LABELS: dict[Stat, str] = {
    Stat.EPOCHS: "epochs", Stat.FIX_SHARE: "fix %", Stat.RMSE: "RMSE m", Stat.MEAN: "mean m",
    Stat.MEDIAN: "median m", Stat.STD: "std m", Stat.P95: "p95 m", Stat.MAX: "max m", Stat.CEP50: "CEP50 m",
    Stat.CEP95: "CEP95 m", Stat.TIME_PER_EPOCH: "us/epoch", Stat.CRLB: "CRLB m", Stat.PCRLB: "PCRLB m",
}


def error_stats(errors: "np.ndarray") -> dict[Stat, float]:
    """Statistics of one method's horizontal errors over the scored epochs (NaN = scored but no fix).

    With no fix at all the error figures are NaN (reported as null in JSON).
    """
    import numpy as np

    e = np.asarray(errors, dtype=float).ravel()
    scored = e.size
    fixed = e[np.isfinite(e)]
    out: dict[Stat, float] = {Stat.EPOCHS: float(scored),
                              Stat.FIX_SHARE: float(fixed.size / scored) if scored else float("nan")}
    if fixed.size == 0:
        for s in ERROR_STATS[2:]:
            out[s] = float("nan")
        return out
    p50, p95 = np.percentile(fixed, [50.0, 95.0])
    out[Stat.RMSE] = float(np.sqrt(np.mean(fixed ** 2)))
    out[Stat.MEAN] = float(np.mean(fixed))
    out[Stat.MEDIAN] = float(p50)
    out[Stat.STD] = float(np.std(fixed))
    out[Stat.P95] = float(p95)
    out[Stat.MAX] = float(np.max(fixed))
    out[Stat.CEP50] = float(p50)
    out[Stat.CEP95] = float(p95)
    return out


def parse_gate(text: str) -> tuple[str, float]:
    """``METRIC=VALUE`` -> (metric, value); ValueError with a readable message otherwise."""
    name, sep, value = text.partition("=")
    name = name.strip()
    if not sep:
        raise ValueError(f"{text!r} is not METRIC=VALUE (e.g. rmse_m=0.5)")
    if name not in GATEABLE:
        raise ValueError(f"unknown metric {name!r} (known: {', '.join(GATEABLE)})")
    try:
        limit = float(value)
    except ValueError:
        raise ValueError(f"{value!r} is not a number in {text!r}") from None
    return name, limit
