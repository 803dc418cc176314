"""Innovation gating with recovery, and the restart after a long gap (the LIAS static-session divergence)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.algorithms.conftest import make_case
from uwbcli.algorithms import REGISTRY, Tuning
from uwbcli.algorithms.tracking import GATE_OFF, GATE_RESET_EPOCHS, MAX_GAP_S, STATUS_GATED, STATUS_REINIT
from uwbcli.io.rangelog import load_range_table
from uwbcli.io.site import read_site
from uwbcli.localize import prepare_ranges, run_method
from uwbcli.simulate import Scenario

SAMPLES = Path(__file__).resolve().parents[2] / "samples"
GATED = Tuning(gate_sigma=3.0)


@pytest.fixture(scope="module")
def nlos():
    """The paper walk with NLOS spikes: 5 % of the ranges 1.5 m long on average (exponential, positive)."""
    return make_case(Scenario(seed=2, nlos_rate=0.05, nlos_mean_m=1.5), calibrated=True)


@pytest.mark.parametrize("name", ["ekf-c", "ckf-c"])
def test_gating_lowers_the_error_under_nlos(nlos, name):
    """The gate is on by default (issue 13): against no gate (gate_sigma = inf) both the default and --gate 3
    lower the error (0.42 -> 0.10 m)."""
    plain = REGISTRY[name](nlos.anchors, Tuning(gate_sigma=GATE_OFF), nlos.anchor_ids).run(nlos.t, nlos.ranges)
    gated = REGISTRY[name](nlos.anchors, GATED, nlos.anchor_ids).run(nlos.t, nlos.ranges)
    default = REGISTRY[name](nlos.anchors, Tuning(), nlos.anchor_ids)
    assert nlos.rmse(gated) < 0.8 * nlos.rmse(plain)
    assert nlos.rmse(default.run(nlos.t, nlos.ranges)) < 0.8 * nlos.rmse(plain)
    assert np.nansum(gated["rejected"]) > 0.01 * np.isfinite(nlos.ranges).sum()
    assert default.rejected_total > 0.01 * np.isfinite(nlos.ranges).sum()


@pytest.mark.parametrize("name", ["ekf", "ekf-c", "ekf-ec", "ckf", "ckf-c"])
def test_rejected_column_only_with_gating(paper, name):
    plain = REGISTRY[name](paper.anchors, Tuning(), paper.anchor_ids)
    gated = REGISTRY[name](paper.anchors, GATED, paper.anchor_ids)
    assert "rejected" not in plain.columns
    assert gated.columns[-2:] == ["rejected", "status"]
    out = gated.run(paper.t[:50], paper.ranges[:50])
    assert list(out) == ["x", "y"] + gated.columns
    row = gated.step(float(paper.t[50]), paper.ranges[50])
    assert row["rejected"] in (0.0, 1.0, 2.0, 3.0)


@pytest.mark.parametrize("name", ["ekf-c", "ckf-c", "ekf"])
def test_a_filter_forced_off_track_recovers(paper_calibrated, name):
    paper = paper_calibrated
    est = REGISTRY[name](paper.anchors, GATED, paper.anchor_ids)
    est.run(paper.t[:100], paper.ranges[:100])
    x = est.x
    x[0] += 4.0  # 4 m off, and sure of it: every range fails the gate
    P = est.P * 1e-4
    est.x, est.P = x, P
    out = est.run(paper.t[100:], paper.ranges[100:])
    status = out["status"]
    assert status[:5] == [STATUS_GATED] * 5
    k = status.index(STATUS_REINIT)  # more than GATE_RESET_EPOCHS epochs with most ranges rejected, then a restart
    assert GATE_RESET_EPOCHS < k <= GATE_RESET_EPOCHS + 3
    err = np.hypot(out["x"] - paper.truth[100:, 0], out["y"] - paper.truth[100:, 1])
    assert err[:k].min() > 3.0  # off track until then
    assert np.all(err[k + 20:] < 0.5)  # back on it
    assert any(s.reset for s in est.history[100:])  # the restart starts a new smoother segment


def test_without_gating_no_epoch_is_gated(paper):
    out = REGISTRY["ekf-c"](paper.anchors).run(paper.t, paper.ranges)
    assert STATUS_GATED not in out["status"] and "rejected" not in out


@pytest.mark.parametrize("name", ["ekf", "ckf-c"])
def test_a_long_gap_restarts_from_a_fresh_fix(paper, name):
    est = REGISTRY[name](paper.anchors)
    t = paper.t[:60].copy()
    t[30:] += MAX_GAP_S + 20.0  # the tag is silent for 20 s more than the threshold
    out = est.run(t, paper.ranges[:60])
    # the restart takes the first fix after the gap that passes its integrity test (issue 13; uncalibrated
    # ILS fixes on 3 anchors often fail it): the epochs before it are suspect (a stale state)
    k = next(j for j in range(30, 60) if REGISTRY[name](paper.anchors).first_fix(paper.ranges[j]) is not None)
    assert out["status"][k] == STATUS_REINIT and out["status"].count(STATUS_REINIT) == 1
    assert out["status"][30:k] == ["suspect"] * (k - 30)
    assert est.history[k].reset and est.history[k].dt == pytest.approx(t[k] - t[k - 1])
    short = REGISTRY[name](paper.anchors)
    t2 = paper.t[:60].copy()
    t2[30:] += 1.0  # a short gap keeps filtering (4 s would restart too: its prior is wider than 1.5 m)
    assert STATUS_REINIT not in short.run(t2, paper.ranges[:60])["status"]


@pytest.mark.parametrize("name", ["ekf", "ekf-c", "ekf-ec", "ckf", "ckf-c"])
def test_lias_static_sessions_do_not_diverge(name):
    """samples/lias/static-ranges.csv: reference-point sessions 3.5-14 min apart. Before the restart after a
    gap the CV prediction carried the last velocity across the gap (tens to thousands of metres, ekf-c ~56 m
    RMSE); ILS gets 0.17 m there."""
    site = read_site(str(SAMPLES / "lias" / "static-site.json"))
    table = load_range_table(str(SAMPLES / "lias" / "static-ranges.csv"))
    track = run_method(prepare_ranges(table, site), name)
    truth = np.array([site.reference_points[p][:2] for p in table.points])
    err = np.hypot(track.data["x"] - truth[:, 0], track.data["y"] - truth[:, 1])
    assert np.sqrt(np.mean(err ** 2)) < 0.2 and err.max() < 0.5
