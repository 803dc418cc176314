"""Simulated walks with the real-log faults of issue 13 (items 1, 3, 5), for the filter tests.

Built from :mod:`uwbcli.simulate`'s walk plus numpy for the faults (lone near-zero ranges, bursts of spikes,
gaps, backward time jumps): deterministic for a seed. Ranges are the slant ones; ``ranges_for(cls)`` gives a
method what ``uwb localize`` would (horizontal for a method that does not model slant ranges).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from uwbcli.localize import prepare_ranges
from uwbcli.model import RangeTable, horizontal_ranges
from uwbcli.simulate import ChannelErrors, Scenario, simulate_walk

SQUARE_2D = {"A0": (0.0, 0.0), "A1": (10.0, 0.0), "A2": (10.0, 8.0), "A3": (0.0, 8.0)}
SQUARE_3D = {"A0": (0.0, 0.0, 3.6), "A1": (6.0, 0.0, 3.6), "A2": (6.0, 6.0, 3.6), "A3": (0.0, 6.0, 3.6)}


@dataclass
class FaultCase:
    anchors: np.ndarray  # (m, 2)
    anchor_ids: list[str]
    anchor_dz: np.ndarray  # (m,) anchor height above the tag
    t: np.ndarray
    slant: np.ndarray  # (n, m) slant ranges with the faults
    truth: np.ndarray  # (n, 2)
    faults: dict[str, np.ndarray] = field(default_factory=dict)  # name -> bool (n,) epochs hit

    def ranges_for(self, cls: type) -> np.ndarray:
        if getattr(cls, "slant_ranges", False):
            return self.slant
        return horizontal_ranges(self.slant, self.anchor_dz, 0.0)

    def run(self, name: str, tuning=None, **kw):
        from uwbcli.algorithms import REGISTRY

        cls = REGISTRY[name]
        est = cls(self.anchors, tuning, self.anchor_ids, anchor_dz=self.anchor_dz)
        return est, est.run(self.t, self.ranges_for(cls), **kw)

    def error(self, out: dict) -> np.ndarray:
        return np.hypot(np.asarray(out["x"]) - self.truth[:, 0], np.asarray(out["y"]) - self.truth[:, 1])


def walk(anchors: dict, bias_m: float, noise_m: float, seed: int, duration_s: float = 60.0,
         tag_height: float | None = None, loop: tuple[float, float, float, float] | None = None,
         speed_mps: float = 1.0) -> FaultCase:
    scn = Scenario(anchors=dict(anchors), duration_s=duration_s, seed=seed, tag_height=tag_height,
                   speed_mps=speed_mps, **({"loop": loop} if loop else {}))
    scn.errors = {("T0", a): ChannelErrors(0.0, bias_m, noise_m) for a in anchors}
    sim = simulate_walk(scn)
    prep = prepare_ranges(RangeTable.from_epochs(sim.epochs), sim.site, tag_height=tag_height)
    slant = prep.slant if prep.slant is not None else prep.ranges
    dz = prep.anchor_dz if prep.anchor_dz is not None else np.zeros(len(prep.anchor_ids))
    return FaultCase(prep.anchors_xy, prep.anchor_ids, np.asarray(dz, dtype=float), prep.t - prep.t[0],
                     slant.copy(), sim.truth_xyz[:, :2].copy())


def lone_range(case: FaultCase, at_s: float, anchor: int = 0, value: float = 0.07) -> FaultCase:
    """One absurd short range (item 3: 0.07 m among 4-6 m ranges)."""
    k = int(np.searchsorted(case.t, at_s))
    case.slant[k, anchor] = value
    case.faults.setdefault("lone", np.zeros(len(case.t), bool))[k] = True
    return case


def burst(case: FaultCase, at_s: float, anchor: int, length_s: float = 0.5, spike_m: float = 10.0) -> FaultCase:
    """A burst of +spike_m ranges on one anchor (item 3: 0.5 s of +10 m)."""
    hit = (case.t >= at_s) & (case.t < at_s + length_s)
    case.slant[hit, anchor] += spike_m
    case.faults.setdefault("burst", np.zeros(len(case.t), bool))[hit] = True
    return case


def item3_static() -> FaultCase:
    """Item 3's session: a tag standing still 6.2-6.6 m from 4 anchors (2D), clean ranges (ILS ~1 cm): a
    standing tag does not excite the per-channel biases of ekf-ec, so what moves them stays."""
    return walk(SQUARE_2D, 0.0, 0.01, seed=3, speed_mps=0.0, loop=(4.0, 4.0, 6.0, 6.0))


def item3_lone() -> FaultCase:
    """Item 3, first case: one lone 0.07 m range at 2 s."""
    return lone_range(item3_static(), 2.0, anchor=1)


def item3_burst() -> FaultCase:
    """Item 3, second case: 0.5 s of +10 m spikes on one anchor at 2 s."""
    return burst(item3_static(), 2.0, anchor=2)


def item5_3d(seed: int = 5) -> FaultCase:
    """Item 5: anchors 3.6 m high on a 6 m square, tag at 1.0 m, slant bias -0.3 m on every channel,
    sigma 0.05 m, 0.3 % lone 0.07 m ranges on A0, one 0.5 s burst of +10 m on A2."""
    case = walk(SQUARE_3D, -0.3, 0.05, seed=seed, tag_height=1.0, loop=(1.0, 1.0, 5.0, 5.0))
    rng = np.random.default_rng(seed)
    lone = rng.random(len(case.t)) < 0.003
    lone[:5] = False
    case.slant[lone, 0] = 0.07
    case.faults["lone"] = lone
    return burst(case, 30.0, anchor=2)
