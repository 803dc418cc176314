"""Epochs that repeat the previous epoch's time (a logger that wrote every row twice, a clock that did not
advance) are found by doctor, info and localize; before, "nothing found" on a log whose 600 rows were each written
twice."""

from __future__ import annotations

import json

from tests.conftest import SAMPLES, run_uwb

WALK = SAMPLES / "sim" / "walk.csv"
SITE = SAMPLES / "sim" / "site.json"


def test_duplicated_rows_are_found_by_doctor_info_and_localize(tmp_path):
    """io.timecheck.TimeCheck, the one checker of per-tag time anomalies, counts repeated times: doctor reports
    them, info and localize warn (before, only doctor, from a check of its own)."""
    header, *rows = WALK.read_text().splitlines()
    doubled = tmp_path / "doubled.csv"
    doubled.write_text("\n".join([header] + [r for r in rows[:100] for _ in (0, 1)]) + "\n")
    first_t = float(rows[0].split(",")[0])
    line = (f"100 epoch(s) repeat the time of the tag's epoch before (first at t={first_t:.3f}): duplicated rows, or "
            "a clock that did not advance?")
    proc = run_uwb("doctor", doubled, "--site", SITE, "--json", tmp_path / "d.json", "--strict")
    assert proc.returncode == 3, proc.stderr
    assert line.encode() in proc.stdout
    findings = json.loads((tmp_path / "d.json").read_text())["findings"]
    assert [f["check"] for f in findings if f["message"] == line] == ["time"]
    info = run_uwb("info", doubled, "--json")
    assert json.loads(info.stdout)["time"]["repeated_times"]["count"] == 100
    track = run_uwb("localize", doubled, "--site", SITE, "--algo", "ekf-c", "-o", tmp_path / "t.csv")
    assert track.returncode == 0 and f"uwb: warning: {doubled}: {line}" in track.stderr.decode()
    plain = run_uwb("doctor", WALK, "--site", SITE)
    assert plain.returncode == 0 and b"repeat the time" not in plain.stdout


def test_bench_plot_into_a_file_is_refused_before_the_methods_run(tmp_path):
    """Before, every method ran (and was timed) and then: 'cannot create the plot directory: File exists'."""
    taken = tmp_path / "figs"
    taken.write_text("a file the user keeps\n")
    proc = run_uwb("bench", WALK, "--site", SITE, "--truth", SAMPLES / "sim" / "truth.csv", "--plot", taken)
    assert proc.returncode == 2 and b"uwb bench: " not in proc.stderr  # no method ran
    assert f"--plot {taken}: is a file".encode() in proc.stderr
    assert taken.read_text() == "a file the user keeps\n"
