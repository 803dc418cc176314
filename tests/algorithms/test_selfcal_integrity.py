"""selfcal never diverges silently (issue 13, item 2): static and nearly straight walks are detected, channel
estimates stay within the integrity bounds, and no row is ``ok`` far from the truth."""

from __future__ import annotations

import numpy as np
import pytest

from uwbcli.algorithms.integrity import STATUS_SUSPECT, IntegrityLimits
from uwbcli.algorithms.selfcal import SelfCal, self_calibrate
from uwbcli.algorithms.selfcal.options import MOTION_MOVING, MOTION_STATIC, MOTION_STRAIGHT
from uwbcli.algorithms.selfcal.result import neighbours_pass
from uwbcli.model import RangeTable
from uwbcli.simulate import Scenario, layout_anchors, simulate_walk
from uwbcli.simulate.faults import BlockedAnchor

# the LIAS-CUHKSZ room (samples/lias/site.json), horizontal
LIAS = {"A0": (-3.42, 3.01), "A1": (0.0, 3.01), "A2": (3.61, 2.98), "A3": (3.60, 0.0), "A4": (3.57, -3.01),
        "A5": (-0.01, -2.97), "A6": (-3.47, -2.96), "A7": (-3.49, -0.01)}
SQUARE = {"A0": (0.0, 0.0), "A1": (10.0, 0.0), "A2": (10.0, 8.0), "A3": (0.0, 8.0)}


def _run(blocked: str | list[BlockedAnchor] | None, seed: int = 0, **scenario):
    """A 60 s simulated session through the SelfCal estimator; ``blocked``: that anchor's ranges get a 1-2 m
    NLOS excess (uniform, every range: the anchor is behind a wall), or the simulator's blocked spells."""
    if scenario.get("anchors") is None:
        scenario.pop("anchors", None)
    faults = {} if isinstance(blocked, str) or blocked is None else {"blocked": blocked}  # the simulator's own
    sim = simulate_walk(Scenario(duration_s=60.0, seed=seed, **faults, **scenario))
    tab = RangeTable.from_epochs(sim.epochs)
    ids = sim.site.anchor_ids
    r = tab.ranges[:, [tab.anchors.index(a) for a in ids]].copy()
    if isinstance(blocked, str):
        r[:, ids.index(blocked)] += np.random.default_rng(seed + 100).uniform(1.0, 2.0, len(r))
    est = SelfCal(sim.site.anchor_xy(), anchor_ids=ids)
    out = est.run(tab.t, r)
    err = np.hypot(out["x"] - sim.truth_xyz[:, 0], out["y"] - sim.truth_xyz[:, 1])
    return est.result, np.array(out["status"]), err, out


def _static(**kw):
    return dict(speed_mps=0.0, **kw)


@pytest.mark.parametrize("anchors, blocked", [(LIAS, "A0"), (LIAS, None), (SQUARE, "A0"), (SQUARE, None),
                                              (None, "A0"), (None, None)])
def test_static_session_is_refused_and_never_ok_far_off(anchors, blocked):
    # before: every row ok, 1-5 m off (8 anchors, A0 blocked: 3.3 m; 4 anchors: 4.4 m), channels up to B 5.7 m
    kw = {"anchors": anchors, "loop": (0.5, 0.3, 2.5, 2.3)} if anchors is LIAS else {"anchors": anchors}
    res, status, err, out = _run(blocked, **_static(noise_std_m=0.05, **kw))
    assert res.motion == MOTION_STATIC
    assert any("too little motion" in w and "held at 0" in w for w in res.warnings)
    assert res.held == res.anchor_ids and np.isnan(res.bias_m).all()  # not estimated, reported as such
    assert not np.any((status == "ok") & (err > 1.0))
    assert np.all(np.isin(status, ["ok", STATUS_SUSPECT]))
    if blocked:  # the blocked anchor's 1-2 m leave inconsistent residuals on every row
        assert np.all(status == STATUS_SUSPECT) and res.suspect == len(status)
        assert any("failed their integrity test" in w for w in res.warnings)


@pytest.mark.slow
def test_straight_walk_is_warned_and_never_ok_far_off():
    straight = dict(loop=(2.0, 3.0, 8.0, 3.02), corner_radius_m=0.005)
    res, status, err, _ = _run(None, **straight)
    assert res.motion == MOTION_STRAIGHT
    assert any("nearly straight" in w for w in res.warnings)
    assert not np.any((status == "ok") & (err > 1.0))
    for anchors in (None, SQUARE):  # one anchor blocked on top: the fit goes astray, the channels are held
        res, status, err, _ = _run("A0", anchors=anchors, **straight)
        assert any("went astray" in w for w in res.warnings)
        assert not np.any((status == "ok") & (err > 1.0))


def test_channel_estimates_stay_within_the_bounds():
    limits = IntegrityLimits()
    for kw in ({"speed_mps": 0.0, "anchors": SQUARE}, {"loop": (2.0, 3.0, 8.0, 3.02), "corner_radius_m": 0.005},
               {"anchors": SQUARE}):
        res, *_ = _run("A0", **kw)
        b, s = res.bias_m[np.isfinite(res.bias_m)], res.scale_factor_error[np.isfinite(res.scale_factor_error)]
        assert np.all(np.abs(b) <= limits.max_bias_m) and np.all(np.abs(s) <= limits.max_scale_error)


def test_moving_walk_unchanged_by_the_verdict():
    res, status, err, _ = _run(None)
    assert res.motion == MOTION_MOVING and not res.held and res.suspect == 0
    assert np.all(status == "ok") and err.max() < 0.3
    # a blocked anchor on a loop: its excess is a bias (within the bounds), the track stays good
    res, status, err, _ = _run("A0", anchors=SQUARE)
    assert not res.held and 1.0 < res.bias_m[0] < 2.0
    assert np.sqrt(np.mean(err ** 2)) < 0.1 and not np.any((status == "ok") & (err > 1.0))


def test_tighter_bounds_hold_the_channel():
    sim = simulate_walk(Scenario(duration_s=60.0, seed=0))
    tab = RangeTable.from_epochs(sim.epochs)
    # the paper's A2 has B = 0.58 m: with max_bias_m 0.3 it is held at 0 and its rows are suspect
    res = self_calibrate(tab.t, tab.ranges, sim.site.anchor_xy(), loss="huber",
                         integrity=IntegrityLimits(max_bias_m=0.3))
    assert "A2" in res.held and np.isnan(res.bias_m[2])
    assert any("A2" in w and "went astray" in w for w in res.warnings)
    assert all(s != "ok" for s in res.status)


def test_per_epoch_anchor_heights():
    # a tag at two heights (0.5 m, then 1.5 m) under anchors at 2.5 m: one dz row per epoch
    sim = simulate_walk(Scenario(duration_s=60.0, seed=4, noise_std_m=0.02))
    xy = sim.truth_xyz[:, :2]
    anchors = sim.site.anchor_xy()
    n = len(xy)
    h = np.where(np.arange(n) < n // 2, 0.5, 1.5)
    dz = 2.5 - h[:, None] * np.ones((1, 3))
    d = np.sqrt(((xy[:, None, :] - anchors[None]) ** 2).sum(axis=2) + dz ** 2)
    r = 1.01 * d + 0.2 + np.random.default_rng(0).normal(0.0, 0.02, d.shape)
    res = self_calibrate(sim.truth_t, r, anchors, anchor_dz=dz)
    assert np.sqrt(np.mean((res.x - xy[:, 0]) ** 2 + (res.y - xy[:, 1]) ** 2)) < 0.05
    assert np.allclose(res.bias_m, 0.2, atol=0.05) and np.allclose(res.scale_factor_error, 0.01, atol=0.01)


@pytest.mark.parametrize("anchors", [LIAS, SQUARE])
def test_channel_astray_over_part_of_the_walk_costs_only_its_faulted_ranges(anchors):
    # A2 +2.5 m over 40 of the 60 s: its estimate goes beyond the bounds. Before: held at 0 with every range in
    # the fit (a second channel then astray too), so every row (all have an A2 range) was suspect
    loop = (-2.5, -2.0, 2.5, 2.0) if anchors is LIAS else (2.0, 2.0, 8.0, 6.0)
    sim = simulate_walk(Scenario(duration_s=60.0, seed=2, anchors=anchors, noise_std_m=0.05, loop=loop))
    tab = RangeTable.from_epochs(sim.epochs)
    ids = sim.site.anchor_ids
    r = tab.ranges[:, [tab.anchors.index(a) for a in ids]].copy()
    fault = (tab.t >= tab.t[0] + 10.0) & (tab.t < tab.t[0] + 50.0)
    clean = self_calibrate(tab.t, r, sim.site.anchor_xy(), loss="huber", anchor_ids=ids)
    r[fault, ids.index("A2")] += 2.5
    res = self_calibrate(tab.t, r, sim.site.anchor_xy(), loss="huber", anchor_ids=ids)
    err = np.hypot(res.x - sim.truth_xyz[:, 0], res.y - sim.truth_xyz[:, 1])
    ok = np.array(res.status) == "ok"
    assert any("A2" in w and "went astray" in w for w in res.warnings)
    assert any("A2" in w and "left out" in w for w in res.warnings)
    j = ids.index("A2")  # estimated again, from its good ranges
    assert "A2" not in res.held and abs(res.bias_m[j] - clean.bias_m[j]) < 0.1
    assert ok[fault].mean() > 0.9 and ok[~fault].mean() > 0.9  # not every row thrown away
    assert err[ok].max() < 0.5 and np.sqrt(np.mean(err[ok] ** 2)) < 0.15



def _square_walk_a2_faulted():
    """4 anchors, 60 s, A2 +2 m from 10 to 40 s: the simulation, its table, the anchor ids, the site-ordered
    ranges with the fault added, and the faulted rows."""
    sim = simulate_walk(Scenario(duration_s=60.0, seed=3, anchors=SQUARE, noise_std_m=0.05, loop=(2.0, 2.0, 8.0, 6.0)))
    tab = RangeTable.from_epochs(sim.epochs)
    ids = sim.site.anchor_ids
    r = tab.ranges[:, [tab.anchors.index(a) for a in ids]].copy()
    fault = (tab.t >= tab.t[0] + 10.0) & (tab.t < tab.t[0] + 40.0)
    r[fault, ids.index("A2")] += 2.0
    return sim, tab, ids, r, fault

def test_channel_faulted_within_the_bounds_leaves_out_its_faulted_ranges():
    # 4 anchors, A2 +2 m over 30 of the 60 s: its estimate (B + 1 m) stays within the bounds. Before: the fault
    # bent the track (1 dof a row) and 405 of 600 rows were ok at 0.93 m RMSE, up to 1.11 m off
    sim, tab, ids, r, fault = _square_walk_a2_faulted()
    res = self_calibrate(tab.t, r, sim.site.anchor_xy(), loss="huber", anchor_ids=ids)
    err = np.hypot(res.x - sim.truth_xyz[:, 0], res.y - sim.truth_xyz[:, 1])
    ok = np.array(res.status) == "ok"
    assert any("A2" in w and "beyond 3 sigma of the fit" in w and "left out" in w for w in res.warnings)
    assert not res.held and ok.mean() > 0.9
    assert err[ok].max() < 0.5 and np.sqrt(np.mean(err[ok] ** 2)) < 0.15


def test_untestable_ranges_neither_leave_out_nor_stretch_the_spell():
    # as above, A0's range missing on every 9th row outside the fault: A2's range there has 2 others on the
    # probe and cannot be tested. Before: counted with the misfits and in the span (0.x to 59.x s for a 10-40 s
    # fault). Now the span and count are the tested misfits', the untestable said apart
    sim, tab, ids, r, fault = _square_walk_a2_faulted()
    gone = ~fault & (np.arange(len(r)) % 9 == 0)
    r[gone, ids.index("A0")] = np.nan
    res = self_calibrate(tab.t, r, sim.site.anchor_xy(), loss="huber", anchor_ids=ids)
    said = [w for w in res.warnings if "A2" in w and "left out" in w]
    first, last = tab.t[fault][[0, -1]] - tab.t[0]
    assert len(said) == 1 and f"({first:.2f} to {last:.2f} s into the log)" in said[0], said
    assert f"{int(gone.sum())} more cannot be tested" in said[0] and f"{int(fault.sum())} of 600" in said[0], said


def test_rows_amid_a_failed_spell_are_not_ok():
    # the sweep's s3p_blk36 (`uwb simulate --seed 2 --blocked A1:20:40 --blocked-excess 3 6`): 3 anchors, A1 NLOS
    # by 3-6 m for 20 s. Nothing can be left out (no probe track without one of 3 anchors); the fit moves the
    # fault onto A2 and before, 14 rows in the spell passed their own test 1.5-3.4 m off, amid failed rows
    res, status, err, _ = _run([BlockedAnchor("A1", 20.0, 40.0, 3.0, 6.0)], 2)
    ok = status == "ok"
    assert any("most rows within 1 s failed" in w for w in res.warnings)
    assert err[ok].max() < 1.5
    assert np.count_nonzero(ok) >= 300  # outside the spell the rows stay ok (344 of 600; before 363)


@pytest.mark.parametrize("seed", [2, 4])
def test_rows_without_a_spare_range_are_judged_by_their_neighbours_on_any_site(seed):
    # 4 anchors (`uwb simulate --anchors 4 --layout paper --blocked A2:20:40 --blocked-excess 3 6`), A3's range
    # in 1 row of 20 only: the other rows have 3 ranges, as on 3 anchors, and the rule applied on 3-anchor sites
    # only: ok rows 7.5 m off (seed 2; 4.2 m seed 4) amid the spell, 1.1-1.3 m without the A3 column
    sim = simulate_walk(Scenario(anchors=layout_anchors(4, "paper"), duration_s=60.0, seed=seed,
                                 loop=(2.0, 1.52, 8.0, 5.52), blocked=[BlockedAnchor("A2", 20.0, 40.0, 3.0, 6.0)]))
    tab = RangeTable.from_epochs(sim.epochs)
    ids = sim.site.anchor_ids
    r = tab.ranges[:, [tab.anchors.index(a) for a in ids]].copy()
    r[np.arange(len(r)) % 20 != 0, ids.index("A3")] = np.nan
    est = SelfCal(sim.site.anchor_xy(), anchor_ids=ids)
    out = est.run(tab.t, r)
    err = np.hypot(out["x"] - sim.truth_xyz[:, 0], out["y"] - sim.truth_xyz[:, 1])
    ok = np.array(out["status"]) == "ok"
    assert err[ok].max() < 2.0  # 1.5 m (seed 2), 1.0 m (seed 4)
    assert np.count_nonzero(ok) >= 340  # 370, 369 of 600 (377, 376 before)


def test_a_row_is_ok_only_when_most_rows_around_it_passed():
    t = np.arange(100) * 0.1
    own = np.ones(100, dtype=bool)
    own[40:60] = False
    own[50] = True  # alone amid failed rows
    own[5] = False  # a failed row amid good ones leaves its neighbours ok
    has_fix = np.ones(100, dtype=bool)
    has_fix[90:] = False  # rows without a fix count neither way
    around = neighbours_pass(t, own, has_fix)
    assert not around[50] and around[4] and around[6] and around[35] and not around[45]
    assert around[90:].all()
    assert neighbours_pass(t, np.ones(100, dtype=bool), has_fix).all()


@pytest.mark.parametrize("anchors", [
    {"A0": (0.0, 0.0), "A1": (8.0, 0.05), "A2": (16.0, -0.05), "A3": (24.0, 0.0)},  # a corridor: nearly in a line
    {"A0": (0.0, 0.0), "A1": (7.0, 0.0), "A2": (14.0, 0.0), "A3": (20.0, 0.0)},  # one wall: exactly in a line
])
def test_anchors_in_a_line_give_no_ok_row(anchors):
    """The red team's corridor and wall (red9 F3): the ranges cannot tell which side of the anchors' line the tag
    walks, and the fit carried the track to the wrong side with channel errors that fit it (ok rows 3.8 m off;
    on the exact line the covariance failed, and its NaN 1-sigma passed the precision test)."""
    result, status, err, _ = _run(None, seed=3, anchors=anchors, loop=(2.0, 1.5, 18.0, 5.5))
    assert not (status == "ok").any()
    assert any("nearly in a line" in w for w in result.warnings)


def test_a_triangle_keeps_its_rows_off_the_edges():
    """The mirror test tries only lines every other anchor is near: the paper's triangle and the square keep
    every row (the clean-walk availability of selfcal)."""
    for anchors in (None, SQUARE):
        _, status, err, _ = _run(None, seed=1, anchors=anchors)
        assert (status == "ok").mean() > 0.98 and err[status == "ok"].max() < 0.5
