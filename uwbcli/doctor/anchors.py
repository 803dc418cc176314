"""Is one anchor mis-surveyed, or are two swapped? Fits of the whole walk (``walkfit.py``) on the site as
surveyed and on its alternatives, compared by their cost at the same Huber scale (a likelihood ratio).

- **misplaced**: each anchor in turn is given a free horizontal position (the channels' Eq. 2 scale and bias
  free as well, unless a calibration table removed them). The cost falls by ``chi2`` (about a chi-square of
  2 degrees of freedom when the site is right, once divided by the residuals' correlation time); the site
  disagrees with the ranges when an anchor's ``chi2`` is at least :data:`MISPLACED_CHI2` and its fitted
  position more than :data:`MISPLACED_M` off the surveyed one; that anchor is named when its ``chi2`` also
  beats every other anchor's by :data:`NAME_MARGIN` and by the factor :data:`NAME_RATIO` (freeing any one
  anchor absorbs part of another's error:
  on 4 anchors without a calibration the fits cannot tell which one is off, and the report says so).
- **swapped** (the walk-fit swap test): every pair exchanged in the site, the walk refitted on
  :data:`SWAP_FIT_EPOCHS` epochs with the same unknowns: an exchange whose cost is lower than the site's by
  :data:`SWAP_CHI2` fits the ranges better with no extra freedom. Unlike the median residual of
  ``localize.swapcheck.swap_test`` it uses every range's residual, so it finds the near-symmetric exchanges (the two
  opposite corners of a rectangle) that leave most residuals small.
- A log whose tag hardly moves (within ``localize.swapcheck.STATIC_SPREAD_M`` by ``sitefit.range_spread``: the
  ranges' own spread, which an exchange of two anchors' labels cannot change, where the first fixes on a swapped site
  draw together: LIAS dynamic-mid's first 1000 epochs with A1/A3 exchanged, fixes 0.33 m, ranges 0.60 m) cannot
  tell an anchor's position from its channel's bias: nothing is fitted and the report says so.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from uwbcli.model.median import median

if TYPE_CHECKING:
    import numpy as np

    from uwbcli.doctor.walkfit import WalkData

MISPLACED_CHI2 = 50.0  # clean simulated walks: at most 29; the LIAS recordings: at most 25 (docs/doctor.md)
MISPLACED_M = 0.2
NAME_MARGIN = 20.0
NAME_RATIO = 1.5  # 4 calibrated anchors, one 0.3 m off: the next anchor reaches 0.5-0.86 of its chi2 (docs/doctor.md)
SWAP_CHI2 = 50.0
SWAP_FIT_EPOCHS = 300
MIN_EPOCHS = 30


@dataclass
class AnchorFit:
    """One anchor given a free position: where the walk puts it, how far from the survey, how sure."""

    anchor: str
    dx_m: float
    dy_m: float
    sigma_m: float  # the fitted position's largest standard deviation
    chi2: float  # the cost's fall from the site's fit

    @property
    def offset_m(self) -> float:
        return float((self.dx_m ** 2 + self.dy_m ** 2) ** 0.5)

    def as_dict(self) -> dict[str, Any]:
        return {"anchor": self.anchor, "offset_m": round(self.offset_m, 4), "dx_m": round(self.dx_m, 4),
                "dy_m": round(self.dy_m, 4), "sigma_m": round(self.sigma_m, 4), "chi2": round(self.chi2, 2)}


@dataclass
class SiteCheck:
    """The walk fits' verdict on the site: per anchor (free position), the best exchange, and why nothing was
    fitted (``note``) when the log cannot say."""

    epochs: int
    scale_m: float
    calibrated: bool
    note: str = ""
    anchors: list[AnchorFit] = field(default_factory=list)
    swap_pair: tuple[str, str] | None = None
    swap_chi2: float = 0.0  # the site's cost less the best exchange's (> 0: the exchange fits better)
    swap_alike: list[tuple[str, str]] = field(default_factory=list)  # the same site as the best exchange
    swap_bias_chi2: float | None = None  # calibrated, a swap found: the same with the channels' terms fitted
    correlation: float = 1.0  # the residuals' integrated autocorrelation time, in fitted epochs of a tag

    @property
    def testable(self) -> bool:
        return not self.note

    def ranked(self) -> list[AnchorFit]:
        return sorted(self.anchors, key=lambda a: -a.chi2)

    @property
    def disagrees(self) -> bool:
        """Some anchor's free position fits significantly better than the survey, and is more than
        :data:`MISPLACED_M` off it (a few centimetres, however significant, are no mis-survey)."""
        return any(a.chi2 >= MISPLACED_CHI2 and a.offset_m > MISPLACED_M for a in self.anchors)

    @property
    def misplaced(self) -> AnchorFit | None:
        """The anchor named mis-surveyed (see the module), or None."""
        if not self.disagrees:
            return None
        best, *rest = self.ranked()
        if best.chi2 < MISPLACED_CHI2 or best.offset_m <= MISPLACED_M:
            return None
        if rest and (best.chi2 - rest[0].chi2 < NAME_MARGIN or best.chi2 < NAME_RATIO * rest[0].chi2):
            return None
        return best

    @property
    def beaten(self) -> bool:
        return self.swap_pair is not None and self.swap_chi2 >= SWAP_CHI2

    @property
    def swapped(self) -> bool:
        """The best exchange fits better, and still does with the channels' Eq. 2 terms fitted (a calibrated log:
        the table may be another session's)."""
        return self.beaten and (self.swap_bias_chi2 is None or self.swap_bias_chi2 >= SWAP_CHI2)

    @property
    def swap_ambiguous(self) -> bool:
        """The exchange fits better only with the calibration's channel errors taken as right: a swap that cannot
        be told from channel biases (on 3 anchors it never can)."""
        return self.beaten and not self.swapped

    def as_dict(self) -> dict[str, Any]:
        named = self.misplaced
        return {"epochs": self.epochs, "scale_m": round(self.scale_m, 4),
                "correlation_time": round(self.correlation, 3), "calibrated": self.calibrated,
                "testable": self.testable, "note": self.note, "disagrees": self.disagrees,
                "misplaced": named.anchor if named else None, "anchors": [a.as_dict() for a in self.anchors],
                "swap": {"anchors": list(self.swap_pair) if self.swap_pair else None,
                         "chi2": round(self.swap_chi2, 2), "swapped": self.swapped,
                         "chi2_channel_terms_fitted": None if self.swap_bias_chi2 is None else
                         round(self.swap_bias_chi2, 2), "ambiguous": self.swap_ambiguous,
                         "or_anchors": [list(p) for p in self.swap_alike]}}


def _start(anchors_xy: np.ndarray, ranges: np.ndarray) -> tuple[float, np.ndarray]:
    """The log's common bias and the first fixes that start a fit (the anchors' centroid where none)."""
    import numpy as np

    from uwbcli.localize.sitefit import common_bias, site_fixes

    bias = common_bias(anchors_xy, ranges)
    _, x = site_fixes(anchors_xy, ranges - bias, robust=True)
    x = x[:, :2].copy()
    x[~np.isfinite(x).all(axis=1)] = anchors_xy.mean(axis=0)
    return bias, x


def check_site(anchor_ids: list[str], anchors_xy: np.ndarray, tags: list[str], ranges: np.ndarray,
               slant: np.ndarray, anchor_dz: np.ndarray | None, calibrated: bool) -> SiteCheck:
    """The walk fits of the module on the ranged anchors ``anchor_ids`` (``anchors_xy`` theirs): horizontal
    ``ranges`` for the first fixes, ``slant`` ones (the same on a 2D site) for the fits."""
    import numpy as np

    from uwbcli.doctor.walkfit import WalkData, fit_walk
    from uwbcli.localize.sitefit import range_spread
    from uwbcli.localize.swapcheck import STATIC_SPREAD_M

    bias, start = _start(anchors_xy, ranges)
    data = WalkData.build(tags, slant, anchor_dz, start, bias, not calibrated)
    out = SiteCheck(data.epochs, 0.0, calibrated)
    if len(anchor_ids) < 4 and not calibrated:
        out.note = (f"{len(anchor_ids)} anchors whose channels' scale and bias are unknown: one anchor's position "
                    "error is absorbed by them (give --calibration)")
        return out
    if data.epochs < MIN_EPOCHS:
        out.note = f"{data.epochs} epochs with 3 ranges or more and a fix: too few to fit the walk"
        return out
    spread = range_spread(ranges)
    if spread < STATIC_SPREAD_M:
        out.note = (f"the tag hardly moves (its ranges' spread {spread:.2f} m): an anchor's position "
                    "error cannot be told from its channel's bias, nor a swap, on such a log")
        return out
    first = fit_walk(data, anchors_xy, _scale_of(data.start_xy, data, anchors_xy)).residuals
    # the residuals' MAD, widened by the degrees of freedom the fit took (2 per epoch and the channel terms):
    # with 3 anchors a fit leaves a third of each epoch's noise in its residuals
    unknowns = 2 * data.epochs + (2 * data.channels if data.channel_terms else 0)
    count = int(np.isfinite(first).sum())
    out.scale_m = _scale(first) * float(np.sqrt(count / max(count - unknowns, 1)))
    site = fit_walk(data, anchors_xy, out.scale_m)
    best = site
    for k, anchor in enumerate(anchor_ids):
        fit = fit_walk(data, anchors_xy, out.scale_m, free=k)
        assert fit.anchor_xy is not None and fit.anchor_cov is not None
        dx, dy = (fit.anchor_xy - anchors_xy[k]).tolist()
        sigma = float(np.sqrt(max(np.linalg.eigvalsh(fit.anchor_cov).max(), 0.0)))
        out.anchors.append(AnchorFit(anchor, dx, dy, sigma, site.cost - fit.cost))
        best = fit if fit.cost < best.cost else best
    # residuals correlated from epoch to epoch (real multipath along a path, a fast logger) count less than
    # their number: every chi2 is divided by the integrated autocorrelation time of the best fit's residuals
    # (the site with one anchor free: a mis-surveyed anchor's own misfit is smooth along the walk)
    out.correlation = _correlation_time(best.residuals, data)
    for fitted in out.anchors:
        fitted.chi2 /= out.correlation
    out.swap_pair, out.swap_chi2, out.swap_alike = _swap(anchor_ids, anchors_xy, tags, ranges, slant, anchor_dz,
                                                         calibrated, out.scale_m)
    out.swap_chi2 /= out.correlation
    if calibrated and out.beaten and out.swap_pair is not None:  # a wrong table's biases can favour an exchange
        _, out.swap_bias_chi2, _ = _swap(anchor_ids, anchors_xy, tags, ranges, slant, anchor_dz, False, out.scale_m,
                                         out.swap_pair)
        out.swap_bias_chi2 /= out.correlation
    return out


def _scale_of(start_xy: np.ndarray, data: WalkData, anchors_xy: np.ndarray) -> float:
    """A first Huber scale: the MAD of the first fixes' residuals (the channel terms at their start)."""
    import numpy as np

    d = np.sqrt(((start_xy[:, None, :] - anchors_xy[None]) ** 2).sum(axis=2) + data.anchor_dz[None] ** 2)
    return _scale(data.ranges - data.bias0 - d)


SOKAL_C = 5.0
MAX_LAG = 100


def _correlation_time(res: np.ndarray, data: WalkData) -> float:
    """The residuals' integrated autocorrelation time along each tag's fitted epochs (1: independent), pooled
    over channels: 1 + 2 sum of the lag-k correlations, summed up to the first window :data:`SOKAL_C` times
    the running estimate (Sokal's automatic window), at most :data:`MAX_LAG` lags."""
    import numpy as np

    m = res.shape[1]
    tag = data.channel[:, 0] // m
    series = []
    for g in np.unique(tag):
        r = res[tag == g]
        series.append(np.where(np.isfinite(r), r - np.nanmedian(r, axis=0), np.nan))
    tau = 1.0
    for lag in range(1, MAX_LAG + 1):
        num = den = 0.0
        for r in series:
            if len(r) <= lag:
                continue
            pair = np.isfinite(r[lag:]) & np.isfinite(r[:-lag])
            num += float(np.where(pair, r[lag:] * r[:-lag], 0.0).sum())
            den += float(np.where(pair, 0.5 * (r[lag:] ** 2 + r[:-lag] ** 2), 0.0).sum())
        if den <= 0:
            break
        tau += 2.0 * num / den
        if lag >= SOKAL_C * tau:
            break
    return float(np.clip(tau, 1.0, MAX_LAG))


def _scale(res: np.ndarray) -> float:
    import numpy as np

    r = res[np.isfinite(res)]
    return max(1.4826 * median(np.abs(r - median(r))), 1e-3) if len(r) else 1.0


def _swap(anchor_ids: list[str], anchors_xy: np.ndarray, tags: list[str], ranges: np.ndarray, slant: np.ndarray,
          anchor_dz: np.ndarray | None, calibrated: bool, scale: float, only: tuple[str, str] | None = None
          ) -> tuple[tuple[str, str] | None, float, list[tuple[str, str]]]:
    """The exchange whose walk fit beats the site's most (on :data:`SWAP_FIT_EPOCHS` epochs), by how much, and
    the exchanges that give the same site up to a rigid motion (as likely); exchanges that keep every
    anchor-anchor distance (a symmetry: ``localize.sitefit.SYMMETRY_M``) are skipped. ``only``: that pair
    alone."""
    import numpy as np

    from uwbcli.doctor.walkfit import WalkData, fit_walk
    from uwbcli.localize.sitefit import distinct_exchanges, evenly_spread

    rows = np.flatnonzero(np.isfinite(slant).sum(axis=1) >= 3)
    rows = rows[evenly_spread(len(rows), SWAP_FIT_EPOCHS)]
    sub_tags = [tags[i] for i in rows]

    def cost(xy: np.ndarray) -> float:
        bias, start = _start(xy, ranges[rows])
        return fit_walk(WalkData.build(sub_tags, slant[rows], anchor_dz, start, bias, not calibrated), xy,
                        scale).cost

    base = cost(anchors_xy)
    exchanges, _ = distinct_exchanges(anchor_ids, anchors_xy)  # a symmetry of the layout: untestable, skipped
    tried = [(pair, base - cost(anchors_xy[order]), alike) for order, pair, alike in exchanges
             if only is None or pair == only]
    if not tried:
        return None, 0.0, []
    pair, gain, alike = max(tried, key=lambda t: t[1])
    return pair, float(gain), alike
