"""The verifiability part of the integrity test: RAIM's protection level after an exclusion, the common bias
bound, and the 4-anchor faults that were `ok` metres off before."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.conftest import examples
from uwbcli.algorithms import REGISTRY, Tuning
from uwbcli.algorithms.geometry import range_residuals
from uwbcli.algorithms.integrity import IntegrityLimits, chi2_threshold
from uwbcli.algorithms.raim import protection_level
from uwbcli.localize import prepare_ranges, run_method
from uwbcli.model import RangeTable
from uwbcli.simulate import Scenario, layout_anchors, simulate_walk
from uwbcli.simulate.faults import Gap, NearZeroRanges, SpikeBurst


def _gauss_newton(anchors: np.ndarray, r: np.ndarray, p: np.ndarray, with_bias: bool) -> np.ndarray:
    x = np.append(p, 0.0) if with_bias else p.copy()
    for _ in range(50):
        d = np.linalg.norm(x[:2] - anchors, axis=1)
        H = (x[:2] - anchors) / d[:, None]
        if with_bias:
            H = np.column_stack([H, np.ones(len(r))])
        res = r - d - (x[2] if with_bias else 0.0)
        x = x + np.linalg.lstsq(H, res, rcond=None)[0]
    return x


def _spread_geometry(seed: int, m: int) -> tuple[np.ndarray, np.ndarray] | None:
    """``m`` anchors in a 10 m square and a tag inside (seeded), or None when the anchors are nearly on a line."""
    rng = np.random.default_rng(seed)
    anchors = rng.uniform(0, 10, (m, 2))
    p = rng.uniform(2, 8, 2)
    if np.linalg.svd(anchors - anchors.mean(0), compute_uv=False)[-1] < 1.0:
        return None
    return anchors, p


def _range_jacobian(anchors: np.ndarray, p: np.ndarray, with_bias: bool) -> tuple[np.ndarray, np.ndarray]:
    """The distances to ``p`` and their Jacobian (unit vectors; a column of ones for a common bias), written out
    here, independently of the package's."""
    d = np.linalg.norm(p - anchors, axis=1)
    H = (p - anchors) / d[:, None]
    return d, np.column_stack([H, np.ones(len(d))]) if with_bias else H


@examples(40)
@given(st.integers(0, 10_000), st.sampled_from([(4, False), (5, False), (5, True), (6, True)]))
def test_protection_level_is_the_worst_shift_of_a_fault_at_the_threshold(seed: int, case) -> None:
    """A fault on range i sized so that the test statistic reaches its threshold moves the (linearised) fix by
    slope_i * pbias: the largest such move over i is the protection level."""
    m, with_bias = case
    geometry = _spread_geometry(seed, m)
    if geometry is None:
        return
    anchors, p = geometry
    unknowns = 3 if with_bias else 2
    sigma, alpha = 0.25, 1e-3
    used = np.ones((1, m), dtype=bool)
    hpl = protection_level(anchors, np.append(p, 0.0)[None, :unknowns], used, unknowns, sigma, alpha)[0]
    d, H = _range_jacobian(anchors, p, with_bias)
    A = np.linalg.pinv(H)
    S = np.eye(m) - H @ A
    th = chi2_threshold(m - unknowns, alpha)
    shifts = []
    for i in range(m):
        f = np.zeros(m)
        f[i] = sigma * np.sqrt(th / S[i, i])  # the fault whose residual statistic f^T S f / sigma^2 = threshold
        assert f @ S @ f / sigma ** 2 == pytest.approx(th)
        shifts.append(float(np.hypot(*(A @ f)[:2])))
    assert hpl == pytest.approx(max(shifts), rel=1e-9)
    # and the nonlinear fix moves by about that much for a small-enough sigma (linearisation holds)
    i = int(np.argmax(shifts))
    f = np.zeros(m)
    f[i] = 1e-4 * np.sqrt(th / S[i, i])
    moved = _gauss_newton(anchors, d + f, p, with_bias)[:2] - p
    assert np.hypot(*moved) == pytest.approx(max(shifts) * 1e-4 / sigma, rel=1e-2)


@examples(40)
@given(st.integers(0, 10_000), st.sampled_from([3, 4, 5]))
def test_zero_bias_protection_level_bounds_a_fix_without_a_spare_range(seed: int, m: int) -> None:
    """With ILS-C's zero-bias test (calibrated ranges) and no spare range (3 ranges) a fault on range i passes
    while the bias test (A[b, i]^2 f^2 <= thr(1) sigma^2 [(H^T H)^-1]_bb) does: the largest move of the fix by
    such a fault is the protection level, finite. With spare ranges it is the residual test's alone (the smaller
    of the two made ILS-C fixes that had excluded an NLOS range ok 1.4-1.5 m off on 6 and 8 anchors)."""
    rng = np.random.default_rng(seed)
    anchors = rng.uniform(0, 10, (m, 2))
    p = rng.uniform(2, 8, 2)
    if np.linalg.svd(anchors - anchors.mean(0), compute_uv=False)[-1] < 1.0:
        return
    sigma, alpha = 0.11, 1e-3
    used = np.ones((1, m), dtype=bool)
    d = np.linalg.norm(p - anchors, axis=1)
    H = np.column_stack([(p - anchors) / d[:, None], np.ones(m)])
    if np.linalg.cond(H) > 1e6:
        return
    A = np.linalg.pinv(H)
    S = np.eye(m) - H @ A
    var_b = np.linalg.inv(H.T @ H)[2, 2]
    shifts = []
    for i in range(m):
        size = (sigma * np.sqrt(chi2_threshold(1, alpha) * var_b) / abs(A[2, i]) if m == 3
                else sigma * np.sqrt(chi2_threshold(m - 3, alpha) / S[i, i]))
        shifts.append(float(np.hypot(*A[:2, i])) * size)
    hpl = protection_level(anchors, np.append(p, 0.0)[None], used, 3, sigma, alpha, zero_bias=True)[0]
    assert hpl == pytest.approx(max(shifts), rel=1e-9)
    plain = protection_level(anchors, np.append(p, 0.0)[None], used, 3, sigma, alpha)[0]
    assert np.isinf(plain) if m == 3 else hpl == pytest.approx(plain, rel=1e-12)


def test_no_redundancy_left_has_an_infinite_protection_level() -> None:
    anchors = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 8.0], [0.0, 8.0]])
    used = np.array([[True, True, True, False]])
    assert np.isinf(protection_level(anchors, np.array([[3.0, 4.0, 0.2]]), used, 3, 0.25, 1e-3)).all()
    assert np.isfinite(protection_level(anchors, np.array([[3.0, 4.0]]), used, 2, 0.25, 1e-3)).all()


def test_no_redundancy_gives_inf_without_a_numpy_warning() -> None:
    """inf * 0 (an unseen fault's slope times the zero threshold of no dof) warned 'invalid value'."""
    anchors = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 8.0], [0.0, 8.0]])
    used = np.array([[True, True, True, False], [True, True, True, True]])
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        hpl = protection_level(anchors, np.array([[3.0, 4.0, 0.2], [3.0, 4.0, 0.2]]), used, 3, 0.25, 1e-3)
    assert np.isinf(hpl[0]) and np.isfinite(hpl[1])


def test_a_lone_near_zero_range_on_four_anchors_is_never_ok_far_off() -> None:
    """The lone 0.07 m range drew ILS-C's bias to -1.1 to -1.7 m with the fix 2.4-3.7 m off, ok."""
    anchors = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 8.0], [0.0, 8.0]])
    truth = np.array([3.5, 1.5])
    r = np.linalg.norm(truth - anchors, axis=1) + np.array([0.26, 0.40, 0.58, 0.21])  # Table-1-like biases
    r[0] = 0.07
    for name in ("ils-c", "ils", "dsrm", "ds"):
        row = REGISTRY[name](anchors, Tuning()).step(0.0, r)
        assert row["status"] != "ok" or np.hypot(row["x"] - truth[0], row["y"] - truth[1]) < 1.0, name


@pytest.fixture(scope="module")
def four_anchor_faults():
    """`uwb simulate --anchors 4 --layout corners --near-zero A0:0.01 --spike-burst A1:20:0.5 --gap 30:8
    --nlos-rate 0.05 --seed 3`: before the verifiability test ILS-C was ok 3.7 m off, ILS and DSRM 3.2 m."""
    scn = Scenario(anchors=layout_anchors(4, "corners"), loop=(2.0, 1.52, 8.0, 5.52), nlos_rate=0.05, seed=3,
                   near_zero=[NearZeroRanges("A0", 0.01)], bursts=[SpikeBurst("A1", 20.0, 0.5)],
                   gaps=[Gap(30.0, 8.0)])
    sim = simulate_walk(scn)
    assert len(sim.epochs) == 519  # the same walk as the command line
    return sim, prepare_ranges(RangeTable.from_epochs(sim.epochs, sim.site.anchor_ids), sim.site)


@pytest.mark.parametrize("name,worst", [("ils-c", 1.2), ("ils", 1.4), ("dsrm", 0.9), ("ds", 1.4)])
def test_four_anchor_faults_give_no_ok_fix_metres_off(four_anchor_faults, name: str, worst: float) -> None:
    sim, prep = four_anchor_faults
    track = run_method(prep, name, Tuning())
    ok = np.array([s == "ok" for s in track.data["status"]])
    e = np.hypot(track.data["x"] - sim.truth_xyz[:, 0], track.data["y"] - sim.truth_xyz[:, 1])
    assert ok.any() and np.nanmax(e[ok]) < worst
    loose = run_method(prep, name, Tuning(integrity=IntegrityLimits(alert_limit_m=1e9, max_common_bias_m=1e9)))
    ok_loose = np.array([s == "ok" for s in loose.data["status"]])
    assert ok_loose.sum() >= ok.sum()  # the limits only take fixes away


def test_the_common_bias_bound_only_applies_to_the_common_bias() -> None:
    anchors = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 8.0], [0.0, 8.0], [5.0, 9.0]])
    truth = np.array([4.0, 3.0])
    r = np.linalg.norm(truth - anchors, axis=1) + 1.3  # every channel 1.3 m long: a common bias beyond 1 m
    row = REGISTRY["ils-c"](anchors, Tuning()).step(0.0, r)
    assert abs(row["bias"] - 1.3) < 1e-6 and row["status"] == "suspect"
    row = REGISTRY["ils-c"](anchors, Tuning(integrity=IntegrityLimits(max_common_bias_m=1.5))).step(0.0, r)
    assert row["status"] == "ok"
    assert np.allclose(range_residuals(anchors, r[None], np.array([[row["x"], row["y"]]]), np.array([row["bias"]])),
                       0.0, atol=1e-6)


def _with_fault_term(anchors: np.ndarray, p: np.ndarray, unknowns: int, tuning: Tuning) -> tuple[float, float]:
    """(sx, sy) 0.1, 0.2 m of one epoch whose fix p used every range, after add_fault_term."""
    from uwbcli.algorithms.raim import add_fault_term

    out = {"sx": np.array([0.1]), "sy": np.array([0.2])}
    m = len(anchors)
    x = np.append(p, 0.0)[None, :unknowns]
    ranges = np.linalg.norm(p - anchors, axis=1)[None]
    add_fault_term(out, anchors, ranges, x, np.ones((1, m)), unknowns, tuning)
    return float(out["sx"][0]), float(out["sy"][0])


@examples(40)
@given(st.integers(0, 10_000), st.sampled_from([(3, False), (3, True), (4, True)]))
def test_fault_term_is_each_axis_largest_move_of_a_one_sigma_fault(seed: int, case) -> None:
    """Calibrated, one spare range (ILS on 3, ILS-C on 4) or none (ILS-C on 3: its zero-bias test): each axis's
    sigma gains the largest move along it of one range's fault that adds one test sigma to the square root of
    the statistic it is tested by (the residuals', or the bias's), ``sigma_t max_i |A[x, i]| / sqrt(S_ii)``: 3 of
    it is 0.91 of that axis's protection level at alpha = 1e-3 (3 / sqrt(chi2_isf(1e-3, 1)))."""
    m, with_bias = case
    geometry = _spread_geometry(seed, m)
    if geometry is None:
        return
    anchors, p = geometry
    d, H = _range_jacobian(anchors, p, with_bias)
    if np.linalg.cond(H) > 1e6:
        return
    tuning = Tuning(integrity=IntegrityLimits(calibrated_sigma_m=0.05))
    sigma_t = tuning.integrity.test_sigma(tuning.range_sigma_m)
    A = np.linalg.pinv(H)
    S = np.eye(m) - H @ A
    moves = []
    for i in range(m):  # the fault on range i that raises the tested statistic's square root by one
        seen = abs(A[2, i]) / np.sqrt(np.linalg.inv(H.T @ H)[2, 2]) if H.shape[1] == m else np.sqrt(S[i, i])
        f = np.zeros(m)
        f[i] = sigma_t / seen
        moves.append(np.abs(A[:2] @ f))
    sx, sy = _with_fault_term(anchors, p, H.shape[1], tuning)
    assert np.sqrt([sx ** 2 - 0.1 ** 2, sy ** 2 - 0.2 ** 2]) == pytest.approx(np.max(moves, axis=0), rel=1e-6)


def test_fault_term_leaves_two_spare_ranges_and_uncalibrated_ranges_alone() -> None:
    """Two spare ranges or more (ILS on 4 and 8 anchors, ILS-C on 8) see a fault the size of the noise: their
    sigma is the noise's; so is every sigma on uncalibrated ranges (the floor's test, 2-5 m protection levels)."""
    rng = np.random.default_rng(3)
    calibrated = Tuning(integrity=IntegrityLimits(calibrated_sigma_m=0.05))
    for m, unknowns in ((4, 2), (8, 2), (8, 3)):
        anchors = rng.uniform(0, 10, (m, 2))
        assert _with_fault_term(anchors, np.array([4.0, 5.0]), unknowns, calibrated) == (0.1, 0.2)
    anchors = np.array([[0.0, 0.0], [10.0, 0.0], [5.0, 8.0]])
    assert _with_fault_term(anchors, np.array([4.0, 3.0]), 2, Tuning()) == (0.1, 0.2)
    sx, sy = _with_fault_term(anchors, np.array([4.0, 3.0]), 2, calibrated)
    assert sx > 0.12 and sy > 0.22
