"""Fixtures for the algorithm tests: the simulated paper scenario (seeded), as site-ordered arrays."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from uwbcli.localize import prepare_ranges
from uwbcli.model import CalibrationTable, ChannelCalibration, RangeTable
from uwbcli.simulate import Scenario, Simulation, simulate_walk


@dataclass
class Case:
    sim: Simulation
    anchors: np.ndarray  # (m, 2)
    anchor_ids: list[str]
    t: np.ndarray
    ranges: np.ndarray  # (n, m), as the estimators see them
    truth: np.ndarray  # (n, 2)

    def rmse(self, out: dict) -> float:
        err2 = (out["x"] - self.truth[:, 0]) ** 2 + (out["y"] - self.truth[:, 1]) ** 2
        return float(np.sqrt(np.mean(err2)))


def true_calibration(sim: Simulation) -> CalibrationTable:
    return CalibrationTable([ChannelCalibration(tag, a, e.scale_factor_error, e.bias_m)
                             for (tag, a), e in sim.errors.items()])


def make_case(scn: Scenario, calibrated: bool = False) -> Case:
    sim = simulate_walk(scn)
    prep = prepare_ranges(RangeTable.from_epochs(sim.epochs), sim.site,
                          true_calibration(sim) if calibrated else None)
    return Case(sim, prep.anchors_xy, prep.anchor_ids, prep.t, prep.ranges, sim.truth_xyz[:, :2])


@pytest.fixture(scope="session")
def paper() -> Case:
    """The paper's walk (uwbcli.simulate defaults, 60 s, seed 0), uncalibrated."""
    return make_case(Scenario(seed=0))


@pytest.fixture(scope="session")
def paper_calibrated() -> Case:
    """The same walk with Eq. 5 applied with the true injected errors."""
    return make_case(Scenario(seed=0), calibrated=True)
