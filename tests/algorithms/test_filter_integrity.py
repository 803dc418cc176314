"""Issue 13, the filters: outliers handled by default (a bias-aware robust gate), no start on a bad fix,
restarts after gaps and time jumps with an honest status, the slant ranges of 3D sites."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.algorithms.faults import FaultCase, item3_burst, item3_lone, item5_3d, walk
from uwbcli.algorithms import REGISTRY, Tuning
from uwbcli.algorithms.epochs import CONFIRM_EPOCHS
from uwbcli.algorithms.tracking import GATE_OFF, MAX_BACK_S, STATUS_REINIT, STATUS_SUSPECT

FILTERS = ["ekf", "ekf-ec", "ekf-c", "ckf", "ckf-c"]
OFF = Tuning(gate_sigma=GATE_OFF)


def ok_far(case: FaultCase, out: dict, limit: float = 1.0) -> int:
    """Epochs reported ok more than ``limit`` from the truth."""
    return int(np.sum((np.array(out["status"]) == "ok") & (case.error(out) > limit)))


def test_without_the_gate_ekf_ec_locks_on_one_fault():
    """The observed case (item 3): a standing tag, one 0.07 m range moves the per-channel biases and they never
    come back (the +10 m burst did the same, 2.0 m off for good, before; without the gate the integrity test
    now catches it: |bias| > max_bias_m, a restart)."""
    case = item3_lone()
    _, out = case.run("ekf-ec", OFF)
    after = case.t > 3.0
    assert np.median(case.error(out)[after]) > 0.2


@pytest.mark.parametrize("make", [item3_lone, item3_burst], ids=["lone", "burst"])
@pytest.mark.parametrize("name", FILTERS)
def test_the_default_gate_rejects_lone_ranges_and_bursts(make, name):
    case = make()
    est, out = case.run(name)
    err = case.error(out)
    after = case.t > 3.0
    assert np.median(err[after]) < 0.02 and err.max() < 0.1  # at noise level (ILS: 0.009 m)
    hit = int(sum(f.sum() for f in case.faults.values()))
    assert est.rejected_total == hit  # exactly the faults
    for column in [c for c in out if c.startswith("bias")]:
        assert np.all(np.abs(out[column][after]) < 0.03), column  # the bias states recover / never move
    assert "rejected" not in out  # the column comes with an explicit --gate K


def test_gate_k_sets_the_threshold_and_inf_switches_it_off():
    case = item3_burst()
    est, out = case.run("ekf-c", Tuning(gate_sigma=3.0))
    assert "rejected" in out and np.nansum(out["rejected"]) == est.rejected_total >= 5
    est, out = case.run("ekf-c", OFF)
    assert est.rejected_total == 0 and "rejected" not in out


@pytest.mark.parametrize("name", ["ekf-c", "ckf-c", "ekf-ec"])
def test_an_absurd_ils_c_fix_is_never_a_start(name):
    """Item 1's epoch: the paper's ILS-C gives (106.05, 100.95) with a common bias of -103.56 m: never a start.
    The robust ILS-C rejects A1's range and gives the consensus fix of the other three (the tag by A2)."""
    anchors = np.array([[0.0, 0.0], [20.0, 0.0], [20.0, 40.0], [0.0, 40.0]])
    z = np.array([44.064, 28.606, 0.623, 19.322])
    plain = REGISTRY[name](anchors, Tuning(robust_loss="none"))
    assert plain.first_fix(z) is None
    start = REGISTRY[name](anchors).first_fix(z)
    assert start is None or np.hypot(start[0][0] - 19.6, start[0][2] - 39.6) < 1.0


def field_40x20() -> FaultCase:
    anchors = {"A0": (0.0, 0.0, 1.2), "A1": (20.0, 0.0, 1.2), "A2": (20.0, 40.0, 1.2), "A3": (0.0, 40.0, 1.2)}
    return walk(anchors, 0.1, 0.05, seed=11, tag_height=1.2, loop=(5.0, 10.0, 15.0, 30.0), duration_s=40.0)


@pytest.mark.parametrize("name", FILTERS)
@pytest.mark.parametrize("gate", [None, 3.0])
def test_after_a_gap_absurd_fixes_are_not_trusted(name, gate):
    """Item 1: after a 6 s gap the first epochs carry a lone near-zero range on A2: the restart waits for a
    fix that passes, no epoch is ok far off the truth."""
    case = field_40x20()
    keep = (case.t < 15.0) | (case.t > 21.0)
    case.t, case.slant, case.truth = case.t[keep], case.slant[keep], case.truth[keep]
    k = int(np.searchsorted(case.t, 21.0))
    case.slant[k:k + 3, 2] = 0.623
    est, out = case.run(name, Tuning(gate_sigma=gate))
    assert ok_far(case, out) == 0
    status = out["status"]
    assert STATUS_REINIT in status[k:k + 5]
    err = case.error(out)
    assert np.all(err[k + 10:] < 0.5)


@pytest.mark.parametrize("name", FILTERS)
def test_a_backward_time_jump_restarts(name):
    """Item 7: a spliced log jumps back 30 s: a restart (status reinitialised), not a silent dt = 0."""
    case = walk({"A0": (0.0, 0.0), "A1": (10.0, 0.0), "A2": (10.0, 8.0), "A3": (0.0, 8.0)}, 0.0, 0.05, seed=4)
    case.t[300:] -= 30.0
    est, out = case.run(name)
    assert out["status"][300] == STATUS_REINIT and out["status"].count(STATUS_REINIT) == 1
    assert est.history[300].reset
    assert ok_far(case, out, 0.5) == 0
    jitter = walk({"A0": (0.0, 0.0), "A1": (10.0, 0.0), "A2": (10.0, 8.0), "A3": (0.0, 8.0)}, 0.0, 0.05, seed=4)
    jitter.t[300] = jitter.t[299] - 0.5 * MAX_BACK_S  # out of order, not a jump
    assert STATUS_REINIT not in jitter.run(name)[1]["status"]


@pytest.mark.parametrize("name", ["ekf", "ekf-c", "ckf-c"])
def test_an_implausible_state_is_suspect_and_restarts(name):
    case = walk({"A0": (0.0, 0.0), "A1": (10.0, 0.0), "A2": (10.0, 8.0), "A3": (0.0, 8.0)}, 0.0, 0.05, seed=4)
    est = REGISTRY[name](case.anchors, None, case.anchor_ids)
    est.run(case.t[:100], case.slant[:100])
    x = est.x
    x[0] += 100.0  # far off the site
    est.x = x
    est.P = est.P * 1e4  # and unsure: the ranges pass the gate, the state stays off the site
    out = est.run(case.t[100:], case.slant[100:])
    status = out["status"]
    # a prior this wide (sigma ~ 5 m) restarts from a fix at once (epochs.wide_prior); else suspect first
    assert status[0] in (STATUS_SUSPECT, STATUS_REINIT)
    k = status.index(STATUS_REINIT)
    assert k <= 3 and all(s != "ok" for s in status[:k])
    err = np.hypot(out["x"] - case.truth[100:, 0], out["y"] - case.truth[100:, 1])
    assert np.all(err[k + 10:] < 0.5)


def test_inconsistent_innovations_make_the_epoch_suspect():
    case = walk({"A0": (0.0, 0.0), "A1": (10.0, 0.0), "A2": (10.0, 8.0), "A3": (0.0, 8.0)}, 0.0, 0.05, seed=4)
    case.slant[200] += np.array([0.3, -0.3, 0.3, -0.3])  # each passes the gate, together they do not fit
    _, out = case.run("ekf")
    assert out["status"][200] == STATUS_SUSPECT
    # and no other epoch after the first fix's probation (its CONFIRM_EPOCHS - 1 first clean epochs, epochs.settle)
    assert out["status"][CONFIRM_EPOCHS:].count(STATUS_SUSPECT) == 1
    assert out["status"][:CONFIRM_EPOCHS] == [STATUS_SUSPECT] * CONFIRM_EPOCHS


@pytest.fixture(scope="module")
def three_d() -> FaultCase:
    return item5_3d()


@pytest.mark.parametrize("name", FILTERS)
def test_3d_slant_ranges_with_faults(three_d, name):
    """Item 5: anchors 2.6 m above the tag, slant bias -0.3 m, lone 0.07 m ranges, a +10 m burst: every
    filter's max error <= 0.5 m, the -c filters <= 0.07 m RMSE (before: > 7 m max, 0.46 m RMSE)."""
    est, out = three_d.run(name)
    assert est.slant_ranges
    err = three_d.error(out)
    assert err.max() <= 0.5
    if name in ("ekf-c", "ckf-c"):
        assert math.sqrt(np.mean(err ** 2)) <= 0.07
        assert abs(np.median(out["bias"][100:]) + 0.3) < 0.02  # the slant bias itself
    assert ok_far(three_d, out) == 0


def test_slant_model_is_the_horizontal_one_on_2d_sites(paper):
    """dz = 0: the slant model is the horizontal one, to the last bit."""
    a = REGISTRY["ckf-c"](paper.anchors).run(paper.t, paper.ranges)
    b = REGISTRY["ckf-c"](paper.anchors, anchor_dz=np.zeros(len(paper.anchors))).run(paper.t, paper.ranges)
    np.testing.assert_array_equal(a["x"], b["x"])
