"""Issue 13's targets for the model-free methods: the simulated 3D case with lone near-zero ranges and a spike
burst, RMSE / median / max per method with default options (and with the paper's plain least squares).

    python benchmarks/trust.py            # prints the table (about 10 s)

The case (issue 13 item 5): 4 anchors at (0,0), (6,0), (6,6), (0,6), z = 3.6 m, tag at z = 1.0 m, a 60 s walk
at 10 Hz inside the square, slant bias -0.3 m on every channel, sigma 0.05 m, 0.3 % of A1's ranges replaced by
0.07 m, one 0.5 s burst of +10 m on A2. Built with uwbcli.simulate's Scenario (the walk) plus numpy (faults).
"""

from __future__ import annotations

import sys
import time

import numpy as np

from uwbcli.algorithms import Tuning
from uwbcli.localize import prepare_ranges, run_method
from uwbcli.model import RangeTable
from uwbcli.simulate import ChannelErrors, Scenario, simulate_walk

ANCHORS = {"A0": (0.0, 0.0, 3.6), "A1": (6.0, 0.0, 3.6), "A2": (6.0, 6.0, 3.6), "A3": (0.0, 6.0, 3.6)}
METHODS = ("ils", "ils-c", "dsrm", "ds")


def high_anchor_case(seed: int = 0, duration_s: float = 60.0):
    """(simulation, prepared ranges with the faults, truth xy (n, 2)) of the issue's 3D case."""
    errors = {("T0", a): ChannelErrors(0.0, -0.3, 0.05) for a in ANCHORS}
    scn = Scenario(seed=seed, anchors=dict(ANCHORS), errors=errors, tag_height=1.0, duration_s=duration_s,
                   loop=(1.0, 1.0, 5.0, 5.0), corner_radius_m=0.5)
    sim = simulate_walk(scn)
    table = RangeTable.from_epochs(sim.epochs, sim.site.anchor_ids)
    rng = np.random.default_rng(seed + 1000)
    r = table.ranges.copy()
    cols = {a: k for k, a in enumerate(table.anchors)}
    n = len(r)
    lone = rng.random(n) < 0.003
    r[lone, cols["A1"]] = 0.07  # lone near-zero ranges on one anchor
    start = n // 3
    r[start:start + 5, cols["A2"]] += 10.0  # a 0.5 s burst of +10 m on another
    table = RangeTable(table.t, table.tags, table.anchors, r, table.points)
    return sim, prepare_ranges(table, sim.site), sim.truth_xyz[:, :2]


def scores(track, truth) -> tuple[float, float, float, int]:
    e = np.hypot(track.data["x"] - truth[:, 0], track.data["y"] - truth[:, 1])
    ok = np.array([s == "ok" for s in track.data["status"]])
    bad_ok = int((ok & (e > 1.0)).sum())
    return float(np.sqrt(np.nanmean(e ** 2))), float(np.nanmedian(e)), float(np.nanmax(e)), bad_ok


def main() -> int:
    sim, prep, truth = high_anchor_case()
    print(f"simulated 3D case: {len(prep.t)} epochs, 4 anchors 2.6 m above the tag, bias -0.3 m, sigma 0.05 m")
    print(f"{'method':8} {'options':10} {'RMSE m':>8} {'median m':>9} {'max m':>7} {'suspect':>8} "
          f"{'ok >1 m':>8} {'us/epoch':>9}")
    for method in METHODS:
        for label, tuning in (("default", Tuning()), ("--robust none", Tuning(robust_loss="none"))):
            t0 = time.perf_counter()
            track = run_method(prep, method, tuning)
            us = (time.perf_counter() - t0) / len(prep.t) * 1e6
            rmse, med, mx, bad_ok = scores(track, truth)
            suspect = track.data["status"].count("suspect")
            print(f"{method:8} {label:10} {rmse:8.3f} {med:9.3f} {mx:7.3f} {suspect:8d} {bad_ok:8d} {us:9.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
