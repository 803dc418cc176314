"""The filters' coasting rule (epochs.coasting): an `ok` epoch without a spare range is ok only within COAST_S of
the track's last verified epoch. On `uwb simulate` walks through the installed `uwb`: a stale anchor whose
dropped range left two for 20 s (ok 3.6 m off before), and a dropout walk whose short runs of two ranges stay
ok."""

from __future__ import annotations

from tests.cli.test_filter_restarts import bench


def test_two_ranges_for_20_s_are_not_ok(tmp_path):
    """The paper's three anchors, A0's range frozen from 20 s (dropped as stale repeats): the filters ran on A1
    and A2 alone, ok for 20 s, ekf and ckf 3.6 m off, ekf-c and ckf-c 2.4 m (their uncalibrated biases, then
    the mirror across A1-A2)."""
    methods = bench(tmp_path, "--seed", "2", "--duration", "40", "--stale", "A0:20:20")
    for name, m in methods.items():
        assert m["max_ok_error_m"] < 1.5, name  # 1.2 m: the first second of the stale run
        assert 200 <= m["ok_fixes"] <= 215, name  # the 20 s before, the probation, one coasting second


def test_short_runs_of_two_ranges_stay_ok(tmp_path):
    """Three anchors, 30 % of single ranges missing (44 % of the epochs have two): the runs of two are short, so
    the bias filters keep 96 % of their ok fixes (383 -> 368 of 400); ekf and ckf, locked on a mirror image
    before (ok 11.7 m off), keep the fixes near the truth."""
    methods = bench(tmp_path, "--seed", "2", "--duration", "40", "--dropout", "0.3")
    for name, m in methods.items():
        assert m["max_ok_error_m"] < 2.0, name  # 1.75 m (ekf, ckf), 0.7-0.8 m the bias filters
        # ekf, ckf 164 / 166 since their raw consistency test's variance is capped at the floor (fourteenth round;
        # 193 before, the same worst ok fix): the raw paper channels' biases (0.26-0.58 m) are theirs to carry
        assert m["ok_fixes"] >= (150 if name in ("ekf", "ckf") else 360), name


def test_a_failed_epoch_ends_the_coast(tmp_path):
    """Three anchors, 20 % dropout, 5 % NLOS: after the verified epoch at 74.3 s two three-range epochs failed
    (suspect), and the one- and two-range epochs within the second after 74.3 s were ok 4.3 m off (ekf, ckf):
    a failed epoch that had ranges ends the coast (worst ok 4.34 -> 2.03 m)."""
    methods = bench(tmp_path, "--seed", "4", "--duration", "120", "--dropout", "0.2", "--nlos-rate", "0.05")
    for name, m in methods.items():
        assert m["max_ok_error_m"] < 2.5, name  # 2.0 m (ekf, ckf), 1.0 m the bias filters
        # 786 (ekf, ckf: 1041 before the capped raw consistency test, fourteenth round), 1034 (ekf-c, ckf-c) of 1200
        assert m["ok_fixes"] >= (750 if name in ("ekf", "ckf") else 1000), name
