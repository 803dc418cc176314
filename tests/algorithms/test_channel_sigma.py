"""The channels' Eq. 2 errors in the reported sigma (uwbcli/algorithms/channel_sigma.py): the first-order
covariance G S G^T against a brute-force Monte Carlo of re-solved fixes, and what the localize stage does with
it (only sx, sy move; 0,0 gives the noise-only sigmas exactly)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import least_squares

from uwbcli.algorithms import Tuning
from uwbcli.algorithms.channel_sigma import (
    UNCALIBRATED_BIAS_SIGMA_M,
    add_channel_term,
    channel_covariance,
    channel_gain,
    channel_states,
)
from uwbcli.localize import method_class, prepare_ranges, run_method
from uwbcli.model import RangeTable

DRAWS = 800
TOLERANCE = 0.2  # the whitened empirical covariance's eigenvalues within 1 +- 4 sqrt(2 / DRAWS)


def _draws(d: np.ndarray, bias_sigma: float, scale_sigma: float, rng: np.random.Generator) -> np.ndarray:
    """(DRAWS, m): every channel's constant range error drawn anew, Eq. 2 noise-free: dSF_i d_i + beta_i."""
    return rng.normal(0.0, scale_sigma, (DRAWS, len(d))) * d + rng.normal(0.0, bias_sigma, (DRAWS, len(d)))


def _re_solved(anchors: np.ndarray, dz: np.ndarray, p: np.ndarray, errors: np.ndarray, common: bool) -> np.ndarray:
    """Each draw's fix re-solved by scipy least_squares from the truth: its position error (DRAWS, 2)."""
    d = np.sqrt(((p - anchors) ** 2).sum(axis=1) + dz ** 2)
    out = np.empty((len(errors), 2))
    for k, e in enumerate(errors):
        r = d + e

        def residual(q: np.ndarray, r: np.ndarray = r) -> np.ndarray:
            return r - np.sqrt(((q[:2] - anchors) ** 2).sum(axis=1) + dz ** 2) - (q[2] if common else 0.0)

        out[k] = least_squares(residual, np.r_[p, 0.0] if common else p, xtol=1e-12, ftol=1e-12).x[:2] - p
    return out


def _whitened_eigenvalues(cov: np.ndarray, errors: np.ndarray) -> np.ndarray:
    emp = errors.T @ errors / len(errors)  # zero-mean errors: the covariance about 0
    w = np.linalg.inv(np.linalg.cholesky(cov))
    return np.linalg.eigvalsh(w @ emp @ w.T)


@pytest.mark.parametrize(("m", "common", "height", "seed"), [
    (3, False, 0.0, 1), (4, False, 0.0, 2), (6, False, 1.5, 3), (4, True, 0.0, 4), (5, True, 2.0, 5),
])
def test_first_order_covariance_matches_re_solved_fixes(m: int, common: bool, height: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    angles = np.sort(rng.uniform(0, 2 * np.pi, m)) + np.linspace(0, 2 * np.pi, m, endpoint=False) * 0.5
    anchors = np.column_stack([6 * np.cos(angles), 6 * np.sin(angles)]) + rng.normal(0, 0.5, (m, 2))
    dz = rng.uniform(0.5, 1.0, m) * height
    p = rng.uniform(-2, 2, 2)
    bias_sigma, scale_sigma = 0.02, 0.004  # small: the first order holds to well within the sampling error
    available = np.ones((1, m), bool)
    gx, gy, d = channel_gain(p[None], available, anchors, dz, common)
    errors = _draws(d[0], bias_sigma, scale_sigma, rng)
    moved = _re_solved(anchors, dz, p, errors, common)
    cov = channel_covariance(p[None], available, anchors, dz, bias_sigma, scale_sigma, common)[0]
    # each draw: the re-solved fix moved by G e (first order: the rest is second order, 0.1-2 % RMS here; no
    # draw fell into another minimum)
    linear = errors @ np.stack([gx[0], gy[0]], axis=1)
    assert np.sqrt(((moved - linear) ** 2).mean()) < 0.05 * np.sqrt((moved ** 2).mean())
    eig = _whitened_eigenvalues(cov, moved)  # and G S G^T is their covariance, within the sampling error
    assert np.all(np.abs(eig - 1) < TOLERANCE), eig
    if common and m > 3:  # the test can fail: the covariance of the other model (no common bias) is rejected
        other = channel_covariance(p[None], available, anchors, dz, bias_sigma, scale_sigma, False)[0]
        assert np.any(np.abs(_whitened_eigenvalues(other, moved) - 1) > TOLERANCE)


def test_too_few_ranges_and_no_fix_add_nothing() -> None:
    anchors = np.array([[0.0, 0.0], [10.0, 0.0], [5.0, 8.0]])
    xy = np.array([[5.0, 3.0], [5.0, 3.0], [np.nan, np.nan]])
    available = np.array([[True, True, True], [True, True, False], [True, True, True]])
    cov = channel_covariance(xy, available, anchors, np.zeros(3), 0.4, 0.03, common=True)
    assert np.all(cov[0].diagonal() > 0) and np.all(cov[1:] == 0)  # 2 ranges, 3 unknowns; no fix


def test_a_common_bias_epoch_with_two_ranges_gets_the_whole_channel_errors() -> None:
    # ekf-c on 2 ranges cannot tell its common bias from that epoch: the term of a method without one (with no
    # term there, 4 corners with 30 % dropouts had ekf-c 25-28 % of its ok fixes beyond 3 sigma)
    anchors = np.array([[0.0, 0.0], [10.0, 0.0], [5.0, 8.0]])
    ranges = np.array([[5.0, 6.0, np.nan], [5.0, 6.0, 4.0]])
    sigmas = {}
    for name in ("ekf", "ekf-c"):
        out = {"x": np.array([4.0, 4.0]), "y": np.array([3.0, 3.0]), "sx": np.zeros(2), "sy": np.zeros(2)}
        add_channel_term(out, ranges, anchors, None, method_class(name), Tuning(), calibrated=False)
        sigmas[name] = out["sx"]
    assert sigmas["ekf-c"][0] == sigmas["ekf"][0] > 0  # 2 ranges: the same term
    assert 0 < sigmas["ekf-c"][1] != sigmas["ekf"][1]  # 3 ranges: the common bias is estimated


@pytest.mark.parametrize("bad", [(-0.1, 0.0), (float("nan"), 0.0), (0.4, 1.0)])
def test_a_bad_channel_sigma_is_refused(bad: tuple[float, float]) -> None:
    from uwbcli.algorithms.channel_sigma import channel_sigmas

    with pytest.raises(ValueError, match="channel_sigma"):
        channel_sigmas(Tuning(channel_sigma=bad), calibrated=False)


def test_what_each_method_leaves_unmodelled() -> None:
    states = {name: channel_states(method_class(name))
              for name in ("ils", "ds", "dsrm", "ekf", "ckf", "ils-c", "ekf-c", "ckf-c", "ekf-ec", "selfcal")}
    assert states == {"ils": "none", "ds": "none", "dsrm": "none", "ekf": "none", "ckf": "none", "ils-c": "common",
                      "ekf-c": "common", "ckf-c": "common", "ekf-ec": "each", "selfcal": "all"}
    anchors = np.array([[0.0, 0.0], [10.0, 0.0], [5.0, 8.0], [0.0, 8.0]])
    ranges = np.full((1, 4), 5.0)
    row = {"x": np.array([4.0]), "y": np.array([3.0]), "sx": np.array([0.05]), "sy": np.array([0.05])}
    for name, tuning, grows in [("selfcal", Tuning(), False), ("ekf-ec", Tuning(channel_sigma=(0.4, 0.0)), False),
                                ("ekf-ec", Tuning(channel_sigma=(0.4, 0.01)), True), ("ils", Tuning(), True)]:
        out = {k: v.copy() for k, v in row.items()}
        add_channel_term(out, ranges, anchors, None, method_class(name), tuning, calibrated=False)
        assert (out["sx"][0] > 0.05) == grows, name  # ekf-ec: its biases are states, only the scale is left


@pytest.fixture(scope="module")
def sim_prepared():
    from tests.conftest import SAMPLES
    from uwbcli.io.rangelog import read_range_log
    from uwbcli.io.site import read_site

    table = RangeTable.from_epochs(list(read_range_log(str(SAMPLES / "sim" / "walk.csv"))))
    return prepare_ranges(table, read_site(str(SAMPLES / "sim" / "site.json")))


@pytest.mark.parametrize("method", ["ils", "ils-c", "ekf", "ekf-c", "ekf-ec", "ds"])
def test_zero_channel_sigma_gives_the_method_own_sigmas_exactly(sim_prepared, method: str) -> None:
    zero = run_method(sim_prepared, method, Tuning(channel_sigma=(0.0, 0.0)))
    est = method_class(method)(sim_prepared.anchors_xy, Tuning(), sim_prepared.anchor_ids)
    own = est.run(sim_prepared.t, sim_prepared.ranges)
    default = run_method(sim_prepared, method, Tuning())
    # to 1e-9 relative, statuses exactly: a process that compiles the filter kernels mid-test (numba, after
    # UWB_JIT_MIN_EPOCHS epochs in it: this file after test_calibrated_integrity.py's in-process runs, on the first
    # run of new sources) runs the later calls on them, equal to the plain path but for the last bits (ekf's x)
    for c in ("sx", "sy"):
        np.testing.assert_allclose(zero.data[c], own[c], rtol=1e-9, atol=1e-12)
    for c in zero.columns[2:]:  # only sx, sy move
        if c not in ("sx", "sy"):
            assert np.array_equal(np.asarray(default.data[c]), np.asarray(zero.data[c])) if c == "status" else \
                np.allclose(default.data[c], zero.data[c], rtol=1e-9, atol=1e-12, equal_nan=True), c
    ok = np.isfinite(zero.data["sx"]) & np.isfinite(zero.data["x"])
    assert np.all(default.data["sx"][ok] > zero.data["sx"][ok])
    # Table 1's biases (0.26-0.58 m) on 3 anchors: the term is decimetres, the noise-only sigma centimetres
    assert np.median(default.data["sx"][ok]) > UNCALIBRATED_BIAS_SIGMA_M / 4 > np.median(zero.data["sx"][ok])


def test_the_carry_takes_each_tags_last_term_across_calls() -> None:
    from uwbcli.algorithms.channel_sigma import carry_channel_term

    a, b = np.diag([1.0, 2.0]), np.diag([3.0, 4.0])
    cov = np.zeros((6, 2, 2))
    cov[1], cov[2] = a, b  # T0's own term on row 1, T1's on row 2
    tags = ["T1", "T0", "T1", "T0", "T1", "T1"]
    fixed = np.array([True, True, True, True, False, True])
    last: dict[str, np.ndarray] = {}
    carry_channel_term(cov, fixed, tags, last)
    np.testing.assert_array_equal(cov, [np.zeros((2, 2)), a, b, a, np.zeros((2, 2)), b])  # none before, no fix
    more = np.zeros((2, 2, 2))
    carry_channel_term(more, np.ones(2, dtype=bool), ["T0", "T1"], last)  # the next block: each tag's last
    np.testing.assert_array_equal(more, [a, b])


@pytest.mark.parametrize("method", ["ekf", "ckf-c"])
def test_a_filter_fix_on_one_range_carries_its_tags_last_term_however_the_log_is_cut(method: str) -> None:
    """A filter's fix on an epoch too short for its own G (1 range) is its earlier epochs' prediction: it reports
    the tag's last channel term, not its noise-only P; the same on the whole table, in chunks and live blocks of
    any size (the carry is in the Localizer, per tag: two tags interleaved here)."""
    import random

    from uwbcli.localize.localizer import Localizer, localize_block
    from uwbcli.simulate import Scenario, simulate_walk
    from uwbcli.simulate.scenario import layout_anchors

    sim = simulate_walk(Scenario(anchors=layout_anchors(4, "corners"), tags=["T0", "T1"], dropout_rate=0.3,
                                 duration_s=30.0, seed=1))
    epochs = sim.epochs
    assert len({e.tag for e in epochs[:2]}) == 2  # interleaved
    table = RangeTable.from_epochs(epochs)
    whole = run_method(prepare_ranges(table, sim.site), method)

    def cut(sizes: list[int]) -> tuple[np.ndarray, np.ndarray]:
        loc = Localizer(sim.site, method, history=False)
        sx: list[np.ndarray] = []
        sy: list[np.ndarray] = []
        i = k = 0
        while i < len(epochs):
            n = sizes[k % len(sizes)]
            block = localize_block(RangeTable.from_epochs(epochs[i:i + n]), loc)
            sx.append(block["sx"])
            sy.append(block["sy"])
            i, k = i + n, k + 1
        return np.concatenate(sx), np.concatenate(sy)

    rng = random.Random(7)
    for sizes in ([1], [len(epochs)], [4096], *([rng.randint(1, 90) for _ in range(len(epochs))] for _ in range(3))):
        sx, sy = cut(sizes)
        # to 1e-9 relative: a process that compiles the filter kernels mid-test (numba, after UWB_JIT_MIN_EPOCHS)
        # runs later cuts on them, equal to the plain path but for the last bits (a 20 m sigma differed by 5e-12)
        np.testing.assert_allclose(sx, whole.data["sx"], rtol=1e-9, atol=1e-12, err_msg=str(sizes[:5]))
        np.testing.assert_allclose(sy, whole.data["sy"], rtol=1e-9, atol=1e-12, err_msg=str(sizes[:5]))
    # the rows with 1 range and a fix, after their tag's first term: above the noise-only sigma they kept before
    own = run_method(prepare_ranges(table, sim.site), method, Tuning(channel_sigma=(0.0, 0.0)))
    ranged = np.isfinite(table.ranges).sum(axis=1)
    tags = np.asarray(table.tags)
    first = {g: int(np.flatnonzero((tags == g) & (ranged >= 3))[0]) for g in ("T0", "T1")}
    after = np.array([k > first[g] for k, g in enumerate(table.tags)])
    carried = (ranged == 1) & np.isfinite(whole.data["x"]) & after
    assert carried.sum() >= 10
    for c in ("sx", "sy"):
        assert np.all(whole.data[c][carried] > own.data[c][carried] + 0.1)  # Table 1's decimetres, uncalibrated
