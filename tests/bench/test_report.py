import json
import math

import numpy as np
import pytest

from uwbcli.algorithms.base import Tuning
from uwbcli.bench import report
from uwbcli.bench.runner import bench_tracks
from uwbcli.bench.timing import MethodTrack
from uwbcli.bench.truth_match import TruthSpec
from uwbcli.io.truth import TruthTrajectory
from uwbcli.model import RangeTable, Site

SITE = Site(anchors={"A0": (0.0, 0.0), "A1": (4.0, 0.0), "A2": (4.0, 4.0), "A3": (0.0, 4.0)})


def tiny_result():
    t = np.array([0.0, 1.0, 2.0, 3.0])
    table = RangeTable(t=t, tags=["T0"] * 4, anchors=list(SITE.anchors), ranges=np.full((4, 4), 2.0),
                       points=[None] * 4)
    truth = TruthTrajectory("truth.csv", {None: (t, np.tile([2.0, 2.0], (4, 1)))}, 2, 4)
    good = MethodTrack("ils", "model-free", {"x": np.array([2.0, 2.3, 2.0, np.nan]),
                                             "y": np.array([2.4, 2.0, 2.0, np.nan]),
                                             "status": ["ok"] * 3 + ["too_few_ranges"]}, [4e-6, 2e-6, 8e-6])
    bad = MethodTrack("ekf-c", "filter", {"x": np.full(4, 3.0), "y": np.full(4, 2.0), "status": ["ok"] * 4,
                                          "bias": np.full(4, 0.2)}, [1e-3])
    return bench_tracks([bad, good], table, SITE, TruthSpec(trajectory=truth), log="log.csv", site_name="site.json",
                        tuning=Tuning(), repeat=3)


def test_figures_by_hand():
    res = tiny_result()
    ils = res.method("ils")
    # errors 0.4, 0.3, 0.0 and one epoch without a fix
    assert ils.stats["epochs"] == 4 and ils.stats["fix_share"] == 0.75
    assert ils.stats["rmse_m"] == pytest.approx(math.sqrt((0.16 + 0.09) / 3))
    assert ils.stats["max_m"] == pytest.approx(0.4)
    # time per epoch: median over repeats of seconds / 4 epochs, in us
    assert ils.stats["time_per_epoch_us"] == pytest.approx(1.0)
    # the centre of a square of anchors 2 sqrt 2 away: J = 2 / s^2 I -> bound = s
    assert ils.stats["crlb_rmse_m"] == pytest.approx(0.1)
    assert math.isnan(ils.stats["pcrlb_rmse_m"])
    assert res.method("ekf-c").bias["bias"][0] == 0.2
    assert [m.name for m in res.ranked()] == ["ils", "ekf-c"]


def test_json_document_is_stable_and_strict_json():
    doc = report.to_json(tiny_result())
    assert tuple(doc) == report.REPORT_KEYS
    assert tuple(doc["truth"]) == report.TRUTH_KEYS
    assert [tuple(m) for m in doc["methods"]] == [report.METHOD_KEYS] * 2
    assert doc["methods"][0]["name"] == "ils" and doc["methods"][0]["pcrlb_rmse_m"] is None
    assert doc["methods"][0]["epochs"] == 4 and isinstance(doc["methods"][0]["epochs"], int)
    json.loads(json.dumps(doc, allow_nan=False))  # no NaN leaks into the JSON


def test_markdown_and_table_rows():
    res = tiny_result()
    headers, rows = report.table_rows(res)
    assert headers[0] == "method" and rows[0][0] == "ils" and rows[0][headers.index("fix %")] == "75.0"
    text = report.to_markdown(res)
    assert "| ils |" in text and "4 of 4 epochs matched" in text


def test_gates():
    res = tiny_result()
    assert report.gate_failures(res, [("rmse_m", 0.5)]) == ["ekf-c: rmse_m = 1 > 0.5"]
    assert report.gate_failures(res, [("rmse_m", 2.0)]) == []
    assert report.gate_failures(res, [("pcrlb_rmse_m", 1.0)])[0].startswith("ils: pcrlb_rmse_m is not available")


def test_spread():
    assert report.spread([1.0, 3.0, float("nan")]) == {"mean": 2.0, "std": 1.0, "min": 1.0, "max": 3.0}
    assert report.spread([]) == {"mean": None, "std": None, "min": None, "max": None}


def test_channel_errors_of_a_self_calibrating_track_and_composition_with_an_applied_table():
    from uwbcli.bench.channels import channel_errors
    from uwbcli.model import CalibrationTable, ChannelCalibration

    t = np.array([0.0, 1.0, 2.0])
    table = RangeTable(t=t, tags=["T0", "T1", "T0"], anchors=["A0"], ranges=np.full((3, 1), 2.0), points=[None] * 3)
    truth = CalibrationTable([ChannelCalibration("T0", "A0", 0.010, 0.30), ChannelCalibration("T1", "A0", 0.02, 0.1)])
    cols = {"x": t, "y": t, "bias_A0": np.array([0.32, 0.13, 0.28]), "scale_A0": np.array([0.012, 0.0, 0.007])}
    # each tag's last row: T0 (0.28, 0.007) -> 0.02 / 0.003; T1 (0.13, 0.0) -> 0.03 / 0.02
    assert channel_errors(cols, table, truth)[:2] == pytest.approx((0.03, 0.02))
    partial = CalibrationTable([truth.channels[0]])  # T1-A0 missing: scored on T0-A0 only, and said
    assert channel_errors(cols, table, partial)[2] == ["T1-A0"]
    assert channel_errors(cols, table, partial)[:2] == pytest.approx((0.02, 0.003))
    assert channel_errors({"x": t, "y": t, "bias_A0": t}, table, truth) is None  # no scale: not a channel fit
    # ranges compensated first (Eq. 5): the method saw what was left, composed back to the raw channel
    applied = CalibrationTable([ChannelCalibration("T0", "A0", 0.008, 0.25), ChannelCalibration("T1", "A0", 0.0, 0.0)])
    left = {"x": t, "y": t, "bias_A0": np.array([np.nan, 0.1, (0.30 - 0.25) / 1.008]),
            "scale_A0": np.array([np.nan, 0.02, 1.010 / 1.008 - 1.0])}
    b, s, _ = channel_errors(left, table, truth, applied)
    assert b == pytest.approx(0.0, abs=1e-12) and s == pytest.approx(0.0, abs=1e-12)


def test_optional_channel_figures_in_json_table_and_gates():
    res = tiny_result()
    assert report.optional_keys(res.methods) == []
    res.method("ils").stats["channel_bias_max_m"] = 0.04
    res.method("ils").stats["channel_scale_max"] = 0.003
    doc = report.to_json(res)
    assert [list(m)[-2:] for m in doc["methods"]] == [["channel_bias_max_m", "channel_scale_max"]] * 2
    assert {m["name"]: m["channel_bias_max_m"] for m in doc["methods"]} == {"ils": 0.04, "ekf-c": None}
    headers, rows = report.table_rows(res)
    assert headers[-2:] == ["chan B err m", "chan dSF err"] and rows[-1][-2:] == ["-", "-"]
    # a channel gate tests the methods that report the figure, and fails when none does
    assert report.gate_failures(res, [("channel_bias_max_m", 0.05)]) == []
    assert report.gate_failures(res, [("channel_bias_max_m", 0.01)]) == ["ils: channel_bias_max_m = 0.04 > 0.01"]
    assert report.gate_failures(tiny_result(), [("channel_scale_max", 0.01)]) == [
        "no method reports channel_scale_max, limit 0.01"]


def sigma_result(spec=None, sigma=0.1):
    """ils (sx = sy = sigma) 0.4 m off in y, 0.3 m off in x, on the truth; ekf-c without sigma columns."""
    t = np.array([0.0, 1.0, 2.0])
    table = RangeTable(t=t, tags=["T0"] * 3, anchors=list(SITE.anchors), ranges=np.full((3, 4), 2.0),
                       points=[None] * 3)
    truth = TruthTrajectory("truth.csv", {None: (t, np.tile([2.0, 2.0], (3, 1)))}, 2, 3)
    ils = MethodTrack("ils", "model-free", {"x": np.array([2.0, 2.3, 2.0]), "y": np.array([2.4, 2.0, 2.0]),
                                            "sx": np.full(3, sigma), "sy": np.full(3, sigma),
                                            "status": ["ok"] * 3}, [1e-6])
    bare = MethodTrack("ekf-c", "filter", {"x": np.full(3, 2.0), "y": np.full(3, 2.0), "status": ["ok"] * 3}, [1e-6])
    return bench_tracks([ils, bare], table, SITE, spec or TruthSpec(trajectory=truth), log="log.csv",
                        site_name="site.json", tuning=Tuning(), repeat=1)


def test_honest_sigma_figures_in_json_table_pooled_and_gates():
    from uwbcli.bench.files import pool_results

    res = sigma_result()
    ils = res.method("ils")
    # the ok fixes' errors in their sigmas: 4, 3 (not beyond 3), 0
    assert ils.stats["sigma_beyond3_share"] == pytest.approx(1 / 3)
    assert ils.stats["sigma_ratio_median"] == pytest.approx(3.0)
    assert "sigma_beyond3_share" not in res.method("ekf-c").stats  # no sigma columns: no figure
    doc = report.to_json(res)
    by = {m["name"]: m for m in doc["methods"]}
    assert list(by["ekf-c"])[len(report.METHOD_KEYS):] == ["sigma_beyond3_share", "sigma_ratio_median"]
    assert by["ekf-c"]["sigma_beyond3_share"] is None and by["ils"]["sigma_ratio_median"] == pytest.approx(3.0)
    headers, rows = report.table_rows(res)
    row = {r[0]: dict(zip(headers, r)) for r in rows}
    assert row["ils"]["ok >3sig %"] == "33.33" and row["ils"]["ok |e|/sig"] == "3.00"
    assert row["ekf-c"]["ok >3sig %"] == "-"
    assert report.gate_failures(res, [("sigma_beyond3_share", 0.0054)]) == [
        "ils: sigma_beyond3_share = 0.3333 > 0.0054"]
    pooled = pool_results([res, sigma_result(sigma=1.0)])  # both logs' ok fixes together, not the larger share
    assert pooled.method("ils").stats["sigma_beyond3_share"] == pytest.approx(1 / 6)
    assert pooled.method("ils").stats["sigma_ratio_median"] == pytest.approx(0.35)  # 0, 0, .3, .4, 3, 4
    assert pooled.method("ils").sigma_ratio is not None and len(pooled.method("ils").sigma_ratio) == 6


def test_no_honest_sigma_figures_against_a_path():
    # a reference path gives a distance, not the error per axis
    res = sigma_result(TruthSpec(path=np.array([[0.0, 2.0], [4.0, 2.0]]), path_source="path.csv"))
    assert "sigma_beyond3_share" not in res.method("ils").stats and report.optional_keys(res.methods) == []
