"""Issue 13 (model-free part): integrity of every fix, outliers by default, consensus, slant ranges."""

from __future__ import annotations

import numpy as np
import pytest

from uwbcli.algorithms import REGISTRY, Tuning
from uwbcli.localize import prepare_ranges, run_method
from uwbcli.model import RangeTable
from uwbcli.simulate import scenario_preset, simulate_walk

ITEM1_ANCHORS = np.array([[0.0, 0.0], [20.0, 0.0], [20.0, 40.0], [0.0, 40.0]])
ITEM1_RANGES = np.array([44.064, 28.606, 0.623, 19.322])  # A1's range is the outlier; truth near (19.6, 39.6)


@pytest.mark.parametrize("name", ["ils", "ils-c", "dsrm", "ds"])
@pytest.mark.parametrize("loss", [None, "none"])
def test_item1_no_ok_fix_far_from_the_truth(name, loss):
    row = REGISTRY[name](ITEM1_ANCHORS, Tuning(robust_loss=loss)).step(0.0, ITEM1_RANGES)
    if row["status"] == "ok":
        assert np.hypot(row["x"] - 19.6, row["y"] - 39.6) < 1.0


def test_item1_plain_ils_c_is_suspect_and_default_rejects_a1():
    plain = REGISTRY["ils-c"](ITEM1_ANCHORS, Tuning(robust_loss="none")).step(0.0, ITEM1_RANGES)
    assert plain["status"] == "suspect" and abs(plain["bias"]) > 100  # the old (106, 101), numbers kept
    row = REGISTRY["ils-c"](ITEM1_ANCHORS, Tuning()).step(0.0, ITEM1_RANGES)
    assert row["rejected"] == 1 and np.hypot(row["x"] - 19.6, row["y"] - 39.6) < 0.5
    # the 3 ranges left fix x, y and the bias exactly: nothing can vouch for them, so not ok
    assert row["status"] == "suspect"


def test_item4_cauchy_finds_the_consensus():
    anchors = np.array([[0.0, 0.0], [5.0, 0.0], [5.0, 5.0], [0.0, 5.0]])
    r = np.linalg.norm(anchors - [1.0, 1.0], axis=1)
    r[2] = 0.07  # one corrupted range: the old robust ILS went to (4.04, 4.04), ok
    ils = REGISTRY["ils"](anchors, Tuning(robust_loss="cauchy")).step(0.0, r)
    assert np.hypot(ils["x"] - 1.0, ils["y"] - 1.0) < 1e-3 and ils["rejected"] == 1
    for name in ("ils", "ils-c", "dsrm"):
        # {A1, A2, A3} also fit a point near A2 within the 0.25 m test sigma: ambiguous, so never ok when off
        row = REGISTRY[name](anchors, Tuning(robust_loss="cauchy")).step(0.0, r)
        assert row["status"] != "ok" or np.hypot(row["x"] - 1.0, row["y"] - 1.0) < 1.0, name


def test_ambiguous_consensus_is_suspect():
    anchors = np.array([[0.0, 0.0], [6.0, 0.0], [6.0, 6.0], [0.0, 6.0]])
    r = np.linalg.norm(anchors - [1.0, 1.0], axis=1)
    r[1] += 2.0  # two subsets of 3 ranges agree with different positions
    row = REGISTRY["ils"](anchors, Tuning()).step(0.0, r)
    assert row["status"] == "suspect" or np.hypot(row["x"] - 1.0, row["y"] - 1.0) < 1.0


@pytest.fixture(scope="module")
def high():
    """Issue 13 item 5's 3D case: the simulate preset (lone 0.07 m ranges on A1, a +10 m burst on A2)."""
    sim = simulate_walk(scenario_preset("high-anchors", seed=0))
    return sim, prepare_ranges(RangeTable.from_epochs(sim.epochs, sim.site.anchor_ids), sim.site), \
        sim.truth_xyz[:, :2]


def test_item5_slant_ils_c_target(high):
    sim, prep, truth = high
    track = run_method(prep, "ils-c", Tuning())
    e = np.hypot(track.data["x"] - truth[:, 0], track.data["y"] - truth[:, 1])
    assert np.sqrt(np.nanmean(e ** 2)) <= 0.08 and np.nanmax(e) <= 0.5
    assert abs(np.nanmedian(track.data["bias"]) + 0.3) < 0.05  # the bias is on the slant range


@pytest.mark.parametrize("name", ["ils", "ils-c", "dsrm"])
def test_item5_no_ok_fix_far_off(high, name):
    sim, prep, truth = high
    track = run_method(prep, name, Tuning())
    e = np.hypot(track.data["x"] - truth[:, 0], track.data["y"] - truth[:, 1])
    ok = np.array([s == "ok" for s in track.data["status"]])
    assert not (ok & (e > 1.0)).any()


def test_short_slant_ranges_are_not_clipped():
    anchors = np.array([[0.0, 0.0], [6.0, 0.0], [6.0, 6.0], [0.0, 6.0]])
    dz = np.full(4, 2.6)
    p = np.array([0.5, 0.5])
    r = np.sqrt(((anchors - p) ** 2).sum(axis=1) + dz ** 2)
    est = REGISTRY["ils"](anchors, Tuning(), anchor_dz=dz)
    row = est.step(0.0, r)
    assert np.hypot(row["x"] - 0.5, row["y"] - 0.5) < 1e-6
    r2 = r.copy()
    r2[1] = 0.07  # shorter than dz: a large residual, rejected, not a clipped 0
    row = est.step(0.0, r2)
    assert np.hypot(row["x"] - 0.5, row["y"] - 0.5) < 1e-3 and row["rejected"] == 1


@pytest.mark.parametrize("alpha", [1e-3, 1e-2, 0.05, 0.5, 1e-6])
def test_chi2_threshold_is_scipys_quantile(alpha):
    from scipy.special import chdtrc, chdtri

    from uwbcli.algorithms.integrity import chi2_survival, chi2_threshold

    for dof in range(1, 80):
        want = float(chdtri(dof, alpha))
        assert chi2_threshold(dof, alpha) == pytest.approx(want, rel=1e-13, abs=0), dof
        for x in (0.1, 0.5 * want, want, 2 * want):
            assert chi2_survival(x, dof) == pytest.approx(float(chdtrc(dof, x)), rel=1e-11, abs=1e-300), (dof, x)
    assert chi2_threshold(0, alpha) == float("inf")
