"""DS: both roots of Eq. 12 satisfy its equations; the root rule; the Red Sea zone flag."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from tests.conftest import examples
from uwbcli.algorithms.ds import DS, ds_candidates

from .strategies import layout_and_point


@examples(80)
@given(case=layout_and_point(), noise=st.lists(st.floats(-0.2, 0.2), min_size=6, max_size=6))
def test_both_roots_satisfy_the_equations(case, noise):
    """p = v + l u and |p|^2 = 2 l (frame at the first anchor) for both candidates."""
    anchors, point = case
    ranges = np.linalg.norm(anchors - point, axis=1) + np.array(noise[: len(anchors)])
    cand, resid, disc = ds_candidates(anchors, ranges[None])
    if disc[0] < 0:
        return  # clamped: the two candidates coincide (checked below)
    S = anchors - anchors[0]
    S_plus = np.linalg.pinv(S)
    u = S_plus.sum(axis=1)
    v = S_plus @ (((S ** 2).sum(axis=1) - ranges ** 2) / 2)
    for k in range(2):
        p = cand[0, k] - anchors[0]
        lam = (p - v) @ u / (u @ u)
        np.testing.assert_allclose(p, v + lam * u, atol=1e-6 * (1 + np.abs(p).max()))
        assert abs(p @ p - 2 * lam) < 1e-6 * (1 + p @ p)


def test_clamped_discriminant_gives_one_root_and_a_flag():
    anchors = np.array([[0.0, 0.0], [10.0, 0.0], [5.0, 8.0]])
    rng = np.random.default_rng(0)
    flagged = 0
    for _ in range(300):
        p = rng.uniform([0, 0], [10, 8])
        ranges = np.linalg.norm(anchors - p, axis=1) + rng.normal(0, 0.3, 3)
        cand, _, disc = ds_candidates(anchors, ranges[None])
        row = DS(anchors).step(0.0, ranges)
        if disc[0] < 0:
            np.testing.assert_allclose(cand[0, 0], cand[0, 1], atol=1e-9)
            assert row["status"] == "red_sea_zone"
            flagged += 1
    assert flagged > 0


def test_residual_picks_the_true_root():
    anchors = np.array([[0.0, 0.0], [10.0, 0.0], [5.0, 8.0], [0.0, 8.0]])
    p = np.array([7.0, 2.0])
    row = DS(anchors).step(0.0, np.linalg.norm(anchors - p, axis=1))
    assert np.hypot(row["x"] - 7, row["y"] - 2) < 1e-9


def test_continuity_breaks_ties():
    """When the residuals cannot tell the roots apart, the one nearer the previous fix wins."""
    anchors = np.array([[0.0, 0.0], [10.0, 0.0], [5.0, 8.0]])
    rng = np.random.default_rng(1)
    est = DS(anchors, None)
    for _ in range(200):
        p = rng.uniform([0, 0], [10, 8])
        ranges = np.linalg.norm(anchors - p, axis=1) + rng.normal(0, 0.1, 3)
        cand, resid, _ = ds_candidates(anchors, ranges[None])
        before = est.last_fix
        row = est.step(0.0, ranges)
        if before is not None and abs(resid[0, 0] - resid[0, 1]) < 0.1:
            near = np.argmin(np.linalg.norm(cand[0] - before, axis=1))
            assert np.allclose([row["x"], row["y"]], cand[0, near])
