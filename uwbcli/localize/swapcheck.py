"""Are two anchors' ids swapped? The site's fit to the ranges against every exchange of two anchors' positions
(the doctor's swap test, here so that ``uwb localize`` and ``uwb bench`` run it too: docs/algorithms.md
"Swapped anchor ids").

Per epoch a site whose two anchors' labels are exchanged is nearly consistent with every range (the fix moves
to where the exchanged ranges agree), so no per-epoch test sees it; over many epochs the exchange shows: the
**swap test** takes up to :data:`SWAP_EPOCHS` epochs evenly spread, fixes each by plain least squares (the score,
the median absolute residual, is robust already) on the site and with each pair's positions exchanged, and
calls a pair swapped when the exchange cuts the median to under :data:`SWAP_GAIN` of the site's (and the
site's is above :data:`SWAP_MIN_M`). With fewer than :data:`BIAS_FROM_ANCHORS` anchors one common bias for the
whole log is subtracted first (:func:`common_bias`). Every exchange is first scored at the site's bias; the best
one is then scored at its own (a bias search per exchange cost 3x as much: the site's bias serves to rank).
**Channel biases** (unequal ones can fake an exchange, or hide one). When the best exchange fits better at all
(below :data:`REFIT_GAIN`), both are scored again at their own bias per anchor (:func:`channel_biases`: the
same model under either hypothesis, so an exchange the test recommends is not accused back). It **looks
swapped** when it beats the site by :data:`SWAP_GAIN` with the biases fitted (and, if it did at equal biases,
still does); when the two then explain the log about equally the test **cannot tell** a swap from channel
biases (:attr:`SwapResult.ambiguous`): no remedy named, every fix ``suspect`` (a genuine swap reads so too).
Below :data:`FITTED_TELLS_FROM` anchors the fitted scores do not separate the two, so there an exchange that
fits better at all, on each half of the epochs too, and ties when fitted cannot be told either; and, raw, a
pair is named only if it beats the next exchange as it beats the site (:attr:`SwapResult.rival_close`).
Calibrated ranges are judged alike. The cases and their margins: docs/algorithms.md "Swapped anchor ids".
An exchange that keeps every anchor-anchor distance (within :data:`.sitefit.SYMMETRY_M`: a mirror symmetry of
the layout, as the paper's isosceles A0-A1-A2) cannot be told from any range and is listed as untestable; two
exchanges that give the same site up to a rigid motion (a rectangle's A0-A1 and A2-A3) are one to the ranges
and are scored once (:func:`.sitefit.distinct_exchanges`).

:class:`~uwbcli.localize.swapwatch.SwapWatch` makes the test once in a run (``swapwatch.py``).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from uwbcli.algorithms.integrity import STATUS_SUSPECT
from uwbcli.localize.sitefit import (
    BIAS_EPOCHS,
    BIAS_FROM_ANCHORS,
    CHANNEL_BIAS_M,
    Pair,
    channel_biases,
    common_bias,
    distinct_exchanges,
    evenly_spread,
    fix_residuals,
    median_abs,
    range_spread,
)
from uwbcli.model.record import Record

if TYPE_CHECKING:
    import numpy as np

SWAP_EPOCHS = BIAS_EPOCHS  # epochs of one test: those the common bias is searched on
SWAP_GAIN = 0.7  # clean logs: the best exchange at least 1.4x the site's median (docs/algorithms.md)
SWAP_MIN_M = 0.01  # the site's median |residual| below which no exchange is scored: the ranges' resolution (cm)
FITTED_TELLS_FROM = 5  # anchors: from this many the scores at a bias per anchor tell a swap from channel biases
REFIT_GAIN = 1.0  # the best exchange fits better at all: both refitted at a bias per anchor (docs/algorithms.md)
SWAP_WINDOW = 4096  # epochs: a file's first chunk (uwbcli/localize/localizer.py CHUNK)
STATIC_SPREAD_M = 0.5  # the tag's spread (m, RMS about its mean: sitefit.range_spread) below which it is not tested
SWAPPED = STATUS_SUSPECT  # the status an ok fix takes on a swapped site
HINT = "(`uwb doctor` for the report; --no-swap-check skips the test)"  # the end of a run's warning


class SwapResult(Record):
    """The best exchange of two anchors' positions: the pair and the median |residual| before and after."""

    first: str
    second: str
    site_m: float
    swapped_m: float
    symmetric: list[Pair]  # exchanges no range can tell (the layout's)
    alike: list[Pair]  # the same site as the best exchange, turned
    site_fit_m: float | None  # the medians again, each at its own bias per anchor (None: not needed, see below)
    swapped_fit_m: float | None
    anchors: int  # the anchors tested (0: not said; taken as enough for the fitted scores to tell)
    calibrated: bool  # the ranges are calibrated (a table for every channel): what "cannot tell" advises
    halves: tuple[float, float] | None  # the exchange's median over the site's on each half of the epochs
    fit_clipped: bool  # a bias of the exchange's fit ended at its bound (CHANNEL_BIAS_M): no remedy from it
    rival: Pair | None  # the next best exchange (at the site's bias), refitted when a raw log's pair would be named
    rival_fit_m: float | None  # its median at its own bias per anchor (None: not fitted)

    def __init__(self, first: str, second: str, site_m: float, swapped_m: float,
                 symmetric: list[Pair] | None = None, alike: list[Pair] | None = None,
                 site_fit_m: float | None = None, swapped_fit_m: float | None = None, anchors: int = 0,
                 calibrated: bool = False, halves: tuple[float, float] | None = None, fit_clipped: bool = False,
                 rival: Pair | None = None, rival_fit_m: float | None = None) -> None:
        self.first, self.second, self.site_m, self.swapped_m = first, second, site_m, swapped_m
        self.symmetric = [] if symmetric is None else symmetric
        self.alike = [] if alike is None else alike
        self.site_fit_m, self.swapped_fit_m = site_fit_m, swapped_fit_m
        self.anchors, self.calibrated, self.halves, self.fit_clipped = anchors, calibrated, halves, fit_clipped
        self.rival, self.rival_fit_m = rival, rival_fit_m

    @property
    def beaten(self) -> bool:
        """The exchange beats the site with every channel's bias taken as the same (the first scores)."""
        return self.site_m > SWAP_MIN_M and self.swapped_m < SWAP_GAIN * self.site_m

    @property
    def fitted_ratio(self) -> float | None:
        """The exchange's median over the site's, each at its own bias per anchor (None: not refitted)."""
        fit = (self.site_fit_m, self.swapped_fit_m)
        if None in fit or not all(math.isfinite(v) for v in fit if v is not None):  # no fit: the first scores
            return None
        site, swapped = fit
        assert site is not None and swapped is not None
        return swapped / site if site > 0 else float("inf")

    @property
    def refit(self) -> bool:
        """Both are to be scored again at a bias per anchor: the exchange fits better at all (its median below
        :data:`REFIT_GAIN` of the site's): unequal biases can hide a near-symmetric exchange (a rectangle's
        diagonal: 0.60-0.87 with biases spread by 1.2 m) as they can fake one."""
        return self.site_m > SWAP_MIN_M and self.swapped_m < REFIT_GAIN * self.site_m

    @property
    def rival_close(self) -> bool:
        """The next exchange (:attr:`rival`) explains the log nearly as well, both with a bias fitted per anchor:
        the pair does not beat it by :data:`SWAP_GAIN` as it must beat the site, so the log does not say which
        pair (uncalibrated, below :data:`FITTED_TELLS_FROM` anchors: the paper's 3 anchors with 20 % NLOS and
        A1/A2 exchanged named A0/A1, 0.068 m against A1/A2's 0.087 m; docs/algorithms.md)."""
        fit, rival = self.swapped_fit_m, self.rival_fit_m
        return fit is not None and rival is not None and math.isfinite(rival) and not fit < SWAP_GAIN * rival

    @property
    def swapped(self) -> bool:
        """The pair looks swapped (:meth:`_exchange_wins`), from bias fits that stayed within their bounds (one
        at its bound is no ground for a remedy: 3 corners with biases spread by 1.2 m named a wrong pair so), and
        beating the next exchange as well (:attr:`rival_close`)."""
        return self._exchange_wins() and not self.fit_clipped and not self.rival_close

    def _exchange_wins(self) -> bool:
        """The exchange beats the site, and still does with their biases fitted; or it only fits better at all
        (:attr:`refit`) and beats the site by :data:`SWAP_GAIN` with their biases fitted."""
        q = self.fitted_ratio
        if not self.beaten:
            return self.refit and q is not None and q < SWAP_GAIN
        return q is None or q < SWAP_GAIN

    @property
    def ambiguous(self) -> bool:
        """The exchange fits better only while the channels' biases are taken as equal: with a bias per anchor
        fitted the two explain the log about equally (a swap cannot be told from channel biases; calibrated or
        not: a table left off by a few decimetres reads as a near-symmetric exchange, so a table does not
        decide). The exchange beat the site by :data:`SWAP_GAIN`, or, below :data:`FITTED_TELLS_FROM` anchors,
        fits better at all, on each half of the epochs as well (:attr:`halves`; a 10 s walk's best exchange came
        to 0.74-0.99, its halves' 1.04-1.67): on 3 anchors a bias per anchor absorbs any exchange (the fitted
        scores tie), on 4 a swap under heavy NLOS scored 0.72-0.81 both ways (docs/algorithms.md). And an
        exchange that wins only with a bias fit at its bound (:attr:`fit_clipped`) or by less than the gain over
        the next exchange (:attr:`rival_close`)."""
        q = self.fitted_ratio
        if (self.fit_clipped or self.rival_close) and self._exchange_wins():
            return True
        if q is None or not SWAP_GAIN <= q < 1.0 / SWAP_GAIN:
            return False
        halves = self.halves is not None and max(self.halves) < REFIT_GAIN
        return self.beaten or (self.refit and 0 < self.anchors < FITTED_TELLS_FROM and halves)

    @property
    def flagged(self) -> bool:
        """No fix of the log may be ``ok``: a swap, or one that cannot be told from channel biases."""
        return self.swapped or self.ambiguous

    @property
    def ratio(self) -> float:
        """The test statistic: the best exchange's median |residual| over the site's (< SWAP_GAIN: swapped)."""
        return self.swapped_m / self.site_m if self.site_m > 0 else float("inf")

    def as_dict(self) -> dict[str, Any]:
        return {"anchors": [self.first, self.second], "median_abs_residual_m": round(self.site_m, 4),
                "with_positions_exchanged_m": round(self.swapped_m, 4), "swapped": self.swapped,
                "untestable_pairs": [list(p) for p in self.symmetric], "or_anchors": [list(p) for p in self.alike],
                "with_channel_biases_m": None if self.fitted_ratio is None else
                [round(float(self.site_fit_m or 0.0), 4), round(float(self.swapped_fit_m or 0.0), 4)],
                "ambiguous": self.ambiguous, "calibrated": self.calibrated}

    def _cannot_tell(self) -> str:
        return cannot_tell(self.first, self.second, self.calibrated, self.rival if self.rival_close else None)

    def _falls(self) -> str:
        return (f"the median |residual| falls from {self.site_m:.3f} m to {self.swapped_m:.3f} m with their "
                "positions exchanged")

    def _fitted_against(self) -> str:
        bound = f" (a bias at its {CHANNEL_BIAS_M:g} m bound)" if self.fit_clipped else ""
        rival = (f", {self.rival_fit_m:.3f} m with {self.rival[0]} and {self.rival[1]} exchanged instead"
                 if self.rival_close and self.rival is not None else "")
        return f"{self.site_fit_m:.3f} m against {self.swapped_fit_m:.3f} m with a bias fitted per anchor{bound}{rival}"

    def _fitted_from(self) -> str | None:
        return (None if self.fitted_ratio is None else
                f"from {self.site_fit_m:.3f} m to {self.swapped_fit_m:.3f} m with a bias fitted per anchor")

    def finding(self) -> str:
        """The doctor's sentence on a :attr:`flagged` result: the evidence, without what a run did with it."""
        if self.ambiguous:
            return f"{self._cannot_tell()} ({self._falls()}, {self._fitted_against()})"
        fitted = self._fitted_from()
        return f"{self.first} and {self.second} look swapped: {self._falls()}" + (f" ({fitted})" if fitted else "")

    def warning(self, source: str | None = None, consequence: str = f"every fix is {SWAPPED}") -> str:
        """The one line a localize run or a bench warns with (``consequence``: what it did to the statuses)."""
        where = f"{source}: " if source else ""
        if self.ambiguous:
            evidence = f"{self._falls()}, but {self._fitted_against()}"
            return f"{where}{self._cannot_tell()} ({evidence}), so {consequence} {HINT}"
        alike = "".join(f" (or {a} and {b}: the same site turned)" for a, b in self.alike)
        fitted = self._fitted_from()
        return (f"{where}{self.first} and {self.second} look swapped{alike}: {self._falls()}"
                f"{', and ' + fitted if fitted else ''}, so {consequence}: exchange them in the site file {HINT}")


def cannot_tell(first: str, second: str, calibrated: bool = False, rival: Pair | None = None) -> str:
    """The head of a line that cannot tell a swap of ``first`` and ``second`` from channel biases (this test's,
    and the doctor's site-fit test's); ``calibrated``: biases the calibration table left (another session's?);
    ``rival``: another pair the log fits nearly as well exchanged."""
    pair = f"{first}/{second}" + (f" (or of {rival[0]}/{rival[1]})" if rival is not None else "")
    if calibrated:
        return (f"cannot tell a swap of {pair} from channel biases the calibration table leaves: check "
                "that the table is this setup's, and the ids")
    return f"cannot tell a swap of {pair} from channel biases: calibrate, or check the ids"


def swap_test(anchor_ids: list[str], anchors_xy: np.ndarray, ranges: np.ndarray, calibrated: bool = False
              ) -> SwapResult | None:
    """The exchange of two anchors' positions that fits the ranges best (None with fewer than 3 anchors, no
    fix, no testable exchange, or a tag that hardly moves: within :data:`STATIC_SPREAD_M` by
    :func:`range_spread`), on an evenly spread subset of the epochs (see the module); ``calibrated``: the ranges
    are calibrated for every channel (:attr:`SwapResult.calibrated`)."""
    import numpy as np

    if len(anchor_ids) < 3 or not len(ranges):
        return None
    rows = evenly_spread(len(ranges), SWAP_EPOCHS)
    sub = ranges[rows]
    if range_spread(sub) < STATIC_SPREAD_M:  # from the ranges alone: before the bias search and the fits
        return None  # a tag that hardly moves: an exchange can fit one point's errors better (static_mis)
    bias = common_bias(anchors_xy, sub)
    site_res = fix_residuals(anchors_xy, sub, bias, robust=False)  # per epoch: its halves' are slices of it
    base = median_abs(site_res)
    exchanges, symmetric = distinct_exchanges(anchor_ids, anchors_xy)
    if not np.isfinite(base) or not exchanges:
        return None
    scored = [median_abs(fix_residuals(anchors_xy[order], sub, bias, robust=False)) for order, _, _ in exchanges]
    k = _best(scored)
    value = scored[k]
    order, (first, second), alike = exchanges[k]
    own_bias, own_res = 0.0, None
    if len(anchor_ids) < BIAS_FROM_ANCHORS:  # the best exchange at its own common bias
        own_bias = common_bias(anchors_xy[order], sub)
        own_res = fix_residuals(anchors_xy[order], sub, own_bias, robust=False)
        own = median_abs(own_res)
        value = min(value, own) if np.isfinite(own) else value
    result = SwapResult(first, second, base, value, symmetric, alike, anchors=len(anchor_ids), calibrated=calibrated)
    if result.refit:  # unequal channel biases can favour an exchange, or hide one: both again at a bias per
        # anchor (module), each from its own common bias: a fit that depends on its site alone, whichever is tested
        result.site_fit_m = channel_biases(anchors_xy, sub, bias)[1]  # a swapped site's may well reach the bound
        swapped_b, result.swapped_fit_m = channel_biases(anchors_xy[order], sub, own_bias)
        result.fit_clipped = bool(np.max(np.abs(swapped_b - own_bias)) >= CHANNEL_BIAS_M - 1e-6)
        if not result.beaten and own_res is not None and len(anchor_ids) < FITTED_TELLS_FROM:  # each half's evidence
            h = len(sub) // 2
            result.halves = (_ratio(own_res[:h], site_res[:h]), _ratio(own_res[h:], site_res[h:]))
        j = _best([v if i != k else np.inf for i, v in enumerate(scored)])  # the next exchange
        rival_due = len(anchor_ids) < FITTED_TELLS_FROM and j != k and bool(np.isfinite(scored[j]))
        if result._exchange_wins() and not calibrated and rival_due:
            rival_xy, result.rival = anchors_xy[exchanges[j][0]], exchanges[j][1]  # refitted at its own biases
            result.rival_fit_m = channel_biases(rival_xy, sub, common_bias(rival_xy, sub))[1]
    return result


def _best(scores: list[float]) -> int:
    """The index of the lowest finite score (the first with none)."""
    import numpy as np

    return int(np.argmin(np.where(np.isfinite(scores), scores, np.inf)))


def _ratio(exchange_res: np.ndarray, site_res: np.ndarray) -> float:
    """The exchange's median |residual| over the site's (1 where the site's is 0)."""
    site = median_abs(site_res)
    return median_abs(exchange_res) / site if site > 0 else 1.0


def ranged_swap_test(anchor_ids: list[str], anchors_xy: np.ndarray, ranges: np.ndarray, calibrated: bool = False
                     ) -> SwapResult | None:
    """:func:`swap_test` over the anchors with a range in ``ranges`` (the others cannot be told apart)."""
    import numpy as np

    ranged = np.flatnonzero(np.isfinite(ranges).any(axis=0)) if len(ranges) else np.zeros(0, dtype=int)
    return swap_test([anchor_ids[j] for j in ranged], anchors_xy[ranged], ranges[:, ranged], calibrated)
