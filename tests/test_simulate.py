"""uwb simulate: deterministic, and the ranges follow Eq. (2) with Table 1's errors."""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import run_uwb
from uwbcli.io.rangelog import load_range_table
from uwbcli.io.site import read_site
from uwbcli.simulate import PAPER_CHANNEL_ERRORS, Scenario, simulate_calibration, simulate_walk


def test_same_seed_same_log_other_seed_other_log():
    a, b, c = simulate_walk(Scenario(seed=3)), simulate_walk(Scenario(seed=3)), simulate_walk(Scenario(seed=4))
    assert [e.ranges for e in a.epochs] == [e.ranges for e in b.epochs]
    assert [e.ranges for e in a.epochs] != [e.ranges for e in c.epochs]


def test_walk_is_the_papers_setting():
    sim = simulate_walk(Scenario(duration_s=120.0, seed=5))
    t = np.array([e.t for e in sim.epochs])
    assert abs(np.median(np.diff(t)) - 0.1) < 0.005  # 10 Hz
    speed = np.hypot(*np.diff(sim.truth_xyz, axis=0).T) / np.diff(sim.truth_t)
    assert 0.9 < speed.mean() < 1.1  # about 1 m/s
    anchors = sim.site.anchor_array()
    for j, (sf, bias, noise) in enumerate(PAPER_CHANNEL_ERRORS):
        true = np.hypot(*(sim.truth_xyz - anchors[j]).T)
        meas = np.array([e.ranges[f"A{j}"] for e in sim.epochs])
        # Eq. (2): measured - true = dSF * true + B + u; fit it back
        H = np.column_stack([true, np.ones_like(true)])
        (sf_hat, bias_hat), *_ = np.linalg.lstsq(H, meas - true, rcond=None)
        resid = meas - true - H @ [sf_hat, bias_hat]
        assert abs(sf_hat - sf) < 0.01 and abs(bias_hat - bias) < 0.05
        assert abs(resid.std() - noise) < 0.015


def test_calibration_sessions_are_labelled_points():
    sim = simulate_calibration(Scenario(seed=1), points=10, epochs_per_point=70)
    labels = [e.point for e in sim.epochs]
    assert len(sim.epochs) == 700 and len(set(labels)) == 10
    assert set(labels) == set(sim.site.reference_points)


def test_nlos_and_dropouts():
    sim = simulate_walk(Scenario(seed=2, nlos_rate=0.05, dropout_rate=0.1, anchors={
        "A0": (0.0, 0.0), "A1": (10.0, 0.0), "A2": (10.0, 8.0), "A3": (0.0, 8.0)}))
    missing = sum(4 - len(e.ranges) for e in sim.epochs) / (4 * len(sim.epochs))
    assert 0.07 < missing < 0.13


def test_cli_writes_every_file_and_3d_sites(tmp_path):
    result = run_uwb("simulate", "-d", tmp_path / "s", "--anchors", "4", "--layout", "corners",
                     "--anchor-height", "2.5", "--tags", "2", "--seed", "9", "--duration", "10")
    assert result.returncode == 0, result.stderr
    site = read_site(str(tmp_path / "s" / "site.json"))
    assert site.dim == 3 and site.tag_height == 1.0 and len(site.anchors) == 4
    table = load_range_table(str(tmp_path / "s" / "walk.mcap"))
    assert table.tag_ids() == ["T0", "T1"] and len(table) == 200
    truth = (tmp_path / "s" / "truth.csv").read_text().splitlines()
    assert truth[0] == "t,tag,x,y,z" and len(truth) == 201
    for name in ("walk.csv", "path.csv", "errors.json"):
        assert (tmp_path / "s" / name).exists()
    bad = run_uwb("simulate", "-d", tmp_path / "x", "--bias", "0.1,0.2")
    assert bad.returncode == 2 and b"give 1 or 3 values" in bad.stderr


# -- issue 13: simulated real-world faults --------------------------------------------------------------------

def _table(sim):
    import numpy as np

    ids = sim.site.anchor_ids
    t = np.array([e.t for e in sim.epochs]) - sim.epochs[0].t
    r = np.array([[e.ranges.get(a, np.nan) for a in ids] for e in sim.epochs])
    return t, r, ids


def test_a_scenario_without_faults_is_the_shipped_sample(uwb):
    """samples/regenerate.sh builds samples/sim from the default scenario: the faults change none of its bytes."""
    from tests.conftest import SAMPLES

    r = uwb("simulate", "--seed", "1", "--duration", "60", "-o", "-", "--log-format", "csv")
    assert r.returncode == 0 and r.stdout == (SAMPLES / "sim" / "walk.csv").read_bytes()


def test_faulted_ranges_differ_from_the_clean_walk_only_where_the_faults_are():
    import numpy as np

    from uwbcli.simulate import BlockedAnchor, NearZeroRanges, Scenario, SpikeBurst, simulate_walk

    clean = simulate_walk(Scenario(seed=4))
    faulted = simulate_walk(Scenario(seed=4, near_zero=[NearZeroRanges("A0", 0.05)],
                                     bursts=[SpikeBurst("A1", 20.0, 0.5, 10.0)],
                                     blocked=[BlockedAnchor("A2", 40.0, 50.0)]))
    t, r0, ids = _table(clean)
    _, r1, _ = _table(faulted)
    diff = r1 - r0
    changed = np.nan_to_num(np.abs(diff)) > 0
    near = changed[:, 0]
    assert 10 <= near.sum() <= 50 and np.all(r1[near, 0] == 0.07)  # about 5 % of 600, each 0.07 m
    burst = (t >= 20.0) & (t < 20.5)
    assert np.array_equal(changed[:, 1], burst) and np.allclose(diff[burst, 1], 10.0, atol=1e-6)
    window = (t >= 40.0) & (t < 50.0)
    assert np.array_equal(changed[:, 2], window)
    assert diff[window, 2].min() >= 1.0 - 1e-3 and diff[window, 2].max() <= 2.0 + 1e-3
    assert np.array_equal(clean.truth_xyz, faulted.truth_xyz)  # the truth stays the true position
    again = simulate_walk(Scenario(seed=4, near_zero=[NearZeroRanges("A0", 0.05)],
                                   bursts=[SpikeBurst("A1", 20.0, 0.5, 10.0)],
                                   blocked=[BlockedAnchor("A2", 40.0, 50.0)]))
    assert [e.ranges for e in again.epochs] == [e.ranges for e in faulted.epochs]  # seeded


def test_exponential_blocking_over_the_whole_run_is_positive():

    from uwbcli.simulate import BlockedAnchor, Scenario, simulate_walk

    clean = simulate_walk(Scenario(seed=2))
    blocked = simulate_walk(Scenario(seed=2, blocked=[BlockedAnchor("A1", shape="exponential")]))
    diff = (_table(blocked)[1] - _table(clean)[1])[:, 1]
    assert diff.min() >= 1.0 - 1e-3 and 1.3 < diff.mean() < 1.7  # 1 m + exponential of mean 0.5 m


def test_gaps_and_backward_jumps_are_where_the_options_say(uwb, tmp_path):
    import numpy as np

    from uwbcli.io.timecheck import TimeCheck
    from uwbcli.simulate import DEFAULT_T0, Gap, Scenario, TimeJump, simulate_walk

    sim = simulate_walk(Scenario(seed=3, gaps=[Gap(20.0, 8.0)], time_jumps=[TimeJump(50.0, 10.0)]))
    t = np.array([e.t for e in sim.epochs]) - DEFAULT_T0
    assert len(sim.epochs) == len(sim.truth_t) and np.array_equal(sim.truth_t, t + DEFAULT_T0)
    assert not np.any((t >= 20.0) & (t < 28.0))
    check = TimeCheck()
    for e in sim.epochs:
        check.step(e.tag, e.t)
    assert check.backward.count == 1 and 9.8 < check.backward.largest_s < 10.0
    assert t.max() < 50.0 and np.sum(t >= 40.0) > 150  # 50..60 s now at 40..50 s, after 40..50 s
    assert check.gaps.count == 1 and 8.0 < check.gaps.largest_s < 8.4
    r = uwb("simulate", "-d", tmp_path, "--gap", "20:8", "--time-jump", "50:10", "--seed", "3")
    assert r.returncode == 0, r.stderr
    info = uwb("info", tmp_path / "walk.mcap").stdout.decode()
    assert "1 backward time jump(s)" in info and "1 gap(s) longer than 5 s" in info


def test_a_static_session_stands_still():
    import numpy as np

    from uwbcli.simulate import Scenario, simulate_walk

    sim = simulate_walk(Scenario(static_xy=(4.0, 3.0), seed=1))
    assert np.all(sim.truth_xyz == np.array([4.0, 3.0]))
    ranges = np.array([[e.ranges["A0"]] for e in sim.epochs])
    assert ranges.std() < 0.2  # noise only


def test_the_high_anchors_preset_is_issue_13_item_5():
    import numpy as np

    from uwbcli.simulate import Scenario, simulate_walk

    scn = Scenario.high_anchors()
    assert scn.anchors == {"A0": (0.0, 0.0, 3.6), "A1": (6.0, 0.0, 3.6), "A2": (6.0, 6.0, 3.6), "A3": (0.0, 6.0, 3.6)}
    assert scn.tag_height == 1.0
    sim = simulate_walk(scn)
    assert all((e.scale_factor_error, e.bias_m, e.noise_std_m) == (0.0, -0.3, 0.05) for e in sim.errors.values())
    t, r, ids = _table(sim)
    a = np.array([sim.site.anchors[k] for k in ids])
    true = np.sqrt(((sim.truth_xyz[:, None, :2] - a[None, :, :2]) ** 2).sum(axis=2) + 2.6 ** 2)
    resid = r - (true - 0.3)
    lone = np.abs(resid) > 1.0
    near = lone[:, 1] & (r[:, 1] == 0.07)
    burst = (t >= 30.0) & (t < 30.5)
    assert 1 <= near.sum() <= 6 and np.array_equal(lone[:, 2], burst) and not lone[:, [0, 3]].any()
    assert np.allclose(resid[burst, 2], 10.0, atol=0.3)
    assert abs(np.std(resid[~lone]) - 0.05) < 0.01
    assert [f["kind"] for f in sim.faults] == ["near_zero", "spike_burst"]


def test_simulate_and_bench_take_the_preset(uwb, tmp_path):
    import json

    r = uwb("simulate", "-d", tmp_path, "--scenario", "high-anchors")
    assert r.returncode == 0, r.stderr
    errors = json.loads((tmp_path / "errors.json").read_text())
    assert errors["faults"][1] == {"kind": "spike_burst", "anchor": "A2", "start_s": 30.0, "duration_s": 0.5,
                                   "spike_m": 10.0}
    assert uwb("simulate", "--scenario", "high-anchors", "--anchors", "5", "-d", tmp_path).returncode == 2
    r = uwb("simulate", "--near-zero", "A9:0.1", "-d", tmp_path / "fresh")
    assert r.returncode == 2 and b"--near-zero: unknown anchor 'A9'" in r.stderr
    r = uwb("bench", "--simulate", "--scenario", "high-anchors", "--algo", "ils", "--repeat", "1", "--json", "-")
    assert r.returncode == 0, r.stderr
    assert "high-anchors" in r.stdout.decode()


def test_a_misplaced_anchor_moves_in_the_site_file_only(uwb, tmp_path):
    import json

    clean, moved = tmp_path / "clean", tmp_path / "moved"
    for out, extra in ((clean, ()), (moved, ("--misplace", "A2:0.4,-0.25"))):
        r = uwb("simulate", "-d", out, "--anchors", "4", "--layout", "corners", "--seed", "2", "--log-format", "csv",
                *extra)
        assert r.returncode == 0, r.stderr
    a, b = read_site(str(clean / "site.json")), read_site(str(moved / "site.json"))
    assert b.anchors["A2"] == (a.anchors["A2"][0] + 0.4, a.anchors["A2"][1] - 0.25)
    assert {k: v for k, v in a.anchors.items() if k != "A2"} == {k: v for k, v in b.anchors.items() if k != "A2"}
    for name in ("walk.csv", "truth.csv"):  # the ranges and the truth are those of the true site
        assert (clean / name).read_bytes() == (moved / name).read_bytes()
    faults = json.loads((moved / "errors.json").read_text())["faults"]
    assert faults == [{"kind": "misplaced", "anchor": "A2", "dx_m": 0.4, "dy_m": -0.25}]


@pytest.mark.parametrize("option,value", [("--near-zero", "A9:0.1"), ("--spike-burst", "A9:1:2"),
                                          ("--blocked", "A9:20:40"), ("--stale", "A9:1:2"), ("--swap", "A0,A9"),
                                          ("--misplace", "A9:0.4,0")])
def test_a_fault_on_an_anchor_the_site_lacks_is_a_usage_error_naming_the_option(uwb, tmp_path, option, value):
    """It was the scenario's error (exit 1) naming its fault ("blocked anchor: unknown anchor 'A9'"), not the
    option; with --scenario too. Nothing is written."""
    for preset in ((), ("--scenario", "high-anchors")):
        r = uwb("simulate", "-d", tmp_path / "out", *preset, option, value)
        assert r.returncode == 2, r.stderr
        assert f"Invalid value for {option}: unknown anchor 'A9' (anchors: A0, A1, A2" in r.stderr.decode()
        assert not (tmp_path / "out").exists()


def test_misplace_needs_a_known_anchor_and_two_offsets(uwb, tmp_path):
    r = uwb("simulate", "-d", tmp_path, "--misplace", "A1:0.4")
    assert r.returncode == 2 and b"--misplace" in r.stderr
    r = uwb("simulate", "-d", tmp_path, "--misplace", "A7:0.4,0")
    assert r.returncode == 2 and "Invalid value for --misplace: unknown anchor 'A7'" in r.stderr.decode()
    r = uwb("simulate", "-d", tmp_path, "--mode", "calibration", "--misplace", "A1:0.4,0")
    assert r.returncode == 2  # a fault: walks only


@pytest.mark.parametrize("options, message", [
    (["--blocked", "A0:5:2"], "--blocked: A0: needs start < end"),
    (["--spike-burst", "A0:20:-1"], "--spike-burst: A0: the duration must be positive, got -1.0"),
    (["--stale", "A0:5:0"], "--stale: A0: the duration must be positive, got 0.0"),
    (["--near-zero", "A0:2"], "--near-zero: A0: share must be in (0, 1)"),
    (["--gap", "30:-8"], "--gap: at 30.0 s: the duration must be positive"),
    (["--time-jump", "45:-20"], "--time-jump: at 45.0 s: the jump back must be positive"),
    (["--swap", "A0,A0"], "--swap: A0 with itself"),
    (["--misplace", "A0:1,1", "--misplace", "A0:1,2"], "--misplace: each anchor at most once"),
])
def test_a_fault_option_value_the_scenario_refuses_is_a_usage_error_naming_the_option(uwb, tmp_path, options,
                                                                                      message):
    """The unknown anchor of a fault option was made a usage error (exit 2 naming the option); its other values
    the scenario refuses (a window ending before it starts, a swap of an anchor with itself) were still exit 1
    naming the fault, not the option ('uwb: error: swapped anchors: A0 with itself'). With --scenario too."""
    for preset in ((), ("--scenario", "high-anchors")):
        r = uwb("simulate", "-d", tmp_path / "out", *preset, *options)
        assert r.returncode == 2, r.stderr
        assert r.stderr.decode().splitlines()[-1].startswith(f"Error: Invalid value for {message}"), r.stderr
        assert not (tmp_path / "out").exists()
