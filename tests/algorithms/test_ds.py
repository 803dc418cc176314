"""DS: both roots of Eq. 12 satisfy its equations; the root rule; the Red Sea zone flag; its first-order
covariance (the reported sx, sy)."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from tests.conftest import examples
from uwbcli.algorithms.ds import DS, ds_candidates, ds_covariance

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


@examples(60)
@given(case=layout_and_point(), heights=st.lists(st.floats(0.0, 3.0), min_size=6, max_size=6))
def test_the_covariance_is_the_first_order_response_of_the_chosen_root(case, heights):
    """ds_covariance's J J^T against central differences of Eq. 12's root in each range (the slant form too):
    the fix moves by J dr, not by the least-squares gain."""
    anchors, point = case
    dz = np.array(heights[: len(anchors)])
    ranges = np.sqrt(((anchors - point) ** 2).sum(axis=1) + dz ** 2)[None]
    cand, resid, disc = ds_candidates(anchors, ranges, dz)
    k = int(np.argmin(resid[0]))
    if disc[0] <= 0 or np.linalg.norm(cand[0, 0] - cand[0, 1]) < 1e-3 * (1 + np.abs(point).max()):
        return  # the Red Sea zone: the roots merge, no derivative
    step = 1e-6 * (1 + ranges.max())
    jac = np.zeros((2, len(anchors)))
    for i in range(len(anchors)):
        up, down = ranges.copy(), ranges.copy()
        up[0, i] += step
        down[0, i] -= step
        jac[:, i] = (ds_candidates(anchors, up, dz)[0][0, k] - ds_candidates(anchors, down, dz)[0][0, k]) / (2 * step)
    got = ds_covariance(anchors, np.ones(ranges.shape, dtype=bool), cand[0, k][None], ranges, 1.0, dz)[0]
    want = jac @ jac.T
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-6 * np.abs(want).max())


def test_the_reported_sigma_covers_the_noise_of_a_four_corner_fix():
    """Monte Carlo: 4000 noisy epochs at one point, DS's fix spread against its reported sx, sy (the least-squares
    (H^T H)^-1 sigma^2 it reported before understated DS's spread: DS weights the squared ranges alike)."""
    anchors = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 8.0], [0.0, 8.0]])
    point = np.array([7.5, 1.5])
    rng = np.random.default_rng(3)
    sigma = 0.1
    ranges = np.linalg.norm(anchors - point, axis=1) + rng.normal(0, sigma, (4000, 4))
    est = DS(anchors)
    est.tuning = est.tuning.replace(robust_loss="none", range_sigma_m=sigma)
    out = est.solve(ranges)
    spread = np.array([np.std(out["x"]), np.std(out["y"])])
    reported = np.array([np.median(out["sx"]), np.median(out["sy"])])
    np.testing.assert_allclose(reported, spread, rtol=0.06)
    from uwbcli.algorithms.geometry import fix_covariance

    ls = fix_covariance(anchors, np.ones((1, 4), dtype=bool), point[None], sigma)[0]
    assert np.sqrt(ls[0, 0]) < 0.9 * spread[0] or np.sqrt(ls[1, 1]) < 0.9 * spread[1]  # what it reported before


def test_a_subset_root_reports_the_response_of_its_own_ranges():
    """Robust DS replaces a fix by a leave-one-out subset's root (``_consensus``): the fix then does not move
    with the range left out, and its sx, sy are the first-order response of the subset's ranges. Central
    differences of the whole solve on the LIAS clip's first such epochs (review: the covariance took the ranges
    weighted at least 0.5, often the left-out one too: 1.12-1.77 x the response on 60 such epochs; on
    lias-dynamic-mid ok sx, sy up to 2.6 m where the response is at most 0.38 m)."""
    from tests.conftest import SAMPLES
    from uwbcli.algorithms.geometry import slant_dz
    from uwbcli.io.rangelog import read_range_log
    from uwbcli.io.site import read_site
    from uwbcli.localize.ranges import prepare_ranges
    from uwbcli.model import RangeTable

    lias = SAMPLES / "lias"
    prepared = prepare_ranges(RangeTable.from_epochs(list(read_range_log(str(lias / "dynamic-ranges.csv")))),
                              read_site(str(lias / "site.json")), None, 0.97)
    assert prepared.slant is not None
    ranges = prepared.slant[np.asarray(prepared.tags) == "T0"][480:560]  # the first replaced from 490

    def solve(r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        out = DS(prepared.anchors_xy, None, prepared.anchor_ids, anchor_dz=prepared.anchor_dz).solve(r[None])
        return np.array([out["x"][0], out["y"][0]]), np.array([out["sx"][0], out["sy"][0]])

    cand = ds_candidates(prepared.anchors_xy, ranges, slant_dz(prepared.anchor_dz))[0]
    fixes = np.array([solve(r)[0] for r in ranges])
    replaced = np.flatnonzero(np.abs(cand - fixes[:, None]).max(axis=2).min(axis=1) > 1e-9)
    assert len(replaced) >= 8
    sigma = DS(prepared.anchors_xy).tuning.range_sigma_m
    step = 1e-6
    for i in replaced[:8]:
        fix, stated = solve(ranges[i])
        jac = np.zeros((2, ranges.shape[1]))
        for j in np.flatnonzero(np.isfinite(ranges[i])):
            up, down = ranges[i].copy(), ranges[i].copy()
            up[j] += step
            down[j] -= step
            jac[:, j] = (solve(up)[0] - solve(down)[0]) / (2 * step)
        np.testing.assert_allclose(stated, sigma * np.sqrt(np.diag(jac @ jac.T)), rtol=1e-4, err_msg=str(i))
