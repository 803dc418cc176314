"""EKF family: agreement with FilterPy's ExtendedKalmanFilter on the same model and data; gaps; bias states."""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.kalman import ExtendedKalmanFilter

from uwbcli.algorithms import REGISTRY
from uwbcli.algorithms.cv_model import cv_process_noise, cv_transition
from uwbcli.algorithms.epochs import CONFIRM_EPOCHS

TOL = 1e-9  # metres (and m/s, m): the same arithmetic, so only round-off differs


@pytest.mark.parametrize("name", ["ekf", "ekf-c", "ekf-ec"])
def test_matches_filterpy(paper, name):
    est = REGISTRY[name](paper.anchors, None, paper.anchor_ids)
    out = est.run(paper.t[:300], paper.ranges[:300])
    first = est.history[0]
    n, m = est.dim_x, len(paper.anchors)
    fp = ExtendedKalmanFilter(dim_x=n, dim_z=m)
    fp.x = first.x.reshape(-1, 1).copy()
    fp.P = first.P.copy()
    fp.R = np.eye(m) * est.tuning.range_sigma_m ** 2
    idx = np.arange(m)

    def hx(x):
        return est.range_model(x.reshape(1, -1), idx).reshape(-1, 1)

    def jac(x):
        saved = est.x
        est.x = x.reshape(-1)
        _, H = est.jacobian(idx)
        est.x = saved
        return H

    for k, step in enumerate(est.history[1:], start=1):
        fp.F = cv_transition(step.dt, n)
        fp.Q = cv_process_noise(step.dt, est.tuning.accel_psd, n, est.tuning.bias_walk)
        fp.predict()
        np.testing.assert_allclose(fp.x.ravel(), step.x_prior, atol=TOL)
        fp.update(paper.ranges[k].reshape(-1, 1), jac, hx)  # z as a column, as FilterPy wants
        np.testing.assert_allclose(fp.x.ravel(), step.x, atol=TOL)
        np.testing.assert_allclose(fp.P, step.P, atol=TOL)
    np.testing.assert_allclose(out["x"][-1], fp.x[0, 0], atol=TOL)


def test_innovation_and_history_are_exposed(paper):
    est = REGISTRY["ekf-c"](paper.anchors)
    for i in range(5):
        est.step(float(paper.t[i]), paper.ranges[i])
    assert est.y.shape == (3,) and est.S.shape == (3, 3)
    assert len(est.history) == 5
    h = est.history[-1]
    assert h.F.shape == (5, 5) and h.F[0, 1] == pytest.approx(h.dt)
    assert np.allclose(h.P_prior, h.F @ est.history[-2].P @ h.F.T
                       + cv_process_noise(h.dt, est.tuning.accel_psd, 5, est.tuning.bias_walk))


def test_real_time_step_and_gaps(paper):
    """A gap (no ranges) only predicts, and the next update uses the real dt."""
    est = REGISTRY["ekf"](paper.anchors)
    est.step(0.0, paper.ranges[0])
    row = est.step(0.1, np.full(3, np.nan))
    assert row["status"] == "predicted" and np.isfinite(row["x"])
    est.step(2.5, paper.ranges[1])
    assert est.history[-1].dt == pytest.approx(2.4)


def test_waits_for_a_solvable_epoch(paper):
    est = REGISTRY["ekf-c"](paper.anchors)
    two = paper.ranges[0].copy()
    two[0] = np.nan
    row = est.step(0.0, two)
    assert row["status"] == "waiting_for_fix" and np.isnan(row["x"])
    # the first fix is on probation: suspect, and so are the next clean epochs until CONFIRM_EPOCHS of them
    assert est.step(0.1, paper.ranges[1])["status"] == "suspect"
    status = [est.step(0.1 * (k + 2), paper.ranges[k + 2])["status"] for k in range(CONFIRM_EPOCHS)]
    assert status == ["suspect"] * (CONFIRM_EPOCHS - 1) + ["ok"]
    row = est.step(0.1 * (CONFIRM_EPOCHS + 2), two)  # after the first fix, two ranges still update
    assert row["status"] == "ok" and est.y.shape == (2,)


def test_each_channel_columns(paper):
    est = REGISTRY["ekf-ec"](paper.anchors, None, paper.anchor_ids)
    assert est.columns == ["vx", "vy", "bias_A0", "bias_A1", "bias_A2", "sx", "sy", "status"]
    out = est.run(paper.t, paper.ranges)
    late = paper.t > paper.t[0] + 30
    true_b = [paper.sim.errors[("T0", a)].bias_m for a in paper.anchor_ids]
    est_b = [np.median(out[f"bias_{a}"][late]) for a in paper.anchor_ids]
    assert np.all(np.abs(np.array(est_b) - true_b) < 0.25)
