"""Damaged and foreign MCAP files (issue 14, items 3, 4, 9's decompression bomb, 11's MCAP half).

The damaged files are written with the real ``mcap`` writer (small chunks), then bytes are flipped inside one
chunk's compressed data or its CRC, as a bad sector or a bad copy would.
"""

from __future__ import annotations

import io
import struct
import subprocess
import sys

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.conftest import SAMPLES, run_uwb
from uwbcli.errors import UwbError
from uwbcli.io import mcap_read
from uwbcli.io.epoch_fields import epoch_from_message
from uwbcli.io.rangelog import RangeLogInfo, iter_csv_epochs, iter_stream_epochs, read_range_log
from uwbcli.io.rangelog_write import mcap_range_log_writer

WALK = SAMPLES / "sim" / "walk.csv"


def _walk_mcap(per_chunk: int = 10) -> bytes:
    """The 600-epoch walk as an MCAP of 60 chunks of 10 epochs."""
    buf = io.BytesIO()
    with mcap_range_log_writer(buf) as writer:
        for i, e in enumerate(read_range_log(str(WALK))):
            writer.write(e)
            if (i + 1) % per_chunk == 0:
                writer.flush()
    return buf.getvalue()


def _chunks(data: bytes) -> list[tuple[int, int, int]]:
    """(record offset, CRC offset, compressed data offset) of every chunk record, in file order."""
    out, off = [], 8
    while off + 9 <= len(data):
        op = data[off]
        (length,) = struct.unpack_from("<Q", data, off + 1)
        if op == 0x0F:
            break
        if op == 0x06:
            body = off + 9
            (n,) = struct.unpack_from("<I", data, body + 28)
            out.append((off, body + 24, body + 28 + 4 + n + 8))
        off += 9 + length
    return out


def _flip(data: bytes, at: int) -> bytes:
    b = bytearray(data)
    b[at] ^= 0xFF
    return bytes(b)


def _read(data: bytes) -> tuple[list, RangeLogInfo]:
    info = RangeLogInfo("x.mcap")
    return list(iter_stream_epochs(io.BufferedReader(io.BytesIO(data)), "x.mcap", info)), info


def test_the_walk_file_has_60_chunks():
    assert len(_chunks(_walk_mcap())) == 60


@pytest.mark.parametrize("where", ["data", "crc"])
def test_one_bad_chunk_is_skipped_named_and_the_rest_is_read(where):
    data = _walk_mcap()
    chunk = _chunks(data)[3]  # chunk 4 of 60
    bad = _flip(data, chunk[2] + 20 if where == "data" else chunk[1])
    epochs, info = _read(bad)
    whole, _ = _read(data)
    assert len(epochs) == 590  # was 30 before: everything after the bad chunk was dropped
    assert [e.t for e in epochs] == [e.t for e in whole[:30] + whole[40:]]
    assert not info.mcap.truncated and info.mcap.complete and info.mcap.damaged
    [damage] = info.mcap.damage
    assert damage.chunk == 4 and damage.offset == chunk[0] and damage.lost == {"/uwb/ranges": 10}
    assert damage.start_ns == whole[30].log_time_ns and damage.end_ns == whole[39].log_time_ns
    [line] = info.warnings()
    assert line.startswith(f"x.mcap: damaged chunk 4 of 60 at byte {chunk[0]} (log time ")
    assert line.endswith("skipped, 10 epochs lost")
    if where == "crc":
        assert "CRC mismatch" in line


def test_first_chunk_damaged_channels_come_from_the_summary_or_are_reported():
    data = _walk_mcap()
    bad = _flip(data, _chunks(data)[0][1])  # chunk 1 holds the schema and channel records
    epochs, info = _read(bad)  # a file: the summary section names the channels again
    assert len(epochs) == 590 and info.mcap.orphans == 0
    pipe = io.BufferedReader(io.BytesIO(bad))
    pipe.seekable = lambda: False  # type: ignore[method-assign]
    info = RangeLogInfo("-")
    assert list(iter_stream_epochs(pipe, "-", info)) == []  # a pipe cannot reach them: said so, not silent
    assert info.mcap.orphans == 590 and "590 messages on channels whose channel record was lost" in \
        info.warnings()[1]


def test_cli_reports_corruption_as_corruption_and_truncation_apart(tmp_path):
    data = _walk_mcap()
    chunks = _chunks(data)
    bad = _flip(data, chunks[3][1])
    path = tmp_path / "bad.mcap"
    path.write_bytes(bad)
    r = run_uwb("convert", path, "-o", tmp_path / "out.csv")
    assert r.returncode == 0, r.stderr
    assert len((tmp_path / "out.csv").read_text().splitlines()) == 1 + 590
    assert b"uwb: warning: " + str(path).encode() + b": damaged chunk 4 of 60" in r.stderr
    r = run_uwb("info", path)
    assert r.returncode == 0 and b"damaged chunk 4 of 60" in r.stdout and b"cut short" not in r.stdout
    assert b"590 epochs" in r.stdout
    cut = tmp_path / "bad-and-cut.mcap"
    cut.write_bytes(bad[: chunks[50][0] + 30])  # damaged and then cut short by a crash: both said
    r = run_uwb("info", cut)
    assert b"damaged chunk 4" in r.stdout and b"cut short" in r.stdout and b"490 epochs" in r.stdout
    r = run_uwb("localize", path, "--site", SAMPLES / "sim" / "site.json", "--algo", "ils", "-o", tmp_path / "t.csv")
    assert r.returncode == 0 and b"damaged chunk 4 of 60" in r.stderr
    r = run_uwb("bench", path, "--site", SAMPLES / "sim" / "site.json", "--algo", "ils")
    assert b"damaged chunk 4 of 60" in r.stderr


# ---------------------------------------------------------------------------------------- decompression bomb


def _with_chunk(data: bytes, before: int, chunk_body: bytes) -> bytes:
    """``data`` with one more chunk record inserted before the chunk number ``before`` (0-based)."""
    at = _chunks(data)[before][0]
    return data[:at] + b"\x06" + struct.pack("<Q", len(chunk_body)) + chunk_body + data[at:]


def _chunk_body(declared: int, payload: bytes, compression: bytes = b"zstd") -> bytes:
    return (struct.pack("<QQQI", 0, 0, declared, 0) + struct.pack("<I", len(compression)) + compression
            + struct.pack("<Q", len(payload)) + payload)


def _zstd_zeros(n: int, content_size: bool) -> bytes:
    import zstandard

    cobj = zstandard.ZstdCompressor(write_content_size=content_size).compressobj(size=n if content_size else -1)
    block = bytes(1 << 20)
    parts = [cobj.compress(block) for _ in range(n >> 20)]
    parts.append(cobj.flush())
    return b"".join(parts)


def test_a_bomb_chunk_is_refused_before_decompressing(monkeypatch):
    calls = []
    real = mcap_read._decompress
    monkeypatch.setattr(mcap_read, "_decompress", lambda c, d, size: calls.append(size) or real(c, d, size))
    data = _with_chunk(_walk_mcap(), 2, _chunk_body(500_000_000, bytes(16_000)))
    epochs, info = _read(data)
    assert len(epochs) == 600 and 500_000_000 not in calls
    [damage] = info.mcap.damage
    assert damage.chunk == 3 and "over the 64 MiB limit" in damage.reason
    data = _with_chunk(_walk_mcap(), 2, _chunk_body(30 << 20, bytes(16_000)))  # under 64 MiB, 1966x its size
    epochs, info = _read(data)
    assert len(epochs) == 600 and "over 1024x" in info.mcap.damage[0].reason and (30 << 20) not in calls


def test_a_frame_claiming_more_than_its_chunk_is_bounded():
    frame = _zstd_zeros(64 << 20, content_size=True)  # the chunk says 1 KiB, its zstd frame 64 MiB
    epochs, info = _read(_with_chunk(_walk_mcap(), 2, _chunk_body(1024, frame)))
    assert len(epochs) == 600 and "zstd frame claims" in info.mcap.damage[0].reason
    frame = _zstd_zeros(64 << 20, content_size=False)  # no size in the frame: the output is capped
    epochs, info = _read(_with_chunk(_walk_mcap(), 2, _chunk_body(1024, frame)))
    assert len(epochs) == 600 and "does not decompress" in info.mcap.damage[0].reason


def test_reading_a_500_mb_bomb_keeps_memory_low(tmp_path):
    """A 16 KB chunk claiming (and, decompressed, really holding) 500 MB: read in a fresh process."""
    frame = _zstd_zeros(500 << 20, content_size=True)
    assert len(frame) < 64_000
    path = tmp_path / "bomb.mcap"
    path.write_bytes(_with_chunk(_walk_mcap(), 2, _chunk_body(500 << 20, frame)))
    # the peak RSS of this process alone: VmHWM (ru_maxrss keeps the parent's peak across fork + exec)
    code = ("import resource, sys\nfrom uwbcli.io.rangelog import RangeLogInfo, read_range_log\n"
            "info = RangeLogInfo('b')\nn = len(list(read_range_log(sys.argv[1], info)))\n"
            "try:\n    hwm = [int(x.split()[1]) for x in open('/proc/self/status') if x.startswith('VmHWM')][0]\n"
            "except OSError:\n    hwm = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss\n"
            "print(n, len(info.mcap.damage), hwm // 1024)")
    out = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, check=True, timeout=60)
    n, damaged, rss_mb = map(int, out.stdout.split())
    assert (n, damaged) == (600, 1) and rss_mb < 150, rss_mb  # before: 20 epochs, 527 MB; now 16 MB


# ------------------------------------------------------------------------------------------- foreign topics


def _foreign_mcap(with_uwb: bool = True) -> bytes:
    from mcap.writer import Writer

    buf = io.BytesIO()
    w = Writer(buf, chunk_size=4096)
    w.start(profile="ros2", library="someone else")
    image = w.register_schema("sensor_msgs/msg/Image", "ros2msg", b"uint32 height\n")
    cam = w.register_channel("/camera/image", "cdr", image)
    odd = w.register_channel("/notes", "json", 0)
    uwb = 0
    if with_uwb:
        ranges = w.register_schema("uwb.Ranges", "jsonschema", b"{}")
        uwb = w.register_channel("/uwb/ranges", "json", ranges)
    for i in range(20):
        w.add_message(cam, log_time=i, publish_time=i, data=b"\x00\x01\xff" * 10, sequence=i)
        w.add_message(odd, log_time=i, publish_time=i, data=b"{not json", sequence=i)
        if with_uwb:
            w.add_message(uwb, log_time=i, publish_time=i, sequence=i,
                          data=b'{"t": %d, "tag": "T0", "ranges": {"A0": 1.5}}' % i)
    w.finish()
    return buf.getvalue()


def test_foreign_topics_are_skipped_and_listed(tmp_path):
    epochs, info = _read(_foreign_mcap())
    assert len(epochs) == 20 and info.other_topics == {"/camera/image": 20, "/notes": 20}
    cam = info.mcap.topics["/camera/image"]
    assert (cam.schema, cam.schema_encoding, cam.message_encoding, cam.messages) == \
        ("sensor_msgs/msg/Image", "ros2msg", "cdr", 20)
    path = tmp_path / "mixed.mcap"
    path.write_bytes(_foreign_mcap())
    r = run_uwb("info", path)
    assert r.returncode == 0, r.stderr
    assert b"topic /camera/image: 20 messages (schema sensor_msgs/msg/Image, cdr): not uwb's, skipped" in r.stdout
    r = run_uwb("convert", path, "-o", "-")
    assert r.returncode == 0 and len(r.stdout.splitlines()) == 21


def test_a_file_with_no_uwb_topic_is_one_clear_error(tmp_path):
    path = tmp_path / "camera.mcap"
    path.write_bytes(_foreign_mcap(with_uwb=False))
    r = run_uwb("convert", path, "-o", tmp_path / "out.csv")
    assert r.returncode == 1 and not (tmp_path / "out.csv").exists()
    [line] = r.stderr.decode().splitlines()
    assert line == (f"uwb: error: {path}: not a uwb range log: no /uwb/ranges topic; its topics: /camera/image "
                    "(sensor_msgs/msg/Image, cdr, 20 messages), /notes (no schema, json, 20 messages)")
    r = run_uwb("info", path)  # info lists what the file holds
    assert r.returncode == 0 and b"topic /notes: 20 messages" in r.stdout


# ----------------------------------------------------------------------- the CSV reader's rules, in MCAP too


def _ranges_mcap(payloads: list[bytes]) -> bytes:
    from mcap.writer import Writer

    buf = io.BytesIO()
    w = Writer(buf)
    w.start(profile="", library="test")
    ch = w.register_channel("/uwb/ranges", "json", w.register_schema("uwb.Ranges", "jsonschema", b"{}"))
    for i, p in enumerate(payloads):
        w.add_message(ch, log_time=1_000_000_000 * (i + 1), publish_time=0, data=p, sequence=i)
    w.finish()
    return buf.getvalue()


GOOD = b'{"t": 1.0, "tag": "T0", "ranges": {"A0": 1.5}}'


@pytest.mark.parametrize("payload, expected", [
    (b'{"t": 1.0, "tag": "T0", "ranges": {"A0": -1.5}}', "ranges.A0: range -1.5 is negative"),
    (b'{"t": 1.0, "tag": "T0", "ranges": {"A0": Infinity}}', "ranges.A0: inf is not a finite number"),
    (b'{"t": 1.0, "tag": "T0", "ranges": {"A0": NaN}}', "ranges.A0: nan is not a finite number"),
    (b'{"t": 1.0, "tag": "T0", "ranges": {"A0": true}}', "ranges.A0: True is not a number"),
    (b'{"t": 1.0, "tag": "T0", "ranges": {"A0": "1.5"}}', "ranges.A0: '1.5' is not a number"),
    (b'{"t": 1.0, "tag": "", "ranges": {"A0": 1.5}}', "tag: empty tag"),
    (b'{"t": 1.0, "tag": 7, "ranges": {"A0": 1.5}}', "tag: 7 is not a string"),
    (b'{"t": NaN, "tag": "T0", "ranges": {}}', "t: nan is not a finite number"),
    (b'{"t": 1' + b"0" * 400 + b', "tag": "T0", "ranges": {}}', "t: " + "1" + "0" * 36 + "... is too large"),
    (b'{"t": 1.0, "tag": "T0", "ranges": {"raw": 1.5}}', "bad anchor id 'raw'"),
    (b'{"t": 1.0, "tag": "T0", "ranges": [1.5]}', "ranges: [1.5] is not an object of ranges"),
    (b'[1]', "not a uwb.Ranges message (a JSON list, not an object)"),
    (b'{"t": 1.0, "tag": "T0", "ranges": {"A0": 1.5}, "point": 3}', "point: 3 is not a string"),
])
def test_mcap_messages_are_checked_like_csv_rows(payload, expected):
    with pytest.raises(UwbError) as err:
        _read(_ranges_mcap([GOOD, payload]))
    assert str(err.value) == f"x.mcap: message 2 on /uwb/ranges (log time 2.000000000 s): {expected}"


def test_bad_mcap_range_into_convert_is_one_line_not_a_traceback(tmp_path):
    path = tmp_path / "nan.mcap"
    path.write_bytes(_ranges_mcap([GOOD, b'{"t": 2.0, "tag": "T0", "ranges": {"A0": NaN}}']))
    for out in ("y.mcap", "y.csv"):
        r = run_uwb("convert", path, "-o", tmp_path / out)
        [line] = r.stderr.decode().splitlines()
        assert r.returncode == 1 and "ranges.A0: nan is not a finite number" in line
        assert not (tmp_path / out).exists()


def test_writer_refuses_a_time_mcap_cannot_hold(tmp_path):
    r = run_uwb("convert", "-", "-o", tmp_path / "x.mcap", input=b"t,tag,A0,A1,A2\n2e10,T0,1,2,3\n")
    [line] = r.stderr.decode().splitlines()  # the reader refuses it first, naming the line (docs/reliability.md)
    assert r.returncode == 1 and line == "uwb: error: <stdin>:2: t: time 2e10 is out of range (|t| <= 1e+10 s)"
    from uwbcli.io.mcap_io import McapJsonWriter

    w = McapJsonWriter(io.BytesIO())
    with pytest.raises(UwbError, match="outside what MCAP can hold"):
        w.write("/uwb/ranges", "uwb.Ranges", {"t": 1}, log_time_ns=1 << 64)
    with pytest.raises(UwbError, match="cannot be written as JSON"):
        w.write("/uwb/ranges", "uwb.Ranges", {"t": float("nan")}, log_time_ns=1)


# ------------------------------------------------------------------------------------------------ properties

json_values = st.recursive(st.none() | st.booleans() | st.floats() | st.integers() | st.text(max_size=5),
                           lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=3), inner,
                                                                                          max_size=3), max_leaves=8)


def _accepts(fn) -> bool:
    try:
        fn()
    except UwbError:
        return False
    return True


@settings(max_examples=300, deadline=None)
@given(st.one_of(st.floats(), st.integers(min_value=-10**30, max_value=10**30)))
def test_mcap_and_csv_accept_the_same_ranges_and_times(x):
    for row, msg in ((f"1,T0,{x!r}", {"t": 1, "tag": "T0", "ranges": {"A0": x}}),
                     (f"{x!r},T0,1", {"t": x, "tag": "T0", "ranges": {"A0": 1}})):
        csv_ok = _accepts(lambda row=row: list(iter_csv_epochs(["t,tag,A0", row], "c")))
        assert csv_ok == _accepts(lambda msg=msg: epoch_from_message(msg, "m", "uwb.Ranges")), (row, msg)


@settings(max_examples=300, deadline=None)
@given(st.dictionaries(st.sampled_from(["t", "tag", "ranges", "point", "raw", "device"]), json_values) | json_values)
def test_any_json_message_is_an_epoch_or_one_uwb_error(msg):
    try:
        e = epoch_from_message(msg, "m", "uwb.Ranges")
    except UwbError:
        return
    assert e.tag.strip() and all(v >= 0 for v in e.ranges.values())
