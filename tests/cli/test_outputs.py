"""Issue 14 items 1, 2, 6 as real processes: what `-o` does to what is at the path, stop signals and EPIPE in a
live pipeline, and never overwriting the user's data (an input named as output, an existing recording)."""

from __future__ import annotations

import csv
import io
import os
import select
import signal
import stat
import subprocess
import threading
import time
from pathlib import Path

import pytest

from tests.conftest import SAMPLES, run_uwb, uwb_executable
from uwbcli.io.mcap_io import McapReadState, iter_mcap_messages

WALK = SAMPLES / "sim" / "walk.csv"
SITE = SAMPLES / "sim" / "site.json"
CAPTURE = SAMPLES / "captures" / "trek1000_tag_t0.txt"
LINES = WALK.read_text().splitlines(keepends=True)  # a header and 600 epochs


def localize(out: Path | str, *extra: str, log: Path | str = WALK) -> subprocess.CompletedProcess:
    return run_uwb("localize", log, "--site", SITE, "--algo", "ils", "-o", out, *extra)


def rows(path: Path) -> list[list[str]]:
    text = path.read_text()
    assert text.endswith("\n"), "the last line is complete"
    return list(csv.reader(io.StringIO(text)))


# -- item 1: the one rule of every writer ------------------------------------------------------------------
def test_fifo_is_written_in_place_not_replaced(tmp_path):
    fifo = tmp_path / "out.csv"
    os.mkfifo(fifo)
    got: list[bytes] = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_bytes()))
    reader.start()
    r = localize(fifo)
    reader.join(30)
    assert r.returncode == 0, r.stderr
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)  # still a FIFO, not a regular file
    assert got and got[0].count(b"\n") == 601
    assert not list(tmp_path.glob(".uwb-*"))


def test_character_device_stays_one(tmp_path):
    """`-o /dev/null` writes into the device (no temp file + rename onto it). Tried on a null device made in
    tmp_path (root), never on the machine's /dev/null: a regression would replace it for everyone."""
    null = tmp_path / "null"
    try:
        os.mknod(null, stat.S_IFCHR | 0o666, os.makedev(1, 3))
    except (PermissionError, OSError):
        pytest.skip("cannot make a character device here (not root)")
    r = localize(null)
    assert r.returncode == 0, r.stderr
    assert stat.S_ISCHR(os.lstat(null).st_mode) and not list(tmp_path.glob(".uwb-*"))
    link = tmp_path / "out.csv"
    link.symlink_to(null)
    assert localize(link).returncode == 0 and stat.S_ISCHR(os.lstat(null).st_mode) and link.is_symlink()


def test_dev_stdout_is_this_process_stdout():
    r = localize("/dev/stdout")
    assert r.returncode == 0, r.stderr
    assert r.stdout.count(b"\n") == 601 and r.stdout.startswith(b"t,tag,x,y")


def test_symlink_is_followed_and_stays_a_link(tmp_path):
    target = tmp_path / "real" / "track.csv"
    target.parent.mkdir()
    target.write_text("old\n")
    link = tmp_path / "track.csv"
    link.symlink_to(target)
    dangling = tmp_path / "new.csv"
    dangling.symlink_to(tmp_path / "real" / "new-target.csv")
    for path in (link, dangling):
        r = localize(path)
        assert r.returncode == 0, r.stderr
        assert path.is_symlink()
    assert len(rows(target)) == 601 and len(rows(tmp_path / "real" / "new-target.csv")) == 601
    assert not list(tmp_path.rglob(".uwb-*"))


def test_mode_and_hard_links_are_kept(tmp_path):
    out = tmp_path / "track.csv"
    out.write_text("old\n")
    out.chmod(0o640)
    other = tmp_path / "other-name.csv"
    os.link(out, other)
    inode = out.stat().st_ino
    r = localize(out)
    assert r.returncode == 0, r.stderr
    assert out.stat().st_ino == inode and out.stat().st_nlink == 2  # the same file, both names
    assert len(rows(other)) == 601 and stat.S_IMODE(out.stat().st_mode) == 0o640
    single = tmp_path / "single.csv"
    single.write_text("old\n")
    single.chmod(0o600)
    assert localize(single, "--format", "csv").returncode == 0
    assert stat.S_IMODE(single.stat().st_mode) == 0o600 and len(rows(single)) == 601


def test_hard_linked_file_is_untouched_by_a_failed_run(tmp_path):
    out = tmp_path / "track.csv"
    out.write_text("old\n")
    os.link(out, tmp_path / "link.csv")
    bad = tmp_path / "bad.csv"
    bad.write_text("".join(LINES[:50]) + "not,a,number,row,x\n")
    r = localize(out, log=bad)
    assert r.returncode == 1
    assert out.read_text() == "old\n" and not list(tmp_path.glob(".uwb-*"))


def test_record_follows_symlinks_and_writes_fifos_in_place(tmp_path):
    target = tmp_path / "real.mcap"
    link = tmp_path / "rec.mcap"
    link.symlink_to(target)
    r = run_uwb("record", "--input", CAPTURE, "-o", link)
    assert r.returncode == 0, r.stderr
    assert link.is_symlink() and target.stat().st_size > 0
    fifo = tmp_path / "fifo.mcap"
    os.mkfifo(fifo)
    got: list[bytes] = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_bytes()))
    reader.start()
    r = run_uwb("record", "--input", CAPTURE, "-o", fifo)
    reader.join(30)
    assert r.returncode == 0, r.stderr
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode) and got
    state = McapReadState()
    msgs = list(iter_mcap_messages(io.BytesIO(got[0]), "fifo", state))
    assert state.complete and sum(m.topic == "/uwb/ranges" for m in msgs) > 0


# -- item 6: never overwrite the user's data ---------------------------------------------------------------
def test_output_that_is_an_input_is_refused(tmp_path):
    log = tmp_path / "walk.csv"
    log.write_bytes(WALK.read_bytes())
    alias = tmp_path / "alias.csv"
    os.link(log, alias)
    site = tmp_path / "site.json"
    site.write_bytes(SITE.read_bytes())
    before = log.read_bytes()
    cases = [
        ("localize", str(log), "--site", str(site), "--algo", "ils", "-o", str(log)),
        ("localize", str(log), "--site", str(site), "--algo", "ils", "-o", str(alias)),  # same inode
        ("localize", str(log), "--site", str(site), "--algo", "ils", "-o", str(site)),
        ("convert", str(log), "-o", str(tmp_path / "." / "walk.csv")),
        ("calibrate", str(log), "--site", str(site), "-o", str(log)),
        ("bench", str(log), "--site", str(site), "--algo", "ils", "--json", str(log)),
        ("record", "--input", str(log), "-o", str(log), "--force"),
    ]
    for args in cases:
        r = run_uwb(*args)
        err = r.stderr.decode()
        assert r.returncode == 1, (args, err)
        assert err.count("\n") == 1 and "is the input" in err and "uwb: error:" in err, (args, err)
    assert log.read_bytes() == before and site.read_bytes() == SITE.read_bytes()


def test_record_refuses_an_existing_recording_without_force(tmp_path):
    out = tmp_path / "walk.mcap"
    assert run_uwb("record", "--input", CAPTURE, "-o", out).returncode == 0
    before = out.read_bytes()
    r = run_uwb("record", "--input", CAPTURE, "--count", "3", "-o", out)
    err = r.stderr.decode()
    assert r.returncode == 1 and str(out) in err and "--force" in err and err.count("\n") == 1
    assert out.read_bytes() == before
    # a bad option: the existing recording is not touched (even with --force, as no epoch was kept)
    r = run_uwb("record", "--input", CAPTURE, "--format", "rtls", "--force", "-o", out)
    assert r.returncode == 1 and out.read_bytes() == before
    r = run_uwb("record", "--input", CAPTURE, "--count", "3", "--force", "-o", out)
    assert r.returncode == 0 and out.read_bytes() != before


# -- item 2: stop signals and EPIPE in a live pipeline -----------------------------------------------------
def _start_live(out: str, algo: str = "ils", *extra: str) -> subprocess.Popen:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    env["PYTHONFAULTHANDLER"] = "1"  # a process that hangs is sent SIGABRT and shows where (see _wait_stopped)
    return subprocess.Popen([uwb_executable(), "localize", "-", "--site", str(SITE), "--algo", algo, "-o", out,
                             *extra], stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env,
                            preexec_fn=_interactive_signals)


def _interactive_signals() -> None:
    """The child starts with the stop signals at their defaults, as from an interactive shell. A test run started
    in the background of a script (`.ci/run &`) ignores SIGINT, one under `nohup` SIGHUP; its children inherit
    that, and uwb rightly keeps an ignored stop signal ignored: the SIGINT (three clean-clone runs) and the
    SIGHUP case (a clean clone run under nohup) then waited forever."""
    for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(signum, signal.SIG_DFL)


def _wait_rows(directory: Path, n: int, timeout: float = 60) -> None:
    """Until the output's temporary file holds n complete lines (a live run flushes each row)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for part in directory.glob(".uwb-*.part"):
            if part.read_bytes().count(b"\n") >= n:
                return
        time.sleep(0.05)
    pytest.fail(f"no {n} rows in {directory} after {timeout} s")


def _wait_stopped(proc: subprocess.Popen, timeout: float = 30) -> bytes:
    """The stopped process's stderr; if it has not ended after ``timeout`` s, its threads' stacks (faulthandler
    on SIGABRT) in the failure."""
    try:
        proc.wait(timeout=timeout)  # stdin still open (communicate would close it: an end of input)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGABRT)
        _, err = proc.communicate(timeout=30)
        pytest.fail(f"still running {timeout} s after the stop signal; its stacks:\n{err.decode(errors='replace')}")
    _, err = proc.communicate(timeout=30)
    return err


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143), (signal.SIGHUP, 129)])
def test_stop_signal_keeps_the_rows_so_far(tmp_path, sig, code):
    out = tmp_path / "track.csv"
    out.write_text("an older track\n")
    proc = _start_live(str(out))
    assert proc.stdin is not None
    proc.stdin.write("".join(LINES[:101]).encode())
    proc.stdin.flush()
    _wait_rows(tmp_path, 101)  # the header and 100 rows
    proc.send_signal(sig)
    err = _wait_stopped(proc)  # stdin stays open: the stop, not an end of input, ends the run
    assert proc.returncode == code, err
    text = err.decode()
    assert "uwb: localize ils: 100 epochs" in text and f"stopped by {sig.name}" in text
    assert "Traceback" not in text and "Fatal" not in text
    got = rows(out)
    assert got[0][:4] == ["t", "tag", "x", "y"] and len(got) == 101
    assert not list(tmp_path.glob(".uwb-*"))  # no temporary file left


def _wait_drained(pipe: object, timeout: float = 60) -> None:
    """Until the child has read every byte written to its stdin pipe (FIONREAD on the write end)."""
    import fcntl
    import struct
    import termios

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        left = struct.unpack("i", fcntl.ioctl(pipe.fileno(), termios.FIONREAD, b"\0\0\0\0"))[0]  # type: ignore[attr-defined]
        if left == 0:
            return
        time.sleep(0.05)
    pytest.fail(f"stdin not read after {timeout} s")


@pytest.mark.parametrize(("name", "fmt"), [("track.csv", "csv"), ("track.mcap", "mcap"), ("bag.mcap", "ros2")])
def test_stop_before_any_row_leaves_the_old_output(tmp_path, name, fmt):
    """--smooth writes no row until the log ends: a stop before then leaves what was at the path (a CSV header
    only, an empty MCAP or an empty bag replaced it), no temporary file, and says so (hostile-input item 2)."""
    out = tmp_path / name
    out.write_bytes(b"an older track\n")
    proc = _start_live(str(out), "ekf-c", "--smooth", "--format", fmt)
    assert proc.stdin is not None
    proc.stdin.write("".join(LINES[:101]).encode())
    proc.stdin.flush()
    _wait_drained(proc.stdin)  # read by the run (stdin open: the log goes on, so no row is written yet)
    time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)
    err = _wait_stopped(proc).decode()
    assert proc.returncode == 143, err
    assert out.read_bytes() == b"an older track\n", err
    assert f"no row yet, {out} left as it was" in err and "Traceback" not in err
    assert not list(tmp_path.glob(".uwb-*"))


@pytest.fixture(scope="module")
def long_walk(tmp_path_factory) -> Path:
    """6,000 epochs: more than one block of rows (4,096) from a file, so a stop can come between two blocks."""
    folder = tmp_path_factory.mktemp("long")
    r = run_uwb("simulate", "-d", folder, "--duration", "600", "--log-format", "csv", "--seed", "1")
    assert r.returncode == 0, r.stderr
    return folder / "walk.csv"


@pytest.fixture(scope="module")
def long_walk_bag(long_walk, tmp_path_factory) -> Path:
    """The 6,000 epochs as a ROS 2 bag FOLDER (MCAP storage): a directory, a file log like the CSV."""
    pytest.importorskip("rosbags")
    from tests.io.ros_bags import write_range_bag

    with open(long_walk, newline="") as f:
        table = list(csv.reader(f))
    epochs = [(float(r[0]), r[1], {a: float(v) for a, v in zip(table[0][2:], r[2:]) if v}) for r in table[1:]]
    bag = tmp_path_factory.mktemp("bag") / "walk"
    write_range_bag(bag, "mcap", epochs)
    return bag


@pytest.mark.parametrize("log_kind", ["csv", "bag folder"])
@pytest.mark.parametrize("earlier", [True, False])
def test_stop_after_rows_from_a_file_never_replaces_an_earlier_track(tmp_path, long_walk, earlier, log_kind,
                                                                     request):
    """A log that is a file (a ROS 2 bag folder too) can be read again: a stop after the first block keeps an
    earlier track as it was (it was replaced by the rows so far: a bag folder counted as a live stream); with
    no earlier track the rows so far are kept, as in a live run."""
    out = tmp_path / "track.csv"
    if earlier:
        out.write_bytes(b"an earlier track\n")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    env["UWB_NO_JIT"] = "1"  # plain Python: the 6,000 epochs take seconds, time for the stop between blocks
    site = long_walk.parent / "site.json"
    log = long_walk if log_kind == "csv" else request.getfixturevalue("long_walk_bag")
    proc = subprocess.Popen([uwb_executable(), "localize", str(log), "--site", str(site), "--algo", "ekf",
                             "-o", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env,
                            preexec_fn=_interactive_signals)
    deadline = time.monotonic() + 120
    while not any(p.stat().st_size > 100_000 for p in tmp_path.glob(".uwb-*.part")):  # the first block written
        assert proc.poll() is None and time.monotonic() < deadline, "no block written before the end"
        time.sleep(0.01)
    proc.send_signal(signal.SIGINT)
    err = _wait_stopped(proc, 120).decode()
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    if earlier:
        assert out.read_bytes() == b"an earlier track\n", err
        assert f"{out} left as it was: the log is a file" in err
    else:
        assert 4097 <= len(rows(out)) < 6001 and "the rows so far are kept" in err
    assert not list(tmp_path.glob(".uwb-*"))


@pytest.mark.parametrize("name", ["/dev/stdout", "/dev/fd/1", "/proc/self/fd/1"])
def test_stop_with_dev_stdout_into_a_file_keeps_and_closes_the_rows(tmp_path, long_walk, name):
    """`-o /dev/stdout > track.mcap` writes in place, as `-o -` does: a stop keeps the rows and closes the MCAP
    (before: "/dev/stdout left as it was" though the rows were there, and no MCAP summary: a cut file)."""
    out = tmp_path / "track.mcap"
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    env["UWB_NO_JIT"] = "1"
    site = long_walk.parent / "site.json"
    with open(out, "wb") as sink:
        proc = subprocess.Popen([uwb_executable(), "localize", str(long_walk), "--site", str(site), "--algo", "ekf",
                                 "-o", name, "--format", "mcap"], stdout=sink, stderr=subprocess.PIPE, env=env,
                                preexec_fn=_interactive_signals)
        deadline = time.monotonic() + 120
        while out.stat().st_size < 100_000:  # the first block written
            assert proc.poll() is None and time.monotonic() < deadline, "no block written before the end"
            time.sleep(0.01)
        proc.send_signal(signal.SIGINT)
        err = _wait_stopped(proc, 120).decode()
    assert proc.returncode == 130 and "the rows so far are kept" in err, err
    state = McapReadState()
    with open(out, "rb") as f:
        tracked = sum(m.topic == "/uwb/track" for m in iter_mcap_messages(f, str(out), state))
    assert state.complete and 4096 <= tracked < 6000, (tracked, err)


def test_stop_signal_closes_an_mcap_track(tmp_path):
    out = tmp_path / "track.mcap"
    proc = _start_live(str(out))
    assert proc.stdin is not None
    proc.stdin.write("".join(LINES[:51]).encode())
    sent = 50
    deadline = time.monotonic() + 60
    while not any(p.stat().st_size > 2000 for p in tmp_path.glob(".uwb-*.part")):  # flushed about once a second
        assert time.monotonic() < deadline, "no MCAP chunk written"
        proc.stdin.write(LINES[sent + 1].encode())  # a live board: one epoch at a time
        proc.stdin.flush()
        sent += 1
        time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 143, err
    state = McapReadState()
    with open(out, "rb") as f:
        msgs = list(iter_mcap_messages(f, str(out), state))
    assert state.complete and 50 <= sum(m.topic == "/uwb/track" for m in msgs) <= sent


def test_sigterm_on_other_commands_leaves_no_temporary_file(tmp_path):
    """A writer that does not keep partial output (simulate) leaves the path as it was, exit 143."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    proc = subprocess.Popen([uwb_executable(), "bench", "--simulate", "--duration", "600", "--repeat", "20",
                             "--json", str(tmp_path / "r.json")], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            env=env)
    time.sleep(2.0)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert b"Traceback" not in err and not list(tmp_path.iterdir())


@pytest.mark.parametrize("algo", ["ils", "ekf-c"])
def test_epipe_in_a_live_pipeline_exits_0_quietly(algo):
    """`record -o - | localize - -o - | head -5`: reading 5 lines then closing stdout; more input arrives."""
    proc = _start_live("-", algo)
    assert proc.stdin is not None and proc.stdout is not None and proc.stderr is not None
    proc.stdin.write("".join(LINES[:50]).encode())
    proc.stdin.flush()
    got = b""
    while got.count(b"\n") < 5:
        ready, _, _ = select.select([proc.stdout], [], [], 60)
        assert ready, "no rows"
        got += os.read(proc.stdout.fileno(), 4096)
    proc.stdout.close()  # `head -5` has its lines
    for line in LINES[50:]:
        try:
            proc.stdin.write(line.encode())
            proc.stdin.flush()
        except BrokenPipeError:
            break
        if proc.poll() is not None:
            break
        time.sleep(0.002)
    try:
        proc.stdin.close()
    except BrokenPipeError:
        pass
    proc.wait(60)
    err = proc.stderr.read().decode()
    assert proc.returncode == 0, err
    assert "Fatal Python error" not in err and "Traceback" not in err and "uwb: error" not in err


@pytest.mark.parametrize("args", [
    ("localize", str(WALK), "--site", str(SITE), "--algo", "ils"),
    ("convert", str(WALK)),
    ("simulate", "-o", "-", "--log-format", "csv"),
])
def test_epipe_exits_0_for_every_writer(args):
    """`uwb ... | head -1`: stdout closed after the first line; exit 0, no error line (click alone says 1)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    proc = subprocess.Popen([uwb_executable(), *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    assert proc.stdout is not None
    proc.stdout.readline()
    proc.stdout.close()
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    assert b"Traceback" not in err and b"uwb: error" not in err and b"Exception ignored" not in err


_BENCH = ("bench", str(WALK), "--site", str(SITE), "--truth", str(SAMPLES / "sim" / "truth.csv"), "--algo", "ils",
          "-q")


@pytest.mark.parametrize("args", [
    ("plan", "--site", str(SITE), "-o", "-"),
    ("plan", "--site", str(SITE), "--json", "-"),
    ("survey", str(SAMPLES / "sim" / "walk.mcap"), "--fix", "A0=0,0", "--fix", "A1=10,0", "--fix", "A2=5,8", "-q",
     "-o", "-"),
    ("calibrate", "--from-walk", str(WALK), "--site", str(SITE), "-q", "-o", "-"),
    (*_BENCH, "--json", "-"),
    (*_BENCH, "--markdown", "-"),
    (*_BENCH, "--mcap", "-"),
])
def test_epipe_before_the_first_byte_exits_0(args):
    """The reader is gone before the command writes (`uwb plan -o - | head -c 8` on a map larger than the pipe
    holds): exit 0 and no error line, as localize and convert (plan said `uwb: error: -: cannot write the map:
    Broken pipe`, exit 1: its own OSError handler caught the EPIPE)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    read, write = os.pipe()
    os.close(read)  # no reader from the start: the first write is EPIPE, whatever the output's size
    try:
        proc = subprocess.run([uwb_executable(), *args], stdout=write, stderr=subprocess.PIPE, env=env, timeout=120)
    finally:
        os.close(write)
    assert proc.returncode == 0, proc.stderr
    assert b"Traceback" not in proc.stderr and b"uwb: error" not in proc.stderr, proc.stderr


def test_survey_and_plan_refuse_an_input_as_output(tmp_path):
    """Issue 14: survey and plan make the output == input check of the other writers, before reading."""
    site = tmp_path / "site.json"
    site.write_bytes(SITE.read_bytes())
    log = tmp_path / "walk.mcap"
    log.write_bytes((SAMPLES / "sim" / "walk.mcap").read_bytes())
    cases = [
        ("survey", str(log), "-o", str(log)),
        ("survey", str(log), "--site", str(site), "-o", str(site)),
        ("plan", "--site", str(site), "--json", str(site)),
        ("plan", "--site", str(site), "-o", str(site)),
    ]
    for args in cases:
        r = run_uwb(*args)
        err = r.stderr.decode()
        assert r.returncode == 1, (args, err)
        assert err.count("\n") == 1 and "is the input" in err and "uwb: error:" in err, (args, err)
    assert site.read_bytes() == SITE.read_bytes()
    assert log.read_bytes() == (SAMPLES / "sim" / "walk.mcap").read_bytes()


def test_plan_json_and_map_go_through_the_output_rule(tmp_path):
    """plan's --json and -o keep a symlink and write the target (no open(path, 'w') of their own)."""
    target = tmp_path / "real.json"
    target.write_text("old\n")
    link = tmp_path / "link.json"
    link.symlink_to(target)
    r = run_uwb("plan", "--site", SITE, "--room", "10", "8", "--cell", "1", "--json", str(link))
    assert r.returncode == 0, r.stderr.decode()
    assert link.is_symlink() and '"summary"' in target.read_text()
    pytest.importorskip("matplotlib")
    png = tmp_path / "map.png"
    r = run_uwb("plan", "--site", SITE, "--room", "10", "8", "--cell", "1", "-o", str(png))
    assert r.returncode == 0, r.stderr.decode()
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(tmp_path.glob(".uwb-*"))


@pytest.mark.parametrize("args", [
    ["bench", "{log}", "--site", SITE, "--truth", SAMPLES / "sim" / "truth.csv", "--json", "{out}"],
    ["bench", "{log}", "--site", SITE, "--truth", SAMPLES / "sim" / "truth.csv", "--markdown", "{out}"],
    ["calibrate", "--from-walk", "{log}", "--site", SITE, "-o", "{out}"],
    ["survey", "{log}", "--site", SITE, "-o", "{out}"],
    ["convert", "{log}", "-o", "{out}"],
], ids=["bench-json", "bench-markdown", "calibrate-from-walk", "survey", "convert"])
def test_an_output_in_a_missing_folder_is_refused_before_the_work(tmp_path, args):
    """hostile-input item 12: bench --json and calibrate --from-walk found a missing output folder only after all
    the work (11-14 s on a long log). Now before any input is read: given a log that cannot be read at all, the one
    error is the output's, not the log's."""
    log = tmp_path / "walk.csv"
    log.write_text("not a range log\n")
    out = tmp_path / "missing" / "out.json"
    r = run_uwb(*[str(a).format(log=log, out=out) for a in args])
    assert r.returncode == 1 and r.stderr.decode().splitlines() == [f"uwb: error: {out}: no such directory"]
