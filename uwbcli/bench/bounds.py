"""The Cramer-Rao bound of each method's own model, over the epochs its accuracy is scored on.

Which bound (:func:`own_model`): the estimator's own unknowns and priors, so that an RMSE below it points at a
bug (or at truth that is smoother than the motion model, for the posterior bounds):

* model-free methods (ils, ds, dsrm; ils-c): the snapshot bound per epoch, known bias (none) or one common
  bias for the ``-c`` method;
* filters (ekf, ckf, ekf-c, ckf-c, ekf-ec): the posterior bound of the constant-velocity model along the truth
  with the filter's tuning (``-c``: a common bias state, ``-ec``: one bias state per channel, prior
  ``Tuning.bias_sigma_m``, walk ``Tuning.bias_walk``);
* ``<filter>+rts`` rows: the smoother (fixed-interval) bound of the same model;
* selfcal: the smoother bound of its model: the CV motion prior (``Tuning.accel_psd``) and one bias and one
  scale-factor error per channel with selfcal's priors (``BIAS_PRIOR_SIGMA_M``, ``SCALE_PRIOR_SIGMA``).

The posterior and smoother bounds need a trajectory truth (time-ordered positions); with a path or reference
points the filters, smoothers and selfcal fall back to the snapshot bound of their bias model (per channel: with
its prior), which a method that averages over time can beat: the report names the model used.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

from uwbcli.bench.crlb import BiasModel, bias_model_for, crlb_epochs, posterior_crlb
from uwbcli.bench.timing import SMOOTH_SUFFIX

if TYPE_CHECKING:
    import numpy as np

    from uwbcli.algorithms.base import Tuning
    from uwbcli.bench.truth_match import TruthMatch
    from uwbcli.model import RangeTable

BoundKind = Literal["snapshot", "posterior", "smoother"]


@dataclass(frozen=True)
class BoundModel:
    """The bound a method is compared with: its kind, bias unknowns and their priors."""

    kind: BoundKind
    bias: BiasModel
    bias_sigma_m: float | None = None  # prior of the bias unknowns (per channel: needed; filters: their prior)
    scale_sigma: float | None = None  # per-channel scale-factor unknowns with this prior (selfcal)

    @property
    def label(self) -> str:
        """``snapshot:none``, ``posterior:common``, ``smoother:per_channel+scale`` (the JSON's ``crlb_model``)."""
        return f"{self.kind}:{self.bias}" + ("+scale" if self.scale_sigma is not None else "")


def own_model(method: str, family: str, tuning: Tuning, trajectory: bool = True) -> BoundModel:
    """The bound of ``method``'s own model (see the module text); ``trajectory``: a time-ordered truth exists
    (else the posterior / smoother kinds fall back to the snapshot bound of the same unknowns)."""
    base = method.removesuffix(SMOOTH_SUFFIX)
    if base == "selfcal":
        from uwbcli.algorithms.selfcal.options import BIAS_PRIOR_SIGMA_M, SCALE_PRIOR_SIGMA

        return BoundModel("smoother" if trajectory else "snapshot", "per_channel", BIAS_PRIOR_SIGMA_M,
                          SCALE_PRIOR_SIGMA)
    bias = bias_model_for(base)
    kind: BoundKind = "snapshot"
    if family == "filter" and trajectory:
        kind = "posterior"
    elif family == "smoother" and trajectory:
        kind = "smoother"
    prior = float(tuning.bias_sigma_m) if bias != "none" else None  # a snapshot common bias has no prior (ILS-C)
    return BoundModel(kind, bias, prior)


class Bounds:
    """The bounds of one bench's matched epochs, computed once per model (and per filter tuning)."""

    def __init__(self, table: RangeTable, anchors: np.ndarray, available: np.ndarray, match: TruthMatch,
                 tag_height: float | None) -> None:
        import numpy as np

        from uwbcli.localize.ranges import SMALL_SITE

        ranged = np.asarray(available, dtype=bool).any(axis=0)
        if len(anchors) > SMALL_SITE and not ranged.all():
            # an anchor without a range adds nothing to a bound (its rows have no weight, its bias state is never
            # observed) but its share of the arrays: n x m x (m + 2) floats for a per-channel bias (a 2,000-anchor
            # site of which 3 ranged asked for 18 GiB); as localize, the anchors that ranged
            anchors, available = anchors[ranged], np.asarray(available)[:, ranged]
        self.anchors = anchors
        self.available = available[match.matched]
        self.tag_height = tag_height if self.anchors.shape[1] == 3 else None
        self.match = match
        self.t = table.t[match.matched]
        self.tags = np.asarray(table.tags, dtype=object)[match.matched]
        self._cache: dict[tuple, np.ndarray] = {}

    @property
    def has_trajectory(self) -> bool:
        return self.match.kind == "trajectory"

    def snapshot(self, bias: BiasModel, sigma: float, bias_sigma: float | None, est_xy: np.ndarray,
                 scale_sigma: float | None = None) -> np.ndarray:
        """The per-epoch snapshot bound at every matched epoch (a path: at the point nearest each estimate)."""
        key = ("snap", bias, sigma, bias_sigma, scale_sigma)
        if self.match.kind != "path" and key in self._cache:
            return self._cache[key]
        ref = self.match.reference_xy(est_xy)
        out = crlb_epochs(ref, self.anchors, sigma, bias, tag_height=self.tag_height, bias_sigma_m=bias_sigma,
                          scale_sigma=scale_sigma, available=self.available)
        self._cache[key] = out
        return out

    def posterior(self, bias: BiasModel, tuning: Tuning, *, smooth: bool = False,
                  bias_sigma: float | None = None, scale_sigma: float | None = None) -> np.ndarray:
        """The CV posterior (``smooth``: smoother) bound at every matched epoch, along each tag's truth
        (trajectory truth only, else NaN)."""
        import numpy as np

        if not self.has_trajectory:
            return np.full(self.match.count, np.nan)
        prior = float(tuning.bias_sigma_m if bias_sigma is None else bias_sigma)
        key = ("post", bias, smooth, prior, scale_sigma, tuning.range_sigma_m, tuning.accel_psd,
               tuning.velocity_sigma_mps, tuning.bias_walk)
        if key not in self._cache:
            ref = self.match.xy[self.match.matched]
            out = np.full(len(ref), np.nan)
            walk = float(tuning.bias_walk) if scale_sigma is None else 0.0  # selfcal's channels are constant
            for tag in dict.fromkeys(self.tags):
                sel = np.flatnonzero(self.tags == tag)
                order = sel[np.argsort(self.t[sel], kind="stable")]
                out[order] = posterior_crlb(self.t[order], ref[order], self.anchors, tuning.range_sigma_m, bias,
                                            accel_psd=tuning.accel_psd, tag_height=self.tag_height,
                                            velocity_sigma_mps=tuning.velocity_sigma_mps, bias_sigma_m=prior,
                                            bias_walk=walk, scale_sigma=scale_sigma, smooth=smooth,
                                            available=self.available[order])
            self._cache[key] = out
        return self._cache[key]

    def own(self, model: BoundModel, tuning: Tuning, est_xy: np.ndarray) -> np.ndarray:
        """The per-epoch bound of ``model`` at every matched epoch (NaN where it is not finite)."""
        if model.kind == "snapshot":
            return self.snapshot(model.bias, tuning.range_sigma_m, model.bias_sigma_m, est_xy, model.scale_sigma)
        return self.posterior(model.bias, tuning, smooth=model.kind == "smoother", bias_sigma=model.bias_sigma_m,
                              scale_sigma=model.scale_sigma)
