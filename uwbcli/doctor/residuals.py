"""What the site says about the ranges: a robust fix per epoch and each channel's residuals against it.

The fix is the robust ILS of ``uwb localize --algo ils`` (Huber IRLS with a consensus restart) on the
calibrated horizontal ranges, with a common bias unknown per epoch (ILS-C) when the site has at least
:data:`~uwbcli.localize.sitefit.BIAS_FROM_ANCHORS` anchors; with fewer, a per-epoch bias would eat the redundancy
that the checks need, so one common bias for the whole log is subtracted first: the one (on a grid over
``BIAS_RANGE_M``) that gives the smallest median absolute residual (an uncalibrated DW1000 reads every range about
0.3-0.6 m long). The fixes, the residuals and the common bias live in :mod:`uwbcli.localize.sitefit`, the swap test in
:mod:`uwbcli.localize.swapcheck`, which ``uwb localize`` and ``uwb bench`` run too.
A residual is the measured range minus the fix's distance to the anchor (minus the common bias). Per channel:

- **offset**: the median residual; beyond :data:`OFFSET_M` the anchor's surveyed position (or the channel's
  bias: calibrate first) disagrees with the other anchors';
- **outliers**: residuals further than max(:data:`OUTLIER_M`, :data:`OUTLIER_SIGMAS` sigma) from the median,
  sigma the residuals' MAD scale, plus near-zero ranges (below :data:`NEAR_ZERO_M`);
- **NLOS-like excess**: a positive tail: residuals above median + max(3 sigma, :data:`EXCESS_FLOOR_M`) at
  least :data:`EXCESS_SHARE` of the channel's and :data:`EXCESS_RATIO` times those as far below the median
  (a blocked path only adds length);
- **swapped anchors**: the median absolute residual with two anchors' positions exchanged
  (:func:`uwbcli.localize.swapcheck.swap_test`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from uwbcli.model.median import median

if TYPE_CHECKING:
    import numpy as np

OFFSET_M = 0.5
OUTLIER_M = 1.0
OUTLIER_SIGMAS = 6.0
NEAR_ZERO_M = 0.2
EXCESS_SIGMAS = 3.0
EXCESS_FLOOR_M = 0.3  # an NLOS path is longer by decimetres at least
EXCESS_SHARE = 0.02
EXCESS_RATIO = 4.0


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
        med = median(r)
        sigma = 1.4826 * median(np.abs(r - med))
        far = np.abs(r - med) > max(OUTLIER_M, OUTLIER_SIGMAS * sigma)
        tail = max(EXCESS_SIGMAS * sigma, EXCESS_FLOOR_M)
        outliers = int((far | (raw < NEAR_ZERO_M)).sum())
        out.append(ChannelResiduals(tag, anchor, int(have.sum()), med, sigma, outliers,
                                    int((r > med + tail).sum()), int((r < med - tail).sum())))
    return out


