"""`uwb survey` on the red team's ninth-round inputs (hostile9 items 2, 3, 4, 8, 9, 12 and the Low line), through
the installed entry point on generated anchor-anchor logs. Before: a scipy traceback (item 2), `observable` with
anchors 8-16 m off (3) or 0.65 m off with no warning (4), a log counted twice (8), NaN in the site file (9), a
site file no uwb command reads (12), and "0 pair(s) among 0 anchor(s)" naming no file (Low)."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import SAMPLES, run_uwb
from uwbcli.io.anchor_ranges import write_anchor_ranges
from uwbcli.survey import SurveyOptions, read_inputs, survey
from uwbcli.survey.simulated import AnchorRangeErrors, simulate_anchor_ranges

ROOM6 = {"A0": (0.0, 0.0), "A1": (10.0, 0.0), "A2": (10.0, 8.0), "A3": (0.0, 8.0), "A4": (5.0, 0.0),
         "A5": (10.0, 4.0), "A6": (5.0, 8.0), "A7": (0.0, 4.0)}


def aa_log(path: Path, anchors: dict[str, tuple[float, ...]], seed: int = 1, duration_s: float = 30.0,
           biased: str | None = None, bias_m: float = 0.0, pairs: list[tuple[str, str]] | None = None,
           rate_hz: float = 10.0) -> Path:
    """`uwb simulate --anchor-ranges 0.1`'s reports (bias 0.05 m), with ``biased``'s ranges ``bias_m`` longer."""
    reports = simulate_anchor_ranges(anchors, duration_s, rate_hz, 1.7e9, AnchorRangeErrors(0.1, 0.05), seed=seed,
                                     pairs=pairs)
    if biased:
        reports = [(t, {k: v + (bias_m if biased in k.split("-") else 0.0) for k, v in r.items()})
                   for t, r in reports]
    write_anchor_ranges(reports, str(path))
    return path


def one_error(proc) -> str:
    err = proc.stderr.decode()
    assert proc.returncode == 1 and "Traceback" not in err, err
    assert len(err.strip().splitlines()) == 1, err
    return err.strip()


def record(path: Path) -> dict:
    return json.loads(path.read_text(), parse_constant=lambda c: pytest.fail(f"{c} in {path}"))["survey"]


def test_one_anchor_with_biased_ranges_is_weak_and_named(tmp_path: Path) -> None:
    """Item 4: A3's ranges 0.6 m long: the fit moved A3 0.65 m and said `observable`, no warning."""
    six = {a: ROOM6[a] for a in list(ROOM6)[:6]}
    out = tmp_path / "site.json"
    p = run_uwb("survey", aa_log(tmp_path / "b.mcap", six, biased="A3", bias_m=0.6), "-o", out)
    assert p.returncode == 0, p.stderr.decode()
    doc = record(out)
    assert doc["observability"] == "weak"
    said = [w for w in doc["warnings"] if "do not fit one geometry" in w]
    assert len(said) == 1 and "most likely A3: a bias of +" in said[0], doc["warnings"]
    assert 0.4 < float(said[0].split("a bias of ")[1].split(" m")[0]) < 0.8
    clean = tmp_path / "clean.json"
    assert run_uwb("survey", aa_log(tmp_path / "c.mcap", six), "-o", clean).returncode == 0
    assert record(clean)["observability"] == "observable" and not record(clean)["warnings"]


def test_the_fit_test_gives_no_false_alarm_on_clean_logs_and_names_the_biased_anchor(tmp_path: Path) -> None:
    """Clean logs over seeds and sizes pass (360 runs measured: none near the limit, docs/survey.md); a 0.6 m bias
    on one anchor's ranges fails it with that anchor named, for 5, 6 and 8 anchors."""
    for m in (5, 6, 8):
        anchors = {a: ROOM6[a] for a in list(ROOM6)[:m]}
        for seed in range(2):
            res = survey(read_inputs([str(aa_log(tmp_path / f"c{m}{seed}.mcap", anchors, seed=seed,
                                                 duration_s=10.0))], []), SurveyOptions(use_walk=False))
            assert not [w for w in res.warnings if "one geometry" in w], (m, seed, res.warnings)
        res = survey(read_inputs([str(aa_log(tmp_path / f"b{m}.mcap", anchors, biased="A3", bias_m=0.6,
                                             duration_s=10.0))], []), SurveyOptions(use_walk=False))
        assert res.verdict == "weak" and any("most likely A3" in w for w in res.warnings), (m, res.warnings)


def test_few_pairs_give_the_2d_result_without_the_planarity_test(tmp_path: Path) -> None:
    """Item 2: 4 anchors with one pair missing (5 pairs, the 3D fit has 6 unknowns): scipy's "Method 'lm' doesn't
    work when the number of residuals is less than the number of variables" traceback."""
    four = {a: ROOM6[a] for a in ("A0", "A1", "A2", "A3")}
    log = aa_log(tmp_path / "five.mcap", four, pairs=[("A0", "A1"), ("A0", "A2"), ("A1", "A2"), ("A0", "A3"),
                                                      ("A1", "A3")])
    p = run_uwb("survey", log, "-o", tmp_path / "s.json")
    assert p.returncode == 0, p.stderr.decode()
    assert "planarity not tested: 5 anchor-anchor pairs are too few for a 3D fit" in p.stderr.decode()
    p = run_uwb("survey", log, "--height", "A0=2", "--height", "A1=2", "--height", "A2=2", "-o", tmp_path / "h.json")
    assert p.returncode == 0, p.stderr.decode()
    assert "heights of A3 not given: assumed 2.000 m (the given heights' mean; 5 anchor-anchor pairs are too few" \
        in p.stderr.decode()


def test_two_or_collinear_fixed_anchors_leave_the_mirror_weak(tmp_path: Path) -> None:
    """Item 3: --fix A0 --fix A1 put A2 at (10, -8) (truth (10, 8)) with sigma 0.008 m and `observable`."""
    six = {a: ROOM6[a] for a in list(ROOM6)[:6]}
    log = aa_log(tmp_path / "aa.mcap", six)
    for fixes in (["A0=0,0", "A1=10,0"], ["A0=0,0", "A4=5,0", "A1=10,0"]):
        out = tmp_path / "s.json"
        p = run_uwb("survey", log, *[a for f in fixes for a in ("--fix", f)], "-o", out)
        assert p.returncode == 0, p.stderr.decode()
        doc = record(out)
        assert doc["observability"] == "weak" and any("ambiguous reflection" in w for w in doc["warnings"]), doc


def test_a_log_given_twice_is_refused(tmp_path: Path) -> None:
    """Item 8: its data counted twice (A3's 1-sigma 0.36 -> 0.27 m); also through a hard link (realpath alone
    told them apart: exit 0, every 1-sigma shrunk by sqrt 2)."""
    walk = SAMPLES / "sim" / "walk.mcap"
    fix = ["--fix", "A0=0,0", "--fix", "A1=10,0", "--fix", "A2=5,8", "-o", tmp_path / "s.json"]
    line = one_error(run_uwb("survey", walk, walk.parent / "." / walk.name, *fix))
    assert line.endswith(f"walk.mcap: given twice (also as {walk})") and not (tmp_path / "s.json").exists()
    own = tmp_path / "walk.mcap"
    own.write_bytes(walk.read_bytes())
    hard = tmp_path / "hard.mcap"
    os.link(own, hard)
    line = one_error(run_uwb("survey", own, hard, *fix))
    assert line.endswith(f"hard.mcap: given twice (also as {own})") and not (tmp_path / "s.json").exists()


def test_bench_refuses_a_log_given_twice_through_a_hard_link(tmp_path: Path) -> None:
    """bench pooled the doubled counts of `walk.csv hardlink.csv`."""
    own = tmp_path / "walk.csv"
    own.write_bytes((SAMPLES / "sim" / "walk.csv").read_bytes())
    os.link(own, tmp_path / "hardlink.csv")
    line = one_error(run_uwb("bench", own, tmp_path / "hardlink.csv", "--site", SAMPLES / "sim" / "site.json",
                             "--truth", SAMPLES / "sim" / "truth.csv", "--algo", "ils", "-q"))
    assert line.endswith("hardlink.csv: given twice (also as " + str(own) + ")")


def test_the_trek1000_sample_site_has_no_nan_and_keeps_its_verdict(tmp_path: Path) -> None:
    """Item 9: "bias_sigma_m": NaN (not JSON) in every survey whose pair bias is not estimated."""
    log = tmp_path / "a0.mcap"
    assert run_uwb("record", "--input", SAMPLES / "captures" / "trek1000_anchor_a0.txt", "-o", log).returncode == 0
    out = tmp_path / "site.json"
    assert run_uwb("survey", log, "-o", out).returncode == 0
    assert "NaN" not in out.read_text()
    doc = record(out)
    assert doc["observability"] == "weak" and doc["anchor_ranges"]["bias"] == "given"
    assert "bias_sigma_m" not in doc["anchor_ranges"]


def test_a_site_beyond_the_readers_limits_is_not_written(tmp_path: Path) -> None:
    """Item 12: anchors 1.5e6 m apart: exit 0, `observable`, and `uwb plan` then failed on the file. (A range
    above 1e6 m is now refused as it is read, as the tag reader refuses one: here the ranges are below it and
    the fixed anchors put A3 at x = 1.3e6 m.)"""
    far = {"A0": (9.5e5, 0.0), "A1": (9.5e5, 4e5), "A2": (6e5, 0.0), "A3": (1.3e6, 0.0)}
    fix = [a for name in ("A0", "A1", "A2") for a in ("--fix", f"{name}={far[name][0]:g},{far[name][1]:g}")]
    out = tmp_path / "big.json"
    line = one_error(run_uwb("survey", aa_log(tmp_path / "big.mcap", far, duration_s=2.0), *fix, "-o", out))
    assert "not written: a site file uwb could not read (coordinate 1299999.9" in line and "out of range" in line
    assert not out.exists()


def test_pairs_of_few_ranges_use_pair_sigma_and_too_few_pairs_name_the_log(tmp_path: Path) -> None:
    """Low: pairs with fewer than 5 ranges were dropped (a 40-anchor log of 3 ranges per pair: "0 pair(s) among 0
    anchor(s)", naming no file), though --pair-sigma says it serves them."""
    six = {a: ROOM6[a] for a in list(ROOM6)[:6]}
    out = tmp_path / "s.json"
    p = run_uwb("survey", aa_log(tmp_path / "few.mcap", six, duration_s=0.3), "--pair-sigma", "0.1", "-o", out)
    assert p.returncode == 0, p.stderr.decode()
    assert "15 anchor pair(s) with fewer than 5 ranges: their noise is taken as 0.1 m (--pair-sigma)" in \
        p.stderr.decode()
    est = np.array(list(json.loads(out.read_text())["anchors"].values()))
    assert math.dist(est[0], est[1]) == pytest.approx(10.0, abs=0.3)
    two = aa_log(tmp_path / "two.mcap", {"A0": (0.0, 0.0), "A1": (5.0, 0.0)})
    line = one_error(run_uwb("survey", two, "-o", tmp_path / "t.json"))
    assert line.startswith(f"uwb: error: {two}: too few anchor-anchor ranges: 1 pair(s)")
