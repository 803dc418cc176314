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
        errors = [ln for ln in p.stderr.decode().splitlines() if ln.startswith("uwb: error:")]
        many = str(args[-1]).endswith("/")  # -o DIR/: the log it failed for named first, before the closing line
        want = expected.replace("uwb: error: ", f"uwb: error: {log}: ") if many else expected
        assert errors == [want] and b"warning" not in p.stderr, args
        assert not out.exists() and not (tmp_path / "many" / "walk.csv").exists()


def test_a_partial_calibration_table_warns_once_listing_the_channels(uwb, tmp_path):
    import json

    log, site, cal = _calibration(uwb, tmp_path)
    doc = json.loads(cal.read_text())
    doc["channels"] = [c for c in doc["channels"] if c["anchor"] == "A0"]
    part = tmp_path / "part.json"
    part.write_text(json.dumps(doc))
    # the table's file named (it was "calibration table has no channels ...": which table, with several given?)
    line = f"calibration table {part} has no channels T0-A1, T0-A2 (2): their ranges {{}} used uncompensated"
    p = uwb("localize", log, "--site", site, "--calibration", part, "--algo", "ekf-c", "-o", tmp_path / "t.csv")
    assert p.returncode == 0, p.stderr.decode()
    assert p.stderr.decode().count(" has no channel") == 1 and line.format("are").encode() in p.stderr
    p = uwb("localize", log, "--site", site, "--calibration", part, "--algo", "ekf-c", "-o", f"{tmp_path}/many/")
    assert p.returncode == 0 and line.format("are").encode() in p.stderr, p.stderr.decode()
    p = uwb("bench", log, "--site", site, "--calibration", part, "--algo", "ils", "--truth", tmp_path / "truth.csv")
    assert p.returncode == 0 and line.format("were").encode() in p.stderr, p.stderr.decode()
    # many logs: each line names its log, as bench's do (it was the same line twice, after which log unsaid)
    other = tmp_path / "other.csv"
    other.write_bytes(log.read_bytes())
    for jobs in ("1", "2"):
        p = uwb("localize", log, other, "--site", site, "--calibration", part, "--algo", "ekf-c", "-o",
                f"{tmp_path}/many{jobs}/", "--jobs", jobs)
        warned = [ln for ln in p.stderr.decode().splitlines() if " has no channel" in ln]
        assert p.returncode == 0 and warned == [f"uwb: warning: {name}: " + line.format("are")
                                                for name in (log, other)], p.stderr.decode()


def test_a_site_anchor_that_never_ranged_is_not_a_channel_used_uncompensated(uwb, tmp_path):
    """A site anchor with no range in the log and no table entry was warned about as if its ranges were used
    uncompensated; only a channel that ranges is."""
    import json

    log, site, cal = _calibration(uwb, tmp_path)
    doc = json.loads(site.read_text())
    doc["anchors"]["A9"] = [5.0, -4.0]
    wider = tmp_path / "wider.json"
    wider.write_text(json.dumps(doc))
    for args in (("localize", "-o", tmp_path / "t.csv"), ("bench", "--truth", tmp_path / "truth.csv")):
        p = uwb(args[0], log, "--site", wider, "--calibration", cal, "--algo", "ekf-c", *args[1:])
        assert p.returncode == 0 and b"calibration table has no" not in p.stderr, p.stderr.decode()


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
    # localize reads the table once and checks what it read: a table on stdin (read once only) is checked too
    p = uwb("localize", log, "--site", moved, "--calibration", "-", "--algo", "ils", "-o", tmp_path / "c.csv",
            input=cal.read_bytes())
    assert p.returncode == 0, p.stderr.decode()
    assert p.stderr.decode().count("fitted on another site") == 1
    assert (tmp_path / "c.csv").read_bytes() == uwb("localize", log, "--site", moved, "--calibration", cal, "--algo",
                                                    "ils").stdout
    # doctor checks the table it has read: one from stdin too (a path would be read a second time, stdin cannot)
    p = uwb("doctor", log, "--site", moved, "--calibration", "-", input=cal.read_bytes())
    assert p.returncode == 0 and p.stderr.decode().count("fitted on another site") == 1, p.stderr.decode()


def _scaled(path, out, factor):
    """A copy of a CSV range log with every range times ``factor`` (a log in mm: 1000)."""
    import csv

    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    head = rows[0]
    keep = {"t", "tag", "point", "raw"}
    with open(out, "w", newline="") as f:
        csv.writer(f, lineterminator="\n").writerows(
            [head] + [[c if head[i] in keep or not c else repr(float(c) * factor) for i, c in enumerate(r)]
                      for r in rows[1:]])
    return out


def test_ranges_in_mm_or_cm_get_one_hint_in_every_stage(uwb, tmp_path):
    log, site, truth = _sim_copies(tmp_path)
    mm = _scaled(log, tmp_path / "mm.csv", 1000)
    hint = "uwb: warning: {}: the median range {} is {}x the site's size (12.8 m): are the ranges in mm? " \
           "(uwb reads metres)"
    short = tmp_path / "short.csv"  # calibrate's self-calibration on 100 epochs (fast)
    short.write_text("".join(mm.read_text().splitlines(keepends=True)[:101]))
    for args in (("localize", mm, "--algo", "ekf-c", "-o", tmp_path / "a.csv"),  # chunked
                 ("localize", mm, "--algo", "ekf-c", "--smooth", "-o", tmp_path / "b.csv"),  # the whole log
                 ("bench", mm, "--algo", "ils", "--truth", truth),
                 ("calibrate", "--from-walk", short, "-o", tmp_path / "c.json")):
        p = uwb(*args, "--site", site)
        line = hint.format(short, 6632.5, 518) if args[0] == "calibrate" else hint.format(mm, 6736.5, 526)
        assert p.stderr.decode().splitlines().count(line) == 1, (args, p.stderr.decode())
    p = uwb("doctor", mm, "--site", site)
    assert p.returncode == 0 and hint.format(mm, 6736.5, 526).removeprefix("uwb: warning: ").encode() in p.stdout
    assert b"units" in p.stdout
    cm = _scaled(log, tmp_path / "cm.csv", 100)
    p = uwb("localize", cm, "--site", site, "--algo", "ils", "-o", tmp_path / "d.csv")
    assert p.returncode == 0 and b"are the ranges in cm? (uwb reads metres)" in p.stderr
    p = uwb("localize", log, "--site", site, "--algo", "ils", "-o", tmp_path / "e.csv")  # metres: not a word
    assert p.returncode == 0 and b"warning" not in p.stderr, p.stderr.decode()


def test_a_tag_height_above_every_anchor_gets_one_hint(uwb, tmp_path):
    shutil.copy(SAMPLES / "lias" / "site.json", tmp_path / "site.json")
    lines = (SAMPLES / "lias" / "dynamic-ranges.csv").read_text().splitlines(keepends=True)
    (tmp_path / "dynamic-ranges.csv").write_text("".join(lines[:301]))  # 300 epochs: fast
    args = ("localize", tmp_path / "dynamic-ranges.csv", "--site", tmp_path / "site.json", "--algo", "ils")
    p = uwb(*args, "--tag-height", "97", "-o", tmp_path / "a.csv")  # cm for 0.97 m
    assert p.returncode == 0
    assert b"uwb: warning: the tag height 97 m is 96 m above the highest anchor (1.05 m), more than the site's " \
           b"size (9.3 m): is it in cm or mm?" in p.stderr
    p = uwb(*args, "-o", tmp_path / "b.csv")
    assert p.returncode == 0 and b"warning" not in p.stderr, p.stderr.decode()


def test_calibrate_at_points_in_cm_says_why_the_fit_is_implausible(uwb, tmp_path):
    cm = _scaled(SIM / "calibration" / "calibration.csv", tmp_path / "points.csv", 100)
    shutil.copy(SIM / "site.json", tmp_path / "site.json")
    p = uwb("calibrate", cm, "--site", tmp_path / "site.json", "-o", tmp_path / "cal.json")
    assert p.returncode == 1 and not (tmp_path / "cal.json").exists()
    err = p.stderr.decode().strip()
    assert "\n" not in err and "beyond the plausible" in err
    assert err.endswith(f"({cm}: the median range 659.2 is 51x the site's size (12.8 m): are the ranges in cm? "
                        "(uwb reads metres))")


def _scaled_site(site, out, factor):
    import json

    doc = json.loads(site.read_text())
    for key in ("anchors", "reference_points"):
        doc[key] = {k: [c * factor for c in v] for k, v in doc.get(key, {}).items()}
    out.write_text(json.dumps(doc))
    return out


def test_a_site_in_mm_or_cm_or_ranges_in_km_get_one_hint_in_every_stage(uwb, tmp_path):
    """The other way round: every range ~1000x too short for the anchors' distances (before: every fix suspect or
    no fix at all, and not a word why)."""
    log, site, _ = _sim_copies(tmp_path)
    mm = _scaled_site(site, tmp_path / "site-mm.json", 1000)
    hint = "uwb: warning: {}: the ranges are too short for the site: a pair of anchors' two ranges sum to {} times " \
           "the anchors' distance (the median over the epochs and pairs; a tag anywhere makes it at least 1): is " \
           "the site in {}? (uwb reads metres)"
    short = tmp_path / "short.csv"  # calibrate's self-calibration on 100 epochs (fast)
    short.write_text("".join(log.read_text().splitlines(keepends=True)[:101]))
    for args in (("localize", log, "--algo", "ekf-c", "-o", tmp_path / "a.csv"),  # its first epoch (bench's too)
                 ("calibrate", "--from-walk", short, "-o", tmp_path / "c.json")):  # every epoch
        p = uwb(*args, "--site", mm)
        line = hint.format(args[2] if args[0] == "calibrate" else log, 0.0013, "mm, or the ranges in km")
        assert p.stderr.decode().splitlines().count(line) == 1, (args, p.stderr.decode())
    p = uwb("doctor", log, "--site", mm)
    assert p.returncode == 0 and b"units" in p.stdout and b"is the site in mm, or the ranges in km?" in p.stdout
    cm = _scaled_site(site, tmp_path / "site-cm.json", 100)
    p = uwb("localize", log, "--site", cm, "--algo", "ils", "-o", tmp_path / "d.csv")
    assert p.returncode == 0 and hint.format(log, 0.013, "cm").encode() in p.stderr, p.stderr.decode()
    km = _scaled(log, tmp_path / "km.csv", 0.001)
    p = uwb("localize", km, "--site", site, "--algo", "ils", "-o", tmp_path / "e.csv")
    assert p.returncode == 0 and hint.format(km, 0.0013, "mm, or the ranges in km").encode() in p.stderr


def test_a_filter_that_never_starts_says_why(uwb, tmp_path):
    """A0 surveyed 0.7 m off: no epoch's ILS fix passes its integrity test, so ekf never starts; every row is
    waiting_for_fix, and a warning says why and what to run (before: the summary line alone)."""
    p = uwb("simulate", "-d", tmp_path, "--anchors", "4", "--layout", "corners", "--seed", "1", "--misplace",
            "A0:0.5,0.5", "--duration", "5", "--log-format", "csv")
    assert p.returncode == 0, p.stderr.decode()
    p = uwb("localize", tmp_path / "walk.csv", "--site", tmp_path / "site.json", "--algo", "ekf", "-o", "-")
    assert p.returncode == 0, p.stderr.decode()
    lines = p.stderr.decode().splitlines()
    assert lines[-1].endswith(" s") and "50 waiting_for_fix" in lines[-1] and "0 fixes" in lines[-1]
    assert sum("uwb: warning: no fix:" in line and "uwb doctor" in line for line in lines) == 1
    p = uwb("localize", SIM / "walk.csv", "--site", SIM / "site.json", "--algo", "ekf", "-o", "-")
    assert "no fix" not in p.stderr.decode()


def test_a_filter_on_two_ranges_says_so_not_the_site(uwb, tmp_path):
    """Two ranges an epoch: no fix can start, and the warning says that no epoch has 3 ranges, not that the
    site is wrong (before: "a wrong site file or a mis-surveyed anchor?"), streamed and offline alike."""
    two = tmp_path / "two.csv"
    two.write_text("".join(",".join(line.split(",")[:4]) + "\n"
                           for line in (SIM / "walk.csv").read_text().splitlines()[:60]))
    for extra in ([], ["--smooth"]):
        p = uwb("localize", two, "--site", SIM / "site.json", "--algo", "ekf", "-o", "-", *extra)
        assert p.returncode == 0, p.stderr.decode()
        lines = [line for line in p.stderr.decode().splitlines() if "uwb: warning: no fix:" in line]
        assert len(lines) == 1 and "no epoch has 3 ranges" in lines[0] and "(at most 2)" in lines[0], lines
