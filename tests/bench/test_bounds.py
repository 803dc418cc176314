"""Issue 13, item 9: each method's bound is its own model's, over exactly the fixes its RMSE is over."""

import math

import numpy as np
import pytest

from uwbcli.algorithms.base import Tuning
from uwbcli.bench import report
from uwbcli.bench.bounds import own_model
from uwbcli.bench.crlb import crlb_epochs, posterior_crlb, rms
from uwbcli.bench.montecarlo import bench_simulation
from uwbcli.bench.runner import bench_tracks
from uwbcli.bench.timing import MethodTrack
from uwbcli.bench.truth_match import TruthSpec
from uwbcli.io.truth import TruthTrajectory
from uwbcli.model import RangeTable, Site
from uwbcli.simulate import Scenario, layout_anchors


def faulty_walk(methods, seed=0, **kw):
    # the case: a 4-anchor walk with 5 % dropouts and 3 % NLOS (seed 0 has 2-anchor epochs whose
    # known-bias bound is finite but huge, while the common-bias one is singular there)
    scn = Scenario(anchors=layout_anchors(4), seed=seed, dropout_rate=0.05, nlos_rate=0.03, **kw)
    return bench_simulation(scn, seed, methods, log="faulty walk")


def test_known_bias_bound_is_not_above_the_common_bias_one_on_the_same_epochs():
    res = faulty_walk(["ils", "ils-c"])
    ils, ilsc = res.method("ils"), res.method("ils-c")
    # before: ils 0.220 m (every matched epoch, 2-anchor ones included) against ils-c 0.121 m (those dropped)
    assert ils.stats["crlb_rmse_m"] <= ilsc.stats["crlb_rmse_m"]
    assert ils.stats["crlb_rmse_m"] < 0.15
    for m in (ils, ilsc):
        # the bound is over exactly the scored fixes (the ok ones), the same as the RMSE
        assert m.stats["crlb_rmse_m"] == pytest.approx(rms(m.crlb[m.scored]))
        assert m.scored.sum() == m.stats["ok_fixes"] < m.stats["epochs"]
        assert m.stats["crlb_undefined"] == int((m.scored & ~np.isfinite(m.crlb)).sum())
        assert m.stats["rmse_m"] > m.stats["crlb_rmse_m"]
    assert ils.crlb_model == "snapshot:none" and ilsc.crlb_model == "snapshot:common"
    both = ils.scored & ilsc.scored  # per epoch, a common bias can only cost accuracy
    assert np.all(ilsc.crlb[both] >= ils.crlb[both] - 1e-12)


def test_selfcal_and_ekf_ec_get_their_own_models_bound():
    res = faulty_walk(["ekf-ec", "selfcal"], duration_s=30.0)
    sc, ec = res.method("selfcal"), res.method("ekf-ec")
    assert sc.crlb_model == "smoother:per_channel+scale" and ec.crlb_model == "posterior:per_channel"
    # before: selfcal 0.05 m beside a known-bias snapshot "bound" of 0.2-0.6 m; its own model's (the whole log
    # informs every epoch) is of its order
    assert sc.stats["crlb_rmse_m"] < 0.1
    assert 0.5 * sc.stats["crlb_rmse_m"] < sc.stats["rmse_m"]
    assert ec.stats["crlb_rmse_m"] == pytest.approx(ec.stats["pcrlb_rmse_m"])
    # the posterior bound averages over random constant-velocity motion, which a smooth loop is not (docs/bench.md):
    # a filter that now gates the NLOS ranges by default may sit a little below it, never far below
    assert ec.stats["rmse_m"] > 0.8 * ec.stats["crlb_rmse_m"]
    # selfcal's epochs without ranges enough are "predicted": counted, not scored
    assert sc.stats["other_fixes"] == sc.statuses.get("predicted", 0) > 0
    assert sc.stats["ok_fixes"] + sc.stats["suspect_fixes"] + sc.stats["other_fixes"] == sc.stats["epochs"]


def test_own_model_of_every_method():
    tu = Tuning()
    got = {m: own_model(m, fam, tu).label for m, fam in [
        ("ils", "model-free"), ("ds", "model-free"), ("dsrm", "model-free"), ("ils-c", "model-free"),
        ("ekf", "filter"), ("ckf-c", "filter"), ("ekf-ec", "filter"), ("ekf-ec+rts", "smoother"),
        ("selfcal", "batch")]}
    assert got == {"ils": "snapshot:none", "ds": "snapshot:none", "dsrm": "snapshot:none",
                   "ils-c": "snapshot:common", "ekf": "posterior:none", "ckf-c": "posterior:common",
                   "ekf-ec": "posterior:per_channel", "ekf-ec+rts": "smoother:per_channel",
                   "selfcal": "smoother:per_channel+scale"}
    assert own_model("ekf-ec", "filter", tu).bias_sigma_m == tu.bias_sigma_m
    # no trajectory truth (a path, reference points): the snapshot bound of the same unknowns
    assert own_model("selfcal", "batch", tu, trajectory=False).label == "snapshot:per_channel+scale"
    assert own_model("ekf-c", "filter", tu, trajectory=False).label == "snapshot:common"


def test_smoother_bound_is_the_inverse_of_the_whole_information_matrix():
    # brute force on a few epochs: every state and the channel unknowns (bias + scale) in one J, inverted
    rng = np.random.default_rng(3)
    anchors = np.array([[0.0, 0.0], [6.0, 0.0], [6.0, 5.0], [0.0, 5.0]])
    n, m, s, q = 6, 4, 0.1, 0.5
    t = np.cumsum(rng.uniform(0.05, 0.2, n))
    p = np.column_stack([1.0 + 0.5 * t, 2.0 + 0.2 * t])
    avail = rng.random((n, m)) > 0.2
    ps, vs, bs, ss = 10.0, 1.0, 1.0, 0.05
    got = posterior_crlb(t, p, anchors, s, "per_channel", accel_psd=q, position_sigma_m=ps, velocity_sigma_mps=vs,
                         bias_sigma_m=bs, scale_sigma=ss, smooth=True, available=avail)
    k = 4 * n + 2 * m
    J = np.zeros((k, k))
    J[:4, :4] = np.diag(1 / np.array([ps, vs, ps, vs]) ** 2)
    J[4 * n:, 4 * n:] = np.diag([1 / bs ** 2] * m + [1 / ss ** 2] * m)
    for i in range(1, n):
        dt = t[i] - t[i - 1]
        F = np.eye(4)
        F[0, 1] = F[2, 3] = dt
        Q = np.zeros((4, 4))
        Q[0:2, 0:2] = Q[2:4, 2:4] = q * np.array([[dt ** 3 / 3, dt ** 2 / 2], [dt ** 2 / 2, dt]])
        A = np.zeros((4, k))
        A[:, 4 * i:4 * i + 4] = np.eye(4)
        A[:, 4 * (i - 1):4 * i] = -F
        J += A.T @ np.linalg.inv(Q) @ A
    for i in range(n):
        for j in np.flatnonzero(avail[i]):
            d = p[i] - anchors[j]
            r = np.hypot(*d)
            h = np.zeros(k)
            h[4 * i], h[4 * i + 2] = d / r
            h[4 * n + j], h[4 * n + m + j] = 1.0, r
            J += np.outer(h, h) / s ** 2
    C = np.linalg.inv(J)
    want = [math.sqrt(C[4 * i, 4 * i] + C[4 * i + 2, 4 * i + 2]) for i in range(n)]
    assert got == pytest.approx(want, rel=1e-6)
    # the forward bound of the same model is never below the smoother's, and equal at the last epoch
    fwd = posterior_crlb(t, p, anchors, s, "per_channel", accel_psd=q, position_sigma_m=ps, velocity_sigma_mps=vs,
                         bias_sigma_m=bs, scale_sigma=ss, available=avail)
    assert np.all(fwd >= got - 1e-12) and fwd[-1] == pytest.approx(got[-1])


def test_snapshot_scale_unknowns_cost_accuracy_and_vanish_with_a_tight_prior():
    anchors = np.array([[0.0, 0.0], [6.0, 0.0], [6.0, 5.0], [0.0, 5.0], [3.0, 6.0]])
    p = np.array([[2.0, 1.5]])
    bias_only = crlb_epochs(p, anchors, 0.1, "per_channel", bias_sigma_m=0.3)[0]
    both = crlb_epochs(p, anchors, 0.1, "per_channel", bias_sigma_m=0.3, scale_sigma=0.05)[0]
    assert both > bias_only
    assert crlb_epochs(p, anchors, 0.1, "per_channel", bias_sigma_m=0.3, scale_sigma=1e-4)[0] == \
        pytest.approx(bias_only, rel=1e-3)


SITE = Site(anchors={"A0": (0.0, 0.0), "A1": (4.0, 0.0), "A2": (4.0, 4.0), "A3": (0.0, 4.0)})


def status_bench(scoring="ok", available=None):
    n = 6
    t = np.arange(n, dtype=float)
    table = RangeTable(t=t, tags=["T0"] * n, anchors=list(SITE.anchors), ranges=np.full((n, 4), 2.0),
                       points=[None] * n)
    truth = TruthTrajectory("truth.csv", {None: (t, np.tile([2.0, 2.0], (n, 1)))}, 2, n)
    # ok 0.1 m off, ok 3 m off (an integrity miss), suspect 5 m off, predicted 0.2 m off, no fix, ok exact
    x = np.array([2.1, 5.0, 7.0, 2.2, np.nan, 2.0])
    track = MethodTrack("ils-c", "model-free", {"x": x, "y": np.full(n, 2.0), "status": [
        "ok", "ok", "suspect", "predicted", "too_few_ranges", "ok"]}, [1e-3])
    return bench_tracks([track], table, SITE, TruthSpec(trajectory=truth), log="log.csv", site_name="site.json",
                        tuning=Tuning(), repeat=1, scoring=scoring, available=available).method("ils-c")


def test_ok_fixes_are_scored_and_the_others_counted():
    m = status_bench()
    assert (m.stats["ok_fixes"], m.stats["suspect_fixes"], m.stats["other_fixes"]) == (3, 1, 1)
    assert m.stats["epochs"] == 6 and m.stats["fix_share"] == pytest.approx(5 / 6)
    assert m.stats["rmse_m"] == pytest.approx(math.sqrt((0.01 + 9.0) / 3))
    assert m.stats["max_m"] == m.stats["max_ok_error_m"] == pytest.approx(3.0)
    assert m.statuses == {"ok": 3, "suspect": 1, "predicted": 1, "too_few_ranges": 1}
    every = status_bench("all")
    assert every.stats["rmse_m"] == pytest.approx(math.sqrt((0.01 + 9.0 + 25.0 + 0.04) / 5))
    assert every.stats["max_m"] == pytest.approx(5.0) and every.stats["max_ok_error_m"] == pytest.approx(3.0)
    assert every.scored.sum() == 5


def test_gate_on_the_worst_ok_fix_and_the_report_keys():
    m = status_bench()
    res = type("R", (), {"methods": [m], "not_run": {}})()
    assert report.gate_failures(res, [("max_ok_error_m", 1.0)]) == ["ils-c: max_ok_error_m = 3 > 1"]
    assert report.gate_failures(res, [("max_ok_error_m", 3.5)]) == []
    doc = report.method_doc(m)
    assert doc["ok_fixes"] == 3 and isinstance(doc["ok_fixes"], int) and doc["crlb_model"] == "snapshot:common"
    assert doc["statuses"]["suspect"] == 1


def test_scored_fixes_without_a_finite_bound_are_counted_not_hidden():
    avail = np.ones((6, 4), dtype=bool)
    avail[0, 2:] = False  # 2 ranges: a common bias and x, y cannot all be bounded (the track's fix stays scored)
    m = status_bench(available=avail)
    assert m.stats["crlb_undefined"] == 1 and m.stats["ok_fixes"] == 3
    assert m.stats["crlb_rmse_m"] == pytest.approx(rms(m.crlb[m.scored]))
    assert np.isfinite(m.stats["crlb_rmse_m"])
