"""Robust (Huber / Cauchy IRLS) model-free methods: NLOS outliers, weights, the rejected column."""

from __future__ import annotations

import numpy as np
import pytest

from uwbcli.algorithms import REGISTRY, Tuning
from uwbcli.algorithms.base import robust_weight_function
from uwbcli.algorithms.integrity import IntegrityLimits
from uwbcli.algorithms.robust import MAD_TO_SIGMA, irls_weights, mad_sigma, reweighting_loop
from uwbcli.localize import prepare_ranges, run_method
from uwbcli.model import RangeTable
from uwbcli.simulate import ChannelErrors, Scenario, simulate_walk

PLAIN = Tuning(robust_loss="none")  # the paper's least squares (robust is the default)
FIVE = {"A0": (0.0, 0.0), "A1": (10.0, 0.0), "A2": (10.0, 7.0), "A3": (0.0, 7.0), "A4": (5.0, 8.0)}


def _nlos_walk(anchors, seed=1):
    """Calibrated channels (no bias, no scale error, 0.1 m noise) and 5 % NLOS ranges (+1.5 m mean excess)."""
    errors = {("T0", a): ChannelErrors(0.0, 0.0, 0.1) for a in anchors}
    sim = simulate_walk(Scenario(seed=seed, anchors=anchors, errors=errors, nlos_rate=0.05, nlos_mean_m=1.5,
                                 duration_s=30.0))
    return sim, prepare_ranges(RangeTable.from_epochs(sim.epochs, sim.site.anchor_ids), sim.site)


def _rmse(track, sim, ok_only: bool = False):
    e2 = (track.data["x"] - sim.truth_xyz[:, 0]) ** 2 + (track.data["y"] - sim.truth_xyz[:, 1]) ** 2
    if ok_only:
        e2 = e2[np.array([s == "ok" for s in track.data["status"]])]
    return float(np.sqrt(np.nanmean(e2)))


@pytest.fixture(scope="module")
def five():
    return _nlos_walk(FIVE)


@pytest.fixture(scope="module")
def four():
    return _nlos_walk({a: FIVE[a] for a in ("A0", "A1", "A2", "A3")})


@pytest.mark.parametrize("method", ["ils", "ils-c", "dsrm"])
@pytest.mark.parametrize("loss", ["huber", "cauchy"])
def test_robust_beats_least_squares_with_nlos_outliers(five, method, loss):
    sim, prep = five
    plain = run_method(prep, method, PLAIN)
    robust = run_method(prep, method, Tuning(robust_loss=loss))
    assert _rmse(robust, sim) < 0.8 * _rmse(plain, sim)
    assert "rejected" not in plain.columns
    assert robust.columns[-4:] == ["rejected", "sx", "sy", "status"]
    ok = np.array([s == "ok" for s in robust.data["status"]])
    # the rest: epochs with NLOS left over fail their integrity test, or excluded a range and the 4 left cannot
    # bound one more fault within the 1 m alert limit (measured: ils 0.94, ils-c 0.87, dsrm 0.93 ok; with
    # --alert-limit 2: 0.98, 0.94, 0.99)
    assert ok.mean() > 0.85
    e = np.hypot(robust.data["x"] - sim.truth_xyz[:, 0], robust.data["y"] - sim.truth_xyz[:, 1])
    assert np.nanmax(e[ok]) < 1.1


@pytest.mark.parametrize("method", ["ils", "dsrm"])
def test_robust_helps_with_four_anchors_too(four, method):
    sim, prep = four
    # calibrated channels (0.1 m noise): the scale's sigma floor (0.25 m, for uncalibrated logs) is lowered to
    # the noise here. Scored as scripts use a track, over its ok fixes: with 4 anchors a rejected range leaves
    # no redundancy, so robust DSRM marks those epochs suspect (over every fix, suspect ones included, it is
    # 0.52 m against 0.505 m plain; over the ok fixes 0.12 m against 0.20 m)
    tuning = Tuning(robust_loss="cauchy", integrity=IntegrityLimits(sigma_floor_m=0.1))
    robust, plain = run_method(prep, method, tuning), run_method(prep, method, PLAIN)
    assert _rmse(robust, sim, ok_only=True) < _rmse(plain, sim, ok_only=True)
    assert robust.data["status"].count("ok") > 0.4 * len(prep.t)


def test_rejected_counts_the_outliers(five):
    sim, prep = five
    robust = run_method(prep, "ils", Tuning(robust_loss="huber"))
    rejected = robust.data["rejected"]
    ranges = int(np.isfinite(prep.ranges).sum())
    total = float(np.nansum(rejected))
    # about 5 % of the ranges carry an NLOS excess (exponential: the small ones are not outliers)
    assert 0.01 * ranges < total < 0.08 * ranges
    assert set(np.unique(rejected[np.isfinite(rejected)])) <= {0.0, 1.0, 2.0, 3.0}


def test_no_outliers_robust_changes_little():
    anchors = FIVE
    errors = {("T0", a): ChannelErrors(0.0, 0.0, 0.1) for a in anchors}
    sim = simulate_walk(Scenario(seed=2, anchors=anchors, errors=errors, duration_s=20.0))
    prep = prepare_ranges(RangeTable.from_epochs(sim.epochs, sim.site.anchor_ids), sim.site)
    for method in ("ils", "dsrm"):
        plain = _rmse(run_method(prep, method, PLAIN), sim)
        huber = _rmse(run_method(prep, method, Tuning(robust_loss="huber")), sim)
        assert huber < 1.1 * plain


def test_weights():
    no_floor = IntegrityLimits(sigma_floor_m=0.0)  # the scale is k * max(range sigma, the integrity floor)
    w = robust_weight_function(Tuning(robust_loss="huber", range_sigma_m=0.1, integrity=no_floor))
    np.testing.assert_allclose(w(np.array([0.0, 0.1, 0.15, 0.3, -0.6, np.nan])), [1, 1, 1, 0.5, 0.25, 1])
    c = robust_weight_function(Tuning(robust_loss="cauchy", range_sigma_m=0.1, robust_scale_sigmas=2.0,
                                      integrity=no_floor))
    np.testing.assert_allclose(c(np.array([0.0, 0.2, -0.4])), [1.0, 0.5, 0.2])
    assert robust_weight_function(PLAIN) is None and robust_weight_function(Tuning(robust_loss="linear")) is None
    floor = robust_weight_function(Tuning(robust_loss="huber", range_sigma_m=0.1))  # c = 1.5 * 0.25 m
    np.testing.assert_allclose(floor(np.array([0.3, 0.75])), [1.0, 0.5])
    with pytest.raises(ValueError):
        robust_weight_function(Tuning(robust_loss="tukey"))


def test_noise_free_point_is_recovered_and_step_matches_run():
    anchors = np.array(list(FIVE.values()))
    p = np.array([3.0, 2.5])
    r = np.linalg.norm(anchors - p, axis=1)
    r_out = r.copy()
    r_out[2] += 2.0  # one NLOS range
    for name in ("ils", "ils-c", "dsrm"):
        est = REGISTRY[name](anchors, Tuning(robust_loss="cauchy"))
        row = est.step(0.0, r)
        assert abs(row["x"] - p[0]) < 1e-6 and abs(row["y"] - p[1]) < 1e-6 and row["rejected"] == 0
        out = est.run(np.zeros(2), np.vstack([r, r_out]))
        assert np.hypot(out["x"][1] - p[0], out["y"][1] - p[1]) < 0.05
        assert out["rejected"][1] == 1


def test_irls_weights_and_mad_sigma():
    a = np.array([0.0, 1.0, 3.0, -6.0, np.nan])
    np.testing.assert_allclose(irls_weights("huber", a, 1.5)[:4], [1.0, 1.0, 0.5, 0.25])
    assert irls_weights("huber", a, 1.5)[4] == 1.0
    np.testing.assert_allclose(irls_weights("cauchy", a[:4], 3.0), [1.0, 0.9, 0.5, 0.2])
    np.testing.assert_array_equal(irls_weights("linear", a[:4], 1.0), np.ones(4))
    v = np.array([1.0, 2.0, 3.0, 10.0, 5.0, 5.0, 5.0])
    g = np.array([0, 0, 0, 0, 1, 1, 1])
    sig = mad_sigma(v, g, np.bincount(g))
    assert sig[0] == MAD_TO_SIGMA * np.median(np.abs(v[:4] - np.median(v[:4]))) and sig[1] == 0.0


def test_reweighting_loop_refits_until_settled():
    calls = []

    def solve(w):
        calls.append(w)
        return w / 2.0

    sol, w = reweighting_loop(solve, lambda s: s, 8.0, 10, solution_settled=lambda old, new: abs(new - old) < 1.5)
    assert calls == [8.0, 4.0, 2.0] and (sol, w) == (1.0, 2.0)
    sol, w = reweighting_loop(solve, lambda s: s, 8.0, 0)
    assert (sol, w) == (4.0, 8.0)
    sol, w = reweighting_loop(solve, lambda s: 8.0, 8.0, 5, weights_settled=lambda old, new: old == new)
    assert (sol, w) == (4.0, 8.0)


@pytest.mark.parametrize("with_bias", [False, True])
def test_ils_fixes_are_ils_robusts_solutions(five, with_bias):
    # the fixes alone (selfcal's start, the doctor's residuals) skip the covariances and statuses, nothing else
    from uwbcli.algorithms.ils import ils_fixes, ils_robust

    _, prep = five
    ranges = prep.ranges.copy()
    ranges[::7, :3] = np.nan  # epochs with too few ranges: NaN both ways
    x, _, _, _ = ils_robust(prep.anchors_xy, ranges, Tuning(), with_bias)
    assert np.isnan(x[::7]).all() and np.isfinite(x[1::7]).all()
    np.testing.assert_array_equal(ils_fixes(prep.anchors_xy, ranges, Tuning(), with_bias), x)
