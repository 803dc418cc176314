"""The RTS smoother (uwbcli.algorithms.smoother): exact on a linear-Gaussian CV model, segments, the walk."""

from __future__ import annotations

import numpy as np
import pytest

from uwbcli.algorithms import Tuning
from uwbcli.algorithms.ckf import CKFC
from uwbcli.algorithms.smoother import segment_starts, smooth_run, smooth_steps, smooth_track
from uwbcli.algorithms.tracking import GATE_OFF
from uwbcli.localize import prepare_ranges, run_method
from uwbcli.model import RangeTable
from uwbcli.simulate import Scenario, simulate_walk

D = np.array([[1.0, 0.0], [0.0, 1.0], [0.6, 0.8]])  # three linear "anchors": projections of the position


def linear_measurement(X, idx):
    return X[:, [0, 2]] @ D[idx].T + X[:, 4:5]


def _linear_filter(seed=1, n=25, reset_at=None):
    """A CKF-C on a linear measurement model (then exactly a linear KF), with gaps and missing values."""
    rng = np.random.default_rng(seed)
    tn = Tuning(range_sigma_m=0.2, accel_psd=0.3, bias_walk=0.01, gate_sigma=GATE_OFF)  # a linear KF: no gate
    f = CKFC(np.zeros((3, 2)), tn, measurement=linear_measurement)
    m0 = np.array([1.0, 0.2, -0.5, 0.1, 0.3])
    P0 = np.diag([0.5, 1.0, 0.4, 1.0, 0.25])
    t = np.cumsum(rng.uniform(0.05, 0.4, n))
    z = rng.normal(0.0, 1.0, (n, 3))
    z[rng.random((n, 3)) < 0.25] = np.nan
    z[5] = np.nan  # a predict-only epoch
    f.initialize(0.0, m0, P0)
    for k in range(n):
        if reset_at is not None and k == reset_at:
            f.initialize(t[k], m0 + 0.5, P0)
            continue
        f.step(t[k], z[k])
    return f, tn, m0, P0, np.concatenate([[0.0], t]), z


def _dense_map(f, tn, m0, P0, times, z):
    """The MAP of the whole trajectory by one dense solve of the normal equations (information form)."""
    n_states = len(times)
    dim = f.dim_x
    N = n_states * dim
    A = np.zeros((N, N))
    b = np.zeros(N)
    sl = lambda k: slice(k * dim, (k + 1) * dim)  # noqa: E731
    W0 = np.linalg.inv(P0)
    A[sl(0), sl(0)] += W0
    b[sl(0)] += W0 @ m0
    r2 = tn.range_sigma_m ** 2
    for k in range(1, n_states):
        dt = times[k] - times[k - 1]
        F = f.transition(dt)
        Qi = np.linalg.inv(f.process_noise(dt))
        # (x_k - F x_{k-1})^T Qi (...)
        A[sl(k), sl(k)] += Qi
        A[sl(k - 1), sl(k - 1)] += F.T @ Qi @ F
        A[sl(k), sl(k - 1)] -= Qi @ F
        A[sl(k - 1), sl(k)] -= F.T @ Qi
        idx = np.flatnonzero(np.isfinite(z[k - 1]))
        if len(idx):
            H = np.zeros((len(idx), dim))
            H[:, [0, 2]] = D[idx]
            H[:, 4] = 1.0
            A[sl(k), sl(k)] += H.T @ H / r2
            b[sl(k)] += H.T @ z[k - 1, idx] / r2
    x = np.linalg.solve(A, b).reshape(n_states, dim)
    cov = np.linalg.inv(A)
    P = np.array([cov[sl(k), sl(k)] for k in range(n_states)])
    return x, P


def test_rts_equals_dense_map_on_linear_gaussian_model():
    f, tn, m0, P0, times, z = _linear_filter()
    assert len(f.history) == len(times)
    xs, Ps = smooth_steps(f.history)
    x_ref, P_ref = _dense_map(f, tn, m0, P0, times, z)
    np.testing.assert_allclose(xs, x_ref, atol=1e-8)
    np.testing.assert_allclose(Ps, P_ref, atol=1e-8)
    # the last epoch is the filter's own estimate; earlier ones differ from it
    np.testing.assert_allclose(xs[-1], f.history[-1].x, atol=1e-12)
    assert np.abs(xs[0] - f.history[0].x).max() > 1e-3


def test_a_reinitialisation_splits_the_segments():
    f, *_ = _linear_filter(reset_at=12)
    steps = f.history
    assert segment_starts(steps) == [0, 13]  # the restart is step 13 (step 0 is the first fix)
    xs, Ps = smooth_steps(steps)
    a_x, a_P = smooth_steps(steps[:13])
    b_x, b_P = smooth_steps(steps[13:])
    np.testing.assert_allclose(xs, np.vstack([a_x, b_x]), atol=1e-12)
    np.testing.assert_allclose(Ps, np.concatenate([a_P, b_P]), atol=1e-12)
    np.testing.assert_allclose(xs[12], steps[12].x, atol=1e-12)  # a segment's end is its filtered estimate


def test_a_step_that_says_it_resets_starts_a_segment():
    f, *_ = _linear_filter()
    f.history[7].reset = True
    assert segment_starts(f.history) == [0, 7]


def test_rows_before_the_first_fix_stay_nan():
    sim = simulate_walk(Scenario(seed=3, duration_s=6.0))
    table = RangeTable.from_epochs(sim.epochs, sim.site.anchor_ids)
    prep = prepare_ranges(table, sim.site)
    r = prep.ranges.copy()
    r[:5, 0] = np.nan  # 2 ranges: no first fix in the first 5 epochs
    est = CKFC(prep.anchors_xy, Tuning(), prep.anchor_ids)
    out = smooth_run(est, prep.t, r)
    assert list(out) == ["x", "y"] + est.columns
    assert np.isnan(out["x"][:5]).all() and out["status"][:5] == ["waiting_for_fix"] * 5
    assert np.isfinite(out["x"][5:]).all() and np.isfinite(out["sx"][5:]).all()
    assert out["sx"][10] <= est.history[5].P[0, 0] ** 0.5  # smoothing never adds uncertainty
    assert smooth_track(est)["x"].shape == (len(est.history),)


@pytest.fixture(scope="module")
def paper():
    sim = simulate_walk(Scenario(seed=0))
    table = RangeTable.from_epochs(sim.epochs, sim.site.anchor_ids)
    return sim, prepare_ranges(table, sim.site)


def _rmse(data, sim):
    e2 = (data["x"] - sim.truth_xyz[:, 0]) ** 2 + (data["y"] - sim.truth_xyz[:, 1]) ** 2
    return float(np.sqrt(np.nanmean(e2)))


@pytest.mark.parametrize("method", ["ekf", "ekf-ec", "ckf-c"])
def test_smoothing_lowers_the_rmse_of_the_paper_walk(paper, method):
    sim, prep = paper
    causal = run_method(prep, method)
    smooth = run_method(prep, method, smooth=True)
    assert smooth.columns == causal.columns
    # a smoothed row's status is its own (re-tested on its epoch's ranges): ok and suspect may trade places,
    # every other status is the causal one
    judged = {"ok", "suspect"}
    assert all(a == b or {a, b} <= judged for a, b in zip(smooth.data["status"], causal.data["status"]))
    assert smooth.data["status"].count("ok") >= 0.95 * causal.data["status"].count("ok")
    assert _rmse(smooth.data, sim) < _rmse(causal.data, sim)
    assert np.nanmedian(smooth.data["sx"]) < np.nanmedian(causal.data["sx"])


@pytest.mark.parametrize("method", ["ekf-c", "ckf-c"])
def test_a_smoothed_row_is_re_tested_with_the_forward_test_s_exclusion(method):
    """Calibrated (the test's sigma 0.05 m): the forward update's test (ekf.tested) passes an epoch of 5 ranges,
    one 1 m long, by excluding that range (4 left, 1 rejected, not outvoted); the smoothed row's re-test at the
    true state is that test (before it had no exclusion: suspect; 5 anchors 20 % NLOS, 27-31 accurate rows)."""
    from uwbcli.algorithms.smoother import smoothed_statuses
    from uwbcli.localize.methods import estimator_tuning, method_class

    anchors = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 8.0], [0.0, 8.0], [5.0, 9.0]])
    est = method_class(method)(anchors, estimator_tuning(Tuning(), True), ["A", "B", "C", "D", "E"])
    p = np.array([4.0, 3.0])
    r = np.hypot(*(p - anchors).T)
    r[2] += 1.0
    out = {"x": [p[0]], "vx": [0.0], "y": [p[1]], "vy": [0.0], "bias": [0.0], "sx": [0.05], "sy": [0.05],
           "status": ["ok"]}
    assert smoothed_statuses(est, out, r[None]) == ["ok"]
    clean = np.hypot(*(p - anchors).T)
    assert smoothed_statuses(est, out, clean[None]) == ["ok"]
    two = r.copy()
    two[0] += 1.0  # two faults: one excluded, the other still fails
    assert smoothed_statuses(est, out, two[None]) == ["suspect"]


@pytest.mark.parametrize("method", ["ekf-ec", "ekf-c", "ckf-c"])
def test_a_smoothed_row_whose_bias_state_the_table_does_not_allow_is_not_ok(method):
    """The forward pass's test of a bias state on calibrated ranges (epochs.table_biases: b^2 <= chi2_1 (P_bb +
    s_b^2), s_b = hypot(0.05, 0.1) m, 0.37 m at P_bb = 0) is also the smoothed row's: ranges that a 1 m bias state
    on A fits exactly were ok (the re-test had no such test; A1 blocked 0.3-0.8 m for 20 s, seeds 2, 3: 38 and
    48 smoothed ekf-ec rows ok with the state beyond it), now suspect; a 0.2 m state (a table from another
    session) stays ok, and so does a 0.4 m one whose smoothed variance (0.2 m sigma) allows it."""
    from uwbcli.algorithms.smoother import smoothed_statuses
    from uwbcli.localize.methods import estimator_tuning, method_class

    anchors = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 8.0], [0.0, 8.0], [5.0, 9.0]])
    est = method_class(method)(anchors, estimator_tuning(Tuning(), True), ["A", "B", "C", "D", "E"])
    p = np.array([4.0, 3.0])
    per_channel = len(est.bias_columns) > 1

    def status(b: float, var: float = 0.0) -> str:
        biases = np.zeros(len(est.bias_columns))
        biases[0] = b
        r = np.hypot(*(p - anchors).T) + (biases if per_channel else b)
        out = {"x": [p[0]], "vx": [0.0], "y": [p[1]], "vy": [0.0], "sx": [0.05], "sy": [0.05], "status": ["ok"],
               **{name: [v] for name, v in zip(est.bias_columns, biases)}}
        return smoothed_statuses(est, out, r[None], np.full((1, len(biases)), var))[0]

    assert status(1.0) == "suspect"
    assert status(0.2) == "ok"
    assert status(0.4) == "suspect"
    assert status(0.4, 0.2 ** 2) == "ok"
