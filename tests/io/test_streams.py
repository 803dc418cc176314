"""The output rule (uwbcli.io.streams.output_target, OutputFile) and the stop-signal deferral (uwbcli.io.stops)."""

from __future__ import annotations

import os
import signal
import stat

import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.conftest import SAMPLES
from uwbcli.errors import UwbError
from uwbcli.io import stops
from uwbcli.io.streams import OutputFile, open_binary_output, open_text_output, output_target, refuse_input_as_output


def test_kinds(tmp_path):
    assert output_target("-").kind == "stdout"
    assert output_target(str(tmp_path / "new.csv")).kind == "new"
    f = tmp_path / "f.csv"
    f.write_text("x")
    assert output_target(str(f)).kind == "replace" and output_target(str(f)).exists
    os.link(f, tmp_path / "g.csv")
    assert output_target(str(f)).kind == "linked"
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    assert output_target(str(fifo)).kind == "in_place"
    assert output_target("/dev/stdout").fd == 1 and output_target("/dev/stdout").kind == "in_place"
    assert output_target("/proc/self/fd/1").fd == 1
    link = tmp_path / "to-stdout"
    link.symlink_to("/dev/stdout")
    assert output_target(str(link)).fd == 1
    link2 = tmp_path / "to-f"
    link2.symlink_to("f.csv")
    assert output_target(str(link2)).target == str(f)


def test_errors(tmp_path):
    with pytest.raises(UwbError, match="is a directory"):
        output_target(str(tmp_path))
    with pytest.raises(UwbError, match="no such directory"):
        output_target(str(tmp_path / "nope" / "x.csv"))
    loop = tmp_path / "loop"
    loop.symlink_to("loop")
    with pytest.raises(UwbError, match="symbolic links"):
        output_target(str(loop))
    ro = tmp_path / "ro.csv"
    ro.write_text("keep")
    ro.chmod(0o444)  # refused by its mode bits, as root too (root's access(W_OK) is always true)
    with pytest.raises(UwbError, match="read-only"):
        output_target(str(ro))
    ro.chmod(0o644)
    assert output_target(str(ro)).kind == "replace"


def test_read_only_output_is_kept_even_as_root(uwb, tmp_path):
    """`chmod 444` keeps a file (the red team's ninth round: as root, localize replaced it, exit 0)."""
    keep = tmp_path / "keep.csv"
    keep.write_text("notes\n")
    keep.chmod(0o444)
    r = uwb("localize", SAMPLES / "sim" / "walk.csv", "--site", SAMPLES / "sim" / "site.json", "--algo", "ils",
            "-o", keep)
    assert r.returncode == 1
    assert r.stderr.decode().strip() == f"uwb: error: {keep}: permission denied (the file is read-only)"
    assert keep.read_text() == "notes\n"


def test_failed_block_leaves_the_path_alone(tmp_path):
    for kind in ("replace", "linked"):
        f = tmp_path / f"{kind}.csv"
        f.write_text("keep\n")
        if kind == "linked":
            os.link(f, tmp_path / "other")
        with pytest.raises(UwbError), open_text_output(str(f)) as out:
            out.write("half")
            raise UwbError("bad input")
        assert f.read_text() == "keep\n"
    assert not list(tmp_path.glob(".uwb-*"))


def test_interrupt_commits_only_with_keep_partial(tmp_path):
    f = tmp_path / "t.csv"
    f.write_text("keep\n")
    with pytest.raises(KeyboardInterrupt), open_text_output(str(f)) as out:
        out.write("row\n")
        raise stops.Stopped(signal.SIGTERM)
    assert f.read_text() == "keep\n"
    with pytest.raises(KeyboardInterrupt), open_text_output(str(f), keep_partial=True) as out:
        out.write("header\nrow\n")
        raise stops.Stopped(signal.SIGTERM)
    assert f.read_text() == "header\nrow\n" and not list(tmp_path.glob(".uwb-*"))


def test_record_style_commit_then_in_place(tmp_path):
    """OutputFile.commit gives the name, then writes go on in place (a live recording); a hard link too."""
    f = tmp_path / "rec.bin"
    f.write_bytes(b"old")
    os.link(f, tmp_path / "alias.bin")
    f.chmod(0o640)
    out = OutputFile(str(f))
    out.handle.write(b"abc")
    assert f.read_bytes() == b"old"
    out.commit()
    out.handle.write(b"def")
    out.handle.flush()
    assert f.read_bytes() == b"abcdef" == (tmp_path / "alias.bin").read_bytes()
    assert out.handle.tell() == 6
    out.close()
    assert stat.S_IMODE(f.stat().st_mode) == 0o640 and not list(tmp_path.glob(".uwb-*"))


def test_new_file_gets_the_umask_mode(tmp_path):
    f = tmp_path / "new.bin"
    with open_binary_output(str(f)) as out:
        out.write(b"x")
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(f.stat().st_mode) == 0o666 & ~mask


def test_refuse_input_as_output(tmp_path):
    a = tmp_path / "a.csv"
    a.write_text("x")
    os.link(a, tmp_path / "b.csv")
    refuse_input_as_output(str(tmp_path / "new.csv"), [str(a)])
    refuse_input_as_output(str(a), [None, str(tmp_path / "missing")])
    with pytest.raises(UwbError, match="is the input"):
        refuse_input_as_output(str(tmp_path / "b.csv"), [str(a)])
    with pytest.raises(UwbError, match="is the input"):
        refuse_input_as_output(str(tmp_path / "." / "a.csv"), ["-", str(a)])


def test_writing_defers_a_signal_to_the_end_of_the_block():
    stops._Writing.pending = None
    stops._received.clear()
    old = signal.signal(signal.SIGUSR1, stops._handler)
    try:
        done = []
        with pytest.raises(stops.Stopped) as caught:
            with stops.writing():
                stops._handler(signal.SIGTERM, None)  # as the signal would call it
                done.append("write finished")
        assert done == ["write finished"] and caught.value.signum == signal.SIGTERM
        assert caught.value.exit_code == 143
        with pytest.raises(stops.Stopped):  # a second signal while a write is stuck: at once
            with stops.writing():
                stops._handler(signal.SIGINT, None)
                stops._handler(signal.SIGINT, None)
                done.append("not reached")
        assert "not reached" not in done
    finally:
        signal.signal(signal.SIGUSR1, old)
        stops._Writing.pending = None
        stops._Writing.depth = 0
        stops._received.clear()


@given(st.text(alphabet="ab/.-", min_size=1, max_size=12))
def test_output_target_never_raises_anything_but_uwb_error(name):
    try:
        output_target(name if name != "-" else "x")
    except UwbError:
        pass
