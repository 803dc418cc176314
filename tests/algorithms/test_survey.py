"""The survey's numerics: MDS, the frame, the pair refinement, the joint problem's Jacobian, observability."""

from __future__ import annotations

import numpy as np
import pytest

from uwbcli.algorithms.base import Tuning
from uwbcli.algorithms.survey import mds, observe
from uwbcli.algorithms.survey.joint import WalkData, solve_joint, start_anchors
from uwbcli.algorithms.survey.problem import SurveyProblem

ROOM = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 8.0], [0.0, 8.0], [5.0, 0.0], [10.0, 4.0]])


def pairs_of(xy: np.ndarray, bias: float = 0.0, noise: float = 0.0, n: int = 1, seed: int = 0):
    rng = np.random.default_rng(seed)
    i, j = np.triu_indices(len(xy), 1)
    d = np.linalg.norm(xy[i] - xy[j], axis=1)
    ii, jj = np.repeat(i, n), np.repeat(j, n)
    r = np.repeat(d, n) + bias + rng.normal(0, noise, len(ii)) if noise else np.repeat(d, n) + bias
    return mds.pair_statistics(ii, jj, r, 0.1)


def test_mds_recovers_exact_distances_up_to_a_rigid_motion() -> None:
    stats = pairs_of(ROOM)
    X, eig = mds.classical_mds(mds.distance_matrix(stats, 6), 2)
    Y = mds.convention_frame(X)
    assert np.allclose(Y, ROOM, atol=1e-9)  # ROOM is in the convention frame already (A2 at +y)
    assert abs(eig[2]) < 1e-9 * eig[0]  # planar


def test_convention_frame_reflects_so_the_third_anchor_is_at_plus_y() -> None:
    mirrored = ROOM * np.array([1.0, -1.0]) + np.array([3.0, 2.0])
    assert np.allclose(mds.convention_frame(mirrored), ROOM)


def test_missing_pairs_are_completed_by_shortest_paths() -> None:
    stats = pairs_of(ROOM)
    D = mds.distance_matrix(stats, 6)
    D[0, 2] = D[2, 0] = np.nan
    G = mds.shortest_paths(D)
    assert np.isfinite(G).all() and G[0, 2] >= np.hypot(10, 8) - 1e-12


def test_refine_estimates_the_common_bias_and_positions() -> None:
    stats = pairs_of(ROOM, bias=0.12, noise=0.1, n=600)
    free = np.ones((6, 2), bool)
    free[0] = False
    free[1, 1] = False
    start = ROOM + np.random.default_rng(1).normal(0, 0.2, ROOM.shape) * free
    res = mds.refine(start, np.zeros((6, 6)), stats, free, 0.0, True)
    err = np.linalg.norm(res.xy - ROOM, axis=1)
    assert np.sqrt(np.mean(err ** 2)) < 0.02
    assert abs(res.bias - 0.12) < 4 * res.bias_sigma + 1e-3
    assert 0.5 < res.rms_whitened < 1.6


def test_survey_problem_jacobian_matches_finite_differences() -> None:
    rng = np.random.default_rng(3)
    n, A = 30, 6
    t = np.arange(n) * 0.1
    p = np.column_stack([np.linspace(2, 8, n), np.linspace(2, 6, n)])
    d = np.linalg.norm(p[:, None] - ROOM[None], axis=2)
    ranges = d + rng.normal(0, 0.1, d.shape)
    free = np.zeros((A, 2), bool)
    free[3:] = True
    stats = pairs_of(ROOM, noise=0.1, n=10)
    prob = SurveyProblem(t, ranges, np.arange(A), ROOM, free, np.zeros(A), 0.1, 1.0, 1.0, 0.05,
                         breaks=np.array([10]), pairs=stats, anchor_dz2=np.zeros((A, A)), fit_pair_bias=True)
    z = rng.normal(0, 0.1, prob.nx)
    z[:prob.ns] += np.column_stack([p, np.zeros((n, 2))]).ravel()
    z[prob.nxb:prob.nxb + 6] += ROOM[3:].ravel()
    J = prob.jacobian(z).toarray()
    num = np.zeros_like(J)
    for k in range(prob.nx):
        e = np.zeros(prob.nx)
        e[k] = 1e-6
        num[:, k] = (prob.residuals(z + e) - prob.residuals(z - e)) / 2e-6
    assert np.abs(J - num).max() < 1e-5
    # the motion rows across the segment break are cut
    assert np.allclose(prob.motion[40:44].toarray(), 0.0)


def test_joint_walk_places_unknown_anchors_from_a_walk() -> None:
    rng = np.random.default_rng(5)
    n = 1200
    t = np.arange(n) * 0.1
    s = t * 1.0
    p = np.column_stack([5 + 3 * np.cos(s / 3), 4 + 2 * np.sin(s / 3)])
    d = np.linalg.norm(p[:, None] - ROOM[None], axis=2)
    ranges = d + 0.2 + rng.normal(0, 0.05, d.shape)
    data = WalkData(t, ranges, np.arange(6), np.zeros(6), np.full((n, 2), np.nan), np.zeros(0, int))
    free = np.zeros((6, 2), bool)
    free[3:] = True
    start = start_anchors(data, np.where(free, 0.0, ROOM), ~free.any(axis=1), Tuning(range_sigma_m=0.05))
    res = solve_joint(data, start, free, Tuning(range_sigma_m=0.05))
    err = np.linalg.norm(res.anchors_xy - ROOM, axis=1)[3:]
    sig = np.sqrt(np.trace(res.cov, axis1=1, axis2=2))[3:]
    assert res.converged
    assert np.sqrt(np.mean(err ** 2)) < 0.08
    assert (err < 5 * sig + 0.01).all()


@pytest.mark.parametrize("xy,expected", [(ROOM, False), (np.array([[0, 0], [1, 0.01], [2, 0]]), True)])
def test_collinear(xy: np.ndarray, expected: bool) -> None:
    assert observe.collinear(np.asarray(xy, float)) is expected


def test_ellipse_axes_and_angle() -> None:
    major, minor, angle = observe.ellipse(np.diag([0.04, 0.01]))
    assert major == pytest.approx(0.2) and minor == pytest.approx(0.1) and abs(angle) < 1e-9
    assert observe.verdict([0.01, 0.2], [], False) == "weak"
    assert observe.verdict([0.01], [], False) == "observable"
    assert observe.verdict([float("nan")], [], False) == "not observable"


def test_heights_from_exact_anchor_distances_on_two_levels() -> None:
    from uwbcli.algorithms.survey import heights

    P = np.array([[0, 0, 2.4], [10, 0, 0.4], [10, 8, 2.4], [0, 8, 0.4], [5, 0, 2.4], [10, 4, 0.4], [5, 8, 2.4],
                  [0, 4, 0.4]])
    m = len(P)
    i, j = np.triu_indices(m, 1)
    d = np.linalg.norm(P[i] - P[j], axis=1)
    stats = mds.PairStats(i, j, d, np.full(len(d), 0.01), np.full(len(d), 0.1), np.full(len(d), 100))
    given = np.zeros(m, dtype=bool)
    given[[0, 1, 2, 4]] = True
    z0 = np.where(given, P[:, 2], 1.4)
    free = np.ones((m, 2), dtype=bool)
    free[0] = False
    free[1, 1] = False
    xy0 = P[:, :2] + 0.05 * np.random.default_rng(1).standard_normal((m, 2))
    xy0[~free] = P[:, :2][~free]
    fit = heights.fit_heights(xy0, z0, given, free, mds.distance_matrix(stats, m), np.ones(m, dtype=bool), stats,
                              0.0, False)
    assert fit.observable and not fit.mirror_ambiguous
    np.testing.assert_allclose(fit.refined.xy, P, atol=1e-6)
    assert heights.sets_vertical(P[[0, 2, 4], :2]) and not heights.sets_vertical(P[[0, 4], :2])
    assert not heights.sets_vertical(P[[0, 4, 1], :2][:, :1].repeat(2, axis=1))  # collinear
