"""Range logs: CSV and MCAP round trips, validation, pipes, truncated files."""

from __future__ import annotations

import io
import subprocess

import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.conftest import SAMPLES, examples, run_uwb, uwb_executable
from uwbcli.errors import UwbError
from uwbcli.io.mcap_io import McapReadState
from uwbcli.io.rangelog import RangeLogInfo, iter_csv_epochs, iter_stream_epochs, read_range_log
from uwbcli.io.rangelog_write import CsvRangeLogWriter, mcap_range_log_writer
from uwbcli.model import Epoch

ANCHORS = ["A0", "A1", "A2", "A3"]

finite_range = st.floats(min_value=0.0, max_value=500.0, allow_nan=False, allow_infinity=False)
epoch_strategy = st.builds(
    Epoch,
    t=st.floats(min_value=-1e10, max_value=1e10, allow_nan=False, allow_infinity=False),
    tag=st.text(alphabet="T0123456789abcXYZ_-", min_size=1, max_size=6),
    ranges=st.dictionaries(st.sampled_from(ANCHORS), finite_range, max_size=4),
    point=st.one_of(st.none(), st.sampled_from(["P01", "P02", "S01_T0"])),
    raw=st.one_of(st.none(), st.text(alphabet=st.characters(blacklist_categories=("Cs",),
                                                           blacklist_characters="\x00\r\n"), min_size=1, max_size=70)),
)


def _csv_text(epochs: list[Epoch]) -> str:
    out = io.StringIO()
    writer = CsvRangeLogWriter(out, ANCHORS, with_point=True, with_raw=True)
    for e in epochs:
        writer.write(e)
    return out.getvalue()


def _mcap_bytes(epochs: list[Epoch], flush_every: int = 0) -> bytes:
    buf = io.BytesIO()
    with mcap_range_log_writer(buf) as writer:
        for i, e in enumerate(epochs):
            writer.write(e)
            if flush_every and (i + 1) % flush_every == 0:
                writer.flush()
    return buf.getvalue()


def _same(a: Epoch, b: Epoch) -> bool:
    return (a.t, a.tag, a.ranges, a.point, a.raw) == (b.t, b.tag, b.ranges, b.point, b.raw)


@examples(60)
@given(st.lists(epoch_strategy, max_size=20))
def test_csv_and_mcap_round_trip_every_value_exactly(epochs):
    text = _csv_text(epochs)
    from_csv = list(iter_csv_epochs(io.StringIO(text, newline=""), "mem.csv"))
    assert len(from_csv) == len(epochs)
    assert all(_same(a, b) for a, b in zip(epochs, from_csv))
    stream = io.BufferedReader(io.BytesIO(_mcap_bytes(from_csv)))
    from_mcap = list(iter_stream_epochs(stream, "mem.mcap"))
    assert all(_same(a, b) for a, b in zip(epochs, from_mcap))
    assert _csv_text(from_mcap) == text


def test_sample_csv_and_mcap_hold_the_same_epochs():
    a = list(read_range_log(str(SAMPLES / "sim" / "walk.csv")))
    b = list(read_range_log(str(SAMPLES / "sim" / "walk.mcap")))
    assert len(a) == 600 and all(_same(x, y) for x, y in zip(a, b))


def test_mcap_carries_library_schemas_and_summary():
    from mcap.reader import make_reader

    with open(SAMPLES / "sim" / "walk.mcap", "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
    assert header.library.startswith("uwbcli ")
    assert summary.statistics.message_count == 600
    assert all(s.encoding == "jsonschema" and s.data for s in summary.schemas.values())
    assert all(c.schema_id != 0 for c in summary.channels.values())


def test_truncated_mcap_yields_every_complete_chunk():
    epochs = list(read_range_log(str(SAMPLES / "sim" / "walk.csv")))
    data = _mcap_bytes(epochs, flush_every=100)  # six chunks of 100 epochs
    whole = list(iter_stream_epochs(io.BufferedReader(io.BytesIO(data)), "x.mcap"))
    assert len(whole) == 600
    for cut in range(len(data) // 7, len(data), len(data) // 7):
        state = RangeLogInfo("cut.mcap")
        got = list(iter_stream_epochs(io.BufferedReader(io.BytesIO(data[:cut])), "cut.mcap", state))
        assert len(got) % 100 == 0 and len(got) >= 100 * ((cut * 6) // len(data)) - 100
        assert state.mcap.truncated or len(got) == 600  # a cut in the summary section loses no message
        assert all(_same(a, b) for a, b in zip(epochs, got))


def test_truncated_file_through_the_cli(tmp_path):
    epochs = list(read_range_log(str(SAMPLES / "sim" / "walk.csv")))
    data = _mcap_bytes(epochs, flush_every=100)
    cut = tmp_path / "crash.mcap"
    cut.write_bytes(data[: int(len(data) * 0.75)])
    result = run_uwb("convert", cut, "-o", tmp_path / "out.csv")
    assert result.returncode == 0, result.stderr
    rows = (tmp_path / "out.csv").read_text().splitlines()
    assert len(rows) - 1 in (300, 400, 500) and b"cut short" in result.stderr


def test_mcap_streams_through_a_real_os_pipe_between_two_processes(tmp_path):
    exe = uwb_executable()
    producer = subprocess.Popen([exe, "convert", str(SAMPLES / "sim" / "walk.csv"), "-o", "-", "--format", "mcap"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    consumer = subprocess.Popen([exe, "convert", "-", "-o", "-"], stdin=producer.stdout,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    producer.stdout.close()
    out, err = consumer.communicate(timeout=60)
    producer.wait(timeout=60)
    assert producer.returncode == 0 and consumer.returncode == 0, err
    assert out.decode() == (SAMPLES / "sim" / "walk.csv").read_text()


def test_stdin_may_be_csv_too():
    data = (SAMPLES / "sim" / "walk.csv").read_bytes()
    result = run_uwb("info", "-", "--json", input=data)
    assert result.returncode == 0 and b'"epochs": 600' in result.stdout


@pytest.mark.parametrize("body, where", [
    ("t,tag,A0,A1,A2\n1.0,T0,1,2,x\n", "<stdin>:2: A2: 'x' is not a number"),
    ("t,tag,A0,A1,A2\n1.0,T0,1,2\n", "<stdin>:2: has 4 fields, the header has 5"),
    ("t,tag,A0,A1,A2\n1.0,T0,1,2,3\n2.0,,1,2,3\n", "<stdin>:3: tag: empty tag"),
    ("t,tag,A0,A1,A2\n1.0,T0,1,-2,3\n", "<stdin>:2: A1: range -2 is negative"),
    ("t,tag,A0,A1,A2\nnan,T0,1,2,3\n", "<stdin>:2: t: 'nan' is not a finite number"),
    ("time,tag,A0\n", "<stdin>:1: header must start with 't,tag'"),
    ("t,tag,A0,A0\n", "<stdin>:1: anchor column 'A0' appears twice"),
    ("t,tag\n", "<stdin>:1: header names no anchor column"),
    ("", "<stdin>: empty file"),
])
def test_malformed_csv_gives_one_line_and_exit_1(body, where):
    result = run_uwb("convert", "-", "-o", "-", "--format", "mcap", input=body.encode())
    assert result.returncode == 1
    lines = result.stderr.decode().strip().splitlines()
    assert len(lines) == 1 and where in lines[0], lines
    assert b"Traceback" not in result.stderr


def test_missing_file_and_not_mcap(tmp_path):
    result = run_uwb("info", tmp_path / "nope.csv")
    assert result.returncode == 1 and b"nope.csv: no such file" in result.stderr
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"\x89MCAP0\r\n" + b"\xff" * 40)
    result = run_uwb("info", junk)
    # not a file cut short but garbage: a record claiming 2^64 bytes is damage, reported as such (issue 14)
    assert result.returncode == 0 and b"damaged record at byte 8" in result.stdout


def test_mcap_message_that_is_not_a_range_epoch(tmp_path):
    from uwbcli.io.mcap_io import McapJsonWriter
    from uwbcli.io.schemas import RANGES_SCHEMA_NAME, TOPIC_RANGES

    buf = io.BytesIO()
    writer = McapJsonWriter(buf)
    writer.write(TOPIC_RANGES, RANGES_SCHEMA_NAME, {"t": 1.0, "ranges": {}}, log_time_ns=1)
    writer.finish()
    with pytest.raises(UwbError, match=r"message 1 on /uwb/ranges \(log time 0.000000001 s\): not a uwb.Ranges "
                                       "message: no 'tag'"):
        list(iter_stream_epochs(io.BufferedReader(io.BytesIO(buf.getvalue())), "bad.mcap"))


def test_read_state_reports_complete_file():
    info = RangeLogInfo("x")
    list(read_range_log(str(SAMPLES / "sim" / "walk.mcap"), info))
    assert info.mcap.complete and not info.mcap.truncated and isinstance(info.mcap, McapReadState)
