"""The integrity test every fix passes before it may be called ``ok`` (the contract in docs/algorithms.md).

Two parts, both vectorised over epochs:

* **Consistency** (where the ranges over-determine the fix): the post-fit range residuals e_i = r_i - h_i(x^)
  of the ranges the method used, normalised by the test's sigma, give the statistic
  ``T = sum_i e_i^2 / sigma_t^2``, chi-square with ``dof = ranges - unknowns`` degrees of freedom under the
  model. ``T > chi2_isf(alpha, dof)`` fails the fix. ``sigma_t`` (:meth:`IntegrityLimits.test_sigma`) is the
  sigma of a range's error about the model: on uncalibrated ranges ``max(range_sigma, sigma_floor_m)``, the
  floor keeping the unmodelled channel biases of a real log (0.1-0.3 m on DW1000 kits) from failing good
  fixes, while a wrong minimum or an absurd range leaves residuals of metres; on ranges a calibration table
  was applied to (every channel) those biases are gone, and ``sigma_t = sqrt(range_sigma^2 + s_c^2)``, s_c what
  the table leaves (``calibrated_sigma_m``; channel_sigma.py's, 0.05 m): 0.11 m, where the floor's 0.25 m let
  NLOS faults of 0.5-1.5 m pass (the calibrated fault sweep of docs/algorithms.md). With no redundancy
  (dof = 0) only the plausibility part applies.
* **Plausibility**: the position within the anchors' bounding box grown by a margin, every bias within
  ``max_bias_m``, every scale-factor error within ``max_scale_error``, and the common bias that one epoch's
  fix estimates (ILS-C) within ``max_common_bias_m``: it is the mean of the channels' biases (0.05-0.33 m on
  the LIAS logs, 0.2-0.6 m per channel in Table 1), so a larger one is a range fault absorbed by the bias
  unknown (a lone near-zero range on 4 anchors drew it to -1.1 to -1.7 m with the fix 2.4-3.7 m off). On
  calibrated ranges the table took the channels' biases out, so the common bias is zero but for the noise:
  :func:`zero_bias` tests it against its own sigma, the one redundancy the table gives a fix on three ranges
  (ILS-C on the paper's 3 anchors with 20 % NLOS: 23 % of its ok fixes beyond 3 sigma, 93 of them > 1 m).
* **Verifiability** (:func:`uwbcli.algorithms.raim.verified`, the final status only): the ranges used must
  vouch for the fix by RAIM's horizontal protection level (the largest position error one range fault can
  cause while passing the consistency test). A fix that excluded k ranges held k faults: it needs k + 1 spare
  ranges left (to find k faults and still see one more takes 2k + 1; with fewer, another choice of k explains
  the epoch as well) and the protection level within ``alert_limit_m`` (a 10 m spike on 4 anchors, rejected,
  left ILS-C's 3 ranges 1.6 m off, ok; with 3 of 4 ranges left ILS picked the wrong 3 and was 3.2 m off, ok).
  A fix that excluded none needs its protection level within ``protection_limit_m`` where it used 4 or more
  ranges (a near-zero range that ILS-C's bias absorbed left it 2-2.4 m off with small residuals, ok: its
  protection level was 2.7-3.1 m), on calibrated ranges 3 or more (ILS-C's through its zero-bias test); on 3 or 4
  ranges (2D) the fix must not lie beyond the line of two of their
  anchors, on the far side from the others, by more than half the ambiguity distance
  (:func:`uwbcli.algorithms.raim.mirror_ambiguous`): its mirror image there fits the same ranges with a
  positive (NLOS) fault on each other range as well (the paper's room with one NLOS range in five left ok
  fixes up to 11 m off); on 5 or more ranges of which it used 4, the same where it excluded the others as too
  short and they are not too short at the mirror (:func:`uwbcli.algorithms.raim.short_exclusion_mirror`).

A fix that fails either gets status ``suspect`` (``STATUS_SUSPECT``): its numbers are still written (a user
may want to see them) but scripts that keep ``status == ok`` drop it, and the filters never (re)start on it.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import TYPE_CHECKING

from uwbcli.model.record import FrozenRecord

if TYPE_CHECKING:
    import numpy as np

STATUS_SUSPECT = "suspect"  # the fix failed its integrity test (consistency or plausibility)

ALPHA = 1e-3  # false-alarm probability of the consistency test per fix, under the model
SIGMA_FLOOR_M = 0.25  # the consistency test's sigma is at least this (m): uncalibrated channel biases pass
MARGIN_M = 3.0  # a position may lie this far outside the anchors' bounding box (m) ...
MARGIN_SHARE = 0.5  # ... or this share of the box's longer side, whichever is larger
MAX_BIAS_M = 2.0  # |bias| above this (per channel, or a filter's bias state) is not a UWB channel bias (m)
MAX_COMMON_BIAS_M = 1.0  # |common bias| of one epoch's fix (ILS-C) above this is not the channels' mean bias (m)
ALERT_LIMIT_M = 1.0  # after excluding a range, RAIM's protection level of the fix must be within this (m)
PROTECTION_LIMIT_M = 2.0  # a fix that excluded nothing, on 4+ ranges (calibrated 3+): its protection level within (m)
MAX_SCALE_ERROR = 0.2  # |scale-factor error| above this is not a UWB channel (Table 1: 0.007-0.051)
# How far a calibrated channel's bias may move between the table's session and the log's (1 sigma, m): a table is
# fitted on one session (reference points) and applied to others. lias-static's table left the LIAS dynamic
# sessions' channels up to 0.26 m of bias (ekf-ec's bias states, 24 channels, fast and mid), which a test at the
# table's own 0.05 m failed (restarts: ekf-ec+rts 0.049 -> 0.080 m); at hypot(0.05, 0.1) = 0.11 m its 3.3-sigma
# bound is 0.37 m, while a blocked anchor's excess drives the bias state to 0.9-1.5 m
CALIBRATION_DRIFT_M = 0.1


class IntegrityLimits(FrozenRecord):
    """The integrity test's thresholds (documented defaults; ``uwb localize`` options set them)."""

    alpha: float = ALPHA
    sigma_floor_m: float = SIGMA_FLOOR_M
    margin_m: float = MARGIN_M
    margin_share: float = MARGIN_SHARE
    max_bias_m: float = MAX_BIAS_M
    max_scale_error: float = MAX_SCALE_ERROR
    max_common_bias_m: float = MAX_COMMON_BIAS_M
    alert_limit_m: float = ALERT_LIMIT_M
    protection_limit_m: float = PROTECTION_LIMIT_M
    swap_check: bool = True  # the log's swap test (uwbcli/localize/swapcheck.py: localize and bench run it)
    # the range error (m) a calibration table applied to every channel left (the localize stage sets it where it
    # applied one: localize/methods.estimator_tuning): the test's sigma is sqrt(range_sigma^2 + it^2); None: floor
    calibrated_sigma_m: float | None = None
    calibration_drift_m: float = CALIBRATION_DRIFT_M  # a filter's bias states on calibrated ranges: bias_state_sigma

    def __init__(self, alpha: float = ALPHA, sigma_floor_m: float = SIGMA_FLOOR_M, margin_m: float = MARGIN_M,
                 margin_share: float = MARGIN_SHARE, max_bias_m: float = MAX_BIAS_M,
                 max_scale_error: float = MAX_SCALE_ERROR, max_common_bias_m: float = MAX_COMMON_BIAS_M,
                 alert_limit_m: float = ALERT_LIMIT_M, protection_limit_m: float = PROTECTION_LIMIT_M,
                 swap_check: bool = True, calibrated_sigma_m: float | None = None,
                 calibration_drift_m: float = CALIBRATION_DRIFT_M) -> None:
        self._init(alpha=alpha, sigma_floor_m=sigma_floor_m, margin_m=margin_m, margin_share=margin_share,
                   max_bias_m=max_bias_m, max_scale_error=max_scale_error, max_common_bias_m=max_common_bias_m,
                   alert_limit_m=alert_limit_m, protection_limit_m=protection_limit_m, swap_check=swap_check,
                   calibrated_sigma_m=calibrated_sigma_m, calibration_drift_m=calibration_drift_m)

    def test_sigma(self, range_sigma_m: float) -> float:
        """The consistency test's sigma (module text): on calibrated ranges (``calibrated_sigma_m`` set) the
        noise and what the table left, ``sqrt(range_sigma^2 + calibrated_sigma^2)``; else the method's range
        sigma, at least ``sigma_floor_m`` (the channels' biases the ranges still carry)."""
        if self.calibrated_sigma_m is not None:
            return math.hypot(float(range_sigma_m), self.calibrated_sigma_m)
        return max(float(range_sigma_m), self.sigma_floor_m)

    def bias_state_sigma(self) -> float:
        """On calibrated ranges, the sigma about zero a filter's bias state may hold (epochs.table_biases): what the
        table leaves and the channel's drift since its session, ``hypot(calibrated_sigma, calibration_drift)``
        (0.11 m by default); NaN uncalibrated."""
        if self.calibrated_sigma_m is None:
            return math.nan
        return math.hypot(self.calibrated_sigma_m, self.calibration_drift_m)


def chi2_survival(x: float, dof: int) -> float:
    """P(X > x) for X chi-square with a whole ``dof`` >= 1: the closed form of the regularised upper incomplete
    gamma Q(dof/2, x/2) for whole and half-whole shapes (pure Python: a fix does not load scipy.special)."""
    y = 0.5 * x
    if y <= 0.0:
        return 1.0
    if dof % 2 == 0:  # Q(m, y) = e^-y sum_{i<m} y^i / i!
        term, total = 1.0, 1.0
        for i in range(1, dof // 2):
            term *= y / i
            total += term
        return math.exp(-y) * total
    # Q(m + 1/2, y) = erfc(sqrt y) + e^-y sum_{i=1..m} y^(i-1/2) / Gamma(i + 1/2)
    term, total = 1.0 / math.gamma(1.5) * math.sqrt(y), 0.0
    for i in range(1, dof // 2 + 1):
        total += term
        term *= y / (i + 0.5)
    return math.erfc(math.sqrt(y)) + math.exp(-y) * total


@lru_cache(maxsize=256)
def chi2_threshold(dof: int, alpha: float) -> float:
    """The (1 - alpha) quantile of chi-square with ``dof`` degrees of freedom (inf for dof <= 0): the root of
    ``chi2_survival(x, dof) = alpha`` by bisection to the last bit (scipy's ``chdtri`` to ~1e-14)."""
    if dof <= 0:
        return float("inf")
    if not 0.0 < alpha < 1.0:
        return float("inf") if alpha <= 0.0 else 0.0
    lo, hi = 0.0, float(max(dof, 1))
    while chi2_survival(hi, dof) > alpha:
        lo, hi = hi, 2.0 * hi
    while True:
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            return hi
        if chi2_survival(mid, dof) > alpha:
            lo = mid
        else:
            hi = mid


def consistent(residuals: np.ndarray, used: np.ndarray, unknowns: int, range_sigma_m: float,
               limits: IntegrityLimits) -> np.ndarray:
    """Per epoch (n,): True where the post-fit residuals (n, m) of the ``used`` ranges (n, m bool) pass the
    chi-square test with ``ranges - unknowns`` degrees of freedom; epochs without redundancy pass."""
    import numpy as np

    sigma = limits.test_sigma(range_sigma_m)
    e = np.where(used, np.nan_to_num(residuals), 0.0) / sigma
    T = np.einsum("nm,nm->n", e, e)
    dof = used.sum(axis=1) - unknowns
    thresholds = np.array([chi2_threshold(int(d), limits.alpha) for d in range(int(dof.max(initial=0)) + 1)])
    return np.where(dof > 0, T <= thresholds[np.maximum(dof, 0)], True)


def zero_bias(bias: np.ndarray, variance: np.ndarray, range_sigma_m: float, limits: IntegrityLimits) -> np.ndarray:
    """Per epoch (n,): True where the common bias b (n,) of a fix on calibrated ranges is zero within the
    test, ``b^2 / (v sigma_t^2) <= chi2_isf(alpha, 1)``, ``v`` (n,) its entry of ``(H^T W H)^-1`` (the bias's
    variance per unit range variance), sigma_t the test's sigma. A NaN variance (no estimate) passes."""
    import numpy as np

    sigma = limits.test_sigma(range_sigma_m)
    with np.errstate(invalid="ignore"):
        return ~(np.square(bias) > chi2_threshold(1, limits.alpha) * variance * sigma ** 2)


def site_box(anchors: np.ndarray, limits: IntegrityLimits) -> tuple[float, float, float, float]:
    """(x_min, x_max, y_min, y_max) a plausible position lies in: the anchors' box grown by the margin."""
    lo = anchors[:, :2].min(axis=0)
    hi = anchors[:, :2].max(axis=0)
    margin = max(limits.margin_m, limits.margin_share * float((hi - lo).max()))
    return float(lo[0] - margin), float(hi[0] + margin), float(lo[1] - margin), float(hi[1] + margin)


def plausible(x: np.ndarray, y: np.ndarray, box: tuple[float, float, float, float],
              limits: IntegrityLimits, biases: np.ndarray | None = None,
              scale_errors: np.ndarray | None = None, common_bias: np.ndarray | None = None) -> np.ndarray:
    """Per epoch: True where the position is inside ``box`` and every bias (n,) or (n, k), scale-factor
    error and common bias (n,) is within its limit. NaN positions are not plausible."""
    import numpy as np

    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    ok = (x >= box[0]) & (x <= box[1]) & (y >= box[2]) & (y <= box[3])
    for values, limit in ((biases, limits.max_bias_m), (scale_errors, limits.max_scale_error),
                          (common_bias, limits.max_common_bias_m)):
        if values is not None:
            v = np.abs(np.asarray(values, dtype=float)).reshape(len(x), -1)
            ok &= ~(v > limit).any(axis=1)  # NaN (a channel without an estimate) does not fail
    return ok
