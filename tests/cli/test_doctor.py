"""`uwb doctor` on simulated faults: each fault is found where it was put, a clean walk gives nothing."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.conftest import SAMPLES, run_uwb

FOUR = ("--anchors", "4", "--layout", "corners", "--seed", "3", "--log-format", "csv")


_SIMULATED: dict[tuple[Path, tuple[str, ...]], Path] = {}


def _simulate(tmp: Path, name: str, *options: str) -> Path:
    """`uwb simulate -d tmp/name OPTIONS`, once per module for the same options (the clean walk serves twice)."""
    if (tmp, options) not in _SIMULATED:
        out = tmp / name
        done = run_uwb("simulate", "-d", out, *options)
        assert done.returncode == 0, done.stderr
        _SIMULATED[tmp, options] = out
    return _SIMULATED[tmp, options]


def _doctor(sim: Path, *options: str) -> tuple[int, dict, str]:
    report = sim / "doctor.json"
    done = run_uwb("doctor", sim / "walk.csv", "--site", sim / "site.json", "--json", report, *options)
    assert done.returncode in (0, 3), done.stderr
    return done.returncode, json.loads(report.read_text()), done.stdout.decode()


def _checks(report: dict) -> set[tuple[str, str, str]]:
    return {(f["check"], f["tag"], f["anchor"]) for f in report["findings"]}


@pytest.fixture(scope="module")
def sims(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("doctor")


def test_a_clean_walk_has_nothing_wrong_even_strict(sims: Path) -> None:
    code, report, text = _doctor(_simulate(sims, "clean", *FOUR), "--strict")
    assert code == 0 and report["ok"] and report["findings"] == []
    assert "nothing found" in text
    assert [c["anchor"] for c in report["channels"]] == ["A0", "A1", "A2", "A3"]
    assert report["tags"]["T0"]["rate_hz"] == pytest.approx(10.0, rel=0.01)


def test_a_stale_run_is_found_on_its_channel_and_strict_exits_3(sims: Path) -> None:
    code, report, text = _doctor(_simulate(sims, "stale", *FOUR, "--stale", "A1:20:4"), "--strict")
    assert code == 3
    assert ("stale", "T0", "A1") in _checks(report)
    stale = next(c["stale"] for c in report["channels"] if c["anchor"] == "A1")
    assert stale["runs"] == 1 and stale["longest_run"] >= 40  # 4 s at 10 Hz: the last value before, then 40
    assert all(c["stale"]["runs"] == 0 for c in report["channels"] if c["anchor"] != "A1")
    assert "stale     T0-A1" in text


def test_swapped_anchors_are_named(sims: Path) -> None:
    _, report, _ = _doctor(_simulate(sims, "swap", *FOUR, "--swap", "A0,A1"))
    assert ("swapped", "", "A0,A1") in _checks(report)
    assert report["swap_test"]["swapped"] and report["swap_test"]["anchors"] == ["A0", "A1"]


def test_a_swap_that_is_a_symmetry_of_the_layout_is_reported_untestable(sims: Path) -> None:
    # the paper's A0-A1-A2 is isosceles (A2 above the middle of A0-A1): the exchange is a mirror image
    _, report, _ = _doctor(_simulate(sims, "paper-swap", "--log-format", "csv", "--swap", "A0,A1"))
    assert report["swap_test"]["untestable_pairs"] == [["A0", "A1"]]
    assert not report["swap_test"]["swapped"]


def test_gaps_and_time_jumps_are_found(sims: Path) -> None:
    _, report, _ = _doctor(_simulate(sims, "time", *FOUR, "--gap", "20:8", "--time-jump", "45:20"))
    messages = [f["message"] for f in report["findings"] if f["check"] == "time"]
    assert any("backward time jump" in m for m in messages)
    assert any("longer than 5 s" in m for m in messages)
    assert report["time"]["backward_jumps"]["count"] == 1


def test_a_blocked_anchor_shows_the_most_nlos_like_excess(sims: Path) -> None:
    # a third of the walk behind an obstacle; with 4 anchors the robust fix leaks some excess onto another one
    _, report, _ = _doctor(_simulate(sims, "blocked", *FOUR, "--blocked", "A1:20:40"))
    nlos = {f["anchor"] for f in report["findings"] if f["check"] == "nlos"}
    assert "A1" in nlos
    excess = {c["anchor"]: c["residuals"]["excess_high"] for c in report["channels"]}
    assert max(excess, key=excess.__getitem__) == "A1"


def test_spikes_and_near_zero_ranges_are_outliers(sims: Path) -> None:
    _, report, _ = _doctor(_simulate(sims, "spikes", *FOUR, "--spike-burst", "A3:30:1", "--near-zero", "A1:0.02"))
    outliers = {f["anchor"] for f in report["findings"] if f["check"] == "outliers"}
    assert outliers == {"A1", "A3"}


def test_dropouts_per_channel(sims: Path) -> None:
    _, report, _ = _doctor(_simulate(sims, "drop", *FOUR, "--dropout", "0.2"))
    drops = {f["anchor"] for f in report["findings"] if f["check"] == "dropouts"}
    assert drops == {"A0", "A1", "A2", "A3"}
    assert all(0.15 < c["dropout_share"] < 0.25 for c in report["channels"])


EIGHT = ("--anchors", "8", "--layout", "corners", "--seed", "3", "--log-format", "csv")


def test_a_misplaced_anchor_is_named_on_eight_anchors(sims: Path) -> None:
    # A2 surveyed 0.4 m off (the ranges are from where it is): the walk fit puts it back, and names it alone
    code, report, text = _doctor(_simulate(sims, "misplaced8", *EIGHT, "--misplace", "A2:0.4,0"), "--strict")
    assert code == 3
    assert _checks(report) == {("misplaced", "", "A2")}
    site = report["site_check"]
    assert site["misplaced"] == "A2" and site["testable"] and not site["calibrated"]
    a2 = next(a for a in site["anchors"] if a["anchor"] == "A2")
    assert 0.25 < a2["offset_m"] < 0.55 and a2["dx_m"] < -0.25  # the survey is 0.4 m east of the truth
    assert "misplaced A2" in text and "looks mis-surveyed" in text


def test_eight_clean_anchors_have_no_misplaced_one(sims: Path) -> None:
    code, report, _ = _doctor(_simulate(sims, "clean8", *EIGHT), "--strict")
    assert code == 0 and report["findings"] == []
    site = report["site_check"]
    assert site["misplaced"] is None and not site["disagrees"] and not site["swap"]["swapped"]


def test_four_anchors_need_the_calibration_to_name_the_misplaced_one(sims: Path) -> None:
    sim = _simulate(sims, "misplaced4", *FOUR, "--misplace", "A1:0,0.4")
    _, report, _ = _doctor(sim, "--calibration", sim / "errors.json")  # errors.json: the ideal calibration
    assert _checks(report) == {("misplaced", "", "A1")}
    assert report["site_check"]["calibrated"] and report["site_check"]["misplaced"] == "A1"
    _, report, _ = _doctor(sim)  # without: the channels' bias and scale absorb most of the error
    assert report["site_check"]["misplaced"] is None


def test_a_clean_calibrated_walk_has_nothing_misplaced(sims: Path) -> None:
    sim = _simulate(sims, "clean4", *FOUR)
    code, report, _ = _doctor(sim, "--calibration", sim / "errors.json", "--strict")
    assert code == 0 and report["findings"] == [] and report["site_check"]["calibrated"]


def test_opposite_corners_swapped_are_found(sims: Path) -> None:
    # a near-symmetric exchange of a rectangle's opposite corners
    code, report, _ = _doctor(_simulate(sims, "swap-diagonal", *FOUR, "--swap", "A0,A2"), "--strict")
    assert code == 3 and _checks(report) == {("swapped", "", "A0,A2")}
    swap = report["site_check"]["swap"]
    assert swap["swapped"] and swap["anchors"] == ["A0", "A2"]
    assert swap["or_anchors"] == [["A1", "A3"]]  # the same site turned by 180 degrees: no range tells them apart


def test_a_static_log_cannot_tell_a_misplaced_anchor(sims: Path) -> None:
    _, report, text = _doctor(_simulate(sims, "static", *FOUR, "--static", "5", "4", "--misplace", "A1:0,0.4"))
    site = report["site_check"]
    assert not site["testable"] and "hardly moves" in site["note"] and site["anchors"] == []
    assert "site fit: untestable" in text
    assert not any(f["check"] == "misplaced" for f in report["findings"])


def test_three_anchors_without_calibration_are_untestable(sims: Path) -> None:
    _, report, _ = _doctor(_simulate(sims, "paper", "--log-format", "csv", "--misplace", "A2:0.4,0"))
    assert not report["site_check"]["testable"] and "--calibration" in report["site_check"]["note"]


def test_the_shipped_samples_and_json_to_stdout() -> None:
    done = run_uwb("doctor", SAMPLES / "sim" / "walk.mcap", "--site", SAMPLES / "sim" / "site.json", "--json", "-")
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert report["format"] == "uwb-doctor/1" and report["epochs"] > 0
    assert b"epochs" in done.stderr  # the text report moves to stderr when the JSON takes stdout


def test_bad_input_is_one_line(tmp_path: Path) -> None:
    site = tmp_path / "site.json"
    site.write_text('{"anchors": {"A0": [0, 0], "A1": [10, 0], "A9": [5, 8]}}')  # the log ranges to A2
    done = run_uwb("doctor", SAMPLES / "sim" / "walk.csv", "--site", site)
    assert done.returncode == 1
    lines = done.stderr.decode().strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("uwb: error:") and "A2" in lines[0]


def test_a_swap_that_draws_the_fixes_together_is_still_fitted(tmp_path: Path) -> None:
    """The shipped LIAS clip's first 1000 epochs with A1 and A3's ranges exchanged: the first fixes draw
    together (0.33 m std, under the 0.5 m static limit: the walk fit was skipped as for a still tag), but the
    ranges' own spread (0.60 m, the same whatever the labels) says the tag moves: the walk fit names the pair
    (chi2 144); the clean window is fitted too and accuses nothing."""
    import csv

    with (SAMPLES / "lias" / "dynamic-ranges.csv").open() as f:
        table = list(csv.reader(f))
    for exchange in (("A1", "A3"), None):
        header, body = table[0], [list(r) for r in table[1:1001]]
        if exchange is not None:
            i, j = (header.index(a) for a in exchange)
            for r in body:
                r[i], r[j] = r[j], r[i]
        log = tmp_path / "head.csv"
        with log.open("w", newline="") as f:
            csv.writer(f).writerows([header, *body])
        done = run_uwb("doctor", log, "--site", SAMPLES / "lias" / "site.json", "--tag-height", "0.97",
                       "--json", tmp_path / "doctor.json")
        assert done.returncode in (0, 3), done.stderr
        site = json.loads((tmp_path / "doctor.json").read_text())["site_check"]
        assert site["testable"] and site["note"] == ""
        assert site["swap"]["swapped"] == (exchange is not None)
        assert (exchange is None) or set(site["swap"]["anchors"]) == {"A1", "A3"}
        assert (exchange is not None) or not site["disagrees"]


@pytest.mark.parametrize("anchors, words", [
    ({"A0": [0, 0], "A1": [10, 0], "A2": [20, 0]}, "collinear"),  # A2 typed at (20, 0) for (5, 8)
    ({"A0": [0, 0], "A1": [0, 0], "A2": [5, 8]}, "same place"),  # A1 copied from A0
])
def test_a_site_that_cannot_fix_a_position_is_a_finding(tmp_path: Path, anchors: dict, words: str) -> None:
    """A site whose anchors span no area gives no fix and so no residual to check: before, the report said
    "nothing found" (exit 0 with --strict) although `uwb localize` sends the user to `uwb doctor` for it."""
    site = tmp_path / "site.json"
    site.write_text(json.dumps({"anchors": anchors}))
    report = tmp_path / "doctor.json"
    done = run_uwb("doctor", SAMPLES / "sim" / "walk.csv", "--site", site, "--json", report, "--strict")
    assert done.returncode == 3, done.stderr
    found = json.loads(report.read_text())
    assert not found["ok"] and [f["check"] for f in found["findings"]][:1] == ["geometry"]
    assert words in found["findings"][0]["message"]
    assert "nothing found" not in done.stdout.decode() and "geometry" in done.stdout.decode()
