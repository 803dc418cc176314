"""Hostile and broken files through the installed ``uwb`` (the twelfth red team): each input is a real file made
from the samples, each answer one line naming the file, exit 1, and nothing of the user's lost."""

from __future__ import annotations

import json
import subprocess
import time

from tests.conftest import SAMPLES, uwb_executable

SIM = SAMPLES / "sim"


def test_a_header_of_thirty_thousand_anchor_columns_is_read_in_linear_time(uwb, tmp_path):
    n = 30_000  # the duplicate-column check was quadratic: 26 s here, 267 s at 10^5 columns
    log = tmp_path / "wide.csv"
    log.write_text("t,tag," + ",".join(f"X{i}" for i in range(n)) + "\n1.0,T0" + ",1" * n + "\n")
    start = time.monotonic()
    p = uwb("info", log)
    assert p.returncode == 0, p.stderr.decode()
    assert time.monotonic() - start < 8
    log.write_text("t,tag," + ",".join(f"X{i}" for i in range(n)) + ",X7\n")
    p = uwb("info", log)
    assert p.returncode == 1 and p.stderr.decode() == f"uwb: error: {log}:1: anchor column 'X7' appears twice\n"


def test_two_bench_reports_at_one_file_are_a_usage_error_before_any_work(uwb, tmp_path):
    report = tmp_path / "report.md"  # --markdown's report was replaced by --json's, exit 0
    p = uwb("bench", SIM / "walk.csv", "--site", SIM / "site.json", "--truth", SIM / "truth.csv", "--algo", "ils",
            "--markdown", report, "--json", f"{tmp_path}/./report.md")
    assert p.returncode == 2 and not report.exists()
    assert p.stderr.decode().endswith(f"--json and --markdown both write to the file {report}: "
                                      "give them different places\n")
    p = uwb("bench", SIM / "walk.csv", "--site", SIM / "site.json", "--truth", SIM / "truth.csv", "--algo", "ils",
            "--markdown", "-", "--json", "-")
    assert p.returncode == 2 and b"--json and --markdown both write to stdout" in p.stderr


def test_a_static_walk_writes_no_calibration_table_and_keeps_the_output(uwb, tmp_path):
    p = uwb("simulate", "-d", tmp_path, "--static", "5", "4", "--log-format", "csv")
    assert p.returncode == 0, p.stderr.decode()
    out = tmp_path / "cal.json"
    out.write_text('{"mine": 1}\n')  # the table was written with no channel (exit 0), which every reader refuses
    p = uwb("calibrate", "--from-walk", tmp_path / "walk.csv", "--site", tmp_path / "site.json", "-o", out)
    assert p.returncode == 1 and out.read_text() == '{"mine": 1}\n'
    err = p.stderr.decode().splitlines()
    assert "the tag hardly moved" in err[0] and err[-1] == (
        f"uwb: error: {out}: no channel's errors could be estimated (the warnings say why): a calibration table "
        "without channels is not written (no reader takes one)")


def test_a_reference_path_of_one_point_repeated_is_an_error(uwb, tmp_path):
    path = tmp_path / "path.csv"
    path.write_text("x,y\n2.8,1.52\n2.8,1.52\n2.8,1.52\n")  # was scored: every error the distance to one point
    p = uwb("bench", SIM / "walk.csv", "--site", SIM / "site.json", "--path", path, "--algo", "ils")
    assert p.returncode == 1 and not p.stdout
    assert p.stderr.decode() == f"uwb: error: {path}: a path needs at least 2 distinct vertices, has 1 (3 rows)\n"


def test_a_site_file_beyond_64_mib_is_refused_without_reading_it_all(uwb, tmp_path):
    site = tmp_path / "site.json"
    with open(site, "wb") as f:  # sparse: 65 MiB of NUL bytes (--site /dev/zero was read until 24 GB, killed)
        f.truncate(65 << 20)
    p = uwb("localize", SIM / "walk.csv", "--site", site, "--algo", "ils")
    assert p.returncode == 1 and not p.stdout
    assert p.stderr.decode() == f"uwb: error: {site}: larger than 64 MiB: not a site, calibration table or report\n"


def test_a_csv_input_without_a_line_break_is_refused_at_64_mib(uwb, tmp_path):
    blob = tmp_path / "blob.csv"
    with open(blob, "wb") as f:  # sparse, no line break: `uwb info /dev/zero` was read until a MemoryError traceback
        f.truncate(65 << 20)
    line = f"{blob}:1: a line longer than 64 MiB (no line break): not a CSV row\n"
    p = uwb("info", blob)
    assert p.returncode == 1 and p.stderr.decode() == f"uwb: error: {line}"
    p = uwb("bench", SIM / "walk.csv", "--site", SIM / "site.json", "--truth", blob, "--algo", "ils")
    assert p.returncode == 1 and p.stderr.decode() == f"uwb: error: {line}"


def endless_after(path, source, rows):
    """``path``: the first ``rows`` lines of ``source``, then 65 MiB of NUL bytes (sparse) without a line break."""
    with open(path, "wb") as f:
        f.write(b"".join(source.read_bytes().splitlines(keepends=True)[:rows]))
        f.truncate(f.tell() + (65 << 20))
    return path


def test_an_endless_line_after_good_rows_is_refused_at_its_line_number(uwb, tmp_path):
    log = endless_after(tmp_path / "walk.csv", SIM / "walk.csv", 4)  # only the first line was bounded: a later one
    p = uwb("localize", log, "--site", SIM / "site.json", "--algo", "ils", "-o", tmp_path / "track.csv")  # was read
    assert p.returncode == 1  # to the end of memory
    assert p.stderr.decode().splitlines()[-1] == (f"uwb: error: {log}:5: a line longer than 64 MiB (no line break): "
                                                  "not a CSV row")
    crs = tmp_path / "cr.csv"  # old Mac line ends (CR alone): lines too, bounded and counted as the reader sees them
    (tmp_path / "cr-rows.csv").write_bytes(b"\r".join((SIM / "walk.csv").read_bytes().splitlines()[:3]) + b"\r")
    endless_after(crs, tmp_path / "cr-rows.csv", 3)
    p = uwb("info", crs)
    assert p.returncode == 1 and p.stderr.decode() == (
        f"uwb: error: {crs}:4: a line longer than 64 MiB (no line break): not a CSV row\n")
    truth = endless_after(tmp_path / "truth.csv", SIM / "truth.csv", 3)
    p = uwb("bench", SIM / "walk.csv", "--site", SIM / "site.json", "--truth", truth, "--algo", "ils")
    assert p.returncode == 1 and p.stderr.decode() == (
        f"uwb: error: {truth}:4: a line longer than 64 MiB (no line break): not a CSV row\n")


def test_an_endless_line_from_a_pipe_is_refused_in_bounded_memory(tmp_path):
    # `(echo t,tag,A0; cat /dev/zero) | uwb localize -`: read until memory ran out; here under a 3 GB address
    # space limit that ends as a MemoryError traceback, now one line at line 2
    p = subprocess.run(f"ulimit -v 3000000; (echo t,tag,A0,A1,A2; cat /dev/zero) | {uwb_executable()} localize - "
                       f"--site {SIM / 'site.json'} --algo ils", shell=True, capture_output=True, timeout=60)
    assert p.returncode == 1 and p.stdout == b""  # no row: no header either (it goes out with the first row)
    assert p.stderr.decode() == "uwb: error: <stdin>:2: a line longer than 64 MiB (no line break): not a CSV row\n"


def test_plan_at_a_reference_path_names_no_option_plan_lacks(uwb):
    p = uwb("plan", "--site", SIM / "site.json", "--at", SIM / "path.csv")  # said "pass it with --path": no such
    assert p.returncode == 1 and p.stderr.decode() == (  # option in plan
        f"uwb: error: {SIM / 'path.csv'}:1: header 'x,y' is a reference path, not a trajectory: --at takes a "
        "trajectory t,x,y[,z] (plan has no --path)\n")


def test_bench_plot_never_replaces_an_input_named_like_a_figure(uwb, tmp_path):
    figures = tmp_path / "figs"
    figures.mkdir()
    truth = figures / "tracks.png"  # a truth file in the plot folder under a figure's name: replaced by the figure
    truth.write_bytes((SIM / "truth.csv").read_bytes())
    p = uwb("bench", SIM / "walk.csv", "--site", SIM / "site.json", "--truth", truth, "--algo", "ils",
            "--plot", figures)
    assert p.returncode == 1 and truth.read_bytes() == (SIM / "truth.csv").read_bytes()
    assert p.stderr.decode() == (f"uwb: error: --plot {truth} is the input {truth} (the same file): writing it would "
                                 "destroy the input; write elsewhere\n")


def test_a_stray_quote_is_reported_at_its_line_not_at_the_end_of_the_file(uwb, tmp_path):
    lines = (SIM / "walk.csv").read_text().splitlines()
    log = tmp_path / "walk.csv"
    log.write_text("\n".join([lines[0], '"' + lines[1], *lines[2:]]) + "\n")  # was reported at line 601
    p = uwb("info", log)
    assert p.returncode == 1 and p.stderr.decode() == f"uwb: error: {log}:2: has 1 fields, the header has 5\n"
    truth_lines = (SIM / "truth.csv").read_text().splitlines()
    truth = tmp_path / "truth.csv"
    truth.write_text("\n".join([*truth_lines[:3], '"' + truth_lines[3], *truth_lines[4:]]) + "\n")
    p = uwb("bench", SIM / "walk.csv", "--site", SIM / "site.json", "--truth", truth, "--algo", "ils")
    assert p.returncode == 1 and p.stderr.decode() == f"uwb: error: {truth}:4: has 1 fields, the header has 3\n"


def test_one_reference_point_session_given_twice_is_an_error_not_twice_the_samples(uwb, tmp_path):
    points = SIM / "calibration"  # the CSV and the MCAP of one session: every sample counted twice, exit 0
    out = tmp_path / "cal.json"
    p = uwb("calibrate", points / "calibration.csv", points / "calibration.mcap", "--site", SIM / "site.json",
            "-o", out)
    assert p.returncode == 1 and not out.exists()
    assert p.stderr.decode() == (
        f"uwb: error: {points / 'calibration.csv'}, {points / 'calibration.mcap'}: tag T0: 700 epoch(s) appear twice "
        "(first at t=1765584000.004082): is one log given twice (e.g. walk.csv and walk.mcap)?\n")


def test_a_file_name_with_a_line_break_or_an_escape_gives_one_error_line(uwb, tmp_path):
    log = tmp_path / "walk\n\x1b[31mred.csv"  # the name split the error over two lines, the escape reached the terminal
    log.write_text("t,tag,A0\n")
    p = uwb("localize", log, "--site", SIM / "site.json", "--algo", "ils", "-o", tmp_path / "track.csv")
    assert p.returncode == 1
    assert p.stderr.decode() == (f"uwb: error: {tmp_path}/walk\\n\\x1b[31mred.csv: no epochs: the CSV has a header "
                                 "but no rows\n")


def test_a_name_anywhere_in_an_error_gives_one_line_and_no_terminal_escape(uwb, tmp_path):
    log = tmp_path / "walk.csv"  # only the leading file name was escaped: a second path or an id was printed raw
    log.write_bytes((SIM / "walk.csv").read_bytes())
    link = tmp_path / "w\x1b[31m\nred.csv"
    link.hardlink_to(log)
    p = uwb("localize", log, "--site", SIM / "site.json", "--algo", "ils", "-o", link)
    assert p.returncode == 1 and p.stderr.decode() == (
        f"uwb: error: output {tmp_path}/w\\x1b[31m\\nred.csv is the input {log} (the same file): writing it would "
        "destroy the input; write elsewhere\n")
    p = uwb("plan", "--site", SIM / "site.json", "--remove", "Q\x1b[1m\n\x9bQ")
    assert p.returncode == 1 and p.stderr.decode() == (
        "uwb: error: --remove: --remove names anchor(s) Q\\x1b[1m\\n\\x9bQ that the site does not have (site anchors: "
        "A0, A1, A2)\n")
    p = uwb("plan", "--site", SIM / "site.json", "--remove", "A\u202e2A")  # a bidi override shows "A2A" reversed
    assert p.stderr.decode().endswith("names anchor(s) A\\u202e2A that the site does not have (site anchors: A0, A1, "
                                      "A2)\n")
    p = uwb("survey", log, "--fix", "A\x1b[1m\n0=1,2")
    assert p.returncode == 1 and p.stderr.decode() == (
        "uwb: error: --fix: --fix names anchor(s) A\\x1b[1m\\n0 that no log ranges to (anchors in the logs: A0, A1, "
        "A2)\n")


def test_uwb_alone_shows_its_help_on_lines_not_escaped_into_one(uwb):
    p = uwb()  # click 8.2 gives the help of a bare `uwb` as a usage error: its message was escaped into one line
    err = p.stderr.decode()
    assert p.returncode == 2 and err.startswith("Usage: uwb [OPTIONS] COMMAND [ARGS]...\n\n  uwb: IR-UWB")
    assert "\\n" not in err and "\\x08" not in err and len(err.splitlines()) > 20


def test_bench_all_on_one_epoch_benches_what_can_run_and_reports_selfcal_not_run(uwb, tmp_path):
    log = tmp_path / "one.csv"  # `--algo all` failed outright: selfcal cannot run on one epoch, so nothing was benched
    log.write_bytes(b"".join((SIM / "walk.csv").read_bytes().splitlines(keepends=True)[:2]))
    report = tmp_path / "report.json"
    args = ("bench", log, "--site", SIM / "site.json", "--truth", SIM / "truth.csv", "--quiet")
    p = uwb(*args, "--algo", "all", "--json", report)
    why = "selfcal needs at least 20 ranges to an anchor; this log has at most 1"
    assert p.returncode == 0 and p.stderr.decode() == f"uwb: warning: selfcal not run: {why}\n"
    doc = json.loads(report.read_text())
    assert doc["not_run"] == [{"name": "selfcal", "reason": why}] and len(doc["methods"]) == 9
    assert "selfcal" not in {m["name"] for m in doc["methods"]} and list(doc)[-2:] == ["not_run", "metadata"]
    p = uwb(*args, "--algo", "all")
    rows = [r.split() for r in p.stdout.decode().splitlines() if r.startswith("selfcal")]  # a part a row, when
    # COLUMNS (set in the environment) stacks the table into parts
    assert p.returncode == 0 and rows[0][:3] == ["selfcal", "not", "run"], p.stdout.decode()
    assert all(set(r[3:] if i == 0 else r[1:]) == {"-"} for i, r in enumerate(rows)), p.stdout.decode()
    p = uwb(*args, "--algo", "ils,selfcal", "--fail-above", "rmse_m=5")  # a gate cannot pass for a method not run
    assert p.returncode == 3 and f"uwb: fail-above: selfcal: not run ({why}): rmse_m cannot be checked" in \
        p.stderr.decode()
    p = uwb(*args, "--algo", "selfcal")  # nothing could run: the one line, exit 1
    assert p.returncode == 1 and p.stderr.decode() == f"uwb: error: {why}\n" and not p.stdout


def test_bench_of_logs_where_selfcal_runs_on_the_first_only_tables_each_log(uwb, tmp_path):
    one = tmp_path / "one.csv"  # the per-log table took its columns from the first log: a KeyError traceback
    one.write_bytes(b"".join((SIM / "walk.csv").read_bytes().splitlines(keepends=True)[:2]))
    p = uwb("bench", SIM / "walk.csv", one, "--site", SIM / "site.json", "--truth", SIM / "truth.csv",
            "--algo", "selfcal,ils", "--quiet")
    assert p.returncode == 0, p.stderr.decode()
    table = [r.split() for r in p.stdout.decode().split("RMSE (m) per log")[1].splitlines() if r.strip()]
    assert table[0] == ["log", "selfcal", "ils"]
    rows = {r[0].rsplit("/", 1)[-1]: r[1:] for r in table[2:4]}
    assert rows["walk.csv"][0] != "-" and rows["one.csv"][:2] == ["not", "run"]
    two = tmp_path / "two.csv"  # not run on two logs: the pooled reason names both (it kept the last log's only)
    two.write_bytes(b"".join((SIM / "walk.csv").read_bytes().splitlines(keepends=True)[:3]))
    p = uwb("bench", SIM / "walk.csv", one, two, "--site", SIM / "site.json", "--truth", SIM / "truth.csv",
            "--algo", "selfcal,ils", "--quiet", "--json", tmp_path / "r.json")
    why = json.loads((tmp_path / "r.json").read_text())["pooled"]["not_run"]
    assert p.returncode == 0 and [w["name"] for w in why] == ["selfcal"], p.stderr.decode()
    assert why[0]["reason"].count("selfcal needs at least 20 ranges") == 2 and f"{one}: " in why[0]["reason"]


def test_plan_refuses_an_anchor_removed_or_added_twice(uwb):
    site = SIM / "site.json"  # `--remove A0 --remove A0` was one removal, two --add at one point two anchors there
    for args, message in ((("--remove", "A0", "--remove", "A0"), "Invalid value for '--remove': A0 given twice"),
                          (("--add", "5,8", "--add", "5.0,8"), "Invalid value for '--add': 5.0,8 given twice")):
        p = uwb("plan", "--site", site, *args)
        assert p.returncode == 2 and not p.stdout and p.stderr.decode().splitlines()[-1] == f"Error: {message}"
    p = uwb("plan", "--site", site, "--room", "10", "8", "--remove", "A0", "--add", "5,8.5", "--add", "5,7")
    assert p.returncode == 0, p.stderr.decode()
    p = uwb("plan", "--site", site, "--add", "5,8.004")  # on top of A2 (5, 8): its ranges twice, taken as a new anchor
    assert p.returncode == 2 and not p.stdout and p.stderr.decode().splitlines()[-1] == (
        "uwb: error: --add: 5.0,8.004 is where anchor A2 is (--remove A2 too, to move it)")
    p = uwb("plan", "--site", site, "--room", "10", "8", "--remove", "A2", "--add", "5,8")  # moving A2: allowed
    assert p.returncode == 0, p.stderr.decode()


def test_simulate_refuses_an_anchor_in_two_swaps(uwb, tmp_path):
    for swaps in (("A0,A1", "A0,A1"), ("A0,A1", "A1,A0"), ("A0,A1", "A1,A2")):  # a pair swapped twice: no swap in the
        p = uwb("simulate", "-d", tmp_path / "sim", "--swap", swaps[0], "--swap", swaps[1])  # log, exit 0
        assert p.returncode == 2 and not (tmp_path / "sim").exists()  # an option's value: a usage error
        assert p.stderr.decode().splitlines()[-1] == (f"Error: Invalid value for --swap: "
                                                      f"{'A0, A1' if swaps[1] != 'A1,A2' else 'A1'} in more than one "
                                                      "swap: each anchor at most once")


def test_a_warning_naming_a_file_is_one_line_too(uwb, tmp_path):
    text = (SIM / "walk.csv").read_text()
    cut = tmp_path / "cut\x1b[31m\n.csv"  # a warning's file name went out raw: two lines and a red terminal
    cut.write_text(text[:text.index("\n", 1200) - 2])  # cut inside its last number: a warning names the file
    p = uwb("localize", cut, "--site", SIM / "site.json", "--algo", "ils", "-o", tmp_path / "t.csv")
    assert p.returncode == 0 and b"\x1b" not in p.stderr
    assert [w for w in p.stderr.decode().splitlines() if w.startswith("uwb: warning:")][0].startswith(
        f"uwb: warning: {tmp_path}/cut\\x1b[31m\\n.csv: ")


def test_bench_reports_on_stdout_by_another_name_are_refused(uwb, tmp_path):
    args = ("bench", SIM / "walk.csv", "--site", SIM / "site.json", "--truth", SIM / "truth.csv", "--algo", "ils",
            "--quiet")  # `--json - --markdown /dev/stdout`: the JSON and the markdown on stdout, one after the other
    p = subprocess.run(f"{uwb_executable()} {' '.join(map(str, args))} --json - --markdown /dev/stdout > {tmp_path}/o",
                       shell=True, capture_output=True, timeout=60)
    assert p.returncode == 2 and (tmp_path / "o").read_bytes() == b""
    assert p.stderr.decode().endswith("--json and --markdown both write to stdout: give them different places\n")
    report = tmp_path / "r.md"  # `--markdown r.md > r.md`: the table went to the file the report then replaced
    p = subprocess.run(f"{uwb_executable()} {' '.join(map(str, args))} --markdown {report} > {report}", shell=True,
                       capture_output=True, timeout=60)
    assert p.returncode == 2 and report.read_bytes() == b""
    assert p.stderr.decode().endswith("the table and --markdown both write to stdout: give them different places\n")
    p = uwb(*args, "--json", "-", "--markdown", "/dev/null")  # the null device is nowhere: no clash
    assert p.returncode == 0 and p.stdout.startswith(b"{")


def test_bench_report_on_the_terminal_the_table_is_on_is_allowed(tmp_path):
    """``--json /dev/stderr`` with the table on stdout, both one terminal, was refused ("both write to stdout"):
    a terminal shows both documents, nothing is lost (a pipe or a file stays one place, the test above)."""
    import os
    import pty
    import threading

    primary, secondary = pty.openpty()
    seen = bytearray()

    def drain() -> None:
        while True:
            try:
                chunk = os.read(primary, 65536)
            except OSError:
                return
            if not chunk:
                return
            seen.extend(chunk)

    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    try:
        p = subprocess.run([uwb_executable(), "bench", SIM / "walk.csv", "--site", SIM / "site.json", "--truth",
                            SIM / "truth.csv", "--algo", "ils", "--quiet", "--json", "/dev/stderr"],
                           stdin=subprocess.DEVNULL, stdout=secondary, stderr=secondary, timeout=60)
    finally:
        os.close(secondary)
        reader.join(timeout=10)
        os.close(primary)
    assert p.returncode == 0, bytes(seen).decode(errors="replace")
    assert b'"methods"' in seen and b"RMSE" in seen

