"""`uwb info -` of a track from stdin summarises it as from a file (before: "uwb info summarises a track's rows from
a file only (it reads it twice, stdin once): give its path"): stdin is read once, a copy kept for the track's rows
(uwbcli/io/spool.py), up to a bound that one warning names when a track is over it."""

from __future__ import annotations

import io
import json
import sys

import pytest

from tests.conftest import SAMPLES, run_uwb
from uwbcli.io.summary import summarise_file

SIM = SAMPLES / "sim"


@pytest.fixture(scope="module")
def tracks(tmp_path_factory):
    """A 100-epoch track of the sample walk, as MCAP and CSV."""
    d = tmp_path_factory.mktemp("tracks")
    log = d / "walk.csv"
    log.write_text("".join((SIM / "walk.csv").read_text().splitlines(keepends=True)[:101]))
    for fmt in ("mcap", "csv"):
        proc = run_uwb("localize", log, "--site", SIM / "site.json", "--algo", "ils", "-o", d / f"track.{fmt}")
        assert proc.returncode == 0, proc.stderr
    return d


@pytest.mark.parametrize("fmt", ["mcap", "csv"])
def test_a_track_on_a_pipe_is_summarised(tracks, fmt) -> None:
    path = tracks / f"track.{fmt}"
    from_file = json.loads(run_uwb("info", path, "--json").stdout)
    piped = run_uwb("info", "-", "--json", input=path.read_bytes())
    assert piped.returncode == 0, piped.stderr
    summary = json.loads(piped.stdout)
    assert summary["source"] == "<stdin>" and summary["track"] == from_file["track"]
    assert summary["track"]["rows"] == 100 and not summary.get("warnings")


def _stdin_summary(monkeypatch, data: bytes, limit: int) -> dict:
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BufferedReader(io.BytesIO(data))))
    return summarise_file("-", stdin_limit=limit)


def test_a_track_over_the_bound_says_so(tracks, monkeypatch) -> None:
    data = (tracks / "track.mcap").read_bytes()
    whole = _stdin_summary(monkeypatch, data, len(data))
    assert whole["track"]["rows"] == 100
    over = _stdin_summary(monkeypatch, data, len(data) - 1)
    assert "track" not in over and over["epochs"] == 0
    assert over["warnings"] == [f"<stdin>: a track (/uwb/track) on stdin whose rows uwb info cannot read a second "
                                f"time: it is over the {(len(data) - 1) / (1 << 20):g} MiB kept of stdin: give its "
                                "path"]


@pytest.mark.parametrize("log", ["walk.mcap", "walk.csv"])
def test_a_range_log_on_stdin_is_read_whole_whatever_the_bound(monkeypatch, log) -> None:
    """The copy is for a track only: a range log over the bound is summarised whole, without a word."""
    summary = _stdin_summary(monkeypatch, (SIM / log).read_bytes(), 1)
    assert summary["epochs"] == 600 and summary["source"] == "<stdin>" and not summary["warnings"]


@pytest.fixture
def copies(monkeypatch) -> list:
    """Every stdin copy `summarise_file` makes (uwbcli.io.spool's, watched)."""
    from contextlib import contextmanager

    from uwbcli.io import spool

    made, real = [], spool.stdin_copy

    @contextmanager
    def watched(limit: int):
        with real(limit) as copy:
            made.append(copy)
            yield copy

    monkeypatch.setattr(spool, "stdin_copy", watched)
    return made


def test_a_csv_track_on_stdin_is_not_copied(tracks, monkeypatch, copies) -> None:
    """Read once as a track, never again: before, copied whole to the spool for nothing."""
    head, *rows = (tracks / "track.csv").read_bytes().splitlines(keepends=True)
    data = head + b"".join(rows) * 20  # 130 kB
    assert _stdin_summary(monkeypatch, data, len(data))["track"]["rows"] == 2000
    assert [c.kept <= io.DEFAULT_BUFFER_SIZE for c in copies] == [True]  # what the peek at its header read


def test_stdin_from_a_regular_file_is_read_again_from_it(tracks, monkeypatch, copies) -> None:
    """`uwb info - < track.mcap`: the track's rows come from the file again (/proc/self/fd/0), not from a copy."""
    import os

    with open(tracks / "track.mcap", "rb") as f:
        saved = os.dup(0)
        os.dup2(f.fileno(), 0)
        try:
            monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(open(0, "rb", closefd=False)))
            summary = summarise_file("-")
        finally:
            os.dup2(saved, 0)
            os.close(saved)
    assert summary["track"]["rows"] == 100 and not summary["warnings"]
    assert [c.kept for c in copies] == [0]


def test_another_librarys_mcap_on_stdin_is_not_copied(monkeypatch, copies) -> None:
    """Only uwb writes /uwb/track: an MCAP whose header names another library (200 kB, no uwb topic) stops the copy
    at its header (before: copied whole)."""
    import random

    from mcap.writer import Writer

    noise = random.Random(7).randbytes(200_000)  # does not compress
    buf = io.BytesIO()
    w = Writer(buf)
    w.start(profile="", library="someone else")
    channel = w.register_channel("/camera", "raw", w.register_schema("Image", "raw", b""))
    for i in range(20):
        w.add_message(channel, log_time=i + 1, publish_time=0, data=noise[i * 10_000:(i + 1) * 10_000], sequence=i)
    w.finish()
    summary = _stdin_summary(monkeypatch, buf.getvalue(), 1 << 30)
    assert summary["epochs"] == 0 and summary["library"] == "someone else" and "track" not in summary
    assert [c.kept <= io.DEFAULT_BUFFER_SIZE for c in copies] == [True]
