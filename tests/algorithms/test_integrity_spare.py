"""Verifiability of every fix (raim.verified): k excluded ranges need k + 1 spare ranges left, a fix that
excluded nothing needs its own protection level within the protection limit, and DS's ambiguity test scores a
leave-one-out subset by its least-squares fix. The faulted 5-anchor walk below had ok fixes 2-3 m off."""

from __future__ import annotations

import numpy as np
import pytest

from uwbcli.algorithms import REGISTRY, Tuning
from uwbcli.algorithms.integrity import IntegrityLimits
from uwbcli.algorithms.raim import verified
from uwbcli.localize import prepare_ranges, run_method
from uwbcli.model import RangeTable
from uwbcli.simulate import Scenario, layout_anchors, simulate_walk
from uwbcli.simulate.faults import BlockedAnchor, Gap, NearZeroRanges, SpikeBurst, StaleRange

BOUND_M = 1.5  # what no ok fix of this walk may exceed (docs/algorithms.md, "Status and integrity")


@pytest.fixture(scope="module")
def five_anchor_faults():
    """`uwb simulate --anchors 5 --duration 120 --seed 3 --spike-burst A1:20:3:5 --blocked A2:40:70 --gap 80:4
    --near-zero A0:0.02 --stale A3:90:3` (uncalibrated: Table 1's channel biases, 0.2-0.6 m)."""
    scn = Scenario(anchors=layout_anchors(5, "paper"), loop=(2.0, 1.52, 8.0, 5.52), duration_s=120.0, seed=3,
                   near_zero=[NearZeroRanges("A0", 0.02)], bursts=[SpikeBurst("A1", 20.0, 3.0, 5.0)],
                   blocked=[BlockedAnchor("A2", 40.0, 70.0)], gaps=[Gap(80.0, 4.0)],
                   stale=[StaleRange("A3", 90.0, 3.0)])
    sim = simulate_walk(scn)
    assert len(sim.epochs) == 1159  # the same walk as the command line
    prep = prepare_ranges(RangeTable.from_epochs(sim.epochs, sim.site.anchor_ids), sim.site)
    tracks = {name: run_method(prep, name, Tuning()) for name in ("ds", "dsrm", "ils", "ils-c")}
    return sim, prep, tracks


def _ok_errors(sim, track) -> tuple[np.ndarray, np.ndarray]:
    ok = np.array([s == "ok" for s in track.data["status"]])
    e = np.hypot(track.data["x"] - sim.truth_xyz[:, 0], track.data["y"] - sim.truth_xyz[:, 1])
    return ok, e


@pytest.mark.parametrize("name", ["ds", "dsrm", "ils", "ils-c"])
def test_a_biased_anchor_among_five_leaves_no_ok_fix_far_off(five_anchor_faults, name: str) -> None:
    """Before: ds ok 3.1 m off, ils 2.4 m, ils-c 2.1 m (dsrm 1.2 m)."""
    sim, _, tracks = five_anchor_faults
    ok, e = _ok_errors(sim, tracks[name])
    assert ok.mean() > 0.2  # the test did not just give up: most methods keep a quarter to three quarters
    assert np.nanmax(e[ok]) < BOUND_M


def test_the_protection_limit_is_what_catches_a_fault_the_bias_unknown_absorbed(five_anchor_faults) -> None:
    """ILS-C fits the near-zero A0 range (2.8 m short) with its bias and position: nothing excluded, residuals
    small; only the fix's own protection level (2.7-3.1 m there) says one fault could move it that far."""
    sim, prep, tracks = five_anchor_faults
    loose = run_method(prep, "ils-c", Tuning(integrity=IntegrityLimits(protection_limit_m=1e9)))
    ok_loose, e = _ok_errors(sim, loose)
    assert np.nanmax(e[ok_loose]) > BOUND_M
    ok, _ = _ok_errors(sim, tracks["ils-c"])
    assert not (ok & ~ok_loose).any()  # the limit only takes fixes away


@pytest.mark.parametrize("name", ["ds", "dsrm", "ils", "ils-c"])
def test_an_ok_fix_keeps_more_spare_ranges_than_it_excluded(five_anchor_faults, name: str) -> None:
    sim, prep, tracks = five_anchor_faults
    track = tracks[name]
    ok = np.array([s == "ok" for s in track.data["status"]])
    rejected = np.asarray(track.data["rejected"], dtype=float)
    present = np.isfinite(prep.ranges).sum(axis=1)
    spare = present - rejected - (3 if name == "ils-c" else 2)
    excluded = ok & (rejected >= 1)
    assert (spare[excluded] >= rejected[excluded] + 1).all()
    # 2 unknowns of 5 ranges: one exclusion leaves 2 spare, enough (ok fixes do exclude); ILS-C's 3 leave 1
    assert excluded.any() == (name != "ils-c")


def test_verified_counts_the_exclusions() -> None:
    anchors = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 8.0], [0.0, 8.0], [5.0, 9.0], [5.0, -1.0]])
    p = np.array([[5.0, 4.0]] * 4)
    r = np.hypot(*(p[0] - anchors).T)[None].repeat(4, axis=0)
    w = np.ones(r.shape)
    w[1, 0] = 0.0  # one excluded: 3 spare left, protection level well within 1 m in the middle
    w[2, :2] = 0.0  # two excluded: 2 spare left, fewer than 3
    w[3, :3] = 0.0  # three: 1 spare
    assert verified(anchors, r, p, w, 2, Tuning()).tolist() == [True, True, False, False]
    loose = Tuning(integrity=IntegrityLimits(alert_limit_m=1e9))
    assert verified(anchors, r, p, w, 2, loose).tolist() == [True, True, False, False]  # no limit buys it back


def test_a_fix_that_excluded_nothing_needs_its_own_protection_level() -> None:
    """Four corners, ILS-C (one spare range): near the middle the protection level is below 2 m, near a corner
    above; with three anchors (no spare range) nothing can be tested and the fix passes."""
    anchors = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 8.0], [0.0, 8.0]])
    p = np.array([[5.0, 4.0, 0.3], [0.8, 0.7, 0.3]])
    r = np.hypot(*(p[:, None, :2] - anchors[None]).transpose(2, 0, 1)) + 0.3
    w = np.ones(r.shape)
    assert verified(anchors, r, p, w, 3, Tuning()).tolist() == [True, False]
    assert verified(anchors, r, p, w, 3, Tuning(integrity=IntegrityLimits(protection_limit_m=1e9))).all()
    assert verified(anchors[:3], r[:, :3], p, w[:, :3], 3, Tuning()).all()


def test_ds_does_not_keep_the_mirror_fix_that_dropped_the_range_telling_them_apart() -> None:
    """Epoch 58.2 s of the walk above: A0, A4, A1 on y = 0, the tag 1.5 m above them, A2 blocked (+2.8 m). DS
    dropped A3 and kept the mirror fix below the line, 3.1 m off, ok: the subset without A2 fits as well once
    scored by its least-squares fix (its DS root left 0.8-0.9 m residuals)."""
    anchors = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 8.0], [0.0, 8.0], [5.0, 0.0]])
    truth = np.array([5.160156, 1.52])
    row = REGISTRY["ds"](anchors, Tuning()).step(0.0, np.array([5.552, 5.449, 10.918, 8.378, 1.847]))
    assert row["status"] != "ok" or np.hypot(row["x"] - truth[0], row["y"] - truth[1]) < 1.0


def test_a_fault_that_leaves_no_residual_has_no_protection_level():
    """Three anchors on a line and a fourth off it, the tag on the line: the fourth range alone says y, so its
    fault moves the fix and leaves no residual (S_ii = 0): the protection level is infinite, not that of the
    other ranges (it was 0.39 m here, while at y = 1e-4 it is 15,716 m)."""
    from uwbcli.algorithms.raim import protection_level

    anchors = np.array([[0.0, 0.0], [5.0, 0.0], [10.0, 0.0], [5.0, 8.0]])
    used = np.ones((2, 4), dtype=bool)
    p = np.array([[3.0, 0.0], [3.0, 2.0]])
    hpl = protection_level(anchors, p, used, 2, 0.25, 1e-3)
    assert np.isinf(hpl[0]) and np.isfinite(hpl[1]) and hpl[1] > 0
