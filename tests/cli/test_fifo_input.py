"""An MCAP log read from a FIFO (or ``<(...)``) on a site of more than 16 anchors: the first pass that finds the
anchors with a range must not eat the stream (before, it read the FIFO to its end, and the run then waited
forever for a second writer, writing no row)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading

import pytest

from tests.conftest import SAMPLES, run_uwb, uwb_executable

WALK_MCAP = SAMPLES / "sim" / "walk.mcap"


@pytest.mark.skipif(not hasattr(os, "mkfifo") or sys.platform == "win32", reason="FIFOs")
def test_an_mcap_fifo_on_a_large_site_is_read_once(tmp_path):
    site = json.loads((SAMPLES / "sim" / "site.json").read_text())
    site["anchors"].update({f"X{i}": [0.3 * i, 9 + 0.1 * i] for i in range(20)})  # 23 anchors, 3 of them ranging
    big = tmp_path / "big.json"
    big.write_text(json.dumps(site))
    fifo = tmp_path / "walk.mcap"
    os.mkfifo(fifo)

    def feed() -> None:
        with open(fifo, "wb") as out:
            out.write(WALK_MCAP.read_bytes())

    writer = threading.Thread(target=feed, daemon=True)
    writer.start()
    proc = run_uwb("localize", fifo, "--site", big, "--algo", "ils", timeout=60)
    writer.join(5)
    assert proc.returncode == 0, proc.stderr
    whole = run_uwb("localize", WALK_MCAP, "--site", big, "--algo", "ils")
    assert proc.stdout == whole.stdout and proc.stdout.count(b"\n") == 601


def test_survey_refuses_a_log_it_cannot_read_twice(tmp_path):
    """survey reads each log twice (anchor-anchor ranges, then the walk): from stdin the second read began inside
    the MCAP ("header must start with 't,tag', found '\\x00...uwb.AnchorRanges'"), from a FIFO it waited forever."""
    walk = (SAMPLES / "sim" / "walk.mcap").read_bytes()
    proc = run_uwb("survey", "-", "-q", input=walk)
    assert proc.returncode == 1
    assert proc.stderr.decode().strip() == ("uwb: error: <stdin>: a log is read twice (its anchor-anchor ranges, "
                                            "then its walk): give a file, not a pipe, a FIFO or a terminal")
    fifo = tmp_path / "walk.mcap"
    os.mkfifo(fifo)
    proc = run_uwb("survey", fifo, "-q", timeout=60)  # refused before it is opened: no writer needed
    assert proc.returncode == 1 and f"{fifo}: a log is read twice".encode() in proc.stderr


def test_survey_reads_stdin_that_is_a_file_twice():
    """`uwb survey - < walk.mcap`: stdin is a regular file, read a first time through /proc/self/fd/0
    (io/streams.reread_path, the rule localize's first pass uses): the same survey as from the path."""
    if not os.path.exists("/proc/self/fd/0"):
        pytest.skip("no /proc: stdin cannot be read twice")
    walk = SAMPLES / "sim" / "walk.mcap"
    fix = ["--fix", "A0=0,0", "--fix", "A1=10,0", "--fix", "A2=5,8"]
    whole = run_uwb("survey", walk, *fix, "-q")
    with open(walk, "rb") as stdin:
        proc = subprocess.run([uwb_executable(), "survey", "-", *fix, "-q"], stdin=stdin, capture_output=True,
                              timeout=120)
    assert whole.returncode == 0, whole.stderr
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == whole.stdout
