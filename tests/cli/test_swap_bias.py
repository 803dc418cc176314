"""Channel biases that read as a swap (the red team's ninth-round case): on the paper's 3 anchors, biases of
-0.64, 0.3 and 0.78 m made the swap test (uwbcli/localize/swapcheck.py) call the CORRECT site's A0 and A2
swapped and advise exchanging them, which gave ~480 of 600 `ok` fixes up to 7.4 m off. With a bias fitted per
anchor under each hypothesis the two explain the log equally: the test now says it cannot tell, names no
remedy, claims no swap, and keeps every fix from `ok` (a genuine 3-anchor swap reads the same way;
docs/algorithms.md "Swapped anchor ids")."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from tests.conftest import run_uwb

CANNOT_TELL = "cannot tell a swap of A0/A2 from channel biases: calibrate, or check the ids"


@pytest.fixture(scope="module")
def biased(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The red team's log: 3 anchors (paper), seed 1, channel biases -0.64, 0.3, 0.78 m; and its site with A0
    and A2 exchanged (the advice the old test gave), site_sw.json."""
    root = tmp_path_factory.mktemp("biased")
    done = run_uwb("simulate", "-d", root, "--seed", "1", "--bias=-0.64,0.3,0.78", "--log-format", "csv", "-f")
    assert done.returncode == 0, done.stderr
    site = json.loads((root / "site.json").read_text())
    site["anchors"]["A0"], site["anchors"]["A2"] = site["anchors"]["A2"], site["anchors"]["A0"]
    (root / "site_sw.json").write_text(json.dumps(site))
    return root


def _statuses(path: Path) -> list[str]:
    with path.open() as f:
        return [r["status"] for r in csv.DictReader(f)]


def test_channel_biases_that_read_as_a_swap_give_no_exchange_advice(biased: Path, tmp_path: Path) -> None:
    done = run_uwb("localize", biased / "walk.csv", "--site", biased / "site.json", "--algo", "ckf-c",
                   "-o", tmp_path / "track.csv")
    assert done.returncode == 0, done.stderr
    err = done.stderr.decode()
    assert CANNOT_TELL in err
    assert "exchange them" not in err and "look swapped" not in err
    status = _statuses(tmp_path / "track.csv")
    assert "ok" not in status and status.count("suspect") > 0.9 * len(status)  # cannot tell: no fix vouched for


def test_the_doctor_says_it_cannot_tell_and_claims_no_swap(biased: Path, tmp_path: Path) -> None:
    done = run_uwb("doctor", biased / "walk.csv", "--site", biased / "site.json", "--json", tmp_path / "d.json")
    assert done.returncode == 0, done.stderr
    report = json.loads((tmp_path / "d.json").read_text())
    assert [f["check"] for f in report["findings"]] == ["swap_or_bias"]
    assert report["swap_test"]["swapped"] is False and report["swap_test"]["ambiguous"] is True


def test_the_exchanged_site_is_not_accused(biased: Path, tmp_path: Path) -> None:
    """The site the old test advised: the equal-bias reading prefers it, and it is not accused back."""
    done = run_uwb("localize", biased / "walk.csv", "--site", biased / "site_sw.json", "--algo", "ils",
                   "-o", tmp_path / "track.csv")
    assert done.returncode == 0, done.stderr
    assert "swap" not in done.stderr.decode()


def test_a_calibration_from_another_session_is_no_swap(biased: Path, tmp_path: Path) -> None:
    """The log's own biases removed by a table (errors.json, the ideal calibration) plus another session's
    (0.9, 0.1, -0.2 m, the red team's calX): the doctor's calibrated walk fit read A0/A2 swapped (chi2 +149);
    with the channels' errors fitted the exchange is no better, so it cannot tell."""
    table = json.loads((biased / "errors.json").read_text())
    for channel, wrong in zip(table["channels"], (0.9, 0.1, -0.2), strict=True):
        channel["bias_m"] = wrong
        channel["scale_factor_error"] = 0.0
    (tmp_path / "cal.json").write_text(json.dumps(table))
    sim = tmp_path / "sim"
    done = run_uwb("simulate", "-d", sim, "--seed", "1", "--log-format", "csv", "--no-errors", "--duration", "30")
    assert done.returncode == 0, done.stderr
    done = run_uwb("doctor", sim / "walk.csv", "--site", sim / "site.json", "--calibration", tmp_path / "cal.json",
                   "--json", tmp_path / "d.json")
    assert done.returncode == 0, done.stderr
    report = json.loads((tmp_path / "d.json").read_text())
    checks = [f["check"] for f in report["findings"]]
    assert "swapped" not in checks and "swap_or_bias" in checks
