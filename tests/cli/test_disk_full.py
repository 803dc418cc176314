"""A full disk while writing (real processes): one `uwb: error:` line naming the output, exit 1, and what was at
the path is kept, a hard-linked output included. The disk is filled by the process's file size limit
(RLIMIT_FSIZE: a write past it fails with EFBIG, as ENOSPC does on a full disk) or by /dev/full (ENOSPC)."""

from __future__ import annotations

import os
import resource
import signal
import subprocess
import sys

import pytest

from tests.conftest import SAMPLES, run_uwb, uwb_executable

WALK = SAMPLES / "sim" / "walk.csv"
SITE = SAMPLES / "sim" / "site.json"
LIMIT = 4_000  # bytes: the sample walk's track is 40 kB as CSV, 95 kB as MCAP, 9 kB as TUM

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="RLIMIT_FSIZE and /dev/full: Linux")


def _small_disk() -> None:
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # the write then fails with EFBIG instead of killing
    resource.setrlimit(resource.RLIMIT_FSIZE, (LIMIT, LIMIT))


def uwb_on_small_disk(*args: object, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([uwb_executable(), *map(str, args)], capture_output=True, cwd=cwd, timeout=120,
                          preexec_fn=_small_disk)


def one_error(proc: subprocess.CompletedProcess) -> str:
    err = proc.stderr.decode()
    assert proc.returncode == 1, err
    assert "Traceback" not in err, err
    lines = [ln for ln in err.splitlines() if ln.startswith("uwb: error:")]
    assert len(lines) == 1, err
    return lines[0]


@pytest.mark.parametrize("name", ["track.csv", "track.mcap", "track.tum"])
def test_a_full_disk_is_one_line_and_the_old_output_is_kept(tmp_path, name):
    out = tmp_path / name
    out.write_bytes(b"the user's earlier track\n")
    line = one_error(uwb_on_small_disk("localize", WALK, "--site", SITE, "--algo", "ils", "-o", out))
    assert line == f"uwb: error: {out}: cannot write: File too large (the output is not written; what was at " \
                   "the path is kept)"
    assert out.read_bytes() == b"the user's earlier track\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == [name]  # no .uwb-*.part left


def test_convert_and_simulate_on_a_full_disk(tmp_path):
    line = one_error(uwb_on_small_disk("convert", WALK, "-o", tmp_path / "walk.mcap"))
    assert f"{tmp_path / 'walk.mcap'}: cannot write: File too large" in line
    line = one_error(uwb_on_small_disk("simulate", "-d", tmp_path / "sim"))
    assert "cannot write: File too large" in line
    assert not (tmp_path / "walk.mcap").exists()
    assert not [p for p in (tmp_path / "sim").iterdir() if p.name.endswith(".part")]


def test_stdout_on_a_full_disk(tmp_path):
    for args in (["info", WALK], ["localize", WALK, "--site", SITE, "--algo", "ils"]):
        with open("/dev/full", "wb") as full:
            proc = subprocess.run([uwb_executable(), *map(str, args)], stdout=full, stderr=subprocess.PIPE,
                                  timeout=120)
        assert one_error(proc) in ("uwb: error: cannot write: No space left on device",
                                   "uwb: error: <stdout>: cannot write: No space left on device")


def test_a_full_special_file_is_named(tmp_path):
    """An output written in place (a device) names itself, for bench's four outputs too (the close's error had no
    file name: a bare 'cannot write')."""
    line = one_error(run_uwb("localize", WALK, "--site", SITE, "--algo", "ils", "-o", "/dev/full"))
    assert line == "uwb: error: /dev/full: cannot write: No space left on device"
    line = one_error(run_uwb("bench", WALK, "--site", SITE, "--truth", WALK.parent / "truth.csv", "--algo", "ils",
                             "--json", "/dev/full", "-q"))
    assert line == "uwb: error: /dev/full: cannot write: No space left on device"


def test_a_hard_linked_output_keeps_its_content_when_the_copy_finds_no_room(tmp_path):
    """The copy into a hard-linked output reserves its new size first: a full disk raises before any old byte is
    overwritten (before, the file was emptied and then half-written: both links lost the old track)."""
    old, new = tmp_path / "track.csv", tmp_path / "new.part"
    old.write_bytes(b"old row\n" * 1000)  # 8 kB
    os.link(old, tmp_path / "link.csv")
    new.write_bytes(b"new row\n" * 5000)  # 40 kB: past the limit
    code = f"from uwbcli.io.diskfull import copy_into\ncopy_into({str(new)!r}, {str(old)!r})"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, timeout=60, preexec_fn=_small_disk)
    assert proc.returncode == 1 and b"File too large" in proc.stderr
    assert old.read_bytes() == b"old row\n" * 1000
    assert (tmp_path / "link.csv").read_bytes() == b"old row\n" * 1000


def test_a_hard_linked_output_is_replaced_in_place_when_there_is_room(tmp_path):
    out = tmp_path / "track.csv"
    out.write_bytes(b"x" * 100_000)  # longer than the new track: the copy cuts it to the new length
    os.link(out, tmp_path / "link.csv")
    proc = run_uwb("localize", WALK, "--site", SITE, "--algo", "ils", "-o", out)
    assert proc.returncode == 0, proc.stderr
    text = (tmp_path / "link.csv").read_text()
    assert text.startswith("t,tag,x,y") and text.endswith("\n") and "x" * 10 not in text
    assert out.stat().st_ino == (tmp_path / "link.csv").stat().st_ino


def test_record_on_a_full_disk_stops_in_one_line(tmp_path):
    out = tmp_path / "walk.mcap"
    line = one_error(uwb_on_small_disk("record", "--input", SAMPLES / "captures" / "trek1000_tag_t0.txt",
                                       "-o", out, "-q"))
    assert line.startswith(f"uwb: error: {out}: cannot write: File too large: the recording stopped; ")
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".part")]
