"""Swaps the test used to miss on 3 anchors (eleventh round; docs/algorithms.md "Swapped anchor ids").

The paper's 3 anchors with A0 and A2 exchanged in the site file:
- with 2 cm ranging noise the site's median |residual| was 0.033 m raw, 0.043 m calibrated, under the 0.05 m floor
  below which nothing was scored: 597 of 600 `ok` fixes, up to 7.9 m off, no warning, with or without the
  calibration table `uwb calibrate` made at the site's points. The floor is now the ranges' resolution, 0.01 m;
- calibrated, the exchange cuts the median from 0.043 to 0.006 m, and with a bias per anchor fitted the two tie
  (3 anchors): "cannot tell", now saying to check the table rather than to calibrate. A table does not decide:
  one left off by +-0.15 m reads as a near-symmetric exchange (a review's layout, A2 at x = 5.15 m), and a first
  version that trusted a table's agreement named a swap on that clean log;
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


def test_a_calibrated_swap_under_the_old_floor_is_flagged(site_typo: Path, tmp_path: Path) -> None:
    err = _localize(site_typo, "typo.json", tmp_path / "t.csv", "--calibration", str(site_typo / "cal.json"))
    assert "cannot tell a swap of A0/A2 from channel biases the calibration table leaves" in err
    assert "look swapped" not in err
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


def test_a_near_symmetric_pair_and_a_table_off_by_decimetres_name_no_swap(tmp_path: Path) -> None:
    """A review's case: anchors A0 (0, 0), A1 (10, 0), A2 (5.15, 8) (A0/A1 is 0.15 m from a symmetry of the layout,
    so it is tested), an error-free walk with 3 cm noise, and a table off by +0.15 / -0.15 m on A0 / A1: at equal
    biases the A0/A1 exchange fits better, and the leftover biases are what the exchange would need. No remedy may
    be named (it would wreck a correct site); the fixes are not vouched for either."""
    from uwbcli.io.calibration_file import write_calibration
    from uwbcli.simulate import Scenario, simulate_walk

    scenario = Scenario(anchors={"A0": (0.0, 0.0), "A1": (10.0, 0.0), "A2": (5.15, 8.0)}, seed=1)
    scenario.override_errors(noise=[0.03], no_errors=True)
    sim = simulate_walk(scenario)
    sim.write_files(str(tmp_path), "walk", "csv")
    table = sim.errors_table()
    for channel in table.channels:
        channel.bias_m = {"A0": 0.15, "A1": -0.15}.get(channel.anchor, 0.0)
    write_calibration(table, str(tmp_path / "cal.json"))
    err = _localize(tmp_path, "site.json", tmp_path / "t.csv", "--calibration", str(tmp_path / "cal.json"))
    assert "look swapped" not in err and "exchange them in the site file" not in err
    assert "cannot tell a swap of A0/A1 from channel biases the calibration table leaves" in err
    assert "ok" not in _statuses(tmp_path / "t.csv")
    assert "swap" not in _localize(tmp_path, "site.json", tmp_path / "raw.csv")  # raw: A0/A1 fits worse


@pytest.mark.parametrize(("anchors", "halves", "ambiguous"), [
    (3, (0.8, 0.9), True), (4, (0.8, 0.9), True),  # fits better on the log and on each half: cannot tell
    (3, (0.78, 1.18), False),  # a 10 s walk's weak evidence (2 tags, seed 2: 0.96 over the log)
    (3, None, False), (5, (0.8, 0.9), False),  # not measured; from 5 anchors the fitted scores decide
])
def test_a_better_fit_below_the_gate_cannot_be_told_only_with_evidence_on_both_halves(
        anchors: int, halves: tuple[float, float] | None, ambiguous: bool) -> None:
    from uwbcli.localize.swapcheck import SwapResult

    result = SwapResult("A0", "A2", 0.060, 0.048, site_fit_m=0.034, swapped_fit_m=0.033, anchors=anchors,
                        halves=halves)  # first 0.80 (refitted, not beaten), fitted 0.97 (a tie)
    assert result.refit and not result.beaten and not result.swapped
    assert result.ambiguous is ambiguous and result.flagged is ambiguous


def test_a_win_only_with_a_bias_at_its_bound_names_no_pair() -> None:
    """3 corners (a right triangle), biases spread by 1.2 m, A0/A1 exchanged in the site: the best exchange was
    A1/A2 with its biases fitted to the 2 m bound, and the remedy named that wrong pair; such a win cannot tell."""
    from uwbcli.localize.swapcheck import SwapResult

    won = SwapResult("A1", "A2", 0.736, 0.436, site_fit_m=0.565, swapped_fit_m=0.196, anchors=3)
    clipped = SwapResult("A1", "A2", 0.736, 0.436, site_fit_m=0.565, swapped_fit_m=0.196, anchors=3,
                         fit_clipped=True)
    assert won.swapped and not won.ambiguous
    assert not clipped.swapped and clipped.ambiguous and clipped.flagged
    assert "at its 2 m bound" in clipped.warning() and "exchange them" not in clipped.warning()


RED_TEAM_NLOS = ("--seed", "4", "--anchors", "3", "--layout", "paper", "--bias", "-0.1348,0.2480,0.7829",
                 "--scale-factor-error", "0.0181,0.0133,0.0122", "--noise", "0.05,0.05,0.05", "--nlos-rate", "0.2",
                 "--nlos-mean", "2")


def test_a_pair_the_next_exchange_fits_nearly_as_well_is_not_named(tmp_path: Path) -> None:
    """The red team's channel errors on the paper's 3 anchors with 20 % NLOS, A1 and A2 exchanged in the site file:
    exchanging A0/A1 fits best (0.146 -> 0.072 m; 0.100 -> 0.068 m with a bias per anchor, under the 0.7 gate), and
    the warning said "A0 and A1 look swapped ... exchange them in the site file": following it moves the wrong
    anchors. The right exchange, A1/A2, fits nearly as well (0.087 m with its biases fitted): cannot tell."""
    done = run_uwb("simulate", "-d", tmp_path, "--log-format", "csv", *RED_TEAM_NLOS)
    assert done.returncode == 0, done.stderr
    site = json.loads((tmp_path / "site.json").read_text())
    site["anchors"]["A1"], site["anchors"]["A2"] = site["anchors"]["A2"], site["anchors"]["A1"]
    (tmp_path / "typo.json").write_text(json.dumps(site))
    err = _localize(tmp_path, "typo.json", tmp_path / "t.csv")
    assert "look swapped" not in err and "exchange them in the site file" not in err
    assert "cannot tell a swap of A0/A1 (or of A1/A2) from channel biases: calibrate" in err
    assert "0.087 m with A1 and A2 exchanged instead" in err
    assert "ok" not in _statuses(tmp_path / "t.csv")


def test_a_win_over_the_site_and_the_next_exchange_names_the_pair() -> None:
    """Uncalibrated, below 5 anchors, the pair must beat the next exchange by the gain it beats the site by (both
    with a bias per anchor); a calibrated log is not refitted so (the table's biases rank it: no wrong pair named
    calibrated on the sweeps, docs/algorithms.md)."""
    from uwbcli.localize.swapcheck import SwapResult

    def result(rival_fit_m: float | None) -> SwapResult:
        return SwapResult("A0", "A1", 0.146, 0.072, site_fit_m=0.100, swapped_fit_m=0.068, anchors=3,
                          rival=("A1", "A2"), rival_fit_m=rival_fit_m)

    assert result(None).swapped and result(0.1).swapped  # 0.068 < 0.7 x 0.1
    assert result(float("nan")).swapped  # no fit of the next exchange: nothing against the pair
    close = result(0.087)
    assert close.rival_close and not close.swapped and close.ambiguous and close.flagged
    assert "(or of A1/A2)" in close.finding() and "exchange them" not in close.warning()


def test_a_site_anchor_that_never_ranged_needs_no_table_entry(site_typo: Path, tmp_path: Path) -> None:
    """A 4th site anchor with no range and no table entry left the calibrated "cannot tell" advising to calibrate
    (every channel of the site counted, not every channel that ranged)."""
    site = json.loads((site_typo / "typo.json").read_text())
    site["anchors"]["A9"] = [5.0, -4.0]
    (tmp_path / "typo9.json").write_text(json.dumps(site))
    done = run_uwb("localize", site_typo / "walk.csv", "--site", tmp_path / "typo9.json", "--algo", "ekf-c",
                   "--calibration", site_typo / "cal.json", "-o", tmp_path / "t.csv")
    assert done.returncode == 0, done.stderr
    assert "cannot tell a swap of A0/A2 from channel biases the calibration table leaves" in done.stderr.decode()


def test_bench_and_localize_judge_a_channel_that_first_ranges_after_the_test_alike(site_typo: Path,
                                                                                 tmp_path: Path) -> None:
    """A site anchor without a table entry that first ranges after the tested epochs (the first 4096): bench's
    test counted it (the whole log's channels), so it said "cannot tell ... calibrate" where localize, from a
    file or a pipe, named A0/A2; the tested epochs' channels are what counts."""
    done = run_uwb("simulate", "-d", tmp_path, "--log-format", "csv", *LOW_NOISE, "--duration", "600")
    assert done.returncode == 0, done.stderr
    site = json.loads((site_typo / "typo.json").read_text())
    site["anchors"]["A9"] = [5.0, -4.0]
    (tmp_path / "typo9.json").write_text(json.dumps(site))
    rows = (tmp_path / "walk.csv").read_text().splitlines()  # 6000 epochs; A9 ranges from the 5001st on
    (tmp_path / "late.csv").write_text("\n".join([rows[0] + ",A9"] + [r + (",7.5" if i > 5000 else ",")
                                                                   for i, r in enumerate(rows[1:], 1)]) + "\n")
    common = ("--site", tmp_path / "typo9.json", "--algo", "ils", "--calibration", site_typo / "cal.json")
    for args in (("bench", "--truth", tmp_path / "truth.csv"), ("localize", "-o", tmp_path / "t.csv")):
        done = run_uwb(args[0], tmp_path / "late.csv", *common, *args[1:])
        assert done.returncode == 0, done.stderr
        assert "A0 and A2 look swapped" in done.stderr.decode(), (args[0], done.stderr.decode())
