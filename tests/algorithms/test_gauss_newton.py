"""ILS's batched Gauss-Newton (Eq. 8-11): its closed-form normal-equation solve agrees with LAPACK, and an
epoch's solution does not depend on the other epochs solved with it (the working set is packed as epochs stop)."""

from __future__ import annotations

import numpy as np
import pytest

from uwbcli.algorithms import Tuning
from uwbcli.algorithms.base import robust_weight_function
from uwbcli.algorithms.gauss_newton import _epoch_major, _Work
from uwbcli.algorithms.geometry import invertible, solve_normal
from uwbcli.algorithms.ils import _starts, gauss_newton, model_for
from uwbcli.simulate import Scenario, layout_anchors

from .conftest import make_case


@pytest.fixture(scope="module")
def corners():
    """12 s of a walk among 4 anchors at the corners (seeded), uncalibrated."""
    return make_case(Scenario(anchors=layout_anchors(4, "corners"), duration_s=12.0, seed=7))


def normal_systems(k: int, n: int, m: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """n weighted normal matrices (k, k, n) of m unit-vector rows (the last column 1 for k = 3: the bias), a
    quarter of them from nearly collinear or exactly collinear geometry, and right-hand sides (k, n)."""
    rng = np.random.default_rng(seed)
    angles = rng.uniform(0, 2 * np.pi, (n, m))
    spread = np.where(np.arange(n) % 4 == 0, 10.0 ** rng.uniform(-9, -2, n), 1.0)[:, None]
    spread[::16] = 0.0  # exactly collinear: singular
    angles = angles[:, :1] + spread * angles
    H = np.stack([np.cos(angles), np.sin(angles)] + [rng.normal(size=(n, m)) for _ in range(k - 2)], axis=2)
    if k == 3:
        H[..., 2] = 1.0
    w = rng.uniform(0.05, 1.0, (n, m))
    A = np.einsum("nmi,nm,nmj->ijn", H, w, H)
    return A, rng.normal(size=(k, n))


@pytest.mark.parametrize("k", [2, 3, 4])
def test_closed_form_solve_agrees_with_lapack(k):
    A, g = normal_systems(k, 800, 5, seed=k)
    dx, ok = solve_normal(A, g)
    M = np.moveaxis(A, -1, 0)
    assert np.array_equal(ok, invertible(M))
    assert 0 < ok.sum() < len(ok)  # both kinds are exercised
    want = np.linalg.solve(M[ok], g.T[ok][..., None])[..., 0].T
    scale = np.abs(want).max(axis=0)
    cond = np.linalg.cond(M[ok])
    # Cramer's rule is as accurate as LU here up to the conditioning (error ~ cond * eps)
    assert (np.abs(dx[:, ok] - want).max(axis=0) <= 1e-14 * cond * np.maximum(scale, 1.0)).all()


@pytest.mark.parametrize("with_bias", [False, True])
@pytest.mark.parametrize("robust", [False, True])
def test_an_epochs_fix_does_not_depend_on_the_others(corners, with_bias, robust):
    ranges = np.array(corners.ranges, dtype=float)
    ranges[5, 1:] = np.nan  # one range: no start, unsolvable
    ranges[6, 3] = np.nan  # three ranges
    ranges[7, 2] = ranges[7, 2] + 6.0  # an outlier: more robust iterations
    model = model_for(corners.anchors, None, with_bias)
    tuning = Tuning()
    weight = robust_weight_function(tuning) if robust else None
    start = _starts(model, ranges, tuning)
    start[9] = np.nan  # no start: left NaN, unsolvable
    x, converged, solvable = gauss_newton(model, ranges, start, 60, tuning.tolerance_m, weight)
    assert not solvable[[5, 9]].any() and np.isnan(x[[5, 9]]).all()
    assert converged.mean() > 0.9
    for i in range(len(ranges)):
        xi, ci, si = gauss_newton(model, ranges[i:i + 1], start[i:i + 1], 60, tuning.tolerance_m, weight)
        assert (ci[0], si[0]) == (converged[i], solvable[i]), i
        np.testing.assert_allclose(xi[0], x[i], rtol=0, atol=1e-12, equal_nan=True)


@pytest.mark.parametrize("m", [3, 4, 5, 7, 8, 10])
@pytest.mark.parametrize("u", [2, 3])
def test_normal_equations_add_in_the_einsums_order(m, u):
    """The iterate's normal equations are the einsums of the arrays the loop used to make, bit for bit: the
    anchor-major einsum for a set of anchor-major arrays, the epoch-major one (its own order of the m terms) for
    H^T H of a packed unweighted set, which the loop now adds in two lanes. A numpy whose einsum orders the
    terms otherwise fails here (and shifts the golden tracks in the last bits)."""
    rng = np.random.default_rng(10 * m + u)
    for n in (1, 2, 17, 300):
        H, HW, ew = rng.normal(size=(u, m, n)), rng.normal(size=(u, m, n)), rng.normal(size=(m, n))
        HW[:, 1] = 0.0 * -np.abs(H[:, 1])  # a missing range: signed zero terms
        work = _Work(2, u, (m, n))
        for lanes in (False, True):
            A, g = work.normal_equations(HW, H, ew, lanes)
            held = (_epoch_major(HW), _epoch_major(H)) if lanes else (HW, H)
            assert np.array_equal(A, np.einsum("imn,jmn->ijn", *held)), (n, lanes)
            assert np.array_equal(g, np.einsum("imn,mn->in", H, ew)), (n, lanes)
            assert not np.signbit(A[A == 0]).any()
