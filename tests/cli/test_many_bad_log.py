"""One bad log among good ones, for every command that takes several (docs/many-logs.md, "A bad log among
several"): as `cp` or `gzip` on several files, every good log is done (its output the one a run on it alone
writes), the bad one is one error line naming it and leaves no output (a file already there is left as it
was), and the exit code is 1 at the end; --jobs N the same."""

import json
import shutil

import pytest

from tests.conftest import SAMPLES
from uwbcli.bench.report import without_timings

SIM = SAMPLES / "sim"
SITE = SIM / "site.json"
BROKEN = "t,tag,A0,A1,A2\n0.0,T0,1,2,3\nfoo,T0,1,2,3\n"  # line 3: not a number


def _logs(tmp_path):
    """walk.csv, broken.csv (bad at line 3), cal.csv: the bad one between two good ones."""
    d = tmp_path / "logs"
    d.mkdir()
    shutil.copy(SIM / "walk.csv", d / "walk.csv")
    shutil.copy(SIM / "calibration" / "calibration.csv", d / "cal.csv")
    (d / "broken.csv").write_text(BROKEN)
    return d, [d / "walk.csv", d / "broken.csv", d / "cal.csv"]


def _one_error_line(r, bad):
    errors = [ln for ln in r.stderr.decode().splitlines() if ln.startswith("uwb: error:")]
    assert errors == [f"uwb: error: {bad}:3: t: 'foo' is not a number"], r.stderr.decode()
    assert b"Traceback" not in r.stderr


def _differ(many_run, alone, many: bytes) -> str:
    """What a failure of "the same track alone as among several" shows: both runs' whole stderr and the status
    counts of both tracks (a CI run once had every `ok` of cal.csv `suspect` alone, 639 against 513, no warning;
    not reproduced since)."""
    from collections import Counter

    def counts(track: bytes) -> Counter:
        return Counter(line.rsplit(b",", 1)[-1].decode() for line in track.splitlines()[1:])

    return (f"alone: {dict(counts(alone.stdout))} / among several: {dict(counts(many))}\n"
            f"alone's stderr:\n{alone.stderr.decode()}\nthe run's stderr:\n{many_run.stderr.decode()}")


@pytest.mark.parametrize("jobs", ["1", "2"])
def test_localize_does_every_good_log(uwb, tmp_path, jobs):
    d, inputs = _logs(tmp_path)
    out = tmp_path / "tracks"
    out.mkdir()
    (out / "broken.csv").write_text("an earlier run's track\n")
    r = uwb("localize", *inputs, "--site", SITE, "--algo", "ils", "-o", f"{out}/", "--jobs", jobs)
    assert r.returncode == 1
    _one_error_line(r, d / "broken.csv")
    assert f"1 of 3 failed ({d / 'broken.csv'})" in r.stderr.decode()
    for name in ("walk", "cal"):
        alone = uwb("localize", d / f"{name}.csv", "--site", SITE, "--algo", "ils")
        many = (out / f"{name}.csv").read_bytes()
        assert alone.returncode == 0 and many == alone.stdout, _differ(r, alone, many)
    assert (out / "broken.csv").read_text() == "an earlier run's track\n"  # nothing written over for it
    assert sorted(p.name for p in out.iterdir()) == ["broken.csv", "cal.csv", "walk.csv"]  # no temporary left


def test_a_log_bad_after_its_first_chunk_leaves_no_partial_track(uwb, tmp_path):
    """The bad line comes after a first chunk (4096 epochs) whose rows were written: the track is not kept."""
    d, _ = _logs(tmp_path)
    late = d / "late.csv"
    late.write_text("t,tag,A0,A1,A2\n" + "".join(f"{0.1 * i:.1f},T0,3.4,7.8,7.8\n" for i in range(4200))
                    + "foo,T0,1,2,3\n")
    out = tmp_path / "tracks"
    r = uwb("localize", d / "walk.csv", late, "--site", SITE, "--algo", "ils", "--format", "mcap", "-o", f"{out}/")
    assert r.returncode == 1
    errors = [ln for ln in r.stderr.decode().splitlines() if ln.startswith("uwb: error:")]
    assert errors == [f"uwb: error: {late}:4202: t: 'foo' is not a number"]
    assert sorted(p.name for p in out.iterdir()) == ["walk.mcap"]


def test_convert_does_every_good_log_with_jobs(uwb, tmp_path):
    d, inputs = _logs(tmp_path)
    out = tmp_path / "mcap"
    r = uwb("convert", *inputs, "--format", "mcap", "-o", f"{out}/", "--jobs", "2")
    assert r.returncode == 1
    _one_error_line(r, d / "broken.csv")
    assert sorted(p.name for p in out.iterdir()) == ["cal.mcap", "walk.mcap"]
    for name in ("walk", "cal"):  # back to CSV: every value kept
        back = uwb("convert", out / f"{name}.mcap", "-o", "-")
        assert back.returncode == 0 and back.stdout == (d / f"{name}.csv").read_bytes()


def test_info_summarises_every_good_log(uwb, tmp_path):
    d, inputs = _logs(tmp_path)
    r = uwb("info", *inputs, "--json")
    assert r.returncode == 1
    _one_error_line(r, d / "broken.csv")
    docs = json.loads(r.stdout)
    assert docs == [json.loads(uwb("info", d / name, "--json").stdout) for name in ("walk.csv", "cal.csv")]
    text = uwb("info", *inputs)
    assert text.returncode == 1
    _one_error_line(text, d / "broken.csv")
    assert text.stdout.startswith(f"{d / 'walk.csv'}: csv, 600 epochs".encode())
    assert f"{d / 'cal.csv'}: csv, 700 epochs".encode() in text.stdout


def test_bench_pools_the_good_logs(uwb, tmp_path):
    d, _ = _logs(tmp_path)
    shutil.copy(SIM / "walk.mcap", d / "walk2.mcap")
    args = ["--site", SITE, "--path", SIM / "path.csv", "--algo", "ils,dsrm", "--repeat", "1"]
    r = uwb("bench", d / "walk.csv", d / "broken.csv", d / "walk2.mcap", *args, "--json", tmp_path / "r.json")
    assert r.returncode == 1
    _one_error_line(r, d / "broken.csv")
    good = uwb("bench", d / "walk.csv", d / "walk2.mcap", *args, "--json", tmp_path / "good.json")
    assert good.returncode == 0, good.stderr.decode()
    doc = json.loads((tmp_path / "r.json").read_text())
    assert doc["logs"] == [str(d / "walk.csv"), str(d / "walk2.mcap")]
    assert without_timings(doc) == without_timings(json.loads((tmp_path / "good.json").read_text()))
    gated = uwb("bench", d / "walk.csv", d / "broken.csv", *args, "--fail-above", "rmse_m=0.01")
    assert gated.returncode == 1 and b"uwb: fail-above:" in gated.stderr  # a bad log's 1 wins over a gate's 3
    shutil.copy(d / "broken.csv", d / "broken2.csv")
    none = uwb("bench", d / "broken.csv", d / "broken2.csv", *args, "--json", tmp_path / "none.json")
    assert none.returncode == 1 and none.stderr.decode().count("uwb: error:") == 2  # one each, and no report
    assert not (tmp_path / "none.json").exists() and none.stdout == b""


def test_record_records_every_good_capture(uwb, tmp_path):
    caps = tmp_path / "caps"
    caps.mkdir()
    for name in ("a", "c"):
        shutil.copy(SAMPLES / "captures" / "trek1000_tag_t0.txt", caps / f"{name}.txt")
    (caps / "b.txt").write_text("not a board's output\n")
    r = uwb("record", "--input", caps / "a.txt", caps / "b.txt", caps / "c.txt", "-o", f"{tmp_path / 'rec'}/",
            "--jobs", "2")
    assert r.returncode == 1
    errors = [ln for ln in r.stderr.decode().splitlines() if ln.startswith("uwb: error:")]
    assert len(errors) == 1 and errors[0].startswith(f"uwb: error: {caps / 'b.txt'}: no TREK1000"), errors
    assert sorted(p.name for p in (tmp_path / "rec").iterdir()) == ["a.mcap", "c.mcap"]
    for name in ("a", "c"):
        doc = json.loads(uwb("info", tmp_path / "rec" / f"{name}.mcap", "--json").stdout)
        assert doc["epochs"] == 199


@pytest.mark.parametrize("command", ["localize", "bench"])
def test_the_files_every_log_shares_are_read_once(uwb, tmp_path, command):
    """--site (and --calibration, --truth, --path) are read once, before any log: a bad one is one error line
    naming it, not one per log blamed on the logs, and one on stdin serves every log (the first log used it up)."""
    _, inputs = _logs(tmp_path)
    good = [inputs[0], inputs[2]]
    args = ["--algo", "ils"] + (["-o", f"{tmp_path / 'tracks'}/"] if command == "localize" else ["--path",
                                                                                            SIM / "path.csv"])
    bad = tmp_path / "bad.json"
    bad.write_text("{bad")
    r = uwb(command, *good, "--site", bad, *args)
    errors = [ln for ln in r.stderr.decode().splitlines() if ln.startswith("uwb: error:")]
    assert r.returncode == 1 and len(errors) == 1 and str(bad) in errors[0], r.stderr.decode()
    assert "failed" not in r.stderr.decode() and not (tmp_path / "tracks").exists()
    r = uwb(command, *good, "--site", "-", *args, input=SITE.read_bytes())
    assert r.returncode == 0 and "failed" not in r.stderr.decode(), r.stderr.decode()
    if command == "localize":
        assert sorted(p.name for p in (tmp_path / "tracks").iterdir()) == ["cal.csv", "walk.csv"]
    else:
        assert "2 logs pooled" in r.stdout.decode() + r.stderr.decode()


@pytest.mark.parametrize("jobs", ["1", "2"])
def test_a_log_failing_on_a_shared_file_is_named(uwb, tmp_path, jobs):
    """A log on another clock than the truth every log shares: its error line named the truth file only
    (`uwb: error: truth.csv: found no truth ...`), so which of the logs failed was left to the closing line."""
    d = tmp_path / "logs"
    d.mkdir()
    shutil.copy(SIM / "walk.csv", d / "walk.csv")
    lines = (SIM / "walk.csv").read_text().splitlines()
    late = [lines[0]] + [f"{float(row.split(',', 1)[0]) + 1000:.6f},{row.split(',', 1)[1]}" for row in lines[1:]]
    (d / "late.csv").write_text("\n".join(late) + "\n")
    truth = SIM / "truth.csv"
    r = uwb("bench", d / "walk.csv", d / "late.csv", "--site", SITE, "--truth", truth, "--algo", "ils",
            "--repeat", "1", "--jobs", jobs)
    assert r.returncode == 1
    errors = [ln for ln in r.stderr.decode().splitlines() if ln.startswith("uwb: error:")]
    assert len(errors) == 1 and errors[0].startswith(f"uwb: error: {d / 'late.csv'}: {truth}: found no truth"), errors
