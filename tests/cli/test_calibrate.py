"""`uwb calibrate` through the installed entry point, on real files."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from uwbcli.io.calibration_file import read_calibration
from uwbcli.io.rangelog_write import CsvRangeLogWriter, mcap_range_log_writer
from uwbcli.io.site import write_site
from uwbcli.io.streams import open_binary_output
from uwbcli.simulate import PAPER_CHANNEL_ERRORS, Scenario, simulate_calibration

LIAS = Path(__file__).resolve().parents[2].parent / "shared" / "datasets" / "lias-static"


def write_csv(path: Path, epochs, anchors, with_point: bool = True) -> None:
    with open(path, "w", newline="") as out:
        writer = CsvRangeLogWriter(out, list(anchors), with_point=with_point)
        for e in epochs:
            writer.write(e)


def write_mcap(path: Path, epochs) -> None:
    with open_binary_output(str(path)) as stream, mcap_range_log_writer(stream) as writer:
        for e in epochs:
            writer.write(e)


@pytest.fixture
def session(tmp_path):
    sim = simulate_calibration(Scenario(seed=0))
    write_site(sim.site, str(tmp_path / "site.json"))
    write_csv(tmp_path / "cal.csv", sim.epochs, sim.site.anchors)
    write_mcap(tmp_path / "cal.mcap", sim.epochs)
    return tmp_path, sim


def one_error_line(proc) -> str:
    assert proc.returncode == 1, proc.stderr
    lines = proc.stderr.decode().strip().splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith("uwb: error: ")
    assert b"Traceback" not in proc.stderr
    return lines[0]


@pytest.mark.parametrize("name", ["cal.csv", "cal.mcap"])
def test_calibrate_simulated_session_to_file(uwb, session, name):
    d, sim = session
    proc = uwb("calibrate", d / name, "--site", d / "site.json", "-o", d / "cal.json")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == b""  # the table goes to stderr, the JSON to the file
    err = proc.stderr.decode()
    assert "T0-A0" in err and "T0-A2" in err and "channel-common bias" in err
    cal = read_calibration(str(d / "cal.json"))
    assert cal.extra["method"] == "least-squares"
    for ch, (sf, bias, _) in zip(cal.channels, PAPER_CHANNEL_ERRORS):
        assert abs(ch.scale_factor_error - sf) < 0.005
        assert abs(ch.bias_m - bias) < 0.03
        assert abs(ch.after.mean_m) < 0.01
        assert ch.samples == 700 and ch.points == 10
        assert {"scale_factor_error_std", "bias_std_m"} <= set(ch.extra)
    assert cal.common_bias_m == pytest.approx(0.53, abs=0.05)


def test_calibrate_to_stdout_and_from_stdin(uwb, session):
    d, _ = session
    proc = uwb("calibrate", "-", "--site", d / "site.json", "--robust", input=(d / "cal.mcap").read_bytes())
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["format"] == "uwb-calibration/1" and doc["method"] == "huber"
    assert len(doc["channels"]) == 3
    assert "w<1" in proc.stderr.decode()


def test_several_logs_one_point_each(uwb, tmp_path):
    sim = simulate_calibration(Scenario(seed=2), points=4)
    write_site(sim.site, str(tmp_path / "site.json"))
    files = []
    for p in sim.site.reference_points:
        f = tmp_path / f"{p}.mcap"
        write_mcap(f, [e for e in sim.epochs if e.point == p])
        files.append(f)
    proc = uwb("calibrate", *files, "--site", tmp_path / "site.json", "-o", "-", "-q")
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == b""
    doc = json.loads(proc.stdout)
    assert [c["points"] for c in doc["channels"]] == [4, 4, 4]
    assert [c["samples"] for c in doc["channels"]] == [280, 280, 280]


def test_unknown_point_label(uwb, session):
    d, sim = session
    epochs = list(sim.epochs)
    epochs[5].point = "P99"
    write_csv(d / "bad.csv", epochs, sim.site.anchors)
    line = one_error_line(uwb("calibrate", d / "bad.csv", "--site", d / "site.json", "-o", d / "out.json"))
    assert "'P99'" in line and "bad.csv" in line
    assert not (d / "out.json").exists()


def test_singular_channel(uwb, session):
    d, sim = session
    write_csv(d / "one.csv", [e for e in sim.epochs if e.point == "P01"], sim.site.anchors)
    line = one_error_line(uwb("calibrate", d / "one.csv", "--site", d / "site.json"))
    assert "channel T0-A0" in line and "distinct true distance" in line and "more reference points" in line


def test_min_points(uwb, session):
    d, sim = session
    write_csv(d / "two.csv", [e for e in sim.epochs if e.point in ("P01", "P02")], sim.site.anchors)
    assert uwb("calibrate", d / "two.csv", "--site", d / "site.json", "-q").returncode == 0
    line = one_error_line(uwb("calibrate", d / "two.csv", "--site", d / "site.json", "--min-points", "3"))
    assert "--min-points 3" in line


def test_no_labelled_epochs(uwb, session):
    d, sim = session
    write_csv(d / "walk.csv", sim.epochs, sim.site.anchors, with_point=False)
    line = one_error_line(uwb("calibrate", d / "walk.csv", "--site", d / "site.json"))
    assert "no epoch carries a reference-point label" in line


def test_anchor_missing_from_site(uwb, session):
    d, sim = session
    doc = json.loads((d / "site.json").read_text())
    doc["anchors"]["A3"] = [9.0, 9.0]
    (d / "site4.json").write_text(json.dumps(doc))
    del doc["anchors"]["A2"]
    (d / "site_no_a2.json").write_text(json.dumps(doc))
    line = one_error_line(uwb("calibrate", d / "cal.csv", "--site", d / "site_no_a2.json"))
    assert "A2" in line
    # a site anchor that the log never ranges to: warned, left out of the table
    proc = uwb("calibrate", d / "cal.csv", "--site", d / "site4.json", "-o", "-")
    assert proc.returncode == 0
    assert b"T0-A3" in proc.stderr and b"warning" in proc.stderr
    assert len(json.loads(proc.stdout)["channels"]) == 3


@pytest.mark.skipif(not (LIAS / "ranges.csv").exists(), reason="the LIAS-CUHKSZ static clip is not available")
def test_lias_static_clip(uwb, tmp_path):
    proc = uwb("calibrate", LIAS / "ranges.csv", "--site", LIAS / "site.json", "-o", tmp_path / "cal.json")
    assert proc.returncode == 0, proc.stderr
    cal = read_calibration(str(tmp_path / "cal.json"))
    assert len(cal.channels) == 24
    assert sum(c.samples for c in cal.channels) == 37104 * 8 - 6
    assert all(c.points == 12 for c in cal.channels)
    before = sorted(c.before.mean_m for c in cal.channels)
    assert 0.07 < before[0] and before[-1] < 0.34  # the README's +0.08 .. +0.33 m per-pair mean residuals
    assert cal.common_bias_m == pytest.approx(0.188, abs=0.002)  # pooled mean residual of the README
    for c in cal.channels:
        # least squares: residual std <= std of the raw error (after is in compensated metres: / (1 + dSF))
        assert abs(c.after.mean_m) < 1e-9
        assert c.after.std_m * (1 + c.scale_factor_error) <= c.before.std_m + 1e-12
        # samples at one pose share an error: the per-point standard errors are far larger
        assert c.extra["scale_factor_error_std_by_point"] > 3 * c.extra["scale_factor_error_std"]
