"""A rectangle's diagonal swap under unequal channel biases (the reviewer's tenth-round case): 4 corners, A0 and A2
exchanged, biases 0.1, 0.9, -0.3, 0.5 m and scale-factor errors 1-3 %. Exchanging opposite corners is nearly a
symmetry, and the biases hid the rest: the median test's best exchange came only to 0.86 of the site's (the
swap threshold is 0.7), so the bias refit never ran, and `uwb localize` gave 596 `ok` fixes, 484 of them beyond
1.5 m, worst 7.85 m, while `uwb doctor`'s walk fit said A0 and A2 look swapped. Now an exchange that fits better
at all (below 1.0 of the site's median) is refitted with a bias per anchor, where it wins clearly (0.18 here;
clean walks with such biases: 0.97 or more on 3 anchors, 2.8 on 4; docs/algorithms.md "Swapped anchor ids")."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from tests.cli.swap_bench import ok_fixes_swapped_and_clean
from tests.conftest import run_uwb

CHANNELS = ("--anchors", "4", "--layout", "corners", "--seed", "1", "--bias", "0.1,0.9,-0.3,0.5",
            "--scale-factor-error", "0.01,0.02,0.03,0.01", "--noise", "0.05,0.05,0.05,0.05", "--log-format", "csv")


@pytest.fixture(scope="module")
def walks(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The reviewer's log (A0, A2 swapped) and the same walk unswapped, with the same channel errors."""
    root = tmp_path_factory.mktemp("diagonal")
    for name, extra in (("swapped", ("--swap", "A0,A2")), ("clean", ())):
        done = run_uwb("simulate", "-d", root / name, *CHANNELS, *extra)
        assert done.returncode == 0, done.stderr
    return root


def _statuses(path: Path) -> list[str]:
    with path.open() as f:
        return [r["status"] for r in csv.DictReader(f)]


def test_the_diagonal_swap_is_warned_and_no_fix_is_ok(walks: Path, tmp_path: Path) -> None:
    sim = walks / "swapped"
    done = run_uwb("localize", sim / "walk.csv", "--site", sim / "site.json", "--algo", "ekf-c",
                   "-o", tmp_path / "track.csv")
    assert done.returncode == 0, done.stderr
    err = done.stderr.decode()
    assert "A0 and A2 look swapped (or A1 and A3: the same site turned)" in err
    assert "with a bias fitted per anchor" in err and err.count("look swapped") == 1
    status = _statuses(tmp_path / "track.csv")
    assert "ok" not in status and status.count("suspect") > 0.9 * len(status)


def test_bench_scores_no_ok_fix_on_the_diagonal_swap_and_keeps_the_clean_walk(walks: Path, tmp_path: Path) -> None:
    counts = ok_fixes_swapped_and_clean(walks, tmp_path, "ils-c,ekf-c", "A0 and A2 look swapped")
    assert counts["swapped"] == {"ils-c": 0, "ekf-c": 0}
    assert min(counts["clean"].values()) > 300


def test_the_same_walk_with_the_same_channel_biases_is_not_accused(walks: Path, tmp_path: Path) -> None:
    sim = walks / "clean"
    done = run_uwb("localize", sim / "walk.csv", "--site", sim / "site.json", "--algo", "ekf-c",
                   "-o", tmp_path / "track.csv")
    assert done.returncode == 0, done.stderr
    assert "swap" not in done.stderr.decode()
    status = _statuses(tmp_path / "track.csv")
    assert status.count("ok") > 0.5 * len(status)


def test_a_3_anchor_walk_whose_biases_favour_an_exchange_is_vouched_for_only_calibrated(tmp_path: Path) -> None:
    """The paper's 3 anchors, channel biases -0.225, 0.764, 0.39 m, a stale A1 and 10 % dropouts (seed 3): the best
    exchange comes to 0.74 of the site's median, and with a bias per anchor the two explain the log equally (0.99:
    3 anchors' biases absorb any exchange). A genuine A0/A2 swap reads the same (0.72-0.80 at first, eleventh
    round: its ok fixes were 7-8 m off), so the test cannot tell and no fix is ok; with the channels calibrated
    (the simulation's errors.json) nothing is claimed and the fixes are ok again."""
    sim = tmp_path / "sim"
    done = run_uwb("simulate", "-d", sim, "--seed", "3", "--bias=-0.225,0.764,0.390", "--scale-factor-error",
                   "0.024,0.013,0.024", "--noise", "0.05,0.05,0.05", "--stale", "A1:20:5", "--dropout", "0.1",
                   "--log-format", "csv")
    assert done.returncode == 0, done.stderr
    done = run_uwb("localize", sim / "walk.csv", "--site", sim / "site.json", "--algo", "ils-c",
                   "-o", tmp_path / "track.csv")
    assert done.returncode == 0, done.stderr
    err = done.stderr.decode()
    assert "cannot tell a swap of" in err and "look swapped" not in err
    assert "ok" not in _statuses(tmp_path / "track.csv")
    done = run_uwb("doctor", sim / "walk.csv", "--site", sim / "site.json", "--json", tmp_path / "d.json")
    assert done.returncode == 0, done.stderr
    test = json.loads((tmp_path / "d.json").read_text())["swap_test"]
    site_m, swapped_m = test["with_channel_biases_m"]  # refitted: the first medians came near each other
    assert 0.7 < test["with_positions_exchanged_m"] / test["median_abs_residual_m"] < 0.8
    assert 0.9 < swapped_m / site_m < 1.1 and test["swapped"] is False and test["ambiguous"] is True
    done = run_uwb("localize", sim / "walk.csv", "--site", sim / "site.json", "--calibration", sim / "errors.json",
                   "--algo", "ils-c", "-o", tmp_path / "calibrated.csv")
    assert done.returncode == 0, done.stderr
    assert "swap" not in done.stderr.decode()
    # 195 of 600: a calibrated 3-range fix is held to the protection limit (fourteenth round; over 300 before)
    assert _statuses(tmp_path / "calibrated.csv").count("ok") > 150
