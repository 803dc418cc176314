"""What a terminal gets: binary MCAP refused (exit 2), tables that fit 80 columns, a progress bar only there.

Each test runs the installed `uwb` with stdout or stderr on a pseudo-terminal (tests.conftest.run_uwb_tty)."""

from __future__ import annotations

import json
import re

import pytest

from tests.conftest import SAMPLES, run_uwb, run_uwb_tty

SIM = SAMPLES / "sim"
REFUSED = b"uwb: error: refusing to write binary MCAP to a terminal; use -o FILE or a pipe"
BOX = "─━│┃┏┓┗┛┡┩└┘├┤┼╇"
ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")


def screen_text(screen: bytes) -> str:
    """What the terminal shows: colours and cursor moves removed, LF line ends."""
    return ANSI.sub("", screen.decode()).replace("\r\n", "\n")


@pytest.mark.parametrize("args", [
    ("convert", str(SIM / "walk.csv"), "--format", "mcap"),
    ("convert", str(SIM / "walk.csv"), "-o", "/dev/stdout", "--format", "mcap"),
    ("localize", str(SIM / "walk.csv"), "--site", str(SIM / "site.json"), "--algo", "ils", "--format", "mcap"),
    ("simulate", "--duration", "2", "-o", "-", "--log-format", "mcap"),
    ("record", "--input", str(SAMPLES / "captures" / "trek1000_tag_t0.txt"), "-o", "-"),
], ids=["convert", "convert-dev-stdout", "localize", "simulate", "record"])
def test_binary_to_a_terminal_is_refused(args, tmp_path):
    rc, screen, err = run_uwb_tty(*args, cwd=tmp_path)
    assert rc == 2, (screen, err)
    assert err.strip().splitlines()[-1] == REFUSED
    assert b"MCAP0" not in screen


def test_binary_to_a_terminal_named_by_its_path_is_refused():
    import os
    import pty

    master, slave = pty.openpty()
    try:
        p = run_uwb("convert", str(SIM / "walk.csv"), "--format", "mcap", "-o", os.ttyname(slave))
    finally:
        os.close(master)
        os.close(slave)
    assert p.returncode == 2 and p.stderr.strip() == REFUSED


def test_binary_to_a_pipe_and_text_to_a_terminal_still_work(tmp_path):
    piped = run_uwb("convert", str(SIM / "walk.csv"), "--format", "mcap")
    assert piped.returncode == 0 and piped.stdout.startswith(b"\x89MCAP0")
    rc, screen, err = run_uwb_tty("localize", str(SIM / "walk.csv"), "--site", str(SIM / "site.json"),
                                  "--algo", "ils")
    assert rc == 0, err
    assert screen.startswith(b"t,tag,x,y")


def _bench(*extra: str) -> list[str]:
    return ["bench", str(SIM / "walk.csv"), "--site", str(SIM / "site.json"), "--truth", str(SIM / "truth.csv"),
            "--algo", "ils,ds,dsrm,ils-c,ekf-c,ckf-c", "--repeat", "1", *extra]


@pytest.fixture(scope="module")
def bench_doc() -> dict:
    """The JSON of the bench the table tests show (`_bench("--json", "-")`), run once for the module."""
    p = run_uwb(*_bench("--json", "-"))
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout)


def test_bench_table_fits_80_columns_on_a_terminal(bench_doc):
    rc, screen, err = run_uwb_tty(*_bench(), columns=80)
    assert rc == 0, err
    text = screen_text(screen)
    lines = text.splitlines()
    assert max(len(x) for x in lines) <= 80
    assert "..." not in text and "…" not in text  # nothing cut
    parts = re.search(r"\(1/(\d)\)", text)  # stacked: the columns did not fit side by side, every part shown
    assert parts is not None and int(parts[1]) >= 2
    assert all(f"({k}/{parts[1]})" in text for k in range(1, int(parts[1]) + 1))
    # every figure is there in full: the max error of every row, as the JSON has it
    for m in bench_doc["methods"]:
        if m["max_m"] is not None:  # ds has no ok fix on the 3-anchor sample walk (the mirror test): "-"
            assert f"{m['max_m']:.3f}" in text
        assert m["name"] in text


def test_bench_table_in_a_pipe_is_plain_ascii():
    p = run_uwb(*_bench())
    assert p.returncode == 0
    text = p.stdout.decode()
    assert text.isascii() and not any(c in text for c in BOX)
    header = text.splitlines()[2]
    assert header.split()[:3] == ["method", "epochs", "fix"]
    narrow = run_uwb(*_bench(), env={"COLUMNS": "80"}).stdout.decode()
    assert max(len(x) for x in narrow.splitlines() if not x.startswith(("600 of", "uwb bench"))) <= 80


@pytest.mark.parametrize("style", ["tsv", "markdown", "json"])
def test_table_formats_for_scripts(style, bench_doc):
    p = run_uwb(*_bench("--table", style))
    assert p.returncode == 0, p.stderr
    out = p.stdout.decode()
    doc = bench_doc
    names = [m["name"] for m in doc["methods"]]
    if style == "tsv":
        rows = [r.split("\t") for r in out.splitlines()]
        assert rows[0][0] == "method" and [r[0] for r in rows[1:]] == names
        assert len({len(r) for r in rows}) == 1
    elif style == "markdown":
        assert out.splitlines()[2].startswith("| method |")
        assert out.splitlines()[3].startswith("|---|---:|")
    else:
        rows = json.loads(out)
        assert [r["method"] for r in rows] == names
        assert [r["max m"] for r in rows] == [None if m["max_m"] is None else round(m["max_m"], 3)
                                              for m in doc["methods"]]


def test_calibrate_table_fits_and_goes_to_stderr(tmp_path):
    logs, site = [str(SIM / "calibration" / "calibration.csv")], SIM / "site.json"
    rc, screen, out = run_uwb_tty("calibrate", *logs, "--site", str(site), "-o", str(tmp_path / "cal.json"),
                                  stdout_tty=False, stderr_tty=True, columns=80)
    assert rc == 0, screen
    text = screen_text(screen)
    assert max(len(x) for x in text.splitlines()) <= 80
    assert "T0-A0" in text and "…" not in text and "-..." not in text
    p = run_uwb("calibrate", *logs, "--site", str(site), "-o", str(tmp_path / "cal2.json"), "--table", "tsv")
    rows = [r.split("\t") for r in p.stderr.decode().splitlines() if "\t" in r]
    assert rows[0][:3] == ["channel", "dSF", "sd(dSF)"] and rows[1][0].startswith("T0-")


def test_progress_bar_on_a_terminal_only():
    args = ("bench", "--monte-carlo", "3", "--duration", "5", "--algo", "ils,ekf-c", "--repeat", "1")
    rc, screen, out = run_uwb_tty(*args, stdout_tty=False, stderr_tty=True)
    assert rc == 0, screen
    assert b"uwb bench" in screen and b"ETA" in screen and b"3/3" in screen
    piped = run_uwb(*args)
    assert piped.returncode == 0
    lines = piped.stderr.decode().splitlines()
    assert "ETA" not in piped.stderr.decode() and b"\x1b[" not in piped.stderr
    assert [x for x in lines if x.startswith("uwb bench: run")] == [
        f"uwb bench: run {k}/3 (seed {k - 1}) done" for k in (1, 2, 3)]
    quiet_tty = run_uwb_tty(*args, "--quiet", stdout_tty=False, stderr_tty=True)
    assert b"ETA" not in quiet_tty[1]
    assert run_uwb(*args, "--quiet").stderr == b""


def test_bench_says_how_many_runs_were_timed():
    p = run_uwb(*_bench("--repeat", "2"))
    lines = [x for x in p.stderr.decode().splitlines() if x.startswith("uwb bench: ")]
    assert lines == [f"uwb bench: {n}: 2 timed runs" + x.split("runs")[1] for n, x in
                     zip(["ils", "ds", "dsrm", "ils-c", "ekf-c", "ckf-c"], lines)]
    assert "median of 2 run(s)" in p.stdout.decode()


@pytest.fixture(scope="module")
def survey_sim(tmp_path_factory: pytest.TempPathFactory) -> list[str]:
    """A 20 s walk among 4 anchors with anchor-anchor reports: what `uwb survey` reads."""
    d = tmp_path_factory.mktemp("survey")
    p = run_uwb("simulate", "-d", d, "--anchors", "4", "--layout", "corners", "--duration", "20",
                "--anchor-ranges", "0.1", "--log-format", "mcap")
    assert p.returncode == 0, p.stderr
    return [str(d / "walk.mcap"), str(d / "anchor_ranges.mcap")]


SOLVES = {"localize-selfcal": ("uwb localize: selfcal", "localize", str(SIM / "walk.csv"), "--site",
                               str(SIM / "site.json"), "--algo", "selfcal"),
          "calibrate-from-walk": ("uwb calibrate: selfcal", "calibrate", "--from-walk", str(SIM / "walk.csv"),
                                  "--site", str(SIM / "site.json")),
          "survey": ("uwb survey", "survey")}
FINAL_FRAME = re.compile(r"100% \d+:\d\d:\d\d ETA \d+:\d\d:\d\d")  # done: elapsed, remaining 0:00:00
A_BAR = re.compile(r"━+.* \d+% \d+:\d\d:\d\d ETA (\d+:\d\d:\d\d|-:--:--)")


@pytest.mark.parametrize("case", list(SOLVES))
def test_one_long_solve_shows_a_bar_with_eta_on_a_terminal_only(case, survey_sim):
    """selfcal and the survey report their weighted stages: a bar with percentage, stage, elapsed time and
    remaining time on a terminal, while it runs (cleared after); nothing new in a pipe or with --quiet."""
    name, *args = SOLVES[case]
    if case == "survey":
        args = [*args, *survey_sim]
    rc, screen, out = run_uwb_tty(*args, stdout_tty=False, stderr_tty=True)
    assert rc == 0, screen
    text = screen_text(screen)
    frames = [f for f in re.split(r"[\r\n]", text) if f.startswith(name)]
    assert any(A_BAR.search(f) for f in frames), frames
    assert any(FINAL_FRAME.search(f) for f in frames), frames
    stages = {f.split(" ━")[0].strip() for f in frames}
    # the bar names the pass and its stage; which stages are caught depends on the 10 Hz refresh (the LM rounds
    # of this walk take tens of milliseconds since issue 18, and selfcal's start holds a process's first scipy
    # imports since its fifth round), so any named stage of the plan will do
    wants = (f"{name}: walk: ",) if case == "survey" else (f"{name}: start", f"{name}: channels: ", f"{name}: track: ")
    assert any(s.startswith(wants) for s in stages), stages
    assert out.startswith(b"t,tag,x,y" if case == "localize-selfcal" else b"{")  # stdout untouched by the bar
    piped = run_uwb(*args)
    assert piped.returncode == 0 and piped.stdout == out  # the same numbers with and without the bar
    err = piped.stderr.decode()
    assert "ETA" not in err and "━" not in err and "\x1b[" not in err and not any(w in err for w in wants)
    rc, screen, _ = run_uwb_tty(*args, "--quiet", stdout_tty=False, stderr_tty=True)
    assert rc == 0 and "ETA" not in screen_text(screen) and not A_BAR.search(screen_text(screen))


def test_info_tables_and_their_script_forms():
    log = str(SAMPLES / "lias" / "dynamic-ranges.csv")
    text = run_uwb("info", log).stdout.decode()
    assert text.isascii() and not any(c in text for c in BOX)
    lines = text.splitlines()
    assert lines[1].split() == ["tag", "epochs", "rate", "Hz", "gaps", "gap", ">", "s", "longest", "gap", "s"]
    summary = json.loads(run_uwb("info", log, "--json").stdout)
    doc = json.loads(run_uwb("info", log, "--table", "json").stdout)
    assert [r["tag"] for r in doc["tags"]] == list(summary["tags"])
    assert [r["ranges"] for r in doc["anchors"]] == [a["ranges"] for a in summary["anchors"].values()]
    tsv = run_uwb("info", log, "--table", "tsv").stdout.decode().split("\n\n")
    assert len(tsv) == 2 and tsv[1].startswith("anchor\tranges\tmin m\tmax m\n")


def test_plan_suggestions_are_a_table():
    p = run_uwb("plan", "--site", str(SAMPLES / "lias" / "site.json"), "--suggest", "2", "--table", "tsv")
    assert p.returncode == 0, p.stderr
    rows = [r.split("\t") for r in p.stdout.decode().splitlines() if "\t" in r]
    assert rows[0] == ["suggest", "anchor", "at", "mean CRLB m", "no fix %"] and [r[0] for r in rows[1:]] == ["1", "2"]
    both = run_uwb("plan", "--site", str(SAMPLES / "lias" / "site.json"), "--suggest", "1", "--json", "-")
    assert json.loads(both.stdout)["suggestions"][0]["label"] == "N1"  # the table went to stderr
    assert "suggest" in both.stderr.decode()
