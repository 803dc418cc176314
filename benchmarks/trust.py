"""Issue 13's targets on the simulated 3D case (``uwb simulate --scenario high-anchors``): RMSE / median / max
error per method with default options over several seeds, the fixes marked ok more than 1 m off, and the
paper's plain least squares beside the model-free methods.

    python benchmarks/trust.py              # 4 seeds, every method (about a minute on 2 cores)
    python benchmarks/trust.py --seeds 1

The case (issue 13 item 5, :meth:`uwbcli.simulate.Scenario.high_anchors`): 4 anchors at (0,0), (6,0), (6,6),
(0,6), z = 3.6 m, the tag at z = 1.0 m walking a loop inside for 60 s at 10 Hz, a slant bias of -0.3 m on every
channel, sigma 0.05 m, 0.3 % of A1's ranges replaced by 0.07 m, one 0.5 s burst of +10 m on A2. Targets:
ils-c <= 0.08 m RMSE, ekf-c and ckf-c <= 0.07 m, max error <= 0.5 m for every method but ds; no fix ok > 1 m off.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from uwbcli.algorithms import METHOD_NAMES, Tuning  # noqa: E402
from uwbcli.localize import prepare_ranges, run_method  # noqa: E402
from uwbcli.model import RangeTable  # noqa: E402
from uwbcli.simulate import scenario_preset, simulate_walk  # noqa: E402

TARGET_RMSE = {"ils-c": 0.08, "ekf-c": 0.07, "ckf-c": 0.07}
TARGET_MAX_M = 0.5  # every method but ds


def high_anchor_case(seed: int = 0):
    """(prepared ranges, truth xy (n, 2)) of the issue's 3D case for one seed."""
    sim = simulate_walk(scenario_preset("high-anchors", seed=seed))
    table = RangeTable.from_epochs(sim.epochs, sim.site.anchor_ids)
    return prepare_ranges(table, sim.site), sim.truth_xyz[:, :2]


def scores(track, truth: np.ndarray) -> tuple[float, float, float, int, int]:
    """RMSE, median, max over the ok fixes; ok fixes > 1 m off; suspect fixes."""
    e = np.hypot(track.data["x"] - truth[:, 0], track.data["y"] - truth[:, 1])
    ok = np.array([s == "ok" for s in track.data["status"]])
    eo = e[ok]
    return (float(np.sqrt(np.mean(eo ** 2))), float(np.median(eo)), float(eo.max()), int((eo > 1.0).sum()),
            track.data["status"].count("suspect"))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=4)
    args = parser.parse_args()
    cases = [high_anchor_case(seed) for seed in range(args.seeds)]
    print(f"simulated 3D case (high-anchors), {args.seeds} seed(s) x {len(cases[0][0].t)} epochs; figures over the "
          f"ok fixes, worst seed for max")
    print(f"{'method':8} {'options':14} {'RMSE m':>7} {'median m':>9} {'max m':>7} {'ok>1m':>6} {'suspect':>8} "
          f"{'us/epoch':>9}  target")
    for method in METHOD_NAMES:
        variants = [("default", Tuning())]
        if method in ("ils", "ils-c", "dsrm", "ds"):
            variants.append(("--robust none", Tuning(robust_loss="none")))
        for label, tuning in variants:
            rows, seconds = [], 0.0
            for prep, truth in cases:
                t0 = time.perf_counter()
                track = run_method(prep, method, tuning)
                seconds += time.perf_counter() - t0
                rows.append(scores(track, truth))
            rmse = float(np.sqrt(np.mean([r[0] ** 2 for r in rows])))
            med = float(np.mean([r[1] for r in rows]))
            worst = max(r[2] for r in rows)
            bad_ok, suspect = sum(r[3] for r in rows), sum(r[4] for r in rows)
            us = seconds / sum(len(p.t) for p, _ in cases) * 1e6
            target = []
            if label == "default":
                if method in TARGET_RMSE:
                    met = "met" if rmse <= TARGET_RMSE[method] else "MISSED"
                    target.append(f"RMSE <= {TARGET_RMSE[method]}: {met}")
                if method != "ds":
                    target.append(f"max <= {TARGET_MAX_M}: {'met' if worst <= TARGET_MAX_M else 'MISSED'}")
            print(f"{method:8} {label:14} {rmse:7.3f} {med:9.3f} {worst:7.3f} {bad_ok:6d} {suspect:8d} {us:9.1f}  "
                  f"{'; '.join(target)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
