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


def _calibration(uwb, tmp_path):
    """A calibration table fitted by ``uwb calibrate`` on copies of the samples (it records the site's hash)."""
    log, site, _ = _sim_copies(tmp_path)
    shutil.copy(SIM / "calibration" / "calibration.csv", tmp_path / "points.csv")
    cal = tmp_path / "cal.json"
    p = uwb("calibrate", tmp_path / "points.csv", "--site", site, "-o", cal)
    assert p.returncode == 0, p.stderr.decode()
    return log, site, cal


def test_a_calibration_table_for_another_tag_is_an_error_everywhere(uwb, tmp_path):
    log, site, cal = _calibration(uwb, tmp_path)
    other = tmp_path / "t9.json"
    other.write_text(cal.read_text().replace('"T0"', '"T9"'))
    expected = (f"uwb: error: {other}: matches no channel of the log: the table has tag(s) T9 with anchor(s) "
                "A0, A1, A2, the log has tag(s) T0 with the site's anchor(s) A0, A1, A2: a table for another "
                "tag or site?")
    out = tmp_path / "track.csv"
    for args in (("localize", log, "--algo", "ekf-c", "-o", out), ("localize", log, "--algo", "selfcal", "-o", out),
                 ("localize", log, "--algo", "ils", "-o", f"{tmp_path / 'many'}/"),
                 ("bench", log, "--algo", "ils"), ("doctor", log)):
        p = uwb(*args, "--site", site, "--calibration", other)
        assert p.returncode == 1, (args, p.stderr.decode())
        assert p.stderr.decode().strip().splitlines()[-1] == expected, args
        assert not out.exists() and not (tmp_path / "many" / "walk.csv").exists()


def test_a_partial_calibration_table_warns_once_listing_the_channels(uwb, tmp_path):
    import json

    log, site, cal = _calibration(uwb, tmp_path)
    doc = json.loads(cal.read_text())
    doc["channels"] = [c for c in doc["channels"] if c["anchor"] == "A0"]
    part = tmp_path / "part.json"
    part.write_text(json.dumps(doc))
    line = "calibration table has no channels T0-A1, T0-A2 (2): their ranges {} used uncompensated"
    p = uwb("localize", log, "--site", site, "--calibration", part, "--algo", "ekf-c", "-o", tmp_path / "t.csv")
    assert p.returncode == 0, p.stderr.decode()
    assert p.stderr.decode().count("calibration table has no") == 1 and line.format("are").encode() in p.stderr
    p = uwb("bench", log, "--site", site, "--calibration", part, "--algo", "ils", "--truth", tmp_path / "truth.csv")
    assert p.returncode == 0 and line.format("were").encode() in p.stderr, p.stderr.decode()


def test_a_calibration_fitted_on_another_site_file_warns_naming_both(uwb, tmp_path):
    log, site, cal = _calibration(uwb, tmp_path)
    p = uwb("localize", log, "--site", site, "--calibration", cal, "--algo", "ils", "-o", tmp_path / "a.csv")
    assert p.returncode == 0 and b"another site" not in p.stderr, p.stderr.decode()
    moved = tmp_path / "moved.json"
    moved.write_text(site.read_text().replace("10.0", "10.5", 1))
    assert moved.read_text() != site.read_text()
    for command in ("localize", "bench", "doctor"):
        extra = {"localize": ("--algo", "ils", "-o", tmp_path / "b.csv"), "doctor": (),
                 "bench": ("--algo", "ils", "--truth", tmp_path / "truth.csv")}[command]
        p = uwb(command, log, "--site", moved, "--calibration", cal, *extra)
        assert p.returncode == 0, p.stderr.decode()
        err = p.stderr.decode()
        assert err.count("fitted on another site") == 1 and f"{site} (sha256 " in err and f"not {moved} (sha256" in err
