"""Swaps the test used to miss on 3 anchors (eleventh round; docs/algorithms.md "Swapped anchor ids").

The paper's 3 anchors with A0 and A2 exchanged in the site file:
- with 2 cm ranging noise the site's median |residual| was 0.033 m raw, 0.043 m calibrated, under the 0.05 m floor
  below which nothing was scored: 597 of 600 `ok` fixes, up to 7.9 m off, no warning, with or without the
  calibration table `uwb calibrate` made at the site's points. The floor is now the ranges' resolution, 0.01 m;
- calibrated, the exchange cut the median from 0.043 to 0.006 m, and the bias refit (a bias per anchor absorbs any
  exchange on 3 anchors) would have called it "cannot tell ... calibrate": on calibrated ranges the fitted biases
  now decide where the table agrees with one hypothesis (all within 0.1 m of 0 with the exchange, 0.58 m without),
  and the remedy is named; a table from another session agrees with neither and still cannot tell;
- uncalibrated with the simulation's default channel errors (`--swap A0,A2 --seed 3`) the exchange came to only
  0.72 of the site's median (the gate 0.7): 597 `ok`, 7.7 m off. On 3 anchors an exchange that fits better at all
  now cannot be told from channel biases: no fix is `ok`.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from tests.conftest import run_uwb

LOW_NOISE = ("--seed", "1", "--noise", "0.02,0.02,0.02")


def _statuses(path: Path) -> list[str]:
    with path.open() as f:
        return [r["status"] for r in csv.DictReader(f)]


@pytest.fixture(scope="module")
def site_typo(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 2 cm-noise walk, its site with A0 and A2 exchanged (typo.json), and a table `uwb calibrate` fitted at
    10 simulated points with the same channel errors (cal.json)."""
    root = tmp_path_factory.mktemp("typo")
    for args in (("-d", root, "--log-format", "csv"), ("-d", root / "points", "--mode", "calibration",
                                                        "--log-format", "csv")):
        done = run_uwb("simulate", *args, *LOW_NOISE)
        assert done.returncode == 0, done.stderr
    done = run_uwb("calibrate", root / "points" / "calibration.csv", "--site", root / "points" / "site.json",
                   "-o", root / "cal.json")
    assert done.returncode == 0, done.stderr
    site = json.loads((root / "site.json").read_text())
    anchors = site["anchors"]
    anchors["A0"], anchors["A2"] = anchors["A2"], anchors["A0"]
    (root / "typo.json").write_text(json.dumps(site))
    return root


def _localize(root: Path, site: str, out: Path, *extra: str) -> str:
    done = run_uwb("localize", root / "walk.csv", "--site", root / site, "--algo", "ekf-c", "-o", out, *extra)
    assert done.returncode == 0, done.stderr
    return done.stderr.decode()


def test_a_calibrated_swap_under_the_old_floor_is_named(site_typo: Path, tmp_path: Path) -> None:
    err = _localize(site_typo, "typo.json", tmp_path / "t.csv", "--calibration", str(site_typo / "cal.json"))
    assert "A0 and A2 look swapped" in err and "the calibration table agrees with the exchange" in err
    assert "cannot tell" not in err
    assert "exchange them in the site file" in err
    assert "ok" not in _statuses(tmp_path / "t.csv")


def test_the_same_swap_uncalibrated_cannot_be_told(site_typo: Path, tmp_path: Path) -> None:
    err = _localize(site_typo, "typo.json", tmp_path / "t.csv")
    assert "cannot tell a swap of A0/A2 from channel biases" in err
    assert "ok" not in _statuses(tmp_path / "t.csv")


@pytest.mark.parametrize("calibrated", [False, True])
def test_the_right_site_is_not_accused(site_typo: Path, tmp_path: Path, calibrated: bool) -> None:
    extra = ("--calibration", str(site_typo / "cal.json")) if calibrated else ()
    err = _localize(site_typo, "site.json", tmp_path / "t.csv", *extra)
    assert "swap" not in err
    assert _statuses(tmp_path / "t.csv").count("ok") > 500


def test_a_swap_that_only_fits_better_is_not_ok_on_3_anchors(tmp_path: Path) -> None:
    done = run_uwb("simulate", "-d", tmp_path, "--seed", "3", "--swap", "A0,A2", "--log-format", "csv")
    assert done.returncode == 0, done.stderr
    done = run_uwb("bench", tmp_path / "walk.csv", "--site", tmp_path / "site.json", "--truth", tmp_path / "truth.csv",
                   "--algo", "ekf-c,ils-c", "--repeat", "1", "-q", "--json", tmp_path / "b.json")
    assert done.returncode == 0, done.stderr
    assert "cannot tell a swap of A0/A2 from channel biases" in done.stderr.decode()
    report = json.loads((tmp_path / "b.json").read_text())
    assert {m["name"]: m["ok_fixes"] for m in report["methods"]} == {"ekf-c": 0, "ils-c": 0}


def test_a_table_from_another_session_names_no_swap(tmp_path: Path) -> None:
    """A clean, error-free walk calibrated with another session's biases (0.9, 0.1, -0.2 m: the red team's calX): at
    equal biases the paper's A0/A2 exchange fits better (0.54), with the table's leftover biases fitted the two tie,
    and the table agrees with neither: no remedy is named (it would move the site's anchors wrongly)."""
    done = run_uwb("simulate", "-d", tmp_path, "--seed", "1", "--log-format", "csv", "--no-errors", "--duration", "30")
    assert done.returncode == 0, done.stderr
    table = json.loads((tmp_path / "errors.json").read_text())
    for channel, wrong in zip(table["channels"], (0.9, 0.1, -0.2), strict=True):
        channel["bias_m"], channel["scale_factor_error"] = wrong, 0.0
    (tmp_path / "cal.json").write_text(json.dumps(table))
    err = _localize(tmp_path, "site.json", tmp_path / "t.csv", "--calibration", str(tmp_path / "cal.json"))
    assert "cannot tell a swap of A0/A2 from channel biases the calibration table leaves" in err
    assert "look swapped" not in err and "ok" not in _statuses(tmp_path / "t.csv")
