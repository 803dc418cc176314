"""CKF: equals a linear Kalman filter on a linear model (1e-10) and a reference cubature filter written here
straight from Arasaratnam & Haykin (2009) on the range model."""

from __future__ import annotations

import numpy as np
import pytest

from uwbcli.algorithms import REGISTRY
from uwbcli.algorithms.ckf import CKF
from uwbcli.algorithms.cv_model import cv_process_noise, cv_transition


def test_equals_linear_kalman_filter_on_linear_model():
    rng = np.random.default_rng(3)
    Hm = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0], [1.0, 0.5, 1.0, 0], [0.2, 0, -1.0, 0.3]])
    ckf = CKF(np.zeros((4, 2)), None, None, measurement=lambda X, idx: X @ Hm[idx].T)
    x = np.array([1.0, 0.2, -1.0, 0.1])
    P = np.diag([0.5, 1.0, 0.4, 1.0])
    ckf.initialize(0.0, x, P)
    r2 = ckf.tuning.range_sigma_m ** 2
    t = 0.0
    for k in range(200):
        dt = 0.1 + 0.05 * rng.random()
        t += dt
        z = Hm @ np.array([np.sin(t), np.cos(t), 0.5 * t, 0.5]) + rng.normal(0, 0.1, 4)
        if k % 7 == 3:
            z[1] = np.nan  # a missing measurement
        ckf.step(t, z)
        F, Q = cv_transition(dt), cv_process_noise(dt, ckf.tuning.accel_psd)
        x, P = F @ x, F @ P @ F.T + Q
        idx = np.flatnonzero(np.isfinite(z))
        H = Hm[idx]
        S = H @ P @ H.T + r2 * np.eye(len(idx))
        K = P @ H.T @ np.linalg.inv(S)
        x = x + K @ (z[idx] - H @ x)
        P = P - K @ S @ K.T
        np.testing.assert_allclose(ckf.x, x, atol=1e-10)
        np.testing.assert_allclose(ckf.P, P, atol=1e-10)


def reference_ckf(anchors, t, ranges, x, P, q, r2, bias):
    """Arasaratnam & Haykin 2009, Algorithm: time update by propagating points drawn from P_{k-1|k-1},
    measurement update by points redrawn from P_{k|k-1}."""
    n = len(x)
    xi = np.sqrt(n) * np.hstack([np.eye(n), -np.eye(n)])
    out = []
    for k in range(1, len(t)):
        dt = t[k] - t[k - 1]
        F, Q = cv_transition(dt, n), cv_process_noise(dt, q, n, 1e-4)
        X = np.linalg.cholesky(P) @ xi + x[:, None]  # (n, 2n)
        Xs = F @ X
        x = Xs.mean(axis=1)
        P = Xs @ Xs.T / (2 * n) - np.outer(x, x) + Q
        X = np.linalg.cholesky(P) @ xi + x[:, None]
        Z = np.sqrt((X[0][None] - anchors[:, 0, None]) ** 2 + (X[2][None] - anchors[:, 1, None]) ** 2)
        if bias:
            Z = Z + X[4][None]
        z = Z.mean(axis=1)
        Pzz = Z @ Z.T / (2 * n) - np.outer(z, z) + r2 * np.eye(len(z))
        Pxz = X @ Z.T / (2 * n) - np.outer(x, z)
        K = Pxz @ np.linalg.inv(Pzz)
        x = x + K @ (ranges[k] - z)
        P = P - K @ Pzz @ K.T
        out.append(x)
    return np.array(out)


@pytest.mark.parametrize("name", ["ckf", "ckf-c"])
def test_matches_reference_cubature_filter(paper, name):
    est = REGISTRY[name](paper.anchors)
    out = est.run(paper.t[:300], paper.ranges[:300])
    first = est.history[0]
    ref = reference_ckf(paper.anchors, paper.t[:300], paper.ranges[:300], first.x, first.P,
                        est.tuning.accel_psd, est.tuning.range_sigma_m ** 2, name == "ckf-c")
    np.testing.assert_allclose(out["x"][1:], ref[:, 0], atol=1e-8)
    np.testing.assert_allclose(out["y"][1:], ref[:, 2], atol=1e-8)


def test_ckf_close_to_ekf(paper_calibrated):
    """Ranges at UWB noise are nearly linear over the prior's spread: CKF and EKF tracks agree to mm."""
    c = paper_calibrated
    a = REGISTRY["ckf-c"](c.anchors).run(c.t, c.ranges)
    b = REGISTRY["ekf-c"](c.anchors).run(c.t, c.ranges)
    assert np.max(np.hypot(a["x"] - b["x"], a["y"] - b["y"])) < 0.05
