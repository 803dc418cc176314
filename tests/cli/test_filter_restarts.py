"""The filters' `ok` after a (re)start, on `uwb simulate` walks through the installed `uwb` (epochs.settle's
probation, epochs.contradicts): faulted walks where a restart was `ok` metres off, and a clean walk that keeps
its availability."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.conftest import run_uwb

FILTERS = "ekf,ckf,ekf-c,ckf-c,ekf-ec"


def bench(tmp: Path, *simulate: str) -> dict[str, dict]:
    """Each filter's bench figures on the walk `uwb simulate *simulate` writes into tmp."""
    done = run_uwb("simulate", "-d", tmp, "--log-format", "csv", *simulate)
    assert done.returncode == 0, done.stderr.decode()
    out = tmp / "bench.json"
    done = run_uwb("bench", tmp / "walk.csv", "--site", tmp / "site.json", "--truth", tmp / "truth.csv",
                   "--algo", FILTERS, "--repeat", "1", "-q", "--json", out)
    assert done.returncode in (0, 3), done.stderr.decode()
    return {m["name"]: m for m in json.loads(out.read_text())["methods"]}


def test_three_anchors_a_restart_does_not_take_the_mirror_fix(tmp_path):
    """The paper's three anchors, A1 NLOS by 3-6 m from 20 s on: the track was right (suspect, A1 rejected), the
    gate's restart took the mirror fix the three ranges fit, and every filter was ok 5.7-7.5 m off."""
    methods = bench(tmp_path, "--seed", "2", "--duration", "40", "--blocked", "A1:20:40", "--blocked-excess", "3", "6")
    for name, m in methods.items():
        assert m["max_ok_error_m"] < 1.5, name
        assert m["ok_fixes"] > 180, name  # the 20 clean seconds and the start's probation


def test_a_restart_from_a_spiked_epoch_is_on_probation(tmp_path):
    """Five anchors, 30 % dropout, A1 spiked by 2 m for 5 s: a restart's fix 2.7 m off (the spike passed ILS's
    test with two spare ranges) was ok at the next epochs of two or three ranges: ekf, ckf 2.9 m off."""
    methods = bench(tmp_path, "--anchors", "5", "--layout", "circle", "--seed", "50", "--dropout", "0.3",
                    "--spike-burst", "A1:20:5:2")
    for name, m in methods.items():
        assert m["max_ok_error_m"] < 1.5, name
        # 561 ok for the bias filters, 540 for ekf and ckf (their first fix also passes the mirror test now)
        assert m["ok_fixes"] > 520, name


def test_an_inconsistent_update_opens_a_probation(tmp_path):
    """Four corner anchors, 30 % dropout, 20 % NLOS (mean 2 m): two NLOS ranges of three failed the consistency
    test at 40.0 s and their update dragged the track 1.5 m (suspect); at 40.3 s three ranges, one NLOS by 6 m, fit
    the dragged state and the confirmed track was ok 5.4 m off (ekf, ckf). The inconsistent update now opens a
    probation as a restart does: worst ok 2.55 m (ekf, ckf; the bias filters 0.96 m)."""
    methods = bench(tmp_path, "--seed", "1", "--anchors", "4", "--layout", "corners", "--dropout", "0.3",
                    "--nlos-rate", "0.2", "--nlos-mean", "2")
    for name, m in methods.items():
        assert m["max_ok_error_m"] < 3.0, name
        # 312 ekf-c and ckf-c of 600 (317 before); ekf, ckf 110 since their raw consistency test's variance is
        # capped at the floor (fourteenth round: 326, 323 before, worst ok 2.55 -> 1.2 m)
        assert m["ok_fixes"] >= (100 if name in ("ekf", "ckf") else 300), name


@pytest.mark.parametrize("anchors", ["3", "4"])
def test_a_clean_walk_keeps_its_ok_fixes(tmp_path, anchors):
    """The clean walk (seed 1): only the first fix's probation is lost (3 epochs of 600)."""
    methods = bench(tmp_path, "--seed", "1", "--anchors", anchors, *(["--layout", "corners"] if anchors == "4" else []))
    for name, m in methods.items():
        assert m["ok_fixes"] >= (580 if name in ("ekf", "ckf") else 595), name
        assert m["max_ok_error_m"] < 1.0, name
