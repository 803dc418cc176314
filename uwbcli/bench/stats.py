"""Horizontal error statistics, named in one place (as evo's ``StatisticsType``) so every report agrees.

Definitions (``e`` = horizontal errors, metres, of the scored epochs that have a fix):

* ``rmse_m`` = sqrt(mean(e^2)); ``mean_m``, ``median_m``, ``std_m`` (population), ``max_m`` as usual;
* ``p95_m`` = the 95th percentile of e (numpy's linear interpolation between order statistics);
* ``cep50_m`` / ``cep95_m``: circular error probable, the radius of the circle around the truth holding
  50 % / 95 % of the fixes, i.e. the 50th / 95th percentile of e (so ``cep50_m == median_m`` and
  ``cep95_m == p95_m`` by definition; both names are kept because both are in common use);
* ``epochs`` = epochs with a truth to compare to; ``fix_share`` = share of those with a fix (finite x and
  y); the error statistics are over the **scored fixes**: by default the fixes whose status is ``ok`` (what a
  script keeping ``status == ok`` keeps), with ``scoring="all"`` every fix;
* ``ok_fixes`` / ``suspect_fixes`` / ``other_fixes``: of those epochs, the fixes with status ``ok``, the epochs
  with status ``suspect`` (failed the integrity test), and the fixes with any other status (predicted, gated,
  reinitialised, ...); ``max_ok_error_m`` = the largest error among the ``ok`` fixes, whatever is scored;
* ``crlb_undefined`` = scored fixes at which the method's own bound is not finite (too few ranges for its
  unknowns, a singular geometry): ``crlb_rmse_m`` is the RMS over the others;
* honest sigmas (optional: a method with ``sx``, ``sy`` columns, a truth with both axes: a trajectory or the
  reference points, not a path), over the ``ok`` fixes with a finite sigma, whatever is scored: each fix's
  ``r = max(|ex| / sx, |ey| / sy)`` (:func:`sigma_ratios`); ``sigma_beyond3_share`` = the share with
  ``r > 3`` (an axis error beyond 3 of its own sigma), ``sigma_ratio_median`` = the median of ``r``. Each
  axis' marginal is N(0, s^2) under honest Gaussian sigmas, so the share is at most 2 x 0.27 % = 0.54 %
  (:data:`HONEST_BEYOND3_SHARE`, the union bound, whatever the x-y correlation) and the median lies
  between 0.674 (x and y fully correlated) and 1.052 (independent: (2 Phi(c) - 1)^2 = 1/2; Sidak's
  inequality makes it the largest).
"""

from __future__ import annotations

from enum import Enum
from typing import TYPE_CHECKING, Literal, get_args

from uwbcli.model.median import median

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
    CRLB_UNDEFINED = "crlb_undefined"
    OK_FIXES = "ok_fixes"
    SUSPECT_FIXES = "suspect_fixes"
    OTHER_FIXES = "other_fixes"
    MAX_OK_ERROR = "max_ok_error_m"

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
SIGMA_BEYOND3 = "sigma_beyond3_share"  # ok fixes with |ex| > 3 sx or |ey| > 3 sy, share (needs sx, sy, axis truth)
SIGMA_RATIO_MEDIAN = "sigma_ratio_median"  # median over the ok fixes of max(|ex| / sx, |ey| / sy)
HONEST_BEYOND3_SHARE = 0.0054  # at most, under honest Gaussian sigmas: 2 x P(|N(0, 1)| > 3) = 2 x 0.27 %
SIGMA_KEYS: tuple[str, ...] = (SIGMA_BEYOND3, SIGMA_RATIO_MEDIAN)
OPTIONAL_KEYS: tuple[str, ...] = SIGMA_KEYS + (REJECTED, CHANNEL_BIAS_MAX, CHANNEL_SCALE_MAX)
OPTIONAL_LABELS: dict[str, str] = {REJECTED: "rejected", CHANNEL_BIAS_MAX: "chan B err m",
                                   CHANNEL_SCALE_MAX: "chan dSF err", SIGMA_BEYOND3: "ok >3sig %",
                                   SIGMA_RATIO_MEDIAN: "ok |e|/sig"}
# the figures a --fail-above gate may test (any numeric per-method figure)
GATEABLE: tuple[str, ...] = tuple(s.value for s in Stat) + OPTIONAL_KEYS

STAT_LABELS: dict[Stat, str] = {
    Stat.EPOCHS: "epochs", Stat.FIX_SHARE: "fix %", Stat.RMSE: "RMSE m", Stat.MEAN: "mean m",
    Stat.MEDIAN: "median m", Stat.STD: "std m", Stat.P95: "p95 m", Stat.MAX: "max m", Stat.CEP50: "CEP50 m",
    Stat.CEP95: "CEP95 m", Stat.TIME_PER_EPOCH: "us/epoch", Stat.CRLB: "CRLB m", Stat.PCRLB: "PCRLB m",
    Stat.CRLB_UNDEFINED: "no CRLB", Stat.OK_FIXES: "ok", Stat.SUSPECT_FIXES: "suspect",
    Stat.OTHER_FIXES: "other non-ok", Stat.MAX_OK_ERROR: "max ok m",
}
COUNT_STATS: tuple[Stat, ...] = (Stat.EPOCHS, Stat.CRLB_UNDEFINED, Stat.OK_FIXES, Stat.SUSPECT_FIXES,
                                 Stat.OTHER_FIXES)  # integers in the JSON

Scoring = Literal["ok", "all"]  # which fixes are scored: status ok (the default), or every fix
SCORINGS: tuple[str, ...] = get_args(Scoring)


def error_stats(errors: np.ndarray, scored: np.ndarray | None = None) -> dict[Stat, float]:
    """Statistics of one method's horizontal errors over the matched epochs (NaN = matched but no fix);
    ``scored`` (bool, same length) selects the fixes the error figures are over (default: every fix).

    With no scored fix the error figures are NaN (reported as null in JSON).
    """
    import numpy as np

    e = np.asarray(errors, dtype=float).ravel()
    epochs = e.size
    finite = np.isfinite(e)
    use = finite if scored is None else finite & np.asarray(scored, dtype=bool).ravel()
    fixed = e[use]
    out: dict[Stat, float] = {Stat.EPOCHS: float(epochs),
                              Stat.FIX_SHARE: float(finite.sum() / epochs) if epochs else float("nan")}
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


def sigma_ratios(axis_errors: np.ndarray, sx: np.ndarray, sy: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """Each fix's error in its own sigmas, ``max(|ex| / sx, |ey| / sy)``, at the ``ok`` fixes with a finite
    sigma on both axes (a sigma of 0 with an error: inf); NaN at the others (no fix, not ok, no sigma)."""
    import numpy as np

    e = np.abs(np.asarray(axis_errors, dtype=float))
    s = np.column_stack([np.asarray(sx, dtype=float), np.asarray(sy, dtype=float)])
    use = np.asarray(ok, dtype=bool) & np.isfinite(e).all(axis=1) & np.isfinite(s).all(axis=1) & (s >= 0).all(axis=1)
    out = np.full(len(e), np.nan)
    if use.any():
        with np.errstate(divide="ignore", invalid="ignore"):
            z = np.where(e[use] == 0.0, 0.0, e[use] / s[use])  # 0 / 0: no error, within any sigma
        out[use] = z.max(axis=1)
    return out


def sigma_stats(ratios: np.ndarray) -> dict[str, float]:
    """``sigma_beyond3_share`` and ``sigma_ratio_median`` over the finite entries of :func:`sigma_ratios`'
    result (inf counts: beyond 3); NaN when there is none."""
    import numpy as np

    r = np.asarray(ratios, dtype=float)
    r = r[~np.isnan(r)]
    if r.size == 0:
        return {SIGMA_BEYOND3: float("nan"), SIGMA_RATIO_MEDIAN: float("nan")}
    return {SIGMA_BEYOND3: float(np.mean(r > 3.0)), SIGMA_RATIO_MEDIAN: median(r)}


def parse_gate(text: str) -> tuple[str, float]:
    """``METRIC=VALUE`` -> (metric, value); ValueError with a readable message otherwise."""
    name, sep, value = text.partition("=")
    name = name.strip()
    if not sep:
        raise ValueError(f"{text!r} is not METRIC=VALUE (e.g. rmse_m=0.5)")
    if name not in GATEABLE:
        raise ValueError(f"unknown metric {name!r} (known: {', '.join(GATEABLE)})")
    from uwbcli.model.numbers import parse_finite

    try:
        limit = parse_finite(value)
    except ValueError as err:
        raise ValueError(f"{err} in {text[:60]!r}") from None
    return name, limit
