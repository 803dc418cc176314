"""The paper's comparison (Cho et al. 2017, section 4.2) redone on the simulated paper scenario.

The walk of ``uwbcli.simulate`` with its defaults (3 anchors, Table 1 channel errors, 10 Hz, 60 s; seed
``--seed``) is localized by all nine methods three times: uncalibrated; calibrated with Eq. 5 and the true
injected errors; calibrated with a table fitted (Eq. 3-4) from a simulated calibration session at 10
reference points. Prints a Markdown table: position RMSE against the truth (m) and the median time of one
``step`` (one epoch, microseconds; what a live run costs) and of ``run`` per epoch (the whole log at once).

    python benchmarks/paper_comparison.py [--seed 0]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from uwbcli.algorithms import PAPER_METHOD_NAMES, REGISTRY
from uwbcli.calibrate import fit_calibration
from uwbcli.localize import prepare_ranges
from uwbcli.model import CalibrationTable, ChannelCalibration, RangeTable
from uwbcli.simulate import Scenario, simulate_calibration, simulate_walk


def true_calibration(errors: dict) -> CalibrationTable:
    return CalibrationTable([ChannelCalibration(tag, anchor, e.scale_factor_error, e.bias_m)
                             for (tag, anchor), e in errors.items()])


def rmse(track_x: np.ndarray, track_y: np.ndarray, truth: np.ndarray) -> float:
    err2 = (track_x - truth[:, 0]) ** 2 + (track_y - truth[:, 1]) ** 2
    return float(np.sqrt(np.nanmean(err2)))


def step_times_us(cls, prepared, rows) -> float:
    est = cls(prepared.anchors_xy, None, prepared.anchor_ids)
    times = []
    for i in rows:
        t0 = time.perf_counter_ns()
        est.step(float(prepared.t[i]), prepared.ranges[i])
        times.append(time.perf_counter_ns() - t0)
    return float(np.median(times)) / 1000.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    scn = Scenario(seed=args.seed)
    sim = simulate_walk(scn)
    table = RangeTable.from_epochs(sim.epochs)
    cal_sim = simulate_calibration(scn)
    fitted = fit_calibration(RangeTable.from_epochs(cal_sim.epochs), cal_sim.site)
    conditions = {"uncalibrated": None, "calibrated (true errors)": true_calibration(sim.errors),
                  "calibrated (fitted)": fitted}
    prepared = {name: prepare_ranges(table, sim.site, cal) for name, cal in conditions.items()}
    rows = np.arange(len(table))
    print(f"Simulated paper scenario, seed {args.seed}: {len(table)} epochs, {len(sim.site.anchors)} anchors")
    print()
    print("| method | " + " | ".join(f"RMSE {c} (m)" for c in conditions) + " | step (us, median) | run (us/epoch) |")
    print("|---|" + "---|" * (len(conditions) + 2))
    for name in PAPER_METHOD_NAMES:  # the paper's nine (selfcal is batch-only: docs/selfcal.md)
        cls = REGISTRY[name]
        cells = []
        for _cond, prep in prepared.items():
            est = cls(prep.anchors_xy, None, prep.anchor_ids)
            out = est.run(prep.t, prep.ranges)
            cells.append(f"{rmse(out['x'], out['y'], sim.truth_xyz):.3f}")
        prep = prepared["uncalibrated"]
        step_us = step_times_us(cls, prep, rows)
        runs = []
        for _ in range(3):
            est = cls(prep.anchors_xy, None, prep.anchor_ids)
            t0 = time.perf_counter()
            est.run(prep.t, prep.ranges)
            runs.append((time.perf_counter() - t0) / len(rows) * 1e6)
        print(f"| {name} | " + " | ".join(cells) + f" | {step_us:.1f} | {min(runs):.1f} |")


if __name__ == "__main__":
    main()
