"""An MCAP log read from a FIFO (or ``<(...)``) on a site of more than 16 anchors: the first pass that finds the
anchors with a range must not eat the stream (before, it read the FIFO to its end, and the run then waited
forever for a second writer, writing no row)."""

from __future__ import annotations

import json
import os
import sys
import threading

import pytest

from tests.conftest import SAMPLES, run_uwb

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
                                            "then its walk): give a file, not stdin, a pipe or a FIFO")
    fifo = tmp_path / "walk.mcap"
    os.mkfifo(fifo)
    proc = run_uwb("survey", fifo, "-q", timeout=60)  # refused before it is opened: no writer needed
    assert proc.returncode == 1 and f"{fifo}: a log is read twice".encode() in proc.stderr
