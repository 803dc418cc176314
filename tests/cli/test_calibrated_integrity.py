"""The integrity test on calibrated ranges (integrity.py ``test_sigma``, ``zero_bias``): with a calibration table
applied to every channel the test's sigma is the noise and what the table left (0.11 m), not the floor (0.25 m)
that an uncalibrated log's channel biases need, and ILS-C's common bias is tested against zero. On `uwb simulate`
walks localized with their own (perfect) table through the installed `uwb bench`."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from tests.conftest import run_uwb

MODEL_FREE = "ils,ils-c,ds,dsrm"


def bench(tmp: Path, *simulate: str) -> dict[str, dict]:
    """Each model-free method's bench figures on the walk `uwb simulate *simulate` writes into tmp, localized
    with the walk's own calibration table (errors.json: the channels' true biases and scale errors)."""
    done = run_uwb("simulate", "-d", tmp, "--log-format", "csv", "--seed", "1", *simulate)
    assert done.returncode == 0, done.stderr.decode()
    out = tmp / "bench.json"
    done = run_uwb("bench", tmp / "walk.csv", "--site", tmp / "site.json", "--truth", tmp / "truth.csv",
                   "--calibration", tmp / "errors.json", "--algo", MODEL_FREE, "--repeat", "1", "-q", "--json", out)
    assert done.returncode in (0, 3), done.stderr.decode()
    return {m["name"]: m for m in json.loads(out.read_text())["methods"]}


def test_four_corners_nlos_is_not_ok_metres_off(tmp_path):
    """Four corners, 25 % NLOS, calibrated: at the floor's 0.25 m the NLOS ranges passed, ok fixes 1.6-1.9 m off
    and 17-30 % of them beyond 3 of their sigmas; at 0.11 m, 0.6-0.8 m and 8-12 %."""
    methods = bench(tmp_path, "--anchors", "4", "--layout", "corners", "--nlos-rate", "0.25")
    for name, m in methods.items():
        assert m["max_ok_error_m"] < 1.2, name
        assert m["sigma_beyond3_share"] < 0.15, name
        assert m["ok_fixes"] > 300, name  # 325-369 of 600 (one range in four NLOS: 32 % of epochs clean)


def test_three_anchors_nlos_common_bias_is_tested(tmp_path):
    """The paper's three anchors, 20 % NLOS, calibrated: ILS-C has no spare range (3 unknowns), so only its
    common bias (zero on calibrated ranges) can show a fault: 28 % of its ok fixes were beyond 3 sigma (30 > 1 m
    off), 8.5 % now; the other methods 13-21 % -> 7-8 %."""
    methods = bench(tmp_path, "--anchors", "3", "--nlos-rate", "0.2")
    for name, m in methods.items():
        assert m["sigma_beyond3_share"] < 0.11, name


def test_clean_calibrated_walks_keep_their_ok_fixes(tmp_path):
    """Clean walks, calibrated: the tighter test keeps ILS, ILS-C and DSRM's ok fixes (600 of 600 on four
    corners; 485-490 on three anchors, whose mirror test keeps its 1 m ambiguity distance: 0.5 m there made 9 %
    of ILS's fixes suspect) and DS's within 8 % (the ones it lost were up to 0.78 m off, on 0.1 m noise)."""
    for folder, layout, ok in (("corners", ["--anchors", "4", "--layout", "corners"], (594, 594, 594, 550)),
                               ("three", ["--anchors", "3"], (480, 485, 484, 390))):
        methods = bench(tmp_path / folder, *layout)
        for name, least in zip(("ils", "ils-c", "dsrm", "ds"), ok):
            assert methods[name]["ok_fixes"] >= least, (folder, name)
            assert methods[name]["max_ok_error_m"] < 0.5, (folder, name)


def test_streamed_localize_tests_at_the_calibrated_sigma(tmp_path):
    """`uwb localize` (the streamed path: its estimators are built per tag as the chunks come) tests as bench
    does: the 25 % NLOS walk's ils-c track, calibrated, had ok fixes 1.69 m off; now 0.70 m."""
    done = run_uwb("simulate", "-d", tmp_path, "--log-format", "csv", "--seed", "1", "--anchors", "4", "--layout",
                   "corners", "--nlos-rate", "0.25")
    assert done.returncode == 0, done.stderr.decode()
    out = tmp_path / "track.csv"
    done = run_uwb("localize", tmp_path / "walk.csv", "--site", tmp_path / "site.json", "--calibration",
                   tmp_path / "errors.json", "--algo", "ils-c", "-o", out)
    assert done.returncode == 0, done.stderr.decode()
    truth = np.genfromtxt(tmp_path / "truth.csv", delimiter=",", names=True)
    rows = list(csv.DictReader(out.open()))
    ok = [r for r in rows if r["status"] == "ok"]
    t = np.array([float(r["t"]) for r in ok])
    error = np.hypot(np.array([float(r["x"]) for r in ok]) - np.interp(t, truth["t"], truth["x"]),
                     np.array([float(r["y"]) for r in ok]) - np.interp(t, truth["t"], truth["y"]))
    assert 300 < len(ok) < 450  # 369 of 600 (518 before)
    assert error.max() < 1.0
