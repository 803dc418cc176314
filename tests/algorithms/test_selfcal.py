"""selfcal: batch trajectory + per-anchor bias / scale-factor error (uwbcli.algorithms.selfcal; the walk
calibration stage uwbcli.calibrate.walk)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.conftest import examples
from uwbcli.algorithms.base import Tuning
from uwbcli.algorithms.selfcal import CHANNEL_FIT_ACCEL_PSD, SelfCal, self_calibrate
from uwbcli.algorithms.selfcal.covariance import propagate_noise
from uwbcli.algorithms.selfcal.problem import Problem, initial_guess, smooth_states
from uwbcli.algorithms.selfcal.solver import FitOptions, fit
from uwbcli.calibrate import calibration_from_walk, result_to_calibration
from uwbcli.errors import UwbError
from uwbcli.model import RangeTable
from uwbcli.simulate import Scenario, simulate_walk


def _walk(**kw):
    sim = simulate_walk(Scenario(**kw))
    tab = RangeTable.from_epochs(sim.epochs, sim.site.anchor_ids)
    return sim, tab


def _injected(sim, tab, tag="T0"):
    bias = np.array([sim.errors[(tag, a)].bias_m for a in tab.anchors])
    scale = np.array([sim.errors[(tag, a)].scale_factor_error for a in tab.anchors])
    return bias, scale


def _rmse(res, sim):
    return float(np.sqrt(np.mean((res.x - sim.truth_xyz[:, 0]) ** 2 + (res.y - sim.truth_xyz[:, 1]) ** 2)))


@pytest.fixture(scope="module")
def paper_walk():
    return _walk(duration_s=90.0, seed=3)


def test_analytic_jacobian_matches_central_differences():
    rng = np.random.default_rng(0)
    n = 6
    anchors = np.array([[0.0, 0.0], [10.0, 0.0], [5.0, 8.0], [0.0, 8.0]])
    dz = np.array([1.1, 0.0, 0.8, 1.3])
    t = np.cumsum(rng.uniform(0.005, 0.2, n))
    ranges = rng.uniform(2.0, 9.0, (n, 4))
    ranges[1, 2] = np.nan
    prob = Problem(t, ranges, anchors, dz, 0.1, 0.5, 1.0, 0.05)
    z = np.concatenate([np.column_stack([rng.uniform(1, 9, n), rng.uniform(1, 7, n), rng.normal(0, 1, (n, 2))]
                                        ).ravel(), rng.normal(0.3, 0.1, 4), rng.normal(0.0, 0.02, 4)])
    J = prob.jacobian(z)
    assert J.format == "csr"
    Jd = J.toarray()
    h = 1e-6
    num = np.empty_like(Jd)
    for i in range(len(z)):
        e = np.zeros_like(z)
        e[i] = h
        num[:, i] = (prob.residuals(z + e) - prob.residuals(z - e)) / (2 * h)
    scale = np.maximum(1.0, np.abs(Jd))
    assert np.max(np.abs(Jd - num) / scale) < 1e-6


def test_paper_walk_track_and_channel_errors(paper_walk):
    sim, tab = paper_walk
    res = self_calibrate(tab.t, tab.ranges, sim.site.anchor_xy(), Tuning(), anchor_ids=tab.anchors)
    assert res.converged
    assert _rmse(res, sim) <= 0.10
    bias, scale = _injected(sim, tab)
    # honest bounds: with 3 anchors and 90 s the channel errors are weakly observable (docs/selfcal.md):
    # within 3 reported sigma of the injected values, and the reported sigma is what the docs say
    assert np.all(np.abs(res.bias_m - bias) < 3 * res.bias_std_m + 0.02)
    assert np.all(np.abs(res.scale_factor_error - scale) < 3 * res.scale_factor_error_std + 0.003)
    assert np.all(res.bias_std_m < 0.1) and np.all(res.scale_factor_error_std < 0.02)
    assert np.all(np.isfinite(res.sx)) and np.all(res.sx > 0) and np.nanmedian(res.sx) < 0.1
    assert set(res.status) == {"ok"}


def test_robust_loss_with_nlos():
    sim, tab = _walk(duration_s=90.0, seed=3, nlos_rate=0.03, nlos_mean_m=0.8)
    plain = self_calibrate(tab.t, tab.ranges, sim.site.anchor_xy(), Tuning(), loss="linear")
    robust = self_calibrate(tab.t, tab.ranges, sim.site.anchor_xy(), Tuning(), loss="huber")
    assert _rmse(robust, sim) <= 0.15
    assert _rmse(robust, sim) <= _rmse(plain, sim) + 0.005
    # about 3 % of 900 ranges per channel are NLOS; most of them beyond the Huber corner
    assert np.all(robust.downweighted >= 10) and np.all(robust.rejected >= 5)
    assert plain.downweighted.sum() == 0
    cauchy = self_calibrate(tab.t, tab.ranges, sim.site.anchor_xy(), Tuning(), loss="cauchy")
    assert _rmse(cauchy, sim) <= 0.15


def test_warnings_short_static_and_few_anchors():
    sim, tab = _walk(duration_s=8.0, seed=1)
    res = self_calibrate(tab.t, tab.ranges, sim.site.anchor_xy(), Tuning())
    assert any("too short" in w for w in res.warnings)
    # a static tag: 30 s at one spot
    rng = np.random.default_rng(2)
    anchors = sim.site.anchor_xy()
    t = np.arange(300) * 0.1
    d = np.hypot(*(np.array([4.0, 3.0]) - anchors).T)
    r = 1.01 * d + 0.3 + rng.normal(0, 0.1, (300, 3))
    res = self_calibrate(t, r, anchors, Tuning())
    assert any("too little motion" in w for w in res.warnings)
    assert any("weakly observable" in w or "not separable" in w for w in res.warnings)
    r2 = r.copy()
    r2[:, 2] = np.nan
    res = self_calibrate(t, r2, anchors, Tuning())
    assert any("only 2 anchor" in w for w in res.warnings)
    assert np.isnan(res.bias_m[2])


def test_bad_input():
    with pytest.raises(UwbError, match="time order"):
        self_calibrate(np.array([0.0, 1.0, 0.5]), np.ones((3, 3)), np.eye(3, 2), Tuning())
    with pytest.raises(UwbError, match="no range"):
        self_calibrate(np.arange(3.0), np.full((3, 3), np.nan), np.eye(3, 2), Tuning())
    with pytest.raises(UwbError, match="unknown loss"):
        self_calibrate(np.arange(3.0), np.ones((3, 3)), np.eye(3, 2), Tuning(), loss="tukey")


def test_estimator_run_and_step(paper_walk):
    sim, tab = paper_walk
    est = SelfCal(sim.site.anchor_xy(), Tuning(), tab.anchors)
    assert est.name == "selfcal" and est.family == "batch"
    with pytest.raises(UwbError, match="whole log"):
        est.step(0.0, tab.ranges[0])
    out = est.run(tab.t, tab.ranges)
    for col in ["x", "y"] + est.columns:
        assert len(out[col]) == len(tab.t)
    assert est.columns[-1] == "status" and "bias_A0" in est.columns
    assert abs(out["bias_A2"][0] - est.result.bias_m[2]) == 0


def test_calibration_from_walk_two_tags_3d():
    anchors = {"A0": (0.0, 0.0, 2.0), "A1": (10.0, 0.0, 1.7), "A2": (5.0, 8.0, 2.0), "A3": (0.0, 8.0, 1.7)}
    sim, tab = _walk(duration_s=40.0, seed=4, tags=["T0", "T1"], anchors=anchors, tag_height=0.9)
    cal, warnings = calibration_from_walk(tab, sim.site, Tuning(), loss="huber")
    assert len(cal.channels) == 8
    assert cal.extra["method"] == "self-calibration from a walk"
    for ch in cal.channels:
        assert ch.extra["bias_std_m"] > 0 and ch.extra["scale_factor_error_std"] > 0
        truth = sim.errors[(ch.tag, ch.anchor)]
        assert abs(ch.bias_m - truth.bias_m) < 3 * ch.extra["bias_std_m"] + 0.03
    assert all(w.startswith("tag ") for w in warnings)
    sub = tab.select_tag("T0")
    one = result_to_calibration(self_calibrate(sub.t, sub.ranges, sim.site.anchor_xy(), Tuning(),
                                               anchor_dz=sim.site.anchor_array()[:, 2] - 0.9), "T0")
    assert [c.anchor for c in one.channels] == ["A0", "A1", "A2", "A3"]


def test_lm_direct_solver_matches_scipy_least_squares():
    sim, tab = _walk(duration_s=30.0, seed=2)
    a = self_calibrate(tab.t, tab.ranges, sim.site.anchor_xy(), Tuning(), covariance=False)
    b = self_calibrate(tab.t, tab.ranges, sim.site.anchor_xy(), Tuning(), covariance=False, solver="scipy")
    assert a.converged and b.converged
    assert abs(a.cost - b.cost) <= 1e-6 * b.cost
    assert np.max(np.abs(a.bias_m - b.bias_m)) < 1e-4
    assert np.max(np.abs(a.x - b.x)) < 1e-4
    with pytest.raises(UwbError, match="unknown solver"):
        self_calibrate(tab.t, tab.ranges, sim.site.anchor_xy(), Tuning(), solver="lsmr")


def test_dense_100hz_log_is_fast_and_converges():
    # 100 Hz (steps 2-19 ms): the motion rows outweigh the ranges ~100-1000x (lsmr's bad case: 30 s here)
    sim, tab = _walk(duration_s=20.0, seed=5, rate_hz=100.0)
    assert np.diff(tab.t).min() < 0.005
    res = self_calibrate(tab.t, tab.ranges, sim.site.anchor_xy(), Tuning())
    assert res.converged and res.iterations <= 30  # its time is measured in benchmarks/perf.py
    assert _rmse(res, sim) <= 0.10


def test_correlation_samples_white_and_correlated():
    from uwbcli.algorithms.selfcal import correlation_samples

    rng = np.random.default_rng(1)
    white = rng.normal(0, 0.1, 4000)
    ar = np.zeros(4000)
    e = rng.normal(0, 0.1, 4000)
    for k in range(1, 4000):
        ar[k] = 0.95 * ar[k - 1] + e[k]  # integrated correlation time (1 + phi) / (1 - phi) = 39 samples
    jj = np.repeat([0, 1], 4000)
    tau = correlation_samples(jj, np.concatenate([white, ar]), 2)
    assert tau[0] < 2.0
    assert 20 < tau[1] < 80  # the truncated sum is noisy: 62 for this draw


def test_paper_walk_white_noise_is_not_reweighted(paper_walk):
    sim, tab = paper_walk
    a = self_calibrate(tab.t, tab.ranges, sim.site.anchor_xy(), Tuning(), covariance=False)
    b = self_calibrate(tab.t, tab.ranges, sim.site.anchor_xy(), Tuning(), covariance=False, correlated_noise=False)
    assert np.max(np.abs(a.x - b.x)) < 1e-9


def _channel_fit(t, ranges, anchors):
    """Pass 1 of self_calibrate alone (linear loss): the joint estimate whose bias the correction removes."""
    m = anchors.shape[0]
    prob = Problem(t, ranges, anchors, np.zeros(m), 0.1, CHANNEL_FIT_ACCEL_PSD, 1.0, 0.05)
    p0, b0, good = initial_guess(t, ranges, anchors, np.zeros(m), Tuning())
    x0 = np.concatenate([smooth_states(prob.motion, p0, good, 0.15).ravel(), b0, np.zeros(m)])
    return prob, fit(prob, x0, FitOptions("linear", 1.5, "lm", 200)).x


def test_second_order_bias_matches_noisy_refits():
    """The expansion's O(sigma^2) term against the real thing: exact Eq. 2 ranges of a 30 s walk, refitted with
    noise +e and -e (the mean of such a pair has no first-order part, so it is the second-order bias)."""
    sim, tab = _walk(duration_s=30.0, seed=0)
    anchors = sim.site.anchor_xy()
    bias, scale = _injected(sim, tab)
    dist = np.sqrt(((sim.truth_xyz[:, None, :2] - anchors[None]) ** 2).sum(axis=2))
    clean = (1.0 + scale) * dist + bias
    prob, z0 = _channel_fit(tab.t, clean, anchors)
    noise = 0.03
    predicted = propagate_noise(prob, z0, np.full(3, noise), np.ones(3), 32, seed=4).bias[prob.ns:]
    def refit(ranges):
        return fit(Problem(tab.t, ranges, anchors, np.zeros(3), 0.1, CHANNEL_FIT_ACCEL_PSD, 1.0, 0.05), z0,
                    FitOptions("linear", 1.5, "lm", 200)).x[prob.ns:]

    rng = np.random.default_rng(9)
    pairs = []
    for _ in range(8):
        e = rng.normal(0.0, noise, clean.shape)
        pairs.append(0.5 * (refit(clean + e) + refit(clean - e)) - z0[prob.ns:])
    measured = np.mean(pairs, axis=0)
    assert np.all(measured[:3] < -0.005)  # a real, negative bias in B (about -0.009 m at 3 cm noise) ...
    assert np.all(np.abs(predicted - measured) <= 0.10 * np.abs(measured) + 1e-4)  # ... that the formula predicts


def test_channel_errors_unbiased_over_seeds():
    """Eight 90 s paper walks: the raw joint estimate is biased along the weak direction (biases low, scales
    high, by several standard errors of the mean); the corrected one is not."""
    errs = {"second-order": [], "none": []}
    for seed in range(8):
        sim, tab = _walk(duration_s=90.0, seed=seed)
        bias, scale = _injected(sim, tab)
        for mode in errs:
            res = self_calibrate(tab.t, tab.ranges, sim.site.anchor_xy(), Tuning(), bias_correction=mode,
                                 covariance=mode == "none")
            errs[mode].append(np.concatenate([res.bias_m - bias, res.scale_factor_error - scale]))
            if mode == "none":
                sd = np.concatenate([res.bias_std_m, res.scale_factor_error_std])
    raw, fixed = np.mean(errs["none"], axis=0), np.mean(errs["second-order"], axis=0)
    sem = sd / np.sqrt(8)
    assert np.all(raw[:3] < -2.5 * sem[:3]) and np.all(raw[3:] > 2.5 * sem[3:])
    assert np.all(np.abs(fixed) < 1.5 * sem)


@pytest.mark.slow
def test_ten_minute_paper_walks_meet_the_channel_targets():
    """Issue 8's targets on the paper scenario (Table 1 errors, 3 anchors, no calibration given), on 10-minute
    walks: there the 1-sigma along the weak direction is 0.029 m / 0.0043 (0.072 m / 0.011 at 90 s, where no
    estimator can meet 0.05 m reliably). Over 16 seeds 15 meet the bias target on every channel, all the
    scale target (docs/selfcal.md); seed 0 misses by 5 mm (A1: +0.055 m, 1.9 sigma)."""
    within = []
    for seed in range(4):
        sim, tab = _walk(duration_s=600.0, seed=seed)
        bias, scale = _injected(sim, tab)
        res = self_calibrate(tab.t, tab.ranges, sim.site.anchor_xy(), Tuning())
        assert res.converged and res.warnings == []
        assert np.all(np.abs(res.scale_factor_error - scale) < 0.01)
        assert np.all(np.abs(res.bias_m - bias) < 2.5 * res.bias_std_m)
        assert np.all(res.bias_std_m < 0.035) and np.all(res.scale_factor_error_std < 0.006)
        assert _rmse(res, sim) <= 0.06
        assert np.all(np.abs(res.noise_m - [0.113, 0.103, 0.073]) < 0.01)  # Table 1's noise column, estimated
        within.append(bool(np.all(np.abs(res.bias_m - bias) < 0.05)))
    assert sum(within) >= 3


def test_estimator_rows_out_of_time_order_come_back_in_their_order(paper_walk):
    sim, tab = paper_walk
    est = SelfCal(sim.site.anchor_xy(), Tuning(), tab.anchors)
    ref = est.run(tab.t, tab.ranges)
    swap = np.arange(len(tab.t))
    swap[[10, 11]] = [11, 10]  # two rows swapped, as a merged capture may have them
    out = SelfCal(sim.site.anchor_xy(), Tuning(), tab.anchors).run(tab.t[swap], tab.ranges[swap])
    assert np.array_equal(out["x"], ref["x"][swap]) and out["status"] == [ref["status"][k] for k in swap]


def test_anchor_with_too_few_ranges_is_left_out_and_said():
    sim, tab = _walk(duration_s=30.0, seed=1)
    r = tab.ranges.copy()
    r[:, 2] = np.nan
    r[100:105, 2] = tab.ranges[100:105, 2]
    res = self_calibrate(tab.t, r, sim.site.anchor_xy(), Tuning())
    assert np.isnan(res.bias_m[2]) and np.isnan(res.noise_m[2])
    assert any("only 5 range(s)" in w for w in res.warnings) and any("only 2 anchor" in w for w in res.warnings)
    r[100:120, 2] = tab.ranges[100:120, 2]  # 20 ranges: used, but 280 epochs see 2 anchors only
    res = self_calibrate(tab.t, r, sim.site.anchor_xy(), Tuning())
    assert any("only 20 of 300 epochs" in w for w in res.warnings)
    with pytest.raises(UwbError, match="anchor_dz needs 3"):
        self_calibrate(tab.t, tab.ranges, sim.site.anchor_xy(), Tuning(), anchor_dz=[0.0, 1.0])
    with pytest.raises(UwbError, match="must be positive"):
        self_calibrate(tab.t, tab.ranges, sim.site.anchor_xy(), Tuning(), "huber", robust_k=0.0)


def test_a_few_known_positions_pin_the_weak_direction():
    """90 s walk, the tag's position known (a surveyed point) in three 1 s windows: the channels' 1-sigma drops
    from about 0.07 m to 0.03 m and the issue's targets are met at 90 s (16-seed figures in docs/selfcal.md)."""
    sim, tab = _walk(duration_s=90.0, seed=3)
    bias, scale = _injected(sim, tab)
    rel = tab.t - tab.t[0]
    known = np.full((len(tab.t), 2), np.nan)
    for start in (0.0, 30.0, 60.0):
        sel = (rel >= start) & (rel < start + 1.0)
        known[sel] = sim.truth_xyz[sel, :2]
    alone = self_calibrate(tab.t, tab.ranges, sim.site.anchor_xy(), Tuning())
    pinned = self_calibrate(tab.t, tab.ranges, sim.site.anchor_xy(), Tuning(), known_xy=known)
    assert np.all(alone.bias_std_m[:2] > 0.06) and np.all(pinned.bias_std_m < 0.035)
    assert np.all(pinned.scale_factor_error_std < 0.006)
    assert np.all(np.abs(pinned.bias_m - bias) < 0.05) and np.all(np.abs(pinned.scale_factor_error - scale) < 0.01)
    assert _rmse(pinned, sim) < 0.06


def test_joined_points_are_checked_against_the_ranges_and_the_log():
    sim, tab = _walk(duration_s=30.0, seed=2)
    site = sim.site  # the walk's site holds the room's reference points P01..P10

    def labelled(points):
        return RangeTable(t=tab.t, tags=list(tab.tags), anchors=list(tab.anchors), ranges=tab.ranges, points=points)

    far = [None] * len(tab.t)
    far[100] = "P10"  # the tag was metres away from P10 at that epoch
    _, warnings = calibration_from_walk(labelled(far), site, Tuning())
    assert any("the ranges on the surveyed point at" in w and "miss it by" in w for w in warnings)
    every_other = [("P01" if k % 2 else None) for k in range(len(tab.t))]  # a point session at the walk's times
    _, warnings = calibration_from_walk(labelled(every_other), site, Tuning())
    assert any("interleave with the walk" in w for w in warnings)
    twice = RangeTable(t=np.concatenate([tab.t, tab.t]), tags=list(tab.tags) * 2, anchors=list(tab.anchors),
                       ranges=np.vstack([tab.ranges, tab.ranges]), points=[None] * (2 * len(tab.t)))
    with pytest.raises(UwbError, match="appear twice"):
        calibration_from_walk(twice, site, Tuning())
    with pytest.raises(UwbError, match=r"known_xy needs one \(x, y\) row per epoch"):
        self_calibrate(tab.t, tab.ranges, site.anchor_xy(), Tuning(), known_xy=np.zeros((len(tab.t) + 1, 2)))
    with pytest.raises(UwbError, match="1-sigma must be a positive number"):
        self_calibrate(tab.t, tab.ranges, site.anchor_xy(), Tuning(), known_xy=np.full((len(tab.t), 2), np.nan),
                       known_sigma_m=0.0)


def test_joined_points_at_another_height_than_the_tag_use_their_own_z():
    # issue 13: a point epoch is modelled at the point's own z (it used to be warned about and modelled at the
    # tag height, which the point's ranges then missed)
    from uwbcli.model import Site

    anchors = {"A0": (0.0, 0.0, 2.0), "A1": (10.0, 0.0, 2.3), "A2": (5.0, 8.0, 2.0)}
    sim, tab = _walk(duration_s=20.0, seed=4, anchors=anchors, tag_height=1.0)
    site = Site(anchors=sim.site.anchors, reference_points={"P01": (2.0, 2.0, 1.6)}, tag_height=1.0)
    a = site.anchor_array()
    d = np.linalg.norm(np.array([2.0, 2.0, 1.6]) - a, axis=1)
    errs = [sim.errors[("T0", x)] for x in site.anchor_ids]
    rng = np.random.default_rng(0)
    k = 30  # 3 s on the point, after the walk
    on_point = np.array([(1 + e.scale_factor_error) * d[j] + e.bias_m for j, e in enumerate(errs)])
    ranges = np.vstack([tab.ranges, on_point + rng.normal(0.0, 0.05, (k, 3))])
    t = np.concatenate([tab.t, tab.t[-1] + 1.0 + 0.1 * np.arange(k)])
    points = [None] * len(tab.t) + ["P01"] * k
    _, warnings = calibration_from_walk(RangeTable(t=t, tags=["T0"] * len(t), anchors=list(tab.anchors),
                                                   ranges=ranges, points=points), site, Tuning())
    assert not any("tag height" in w for w in warnings)
    assert not any("surveyed point" in w for w in warnings)  # its ranges fit the point at z = 1.6 m


@pytest.mark.parametrize("tau", [1.0, 1.5, 4.0, 47.3])
def test_ar1_filter_is_lfilter(tau):
    import math

    from scipy.signal import lfilter

    from uwbcli.algorithms.selfcal.covariance import ar1_filter

    rho = (tau - 1.0) / (tau + 1.0)
    for n in (2, 3, 5000):
        w = np.random.default_rng(n).standard_normal(n)
        want = lfilter([math.sqrt(1.0 - rho * rho)], [1.0, -rho], w[1:], zi=[rho * w[0]])[0]
        got = ar1_filter(w, rho)
        if rho == 0.0:  # white: exactly the scaled draws
            assert np.array_equal(got, want)
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-13)


@examples(40)
@given(n=st.integers(1, 40), b=st.integers(1, 5), seed=st.integers(0, 2**31 - 1))
def test_block_tridiagonal_inverse_diag_is_the_dense_inverse(n, b, seed):
    """The diagonal blocks of A^-1 from the banded Cholesky Schur complements equal a dense inverse's."""
    from uwbcli.algorithms.selfcal.covariance import block_tridiagonal_inverse_diag

    rng = np.random.default_rng(seed)
    M = np.zeros((n * b, n * b))  # block lower bidiagonal, well conditioned: A = M M^T is SPD, block-tridiagonal
    for k in range(n):
        M[b * k:b * k + b, b * k:b * k + b] = 0.3 * rng.standard_normal((b, b)) + 2.0 * np.eye(b)
        if k:
            M[b * k:b * k + b, b * k - b:b * k] = 0.3 * rng.standard_normal((b, b))
    A = M @ M.T
    blocks = [slice(b * k, b * k + b) for k in range(n)]
    D = np.array([A[s, s] for s in blocks])
    E = np.array([A[s, t] for s, t in zip(blocks, blocks[1:])]).reshape(n - 1, b, b)
    inv = np.linalg.inv(A)
    want = np.array([inv[s, s] for s in blocks])
    np.testing.assert_allclose(block_tridiagonal_inverse_diag(D, E), want, rtol=1e-9, atol=1e-12)
    if b == 4:  # the positions' 2 x 2 alone, in closed form (what the track's covariance takes)
        np.testing.assert_allclose(block_tridiagonal_inverse_diag(D, E, leading=2), want[:, :2, :2], rtol=1e-9,
                                   atol=1e-12)


@examples(20)
@given(n=st.integers(1, 60), u=st.integers(0, 7), seed=st.integers(0, 2**31 - 1))
def test_reversed_band_is_the_reversed_matrix(n, u, seed):
    """reversed_band(ab) is the upper banded form of P A P (all indices reversed), as a dense round trip shows."""
    from uwbcli.algorithms.selfcal.covariance import reversed_band

    u = min(u, n - 1)
    rng = np.random.default_rng(seed)
    A = np.zeros((n, n))
    for k in range(u + 1):  # a symmetric band of half-width u
        v = rng.standard_normal(n - k)
        A += np.diag(v, k) + (np.diag(v, -k) if k else 0.0)
    ab = np.zeros((u + 1, n))
    for k in range(u + 1):
        ab[u - k, k:] = np.diagonal(A, k)
    R = A[::-1, ::-1]
    want = np.zeros((u + 1, n))
    for k in range(u + 1):
        want[u - k, k:] = np.diagonal(R, k)
    assert np.array_equal(reversed_band(ab), want)


def test_problem_range_jacobian_is_the_jacobians_range_rows():
    """Problem.range_jacobian (built directly) holds exactly the range rows of Problem.jacobian."""
    sim = simulate_walk(Scenario(seed=3, duration_s=20.0))
    table = RangeTable.from_epochs(sim.epochs, sim.site.anchor_ids)
    prob = Problem(table.t, table.ranges, sim.site.anchor_xy(), np.zeros(3), 0.1, 2.0, 1.0, 0.05)
    z = np.random.default_rng(1).standard_normal(prob.nx)
    want = prob.jacobian(z)[:prob.nr].toarray()
    assert np.array_equal(prob.range_jacobian(z).toarray(), want)


def test_newton_normal_equations_are_the_cost_hessian():
    """normal_equations(newton=True) is the Hessian of 0.5 |r|^2 (central differences of J^T r), and without
    ``newton`` it is J^T J: the LM's Newton steps use the true curvature of the range rows."""
    sim = simulate_walk(Scenario(seed=2, duration_s=4.0))
    table = RangeTable.from_epochs(sim.epochs, sim.site.anchor_ids)
    prob = Problem(table.t, table.ranges, sim.site.anchor_xy(), np.full(3, 1.2), 0.1, 2.0, 1.0, 0.05)
    rng = np.random.default_rng(5)
    z = np.concatenate([np.tile([2.0, 3.0, 0.1, 0.0], prob.n) + 0.3 * rng.standard_normal(prob.ns),
                        0.1 * rng.standard_normal(2 * prob.m)])  # away from the optimum: residuals matter

    def dense(newton: bool) -> np.ndarray:
        ab, B, C, _ = prob.normal_equations(z, prob.residuals(z), newton=newton)
        u, ns = ab.shape[0] - 1, prob.ns
        H = np.zeros((prob.nx, prob.nx))
        for k in range(u + 1):
            H[:ns, :ns] += np.diag(ab[u - k, k:], k) + (np.diag(ab[u - k, k:], -k) if k else 0.0)
        H[:ns, ns:], H[ns:, :ns], H[ns:, ns:] = B, B.T, C
        return H

    def gradient(x: np.ndarray) -> np.ndarray:
        return prob.jacobian(x).T @ prob.residuals(x)

    h = 1e-6
    fd = np.column_stack([(gradient(z + h * e) - gradient(z - h * e)) / (2 * h) for e in np.eye(prob.nx)])
    J = prob.jacobian(z).toarray()
    np.testing.assert_allclose(dense(False), J.T @ J, rtol=1e-10, atol=1e-8)
    np.testing.assert_allclose(dense(True), fd, rtol=1e-5, atol=1e-4 * np.abs(fd).max())
    assert np.abs(dense(True) - J.T @ J).max() > 1e-3 * np.abs(fd).max()  # the curvature term is really there
