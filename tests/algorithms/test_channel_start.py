"""Calibrated ekf-ec's start covariance (first_fix.channel_start_covariance): the error covariance of a state
started at ILS-C's fix, each bias state at the common c, each channel's bias c + d_i (d_i ~ N(0, sigma_d^2)),
for any anchor layout, height offsets, and ILS-C's robust weights (a range down-weighted or rejected moves
the fix by its weight, not by 1)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from uwbcli.algorithms import REGISTRY, Tuning
from uwbcli.algorithms.channel_sigma import channel_gain
from uwbcli.algorithms.first_fix import channel_start_covariance
from uwbcli.algorithms.geometry import fix_covariance, jacobian
from uwbcli.algorithms.ils import ils_robust
from uwbcli.algorithms.integrity import IntegrityLimits

from .strategies import layout_and_point


def _start(anchors, point, dz, w, sigma_r, sigma_d):
    cov = fix_covariance(anchors, w[None], point[None], sigma_r, True, dz)[0]
    sol = np.array([point[0], point[1], 0.1])
    return sol, cov, channel_start_covariance(sol, cov, w, anchors, dz, sigma_r, sigma_d, 0.3)


def _expected(anchors, xy, dz, w, cov, sigma_d, velocity_sigma):
    """E C E^T + sigma_d^2 (E L - D)(E L - D)^T, L the weighted least squares gain (sqrt(W) H)^+ sqrt(W) by an
    independent solve: the error covariance of the state (x, vx, y, vy, b_1..b_m) started at the fix."""
    m, n = len(anchors), 4 + len(anchors)
    _, H = jacobian(anchors, np.asarray(xy, dtype=float)[None], True, dz)
    sw = np.sqrt(w)[:, None]
    L = np.linalg.pinv(sw * H[0]) * sw.T  # (3, m): d(x, y, c) / d(range)
    E = np.zeros((n, 3))  # state error per unit fix error: x, y, and every bias state the common c
    E[0, 0] = E[2, 1] = 1.0
    E[4:, 2] = 1.0
    D = np.zeros((n, m))
    D[4:, :] = np.eye(m)  # each bias state's truth c + d_i
    want = E @ cov @ E.T + sigma_d ** 2 * (E @ L - D) @ (E @ L - D).T
    want[1, 1] = want[3, 3] = velocity_sigma ** 2
    return want


@st.composite
def starts(draw):
    anchors, point = draw(layout_and_point(3, 6))
    m = len(anchors)
    dz = np.array([draw(st.floats(-3.0, 3.0)) for _ in range(m)]) if draw(st.booleans()) else np.zeros(m)
    # ILS-C's final weights: 1, down-weighted (Huber), or 0 (a rejected range, or none at this epoch)
    w = np.array([draw(st.sampled_from([1.0, 0.0, draw(st.floats(0.2, 1.0))])) for _ in range(m)])
    return anchors, point, dz, w, draw(st.floats(0.02, 0.3)), draw(st.floats(0.005, 0.5))


@settings(max_examples=150, deadline=None)
@given(starts())
def test_the_start_is_the_weighted_fix_error_covariance(case):
    """P is the weighted fix's error covariance (_expected), symmetric positive definite."""
    anchors, point, dz, w, sigma_r, sigma_d = case
    sol, cov, P = _start(anchors, point, dz, w, sigma_r, sigma_d)
    if (w > 0).sum() < 3 or not np.isfinite(cov).all() or np.linalg.cond(cov) > 1e8:
        return  # ILS-C has no fix there: no start
    want = _expected(anchors, point, dz, w, cov, sigma_d, 0.3)
    scale = np.abs(want).max()
    np.testing.assert_allclose(P, want, rtol=1e-7, atol=1e-9 * scale)
    np.testing.assert_allclose(P, P.T, rtol=0, atol=1e-12 * scale)
    assert np.linalg.eigvalsh((P + P.T) / 2).min() > 0


@settings(max_examples=60, deadline=None)
@given(layout_and_point(3, 6), st.floats(0.01, 0.5))
def test_the_position_block_carries_the_channel_term_of_channel_sigma(layout, sigma_d):
    """All weights 1: the position block is ILS-C's C_pp + sigma_d^2 G G^T, G channel_sigma.channel_gain's."""
    anchors, point = layout
    m = len(anchors)
    w = np.ones(m)
    sol, cov, P = _start(anchors, point, np.zeros(m), w, 0.1, sigma_d)
    if not np.isfinite(cov).all() or np.linalg.cond(cov) > 1e8:
        return
    gx, gy, _ = channel_gain(point[None], w[None] > 0, anchors, np.zeros(m), common=True)
    G = np.vstack([gx, gy])
    pos = np.ix_([0, 2], [0, 2])
    np.testing.assert_allclose(P[pos], cov[:2, :2] + sigma_d ** 2 * G @ G.T, rtol=1e-7, atol=1e-12)


def test_a_filter_started_on_a_down_weighted_range_uses_ils_c_weights():
    """ekf-ec's first fix on calibrated ranges, one range 0.5 m off (ILS-C's Huber loss down-weights it and the
    fix passes its test): the start's covariance is the error covariance at ILS-C's own final weights."""
    anchors = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 8.0], [0.0, 8.0], [5.0, -1.0]])
    tag = np.array([3.0, 2.5])
    ranges = np.hypot(*(tag - anchors).T) + 0.1 + np.array([0.02, -0.03, 0.5, 0.01, -0.02])
    tuning = Tuning(integrity=IntegrityLimits(calibrated_sigma_m=0.05))
    sol, cov, status, w = ils_robust(anchors, ranges[None], tuning, True)
    assert status[0] == "ok" and 0 < w[0].min() < 1  # the case: a start on a down-weighted range
    start = REGISTRY["ekf-ec"](anchors, tuning).first_fix(ranges)
    assert start is not None
    want = _expected(anchors, sol[0, :2], np.zeros(5), w[0], cov[0], 0.05, tuning.velocity_sigma_mps)
    np.testing.assert_allclose(start[1], want, rtol=1e-7, atol=1e-12)
