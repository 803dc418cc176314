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
from uwbcli.simulate.faults import BlockedAnchor, Gap, NearZeroRanges, SpikeBurst, StaleRange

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


@pytest.mark.parametrize("seed", [1, 11])
def test_one_nlos_anchor_of_four_is_never_ok_metres_off(seed):
    """A1 blocked (1-2 m excess) from 20 to 40 s: once it dragged the state the gate rejected a good anchor and
    kept the biased one, ok with sx 0.07 m 2.7-3.6 m off. Three kept of four cannot outvote the one rejected:
    those epochs are suspect now (epochs.settle)."""
    scn = Scenario(anchors=layout_anchors(4, "corners"), loop=LOOP, seed=seed, blocked=[BlockedAnchor("A1", 20, 40)])
    err, _ = ok_errors(scn, "ekf")
    assert err.max() < 1.0 and len(err) > 350


def test_a_ckf_that_reacquires_on_three_of_six_anchors_is_not_ok():
    """The known 6-anchor case: after a 4 s gap the CKF re-acquired 3-9 m off, three ranges kept and three
    rejected every epoch, ok for 5 s (49 ok fixes > 1.5 m, worst 9.87 m)."""
    scn = Scenario(anchors=layout_anchors(6), loop=LOOP, duration_s=120.0, seed=3,
                   bursts=[SpikeBurst("A1", 20, 3, 5)], blocked=[BlockedAnchor("A2", 40, 70)], gaps=[Gap(80, 4)],
                   near_zero=[NearZeroRanges("A0", 0.02)], stale=[StaleRange("A3", 90, 3)])
    err, _ = ok_errors(scn, "ckf")
    assert err.max() < 1.5 and len(err) > 1000


def test_smoothed_rows_carry_their_own_status():
    """A0 and A1 swapped in the log: the smoother moves ekf-ec's positions up to 10 m off while the rows kept the
    forward statuses (169 ok fixes > 1.5 m, forward 60). Each smoothed row is re-tested on its epoch's ranges."""
    from uwbcli.algorithms.smoother import smooth_run
    from uwbcli.simulate.faults import SwappedAnchors

    sim = simulate_walk(Scenario(anchors=layout_anchors(4, "corners"), loop=LOOP, seed=1,
                                 swaps=[SwappedAnchors("A0", "A1")]))
    prep = prepare_ranges(RangeTable.from_epochs(sim.epochs), sim.site)
    est = REGISTRY["ekf-ec"](prep.anchors_xy, Tuning(), prep.anchor_ids)
    out = smooth_run(est, prep.t, prep.ranges)
    ok = np.array(out["status"]) == "ok"
    err = np.hypot(out["x"] - sim.truth_xyz[:, 0], out["y"] - sim.truth_xyz[:, 1])[ok]
    assert np.count_nonzero(err > 1.5) <= 0.1 * 169 and err.max() < 3.0
    forward = REGISTRY["ekf-ec"](prep.anchors_xy, Tuning(), prep.anchor_ids).run(prep.t, prep.ranges)
    assert not (ok & (np.array(forward["status"]) != "ok")).any()  # the re-test never promotes a forward row
    clean = clean_smoothed_ok()
    assert clean > 0.97 * 600  # a clean walk's smoothed rows stay ok


def clean_smoothed_ok() -> int:
    """How many smoothed ekf rows of the clean 4-anchor walk are ok."""
    from uwbcli.algorithms.smoother import smooth_run

    sim = simulate_walk(Scenario(anchors=layout_anchors(4, "corners"), loop=LOOP, seed=1))
    prep = prepare_ranges(RangeTable.from_epochs(sim.epochs), sim.site, true_calibration(sim))
    out = smooth_run(REGISTRY["ekf"](prep.anchors_xy, Tuning(), prep.anchor_ids), prep.t, prep.ranges)
    return int(np.count_nonzero(np.array(out["status"]) == "ok"))


@pytest.mark.parametrize("name", ["ckf", "ckf-c"])
def test_a_ckf_after_a_short_gap_restarts_from_a_fix(name):
    """A 4 s gap (under the 5 s restart): the prior's sigma is 3.6 m, and the CKF's cubature P_zz passed a
    re-acquisition 3.3 m off (the EKF's linearised S failed it). A prior wider than 1.5 m restarts from a fix."""
    scn = Scenario(anchors=layout_anchors(4, "corners"), loop=LOOP, seed=2, gaps=[Gap(30, 4)])
    err, _ = ok_errors(scn, name)
    assert err.max() < 1.0 and len(err) > 540


@pytest.mark.parametrize("name", ["ekf-c", "ckf-c"])
def test_a_slow_regular_logger_is_tracked_not_restarted(name):
    """One epoch every 2 s: the prior's sigma is 1.6 m at every epoch (above the 1.5 m of a gap's restart), but
    2 s is this log's interval, not a gap: the filter tracks (before: reinitialised at every epoch, 1 ok of 150).
    A gap is more than 3 running intervals (epochs.wide_prior). Its gated restarts (every ~20 s, about every other
    epoch suspect at this rate) each put the track on probation (epochs.settle: 7 epochs, 14 s, here): 91 -> 67 ok."""
    scn = Scenario(anchors=layout_anchors(4, "corners"), loop=LOOP, seed=2, rate_hz=0.5, duration_s=300.0)
    err, _ = ok_errors(scn, name, calibrated=True)
    assert len(err) > 0.4 * 150 and err.max() < 1.5


@pytest.mark.parametrize("name", ["ckf", "ckf-c"])
def test_a_track_lost_on_two_ranges_restarts_not_ok_metres_off(name):
    """The paper's three anchors, A0 stale for 20 s (its repeats dropped): two ranges let the CKF's position sigma
    grow to 5.4 m, then one update on three ranges collapsed it to 0.07 m 6-11 m off, ok (the sweep's
    r2cal3_stale20: ckf 588 ok, worst 11.4 m). A state whose own sigma is that wide restarts from a fix."""
    scn = Scenario(seed=51, stale=[StaleRange("A0", 20.0, 20.0)])
    err, dropped = ok_errors(scn, name, calibrated=True)
    assert dropped > 100 and err.max() < 1.0 and len(err) > 400


def raw_ok_sigmas(scn: Scenario, name: str) -> tuple[np.ndarray, np.ndarray]:
    """The errors (m) of a filter's ok fixes on the scenario's raw (uncalibrated) walk and each one's error in its
    reported sigmas, ``max(|ex| / sx, |ey| / sy)`` (bench's sigma_ratios; sx, sy with the channel term, as
    ``uwb localize`` writes them)."""
    from uwbcli.algorithms.channel_sigma import add_channel_term

    sim = simulate_walk(scn)
    prep = prepare_ranges(RangeTable.from_epochs(sim.epochs), sim.site)
    cls, tuning = REGISTRY[name], Tuning()
    out = cls(prep.anchors_xy, tuning, prep.anchor_ids).run(prep.t, prep.ranges)
    add_channel_term(out, prep.ranges, prep.anchors_xy, None, cls, tuning, False, tags=["T0"] * len(prep.t),
                     carry={})
    ok = np.array(out["status"]) == "ok"
    ex, ey = out["x"] - sim.truth_xyz[:, 0], out["y"] - sim.truth_xyz[:, 1]
    ratio = np.maximum(np.abs(ex) / out["sx"], np.abs(ey) / out["sy"])
    return np.hypot(ex, ey)[ok], ratio[ok]


@pytest.mark.parametrize("name", ["ekf", "ckf"])
def test_errors_ignored_filters_on_raw_nlos_ranges_are_not_ok_beyond_their_sigma(name):
    """The paper's 3 anchors, 20 % NLOS, raw ranges: the consistency test's per-channel robust scale had learnt the
    NLOS ranges the gate kept (0.5-0.76 m), so one 2.3 m long passed and dragged the state, ok 2-4.3 m off at sigma
    0.6 m (ekf 5.9 %, ckf 5.5 % of ok fixes beyond 3 sigma, worst 2.14 / 4.30 m). The filters without bias states
    cap that scale at the integrity floor now (ekf.consistent): 1.1-1.2 %, worst 1.63 m."""
    err, ratio = raw_ok_sigmas(Scenario(nlos_rate=0.2, seed=2), name)
    assert len(err) > 200
    assert np.mean(ratio > 3.0) < 0.02 and err.max() < 2.0


@pytest.mark.parametrize("name", ["ekf", "ckf"])
def test_errors_ignored_filters_keep_a_clean_raw_walk_ok(name):
    """The same walk without NLOS: its raw channels' biases (Table 1) pass the floor, every fix but the start's ok."""
    err, ratio = raw_ok_sigmas(Scenario(seed=2), name)
    assert len(err) > 590 and np.mean(ratio > 3.0) == 0.0
