"""Inputs that are wrong but look right (issue: "a measurement tool that is silently wrong is worse than one
that fails"): conflicting truth duplicates, a calibration table for another tag or site, ranges in mm, a tag
above every anchor, and ``--jobs`` saying what really runs. Each through the installed ``uwb`` on copies of the
samples."""

from __future__ import annotations

import shutil

from tests.conftest import SAMPLES

SIM = SAMPLES / "sim"


def test_jobs_beyond_the_logs_says_what_runs(uwb, tmp_path):
    shutil.copy(SIM / "walk.csv", tmp_path / "walk.csv")
    p = uwb("localize", tmp_path / "walk.csv", "--site", SIM / "site.json", "--algo", "ils", "--jobs", "1024",
            "-o", f"{tmp_path / 'out'}/")
    assert p.returncode == 0, p.stderr.decode()
    last = p.stderr.decode().strip().splitlines()[-1]
    assert "sequentially (--jobs 1024, 1 unit)" in last and "1024 local processes" not in last


def _sim_copies(tmp_path):
    for name in ("walk.csv", "site.json", "truth.csv"):
        shutil.copy(SIM / name, tmp_path / name)
    return tmp_path / "walk.csv", tmp_path / "site.json", tmp_path / "truth.csv"


def test_truth_duplicates_that_disagree_are_an_error_and_agreeing_ones_are_averaged(uwb, tmp_path):
    log, site, truth = _sim_copies(tmp_path)
    lines = truth.read_text().splitlines()
    t, x, y = lines[11].split(",")[:3]
    moved = f"{t},{float(x) + 3:.6f},{y}"  # the same time again, 3 m away (another tag's row, a merged file)
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(lines[:12] + [moved] + lines[12:]) + "\n")
    p = uwb("bench", log, "--site", site, "--truth", bad, "--algo", "ils")
    assert p.returncode == 1 and not p.stdout
    err = p.stderr.decode().strip()
    assert err.startswith(f"uwb: error: {bad}:13: t=") and "(line 12 and here" in err and "\n" not in err
    close = f"{t},{float(x) + 0.004:.6f},{y}"  # 4 mm off: a repeat, averaged with a warning
    ok = tmp_path / "ok.csv"
    ok.write_text("\n".join(lines[:12] + [close] + lines[12:]) + "\n")
    p = uwb("bench", log, "--site", site, "--truth", ok, "--algo", "ils")
    assert p.returncode == 0, p.stderr.decode()
    assert b"1 sample(s) repeat an earlier time; samples with the same t (all within 1 cm) averaged" in p.stderr
