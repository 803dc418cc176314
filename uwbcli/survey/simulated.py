"""Simulated anchor-anchor reports (``ma``-style, for `uwb simulate --anchor-ranges`): every pair of anchors
ranged once per report at ``rate_hz``, by Eq. 2 with the reports' own errors:

    r_ij = |a_i - a_j| + b + b_ij + u,   b common, b_ij ~ N(0, bias_spread^2) per pair, u ~ N(0, noise^2)

rounded to millimetres as a DW1000 board prints them. (TREK1000's A0 reports only A0-A1, A0-A2, A1-A2; other
firmwares and DWM1001 auto-positioning range every pair: the simulation gives every pair, or ``pairs``.)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass


@dataclass(frozen=True)
class AnchorRangeErrors:
    noise_std_m: float = 0.1
    bias_m: float = 0.05
    bias_spread_m: float = 0.0


def simulate_anchor_ranges(anchors: dict[str, tuple[float, ...]], duration_s: float, rate_hz: float,
                           t0: float, errors: AnchorRangeErrors = AnchorRangeErrors(), seed: int = 0,
                           pairs: Sequence[tuple[str, str]] | None = None) -> list[tuple[float, dict[str, float]]]:
    """Reports (t, {"A0-A1": r, ...}) over ``duration_s`` (seeded: the same files on every machine)."""
    import numpy as np

    rng = np.random.default_rng(seed + 7)
    ids = list(anchors)
    pairs = list(pairs) if pairs is not None else [(a, b) for k, a in enumerate(ids) for b in ids[k + 1:]]
    pos = {a: np.array(anchors[a], dtype=float) for a in ids}
    true = np.array([math.dist(pos[a], pos[b]) for a, b in pairs])
    pair_bias = errors.bias_m + rng.normal(0.0, errors.bias_spread_m, len(pairs)) if errors.bias_spread_m else \
        np.full(len(pairs), errors.bias_m)
    n = max(1, int(round(duration_s * rate_hz)))
    t = t0 + np.arange(n) / rate_hz + 0.5 / rate_hz
    r = np.round(true + pair_bias + rng.normal(0.0, errors.noise_std_m, (n, len(pairs))), 3)
    keys = [f"{a}-{b}" for a, b in pairs]
    return [(float(round(t[k], 6)), {key: float(v) for key, v in zip(keys, r[k])}) for k in range(n)]
