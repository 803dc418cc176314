"""Many logs at once through the installed `uwb`: globs, output folders, --point-from-filename, the combined
bench report with per-point mean-position errors, --jobs (byte-identical to sequential) and --dask (a local
Dask cluster on loopback gives the same reports)."""

import csv
import json
import shutil
from collections import defaultdict

import pytest

from tests.conftest import SAMPLES
from uwbcli.bench.report import without_timings

SIM = SAMPLES / "sim"
SITE = SIM / "site.json"
CAL = SIM / "calibration" / "calibration.csv"


def logs(tmp_path):
    """Three different real range logs (CSV and MCAP), one folder."""
    d = tmp_path / "logs"
    d.mkdir()
    shutil.copy(SIM / "walk.csv", d / "walk.csv")
    shutil.copy(SIM / "walk.mcap", d / "walk2.mcap")
    shutil.copy(CAL, d / "cal.csv")
    return d


def static_sessions(tmp_path):
    """The calibration log split into one unlabelled log per reference point, named after it."""
    rows = list(csv.DictReader(CAL.open()))
    cols = [c for c in rows[0] if c != "point"]
    by_point = defaultdict(list)
    for r in rows:
        by_point[r["point"]].append(r)
    d = tmp_path / "static"
    d.mkdir()
    for p, rs in by_point.items():
        with (d / f"site1_{p}_static.csv").open("w") as f:
            w = csv.DictWriter(f, cols, extrasaction="ignore", lineterminator="\n")
            w.writeheader()
            w.writerows(rs)
    return d, sorted(by_point)


def test_localize_many_logs_into_a_folder_jobs_byte_identical(uwb, tmp_path):
    d = logs(tmp_path)
    seq = uwb("localize", d / "*", "--site", SITE, "--algo", "ils", "-o", f"{tmp_path / 'seq'}/")
    assert seq.returncode == 0, seq.stderr.decode()
    names = sorted(p.name for p in (tmp_path / "seq").iterdir())
    assert names == ["cal.csv", "walk.csv", "walk2.csv"]
    err = seq.stderr.decode()
    assert err.index("-> " + str(tmp_path / "seq" / "cal.csv")) < err.index(str(tmp_path / "seq" / "walk2.csv"))
    par = uwb("localize", d / "walk.csv", d / "walk2.mcap", d / "cal.csv", "--site", SITE, "--algo", "ils",
              "--out-dir", tmp_path / "par", "--format", "mcap", "--jobs", "2")
    assert par.returncode == 0, par.stderr.decode()
    again = uwb("localize", d / "*", "--site", SITE, "--algo", "ils", "--out-dir", tmp_path / "par2",
                "--format", "mcap")
    for name in ("walk", "walk2", "cal"):
        assert (tmp_path / "par" / f"{name}.mcap").read_bytes() == (tmp_path / "par2" / f"{name}.mcap").read_bytes()
    one = uwb("localize", d / "walk.csv", "--site", SITE, "--algo", "ils", "-o", tmp_path / "one.csv")
    assert one.returncode == again.returncode == 0
    assert (tmp_path / "one.csv").read_bytes() == (tmp_path / "seq" / "walk.csv").read_bytes()


def test_many_logs_refusals(uwb, tmp_path):
    d = logs(tmp_path)
    r = uwb("localize", d / "walk.csv", d / "cal.csv", "--site", SITE, "--algo", "ils")
    assert r.returncode == 1
    assert r.stderr.decode().startswith("uwb: error: 2 inputs need an output folder: -o DIR/ or --out-dir DIR")
    shutil.copy(CAL, tmp_path / "walk.csv")
    r = uwb("convert", d / "walk.csv", tmp_path / "walk.csv", "-o", f"{tmp_path / 'o'}/")
    assert r.returncode == 1 and b"would both be written to" in r.stderr and not (tmp_path / "o" / "walk.csv").exists()
    r = uwb("convert", d / "walk2.mcap", "--out-dir", d)  # d/walk2.csv: fine, a new file
    assert r.returncode == 0 and (d / "walk2.csv").exists()
    r = uwb("convert", d / "walk.csv", "--format", "csv", "--out-dir", d)  # d/walk.csv is the input itself
    assert r.returncode == 1 and b"is the input" in r.stderr
    r = uwb("info", tmp_path / "nothing*.csv")
    assert r.returncode == 1 and r.stderr.decode().strip().endswith("nothing*.csv: no file matches this pattern")
    assert b"Traceback" not in r.stderr


def test_convert_and_info_many(uwb, tmp_path):
    d = logs(tmp_path)
    r = uwb("convert", d / "*.csv", "--format", "mcap", "-o", f"{tmp_path / 'm'}/", "--jobs", "2")
    assert r.returncode == 0, r.stderr.decode()
    back = uwb("convert", tmp_path / "m" / "*.mcap", "-o", f"{tmp_path / 'c'}/")
    assert back.returncode == 0
    for name in ("walk.csv", "cal.csv"):  # every value kept both ways
        assert (tmp_path / "c" / name).read_bytes() == (d / name).read_bytes()
    info = uwb("info", d / "*", "--json")
    docs = json.loads(info.stdout)
    assert [x["source"] for x in docs] == [str(d / n) for n in ("cal.csv", "walk.csv", "walk2.mcap")]
    assert [x["epochs"] for x in docs] == [700, 600, 600]
    one = json.loads(uwb("info", d / "walk.csv", "--json").stdout)
    assert one == docs[1]


def test_bench_many_pooled_per_point_errors_match_the_single_labelled_log(uwb, tmp_path):
    d, points = static_sessions(tmp_path)
    many = uwb("bench", d / "*.csv", "--site", SITE, "--algo", "ils,dsrm", "--repeat", "1",
               "--point-from-filename", r"_(?P<point>P\d+)_", "--json", tmp_path / "many.json", "--jobs", "2")
    assert many.returncode == 0, many.stderr.decode()
    single = uwb("bench", CAL, "--site", SITE, "--algo", "ils,dsrm", "--repeat", "1", "--json", tmp_path / "one.json")
    assert single.returncode == 0
    doc, one = json.loads((tmp_path / "many.json").read_text()), json.loads((tmp_path / "one.json").read_text())
    assert doc["format"] == "uwb-bench-files/1" and len(doc["files"]) == len(doc["logs"]) == len(points)
    assert [f["format"] for f in doc["files"]] == ["uwb-bench/1"] * len(points)
    # model-free methods fix each epoch alone: the per-point logs pooled are the labelled log
    pooled = {m["name"]: m for m in doc["pooled"]["methods"]}
    for m in one["methods"]:
        p = pooled[m["name"]]
        assert list(m["point_errors"]) == points
        for key in ("rmse_m", "p95_m", "ok_fixes", "epochs"):
            assert p[key] == pytest.approx(m[key], rel=1e-12), key
        for point in points:  # a point with no ok fix (beyond a side of the 3 anchors: mirror) has None figures
            got, want = p["point_errors"][point], m["point_errors"][point]
            assert {k for k, v in got.items() if v is None} == {k for k, v in want.items() if v is None}
            assert {k: v for k, v in got.items() if v is not None} == pytest.approx(
                {k: v for k, v in want.items() if v is not None}, rel=1e-9)
    # one file's report holds exactly its own point
    first = doc["files"][0]
    assert all(list(m["point_errors"]) == [points[0]] for m in first["methods"])
    err = one["methods"][0]["point_errors"][points[0]]
    assert err["error_m"] == pytest.approx(((err["mean_x_m"] - err["surveyed_x_m"]) ** 2
                                            + (err["mean_y_m"] - err["surveyed_y_m"]) ** 2) ** 0.5)
    assert b"mean-position error at each reference point" in single.stdout


def test_bench_many_gates_name_the_log_and_pooled(uwb, tmp_path):
    d, _ = static_sessions(tmp_path)
    r = uwb("bench", d / "*_P0[12]_*.csv", "--site", SITE, "--algo", "ils", "--repeat", "1",
            "--point-from-filename", r"(P\d+)", "--fail-above", "rmse_m=0.01")
    assert r.returncode == 3
    lines = [ln for ln in r.stderr.decode().splitlines() if ln.startswith("uwb: fail-above:")]
    assert lines[0].startswith("uwb: fail-above: pooled: ils: rmse_m") and len(lines) == 3
    bad = uwb("bench", d / "*.csv", "--site", SITE, "--point-from-filename", r"(Q\d+)")
    assert bad.returncode == 1 and b"does not match --point-from-filename" in bad.stderr


def test_bench_many_plots_of_two_logs_of_one_name_are_refused_up_front(uwb, tmp_path):
    """hostile-input item 7: a/walk.csv and b/walk.csv both wrote PLOTS/walk/*.png (one log's plots lost);
    refused before any work, as localize and convert refuse the same collision."""
    for sub in ("a", "b"):
        (tmp_path / sub).mkdir()
        shutil.copy(SIM / "walk.csv", tmp_path / sub / "walk.csv")
    plots = tmp_path / "plots"
    r = uwb("bench", tmp_path / "a" / "walk.csv", tmp_path / "b" / "walk.csv", "--site", SITE, "--path",
            SIM / "path.csv", "--algo", "ils", "--repeat", "1", "--plot", plots)
    assert r.returncode == 1 and r.stderr.decode().splitlines() == [
        f"uwb: error: {plots}: {tmp_path / 'b' / 'walk.csv'} and {tmp_path / 'a' / 'walk.csv'} would both be "
        f"written to {plots / 'walk'}: rename one, or run them separately"]
    assert not plots.exists()


def test_a_quoted_pattern_matches_ros2_bag_folders_as_the_shell_does(uwb, tmp_path):
    """hostile-input item 11: `uwb info 'bags/*'` said "no file matches this pattern" though bags/run1 and
    bags/run2 are ROS 2 bags (the unquoted pattern, expanded by the shell, read both); `**` does not read a bag's
    own .mcap a second time; a plain folder is still no match."""
    bags = tmp_path / "bags"
    for run in ("run1", "run2"):
        (bags / run).mkdir(parents=True)
        shutil.copy(SAMPLES / "ros" / "walk_ros2.mcap", bags / run / "walk.mcap")
    (bags / "notes").mkdir()
    (bags / "notes" / "readme.txt").write_text("not a log\n")
    for pattern in ("*", "run*", "**"):
        r = uwb("info", f"{bags}/{pattern}", "--json")
        if pattern == "**":
            assert r.returncode == 1 and "readme.txt" in r.stderr.decode()  # a file, not a log: its one error
        else:
            assert r.returncode == 0, r.stderr.decode()
        assert [d["source"] for d in json.loads(r.stdout)] == [str(bags / "run1"), str(bags / "run2")]


def test_record_many_captures_with_points_from_file_names(uwb, tmp_path):
    caps = tmp_path / "caps"
    caps.mkdir()
    for p in ("P01", "P02"):
        shutil.copy(SAMPLES / "captures" / "trek1000_tag_t0.txt", caps / f"{p}_tag.txt")
    r = uwb("record", "--input", caps / "P01_tag.txt", caps / "P02_tag.txt", "--point-from-filename", r"(P\d+)",
            "-o", f"{tmp_path / 'rec'}/", "--jobs", "2")
    assert r.returncode == 0, r.stderr.decode()
    for p in ("P01", "P02"):
        doc = json.loads(uwb("info", tmp_path / "rec" / f"{p}_tag.mcap", "--json").stdout)
        assert doc["points"] == [p] and doc["epochs"] == 199
    again = uwb("record", "--input", caps / "*.txt", "-o", f"{tmp_path / 'rec'}/")
    assert again.returncode == 1 and b"is a recording (uwb record, " in again.stderr and b"--force" in again.stderr


def test_calibrate_points_from_file_names_equal_the_labelled_log(uwb, tmp_path):
    d, _ = static_sessions(tmp_path)
    a = uwb("calibrate", d / "*.csv", "--point-from-filename", r"_(P\d+)_", "--site", SITE, "-q", "-o",
            tmp_path / "a.json")
    b = uwb("calibrate", CAL, "--site", SITE, "-q", "-o", tmp_path / "b.json")
    assert a.returncode == b.returncode == 0, a.stderr.decode()
    ca, cb = (json.loads((tmp_path / n).read_text()) for n in ("a.json", "b.json"))
    assert ca["channels"] == cb["channels"]


def test_monte_carlo_jobs_same_figures(uwb, tmp_path):
    base = ["bench", "--monte-carlo", "2", "--duration", "10", "--algo", "ils,ekf-c", "--repeat", "1"]
    seq = uwb(*base, "--json", tmp_path / "s.json")
    par = uwb(*base, "--json", tmp_path / "p.json", "--jobs", "2")
    assert seq.returncode == par.returncode == 0, par.stderr.decode()
    assert without_timings(json.loads((tmp_path / "s.json").read_text())) == \
        without_timings(json.loads((tmp_path / "p.json").read_text()))


@pytest.fixture(scope="module")
def dask_cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, processes=False, threads_per_worker=1, protocol="tcp://",
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        yield cluster.scheduler_address


def test_dask_cluster_gives_the_same_outputs_and_reports(uwb, tmp_path, dask_cluster):
    d = logs(tmp_path)
    seq = uwb("localize", d / "*", "--site", SITE, "--algo", "dsrm", "-o", f"{tmp_path / 'seq'}/")
    dsk = uwb("localize", d / "*", "--site", SITE, "--algo", "dsrm", "-o", f"{tmp_path / 'dask'}/",
              "--dask", dask_cluster)
    assert seq.returncode == dsk.returncode == 0, dsk.stderr.decode()
    assert b"on the Dask cluster at" in dsk.stderr
    for name in ("walk.csv", "walk2.csv", "cal.csv"):
        assert (tmp_path / "seq" / name).read_bytes() == (tmp_path / "dask" / name).read_bytes()
    s, k = tmp_path / "s.json", tmp_path / "k.json"
    args = ["bench", d / "walk.csv", d / "walk2.mcap", "--site", SITE, "--truth", SIM / "truth.csv", "--algo",
            "ils,ekf-c", "--repeat", "1"]
    assert uwb(*args, "--json", s).returncode == 0
    assert uwb(*args, "--json", k, "--dask", dask_cluster).returncode == 0
    assert without_timings(json.loads(s.read_text())) == without_timings(json.loads(k.read_text()))
    mc = ["bench", "--monte-carlo", "2", "--duration", "5", "--algo", "ils", "--repeat", "1"]
    assert uwb(*mc, "--json", s).returncode == 0
    assert uwb(*mc, "--json", k, "--dask", dask_cluster).returncode == 0
    assert without_timings(json.loads(s.read_text())) == without_timings(json.loads(k.read_text()))
    missing = uwb("info", d / "walk.csv", tmp_path / "gone.csv", "--dask", dask_cluster)  # the error travels back
    assert missing.returncode == 1
    assert missing.stderr.decode().strip() == f"uwb: error: {tmp_path / 'gone.csv'}: no such file"


def test_dask_without_the_extra_is_one_line(uwb, tmp_path):
    """`import distributed` failing (the extra not installed) gives the install hint, exit 1."""
    shadow = tmp_path / "shadow"
    shadow.mkdir()
    (shadow / "distributed.py").write_text('raise ImportError("not installed")\n')
    r = uwb("info", SIM / "walk.csv", "--dask", "tcp://127.0.0.1:8786", env={"PYTHONPATH": str(shadow)})
    assert r.returncode == 1
    assert r.stderr.decode().strip() == "uwb: error: --dask needs the 'dask' extra: pip install 'uwbcli[dask]'"


@pytest.mark.slow
def test_dask_without_a_scheduler_is_one_line(uwb):
    r = uwb("info", SIM / "walk.csv", "--dask", "tcp://127.0.0.1:9")  # the discard port: nothing listens
    assert r.returncode == 1
    assert r.stderr.decode().startswith("uwb: error: cannot reach a Dask scheduler at 'tcp://127.0.0.1:9'")


def test_dask_units_run_inside_the_contexts(dask_cluster):
    import decimal

    from uwbcli.parallel import Workers, run_units

    got = run_units(decimal.Decimal.__truediv__, [(decimal.Decimal(1), decimal.Decimal(3))],
                    Workers(dask=dask_cluster), contexts=[(decimal.localcontext, decimal.Context(prec=4))])
    assert [str(v) for v in got] == ["0.3333"]


def test_dask_relative_paths_are_the_users_files(uwb, tmp_path, dask_cluster):
    """A Dask worker resolves a relative path against its own directory (here: the test's, where no logs/ is):
    relative LOGs and -o DIR/ are sent absolute, so the user's files are read and written (the red team's
    ninth round: "-> out/good1.csv" exit 0 with the user's out/ empty), and every name is still the user's."""
    (tmp_path / "logs").mkdir()
    shutil.copy(SIM / "walk.csv", tmp_path / "logs" / "a.csv")
    shutil.copy(SIM / "walk.mcap", tmp_path / "logs" / "b.mcap")
    dsk = uwb("localize", "logs/a.csv", "logs/b.mcap", "--site", SITE, "--algo", "ils", "-o", "out/", "--dask",
              dask_cluster, cwd=tmp_path)
    seq = uwb("localize", "logs/a.csv", "--site", SITE, "--algo", "ils", "-o", "seq.csv", cwd=tmp_path)
    assert dsk.returncode == seq.returncode == 0, dsk.stderr.decode()
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["a.csv", "b.csv"]
    assert (tmp_path / "out" / "a.csv").read_bytes() == (tmp_path / "seq.csv").read_bytes()
    bench = uwb("bench", "logs/a.csv", "logs/b.mcap", "--site", SITE, "--truth", SIM / "truth.csv", "--algo", "ils",
                "--repeat", "1", "--json", "-", "--dask", dask_cluster, cwd=tmp_path)
    assert bench.returncode == 0, bench.stderr.decode()
    assert json.loads(bench.stdout)["logs"] == ["logs/a.csv", "logs/b.mcap"]  # as given, as a sequential run
    info = uwb("info", "logs/a.csv", "logs/gone.csv", "--json", "--dask", dask_cluster, cwd=tmp_path)
    assert info.returncode == 1
    assert info.stderr.decode().strip() == "uwb: error: logs/gone.csv: no such file"
    assert [s["source"] for s in json.loads(info.stdout)] == ["logs/a.csv"]
    conv = uwb("convert", "logs/a.csv", "logs/b.mcap", "-o", "conv/", "--dask", dask_cluster, cwd=tmp_path)
    assert conv.returncode == 0, conv.stderr.decode()
    assert sorted(p.name for p in (tmp_path / "conv").iterdir()) == ["a.csv", "b.csv"]
    shutil.copy(SAMPLES / "captures" / "trek1000_tag_t0.txt", tmp_path / "logs" / "P01.txt")
    rec = uwb("record", "--input", "logs/P01.txt", "-o", "rec/", "--dask", dask_cluster, cwd=tmp_path)
    assert rec.returncode == 0, rec.stderr.decode()
    assert [p.name for p in (tmp_path / "rec").iterdir()] == ["P01.mcap"]
    empty = uwb("info", "logs/a.csv", "--dask", "", cwd=tmp_path)  # not a silent sequential run
    assert empty.returncode == 2
    assert b"the Dask scheduler's address is empty" in empty.stderr


def test_dask_warnings_name_the_log_as_given(uwb, tmp_path, dask_cluster):
    """`localize logs/cal.csv -o out/ --dask` warned `uwb: warning: /abs/path/logs/cal.csv: 9 gap(s) ...` (the path
    the unit was sent as), where a sequential or --jobs run says `logs/cal.csv: 9 gap(s) ...`."""
    (tmp_path / "logs").mkdir()
    shutil.copy(SIM / "walk.csv", tmp_path / "logs" / "a.csv")
    shutil.copy(SIM / "calibration" / "calibration.csv", tmp_path / "logs" / "cal.csv")
    args = ["localize", "logs/a.csv", "logs/cal.csv", "--site", SITE, "--algo", "ils"]
    seq = uwb(*args, "-o", "seq/", cwd=tmp_path)
    dsk = uwb(*args, "-o", "dsk/", "--dask", dask_cluster, cwd=tmp_path)
    assert seq.returncode == dsk.returncode == 0, dsk.stderr.decode()
    warned = [line for line in dsk.stderr.decode().splitlines() if line.startswith("uwb: warning:")]
    assert warned == [line for line in seq.stderr.decode().splitlines() if line.startswith("uwb: warning:")]
    assert warned == ["uwb: warning: logs/cal.csv: 9 gap(s) longer than 5 s (largest 20.1 s, first at "
                      "t=1765584006.899)"]


def test_dask_bench_warnings_name_the_log_as_given(uwb, tmp_path, dask_cluster):
    """`bench logs/cut.csv ... --dask` warned `uwb: warning: /abs/path/logs/cut.csv: the last line has no line
    end ...` (the path its unit was sent as); a sequential run says `logs/cut.csv: ...`, as localize's --dask."""
    (tmp_path / "logs").mkdir()
    shutil.copy(SIM / "walk.csv", tmp_path / "logs" / "a.csv")
    (tmp_path / "logs" / "cut.csv").write_text((SIM / "walk.csv").read_text().rstrip("\n"))
    args = ["bench", "logs/a.csv", "logs/cut.csv", "--site", SITE, "--path", SIM / "path.csv", "--algo", "ils"]
    seq, dsk = uwb(*args, cwd=tmp_path), uwb(*args, "--dask", dask_cluster, cwd=tmp_path)
    assert seq.returncode == dsk.returncode == 0, dsk.stderr.decode()
    warned = [line for line in dsk.stderr.decode().splitlines() if line.startswith("uwb: warning:")]
    assert warned == [line for line in seq.stderr.decode().splitlines() if line.startswith("uwb: warning:")]
    assert [line[:40] for line in warned] == ["uwb: warning: logs/cut.csv: the last lin"]
