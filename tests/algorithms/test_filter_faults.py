"""The filters' ``ok`` does not outlive a fault: each case is a seeded walk on four corner anchors with one fault
(the filt7 sweep's cases), and every ``ok`` fix is checked against the truth."""

from __future__ import annotations

import numpy as np
import pytest

from tests.algorithms.conftest import true_calibration
from uwbcli.algorithms import REGISTRY, Tuning
from uwbcli.localize import prepare_ranges
from uwbcli.model import RangeTable
from uwbcli.simulate import Scenario, layout_anchors, simulate_walk
from uwbcli.simulate.faults import StaleRange

LOOP = (2.0, 1.52, 8.0, 5.52)  # `uwb simulate`'s loop in its default 10 x 8 m room


def ok_errors(scn: Scenario, name: str, calibrated: bool = False) -> tuple[np.ndarray, int]:
    """The errors (m) of a filter's ok fixes on the scenario's walk, and how many ranges were dropped as stale."""
    sim = simulate_walk(scn)
    prep = prepare_ranges(RangeTable.from_epochs(sim.epochs), sim.site, true_calibration(sim) if calibrated else None)
    out = REGISTRY[name](prep.anchors_xy, Tuning(), prep.anchor_ids).run(prep.t, prep.ranges)
    ok = np.array(out["status"]) == "ok"
    err = np.hypot(out["x"] - sim.truth_xyz[:, 0], out["y"] - sim.truth_xyz[:, 1])
    dropped = sum(int(n.split()[0]) for n in prep.notes or [] if "stale" in n)
    return err[ok], dropped


@pytest.mark.parametrize("name", ["ekf-c", "ckf-c"])
def test_a_stale_anchor_is_dropped_not_tracked(name):
    """A1's last range repeated for 5 s (the TREK1000 logger's habit): the repeats are dropped in range
    preparation, so the filter never drifts after them (before: 30 ok fixes > 1.5 m, worst 3.3 m)."""
    scn = Scenario(anchors=layout_anchors(4, "corners"), loop=LOOP, seed=3, stale=[StaleRange("A1", 25.0, 5.0)])
    err, dropped = ok_errors(scn, name, calibrated=True)
    assert 40 <= dropped <= 50  # 5 s at 10 Hz, less the first repeats chance still explains
    assert len(err) > 0.95 * 600 and err.max() < 0.5
