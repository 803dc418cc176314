"""`uwb survey` through the installed entry point, on files written by `uwb simulate`."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from uwbcli.algorithms.survey.mds import kabsch

FIX3 = ["--fix", "A0=0,0", "--fix", "A1=10,0", "--fix", "A2=10,8"]


@pytest.fixture(scope="module")
def sim6(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """6 anchors in a 10 x 8 m room, a 60 s walk, 60 s of anchor-anchor reports at 10 Hz, sigma 0.1 m."""
    from tests.conftest import run_uwb

    d = tmp_path_factory.mktemp("sim6")
    p = run_uwb("simulate", "-d", d, "--anchors", "6", "--layout", "corners", "--noise", "0.1",
                "--anchor-ranges", "0.1", "--seed", "3", "--log-format", "mcap")
    assert p.returncode == 0, p.stderr.decode()
    return d


def anchors_of(path: Path) -> tuple[list[str], np.ndarray]:
    doc = json.loads(path.read_text())
    return list(doc["anchors"]), np.array(list(doc["anchors"].values()))


def surveyed(uwb, sim: Path, out: Path, *args: Any) -> tuple[Any, np.ndarray, np.ndarray]:
    """`uwb survey ARGS -o OUT`, checked to succeed: the process, the estimated anchors and the true anchors of
    the simulation in ``sim``."""
    p = uwb("survey", *args, "-o", out)
    assert p.returncode == 0, p.stderr.decode()
    return p, anchors_of(out)[1], anchors_of(sim / "site.json")[1]


def aligned_rms(est: np.ndarray, truth: np.ndarray) -> float:
    R, t = kabsch(est[:, :2], truth[:, :2])
    err = est[:, :2] @ R.T + t - truth[:, :2]
    return float(np.sqrt(np.mean((err ** 2).sum(axis=1))))


def test_anchor_ranges_alone_place_six_anchors_within_3_cm(uwb, sim6: Path, tmp_path: Path) -> None:
    out = tmp_path / "site.json"
    p = uwb("survey", sim6 / "anchor_ranges.mcap", "-o", out)
    assert p.returncode == 0, p.stderr.decode()
    ids, est = anchors_of(out)
    _, truth = anchors_of(sim6 / "site.json")
    assert ids == ["A0", "A1", "A2", "A3", "A4", "A5"]
    assert aligned_rms(est, truth) < 0.03
    # DecaRangeRTLS's frame: A0 at the origin, A1 on +x, A2 at +y
    assert np.allclose(est[0], 0.0) and est[1, 1] == 0.0 and est[2, 1] > 0
    doc = json.loads(out.read_text())["survey"]
    assert doc["observability"] == "observable" and doc["anchor_ranges"]["bias"] == "estimated"
    assert abs(doc["anchor_ranges"]["bias_m"] - 0.05) < 0.01
    assert set(doc["anchors"]["A3"]) >= {"sigma_major_m", "sigma_minor_m", "angle_deg", "status"}
    err = p.stderr.decode()
    assert "verdict: observable" in err and "1-sigma major" in err
    # the site file reads back (the survey record is part of the format)
    assert uwb("plan", "--site", out, "--cell", "1").returncode == 0


def test_walk_with_three_fixed_anchors_finds_the_others(uwb, sim6: Path, tmp_path: Path) -> None:
    out = tmp_path / "site.json"
    _, est, truth = surveyed(uwb, sim6, out, sim6 / "walk.mcap", *FIX3)
    assert np.allclose(est[:3], truth[:3])
    err = np.linalg.norm(est[3:] - truth[3:], axis=1)
    rec = json.loads(out.read_text())["survey"]
    sig = np.array([rec["anchors"][a]["sigma_major_m"] for a in ("A3", "A4", "A5")])
    assert (err < 4 * sig + 0.02).all(), (err, sig)  # a 60 s walk: within its own uncertainty
    assert rec["frame"] == "aligned to the fixed anchors" and rec["walk"]["epochs"] == 600


def test_walk_and_anchor_ranges_together(uwb, sim6: Path, tmp_path: Path) -> None:
    out = tmp_path / "site.json"
    _, est, truth = surveyed(uwb, sim6, out, sim6 / "walk.mcap", sim6 / "anchor_ranges.mcap")
    assert aligned_rms(est, truth) < 0.03
    assert "channel_errors" in json.loads(out.read_text())["survey"]["walk"]


def test_3d_site_with_given_heights(uwb, tmp_path: Path) -> None:
    d = tmp_path / "sim"
    assert uwb("simulate", "-d", d, "--anchors", "8", "--layout", "corners", "--anchor-height", "2.4",
               "--anchor-ranges", "0.1", "--duration", "30", "--log-format", "mcap").returncode == 0
    truth = json.loads((d / "site.json").read_text())["anchors"]
    heights = [x for a, c in truth.items() for x in ("--height", f"{a}={c[2]}")]
    out = tmp_path / "s.json"
    p = uwb("survey", d / "anchor_ranges.mcap", *heights, "-o", out, "--no-walk")
    assert p.returncode == 0, p.stderr.decode()
    _, est = anchors_of(out)
    t = np.array(list(truth.values()))
    assert est.shape == (8, 3) and np.allclose(est[:, 2], t[:, 2])
    assert aligned_rms(est, t) < 0.03


def test_info_counts_the_anchor_ranges(uwb, sim6: Path) -> None:
    p = uwb("info", sim6 / "anchor_ranges.mcap")
    assert p.returncode == 0
    assert "anchor-anchor ranges (ma): 9000 in 600 reports, 15 pairs" in p.stdout.decode()


@pytest.mark.parametrize("args,message", [
    (["walk.mcap", "--fix", "A9=1,2"], "--fix names anchor(s) A9"),
    (["walk.mcap", "--no-walk"], "no anchor-anchor ranges"),
    (["walk.mcap", "--fix", "A0=0,0"], "a walk alone needs >= 3 anchors"),
    # three on one line (the LIAS site's A0, A1, A2 along its north wall): said "needs >= 3 ... known: A0, A1, A2"
    (["walk.mcap", "--fix", "A0=0,0", "--fix", "A1=5,0.01", "--fix", "A2=10,0"], "known: A0, A1, A2 (collinear)"),
    (["walk.mcap", "--height", "A7=2"], "--height names anchor(s) A7"),
])
def test_bad_input_is_one_line_and_exit_1(uwb, sim6: Path, args: list[str], message: str, tmp_path: Path) -> None:
    p = uwb("survey", *[str(sim6 / a) if a.endswith(".mcap") else a for a in args], "-o", tmp_path / "s.json")
    err = p.stderr.decode()
    assert p.returncode == 1, err
    assert message in err and err.count("\n") == 1 and "Traceback" not in err


def test_too_few_anchor_ranges(uwb, tmp_path: Path) -> None:
    from uwbcli.io.anchor_ranges import write_anchor_ranges

    log = tmp_path / "aa.mcap"
    write_anchor_ranges([(float(k), {"A0-A1": 5.0, "A1-A2": 4.0, "A2-A3": 3.0}) for k in range(20)], str(log))
    p = uwb("survey", log, "-o", tmp_path / "s.json")
    assert p.returncode == 1 and "too few anchor-anchor ranges" in p.stderr.decode()


def test_csv_without_walk_or_anchor_ranges(uwb, tmp_path: Path) -> None:
    log = tmp_path / "empty.csv"
    log.write_text("t,tag,A0,A1,A2\n")
    p = uwb("survey", log, "-o", tmp_path / "s.json")
    assert p.returncode == 1 and "nothing to survey from" in p.stderr.decode()


@pytest.mark.parametrize("bad", [["--fix", "A0=1"], ["--fix", "A0"], ["--height", "A0=x"]])
def test_malformed_option_is_a_usage_error(uwb, sim6: Path, bad: list[str]) -> None:
    p = uwb("survey", sim6 / "walk.mcap", *bad)
    assert p.returncode == 2, p.stderr.decode()


@pytest.mark.parametrize(("bad", "line"), [
    (["--fix", "A0=0,0", "--fix", "A0=3,3", "--fix", "A1=10,0", "--fix", "A2=10,8"], "--fix: A0 given twice"),
    (["--height", "A1=1", "--height", "A1=2"], "--height: A1 given twice"),
])
def test_an_anchor_given_twice_is_a_usage_error(uwb, tmp_path: Path, bad: list[str], line: str) -> None:
    """hostile-input item 10: two --fix for one anchor were accepted, the last kept (A0 at [3,3])."""
    from tests.conftest import SAMPLES

    out = tmp_path / "s.json"
    p = uwb("survey", SAMPLES / "sim" / "walk.mcap", *bad, "-o", out)
    assert p.returncode == 2 and p.stderr.decode().splitlines()[-1] == f"Error: Invalid value for {line}"
    assert not out.exists()


def test_reference_point_sessions_join_the_walk(uwb, sim6: Path, tmp_path: Path) -> None:
    cal = tmp_path / "cal"
    p = uwb("simulate", "-d", cal, "--mode", "calibration", "--anchors", "6", "--layout", "corners", "--noise", "0.1",
            "--points", "3", "--epochs-per-point", "30", "--start", "1765580000", "--log-format", "mcap")
    assert p.returncode == 0, p.stderr.decode()
    out = tmp_path / "site.json"
    p = uwb("survey", sim6 / "walk.mcap", cal / "calibration.mcap", "--site", cal / "site.json", *FIX3, "-o", out)
    assert p.returncode == 0, p.stderr.decode()
    doc = json.loads(out.read_text())
    assert doc["survey"]["walk"]["epochs"] == 600 + 90 and len(doc["reference_points"]) == 3


@pytest.fixture(scope="module")
def sim8_levels(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """8 anchors on two levels (2.4 m and 0.4 m), 60 s of anchor-anchor reports at 10 Hz, sigma 0.1 m."""
    from tests.conftest import run_uwb

    d = tmp_path_factory.mktemp("sim8")
    p = run_uwb("simulate", "-d", d, "--anchors", "8", "--layout", "corners", "--anchor-height", "2.4",
                "--anchor-height-step", "2.0", "--noise", "0.1", "--anchor-ranges", "0.1", "--seed", "5",
                "--log-format", "mcap", "--duration", "30")
    assert p.returncode == 0, p.stderr.decode()
    return d


CEILING3 = ["--height", "A0=2.4", "--height", "A2=2.4", "--height", "A4=2.4"]


def test_heights_on_two_levels_are_estimated_from_anchor_ranges(uwb, sim8_levels: Path, tmp_path: Path) -> None:
    out = tmp_path / "site.json"
    p, est, truth = surveyed(uwb, sim8_levels, out, sim8_levels / "anchor_ranges.mcap", *CEILING3, "--height", "A1=0.4")
    assert np.abs(est[:, 2] - truth[:, 2]).max() < 0.05
    assert aligned_rms(est, truth) < 0.03
    doc = json.loads(out.read_text())["survey"]
    assert doc["heights"].startswith("estimated for A3, A5, A6, A7 from the anchor-anchor ranges")
    assert 0 < doc["anchors"]["A7"]["sigma_z_m"] < 0.05 and doc["anchors"]["A0"]["sigma_z_m"] == 0.0
    assert "ambiguous height" not in p.stderr.decode()


def test_three_coplanar_heights_leave_the_mirror_and_keep_the_lower(uwb, sim8_levels: Path, tmp_path: Path) -> None:
    p, est, truth = surveyed(uwb, sim8_levels, tmp_path / "site.json", sim8_levels / "anchor_ranges.mcap", *CEILING3)
    assert np.abs(est[:, 2] - truth[:, 2]).max() < 0.05  # the mirror would put the lower row at 4.4 m
    assert "ambiguous height reflection" in p.stderr.decode()


def test_heights_need_three_given_to_set_the_vertical(uwb, sim8_levels: Path, tmp_path: Path) -> None:
    out = tmp_path / "site.json"
    p = uwb("survey", sim8_levels / "anchor_ranges.mcap", "--height", "A0=2.4", "-o", out)
    assert p.returncode == 0, p.stderr.decode()
    assert "need >= 3 given heights, not in a line, to set the vertical" in p.stderr.decode()
    assert json.loads(out.read_text())["survey"]["heights"] == "given for some, assumed for the others"


def test_a_2d_survey_of_anchors_on_two_levels_says_they_are_not_planar(uwb, sim8_levels: Path,
                                                                         tmp_path: Path) -> None:
    p = uwb("survey", sim8_levels / "anchor_ranges.mcap", "-o", tmp_path / "site.json")
    assert p.returncode == 0, p.stderr.decode()
    assert "anchor-anchor ranges are not planar" in p.stderr.decode()


def test_anchors_on_one_level_keep_their_heights_assumed(uwb, sim6: Path, tmp_path: Path) -> None:
    out = tmp_path / "site.json"
    p = uwb("survey", sim6 / "anchor_ranges.mcap", "--height", "A0=2.0", "--height", "A1=2.0", "--height", "A2=2.0",
            "-o", out)
    assert p.returncode == 0, p.stderr.decode()
    _, est = anchors_of(out)
    assert np.allclose(est[:, 2], 2.0)
    assert "do not show them" in p.stderr.decode() or "not observable" in p.stderr.decode()
    assert "not planar" not in p.stderr.decode()
