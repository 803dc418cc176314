"""A stop signal to the process group of a `uwb localize --jobs 2` on several logs (hostile-input item 3): the
workers stop quietly (no traceback, no "Fatal Python error"), leave no ``.part`` file and no orphan process,
and the exit code is the signal's. The logs are FIFOs fed a few epochs and kept open, so both workers are inside
their unit (their output's temporary file open) when the signal comes."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

from tests.conftest import SAMPLES, uwb_executable

SIM = SAMPLES / "sim"
LINES = (SIM / "walk.csv").read_text().splitlines(keepends=True)


def _children(pid: int) -> set[int]:
    found: set[int] = set()
    for task in Path(f"/proc/{pid}/task").iterdir():
        text = (task / "children").read_text().split()
        found.update(int(p) for p in text)
    return found


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def _session() -> None:  # a new process group (as a shell job), the stop signals at their defaults
    os.setpgid(0, 0)
    for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(signum, signal.SIG_DFL)


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_stop_to_the_group_with_jobs_leaves_nothing_behind(tmp_path, sig, code):
    fifos = [tmp_path / "a.csv", tmp_path / "b.csv"]
    for fifo in fifos:
        os.mkfifo(fifo)
    out = tmp_path / "out"
    out.mkdir()
    (out / "a.csv").write_text("an older track\n")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    proc = subprocess.Popen([uwb_executable(), "localize", *map(str, fifos), "--site", str(SIM / "site.json"),
                             "--algo", "ils", "-o", f"{out}/", "--jobs", "2"], stderr=subprocess.PIPE, env=env,
                            preexec_fn=_session)
    writers = []
    try:
        for fifo in fifos:  # blocks until the worker opens its log
            w = open(fifo, "w")
            w.write("".join(LINES[:21]))
            w.flush()
            writers.append(w)
        deadline = time.monotonic() + 60
        while len(list(out.glob(".uwb-*.part"))) < 2:  # both units inside their output
            assert time.monotonic() < deadline and proc.poll() is None, "the workers never opened their outputs"
            time.sleep(0.05)
        workers = _children(proc.pid)
        assert workers
        os.killpg(proc.pid, sig)
        _, err = proc.communicate(timeout=60)
    finally:
        for w in writers:
            try:
                w.close()
            except BrokenPipeError:
                pass
        if proc.poll() is None:
            proc.kill()
    text = err.decode()
    assert proc.returncode == code, text
    assert text == f"uwb: interrupted ({sig.name})\n"
    assert not list(out.glob(".uwb-*")), "a temporary file left"
    assert (out / "a.csv").read_text() == "an older track\n"  # a stopped unit leaves its output as it was
    deadline = time.monotonic() + 10
    while any(_alive(p) for p in workers):
        assert time.monotonic() < deadline, "worker processes left running"
        time.sleep(0.05)
