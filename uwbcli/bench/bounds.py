"""The Cramer-Rao bounds a bench scores methods against, computed once per bias model (and filter tuning)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from uwbcli.bench.crlb import crlb_epochs, posterior_crlb, rms

if TYPE_CHECKING:
    import numpy as np

    from uwbcli.algorithms.base import Tuning
    from uwbcli.bench.crlb import BiasModel
    from uwbcli.bench.truth_match import TruthMatch
    from uwbcli.model import RangeTable


class Bounds:
    """The Cramer-Rao bounds of the scored epochs, computed once per bias model (and per filter tuning)."""

    def __init__(self, table: "RangeTable", anchors: "np.ndarray", available: "np.ndarray", match: "TruthMatch",
                 tag_height: float | None) -> None:
        import numpy as np

        self.anchors = anchors
        self.available = available[match.matched]
        self.tag_height = tag_height if self.anchors.shape[1] == 3 else None
        self.match = match
        self.t = table.t[match.matched]
        self.tags = np.asarray(table.tags, dtype=object)[match.matched]
        self._cache: dict[tuple, "np.ndarray"] = {}

    def snapshot(self, bias: "BiasModel", sigma: float, bias_sigma: float, est_xy: "np.ndarray") -> "np.ndarray":
        key = ("snap", bias, sigma, bias_sigma)
        if self.match.kind != "path" and key in self._cache:
            return self._cache[key]
        ref = self.match.reference_xy(est_xy)
        out = crlb_epochs(ref, self.anchors, sigma, bias, tag_height=self.tag_height, bias_sigma_m=bias_sigma,
                          available=self.available)
        self._cache[key] = out
        return out

    def posterior(self, bias: "BiasModel", tuning: "Tuning") -> float:
        """RMS of the CV posterior bound along each tag's truth (trajectory truth only, else NaN)."""
        import numpy as np

        if self.match.kind != "trajectory":
            return float("nan")
        key = ("post", bias, tuning.range_sigma_m, tuning.accel_psd, tuning.velocity_sigma_mps,
               tuning.bias_sigma_m, tuning.bias_walk)
        if key not in self._cache:
            ref = self.match.xy[self.match.matched]
            parts = []
            for tag in dict.fromkeys(self.tags):
                sel = self.tags == tag
                parts.append(posterior_crlb(self.t[sel], ref[sel], self.anchors, tuning.range_sigma_m, bias,
                                            accel_psd=tuning.accel_psd, tag_height=self.tag_height,
                                            velocity_sigma_mps=tuning.velocity_sigma_mps,
                                            bias_sigma_m=tuning.bias_sigma_m, bias_walk=tuning.bias_walk,
                                            available=self.available[sel]))
            self._cache[key] = np.concatenate(parts) if parts else np.array([])
        return rms(self._cache[key])
