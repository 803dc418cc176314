"""What the site says about the ranges: a robust fix per epoch and each channel's residuals against it.

The fix is the robust ILS of ``uwb localize --algo ils`` (Huber IRLS with a consensus restart) on the
calibrated horizontal ranges, with a common bias unknown per epoch (ILS-C) when the site has at least
:data:`BIAS_FROM_ANCHORS` anchors; with fewer, a per-epoch bias would eat the redundancy that the checks need, so
one common bias for the whole log is subtracted first: the one (on a grid over :data:`BIAS_RANGE_M`) that
gives the smallest median absolute residual (an uncalibrated DW1000 reads every range about 0.3-0.6 m long).
A residual is the measured range minus the fix's distance to the anchor (minus the common bias). Per channel:

- **offset**: the median residual; beyond :data:`OFFSET_M` the anchor's surveyed position (or the channel's
  bias: calibrate first) disagrees with the other anchors';
- **outliers**: residuals further than max(:data:`OUTLIER_M`, :data:`OUTLIER_SIGMAS` sigma) from the median,
  sigma the residuals' MAD scale, plus near-zero ranges (below :data:`NEAR_ZERO_M`);
- **NLOS-like excess**: a positive tail: residuals above median + max(3 sigma, :data:`EXCESS_FLOOR_M`) at
  least :data:`EXCESS_SHARE` of the channel's and :data:`EXCESS_RATIO` times those as far below the median
  (a blocked path only adds length);
- **swapped anchors**: the median absolute residual with two anchors' positions exchanged, on up to
  :data:`SWAP_EPOCHS` epochs; a pair is called swapped when the exchange cuts it to under :data:`SWAP_GAIN`
  of the site's (and the site's is above :data:`SWAP_MIN_M`). An exchange that keeps every anchor-anchor
  distance (within :data:`SYMMETRY_M`: a mirror symmetry of the layout, as the paper's isosceles A0-A1-A2)
  cannot be told from any range and is listed as untestable.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import numpy as np

BIAS_FROM_ANCHORS = 5
OFFSET_M = 0.5
OUTLIER_M = 1.0
OUTLIER_SIGMAS = 6.0
NEAR_ZERO_M = 0.2
EXCESS_SIGMAS = 3.0
EXCESS_FLOOR_M = 0.3  # an NLOS path is longer by decimetres at least
EXCESS_SHARE = 0.02
EXCESS_RATIO = 4.0
SWAP_EPOCHS = 400
SYMMETRY_M = 0.05  # an exchange that keeps every anchor-anchor distance within this is a symmetry of the layout
BIAS_RANGE_M = (-1.0, 2.0)
BIAS_STEP_M = 0.25
BIAS_TOLERANCE_M = 0.005
SWAP_GAIN = 0.7
SWAP_MIN_M = 0.05


@dataclass
class ChannelResiduals:
    """One channel's residual statistics (metres) against the per-epoch robust fixes."""

    tag: str
    anchor: str
    residuals: int  # ranges with a fix
    offset_m: float  # median residual
    sigma_m: float  # MAD scale
    outliers: int
    excess_high: int  # residuals above median + max(3 sigma, EXCESS_FLOOR_M)
    excess_low: int  # below median - the same

    @property
    def outlier_share(self) -> float:
        return self.outliers / self.residuals if self.residuals else 0.0

    @property
    def nlos_like(self) -> bool:
        n = max(self.residuals, 1)
        return self.excess_high / n >= EXCESS_SHARE and self.excess_high >= EXCESS_RATIO * (self.excess_low + 1)

    def as_dict(self) -> dict[str, Any]:
        return {"tag": self.tag, "anchor": self.anchor, "residuals": self.residuals,
                "offset_m": round(self.offset_m, 4), "sigma_m": round(self.sigma_m, 4), "outliers": self.outliers,
                "outlier_share": round(self.outlier_share, 5), "excess_high": self.excess_high,
                "excess_low": self.excess_low, "nlos_like": self.nlos_like}


@dataclass
class SwapResult:
    """The best exchange of two anchors' positions: the pair and the median |residual| before and after."""

    first: str
    second: str
    site_m: float
    swapped_m: float
    symmetric: list[tuple[str, str]] = field(default_factory=list)  # exchanges no range can tell (the layout's)

    @property
    def swapped(self) -> bool:
        return self.site_m > SWAP_MIN_M and self.swapped_m < SWAP_GAIN * self.site_m

    def as_dict(self) -> dict[str, Any]:
        return {"anchors": [self.first, self.second], "median_abs_residual_m": round(self.site_m, 4),
                "with_positions_exchanged_m": round(self.swapped_m, 4), "swapped": self.swapped,
                "untestable_pairs": [list(p) for p in self.symmetric]}


def fix_residuals(anchors_xy: np.ndarray, ranges: np.ndarray, common_bias_m: float = 0.0, robust: bool = True
                  ) -> np.ndarray:
    """Residuals (n, m) of every range against its epoch's fix (NaN: no range or no fix), the ranges less
    ``common_bias_m``; ``robust=False``: plain least squares (the bias search and the swap test, which score by
    the median absolute residual: robust already, and an order of magnitude faster on a wrong site)."""
    import numpy as np

    ranges = ranges - common_bias_m
    model, x = _fixes(anchors_xy, ranges, robust)
    with np.errstate(invalid="ignore"):
        res = model.residuals(ranges, np.nan_to_num(x))
    res[~np.isfinite(x).all(axis=1)] = np.nan
    return np.where(np.isfinite(ranges), res, np.nan)


def _fixes(anchors_xy: np.ndarray, ranges: np.ndarray, robust: bool) -> tuple[Any, np.ndarray]:
    from uwbcli.algorithms.base import Tuning
    from uwbcli.algorithms.ils import ils_fixes, model_for

    model = model_for(anchors_xy, None, len(anchors_xy) >= BIAS_FROM_ANCHORS)
    tuning = Tuning() if robust else Tuning(robust_loss="none")
    x = ils_fixes(anchors_xy, ranges, tuning, model.with_bias, model=model)
    return model, x


def channel_residuals(tags: list[str], anchors: list[str], ranges: np.ndarray, res: np.ndarray
                      ) -> list[ChannelResiduals]:
    """Per channel statistics of ``res`` (from :func:`fix_residuals`); ``ranges`` for the near-zero ones."""
    import numpy as np

    from uwbcli.model.stale import channels

    out = []
    for tag, rows, j, anchor in channels(tags, anchors):
        r = res[rows, j]
        have = np.isfinite(r)
        if have.sum() < 10:
            continue
        r, raw = r[have], ranges[rows, j][have]
        med = float(np.median(r))
        sigma = 1.4826 * float(np.median(np.abs(r - med)))
        far = np.abs(r - med) > max(OUTLIER_M, OUTLIER_SIGMAS * sigma)
        tail = max(EXCESS_SIGMAS * sigma, EXCESS_FLOOR_M)
        outliers = int((far | (raw < NEAR_ZERO_M)).sum())
        out.append(ChannelResiduals(tag, anchor, int(have.sum()), med, sigma, outliers,
                                    int((r > med + tail).sum()), int((r < med - tail).sum())))
    return out


def common_bias(anchors_xy: np.ndarray, ranges: np.ndarray) -> float:
    """The whole log's common bias (see the module): 0 on a site with a per-epoch bias unknown; else the grid
    value with the smallest median absolute residual, on a subset of epochs, refined by golden-section search
    around it to :data:`BIAS_TOLERANCE_M`."""
    import numpy as np

    if len(anchors_xy) >= BIAS_FROM_ANCHORS or not len(ranges):
        return 0.0
    sub = ranges[np.unique(np.linspace(0, len(ranges) - 1, min(SWAP_EPOCHS, len(ranges))).astype(int))]

    def cost(b: float) -> float:
        value = median_abs(fix_residuals(anchors_xy, sub, b, robust=False))
        return value if np.isfinite(value) else np.inf

    lo, hi = BIAS_RANGE_M
    grid = np.arange(lo, hi + BIAS_STEP_M / 2, BIAS_STEP_M)
    best = float(grid[int(np.argmin([cost(b) for b in grid]))])
    a, b = best - BIAS_STEP_M, best + BIAS_STEP_M
    ratio = (np.sqrt(5.0) - 1.0) / 2.0
    c, d = b - ratio * (b - a), a + ratio * (b - a)
    fc, fd = cost(c), cost(d)
    while b - a > BIAS_TOLERANCE_M:
        if fc <= fd:
            b, d, fd = d, c, fc
            c = b - ratio * (b - a)
            fc = cost(c)
        else:
            a, c, fc = c, d, fd
            d = a + ratio * (b - a)
            fd = cost(d)
    return round((a + b) / 2.0, 4)


def median_abs(res: np.ndarray) -> float:
    import numpy as np

    have = res[np.isfinite(res)]
    return float(np.median(np.abs(have))) if len(have) else float("nan")


def swap_test(anchor_ids: list[str], anchors_xy: np.ndarray, ranges: np.ndarray) -> SwapResult | None:
    """The exchange of two anchors' positions that fits the ranges best (None with fewer than 3 anchors or no
    fix), on an evenly spread subset of the epochs."""
    import numpy as np

    if len(anchor_ids) < 3 or not len(ranges):
        return None
    rows = np.unique(np.linspace(0, len(ranges) - 1, min(SWAP_EPOCHS, len(ranges))).astype(int))
    sub = ranges[rows]
    base = median_abs(fix_residuals(anchors_xy, sub, common_bias(anchors_xy, sub), robust=False))
    if not np.isfinite(base):
        return None
    best: SwapResult | None = None
    symmetric = []
    dist = np.hypot(*(anchors_xy[:, None, :] - anchors_xy[None, :, :]).transpose(2, 0, 1))
    for i in range(len(anchor_ids)):
        for j in range(i + 1, len(anchor_ids)):
            order = np.arange(len(anchor_ids))
            order[[i, j]] = [j, i]
            if np.abs(dist[np.ix_(order, order)] - dist).max() < SYMMETRY_M:
                symmetric.append((anchor_ids[i], anchor_ids[j]))
                continue
            xy = anchors_xy[order]
            value = median_abs(fix_residuals(xy, sub, common_bias(xy, sub), robust=False))
            if best is None or value < best.swapped_m:
                best = SwapResult(anchor_ids[i], anchor_ids[j], base, value)
    if best is not None:
        best.symmetric = symmetric
    return best
