"""MCAP range logs as RangeTable chunks (issue 18): ``iter_mcap_range_tables`` gives, chunk for chunk, exactly
``RangeTable.from_epochs`` over the per-epoch reader ``iter_mcap_epochs``: the values, the sequence numbers, the
anchor columns (every anchor seen so far), the errors (every epoch before a bad message first) and the
reader's state (damage, truncation, topics), on real recordings, simulated logs, odd messages and damaged
bytes."""

from __future__ import annotations

import io
import json
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.conftest import SAMPLES, examples, run_uwb
from tests.io.test_fuzz_readers import WALK_MCAP, damaged, edits
from uwbcli.errors import UwbError
from uwbcli.io.mcap_chunks import decode_payloads, iter_mcap_range_tables
from uwbcli.io.mcap_read import McapReadState, iter_mcap_payloads
from uwbcli.io.rangelog import RangeLogInfo, iter_mcap_epochs
from uwbcli.io.schemas import RANGES_SCHEMA, RANGES_SCHEMA_NAME, TOPIC_RANGES
from uwbcli.io.timecheck import epoch_seq

CAPTURES = SAMPLES / "captures"


def _state(info: RangeLogInfo) -> tuple:
    s = info.mcap
    return (s.library, s.metadata, s.truncated, s.complete, s.chunks, [d.describe(s.chunks) for d in s.damage],
            {t: (ti.schema, ti.message_encoding, ti.messages) for t, ti in s.topics.items()}, s.orphans,
            info.format, info.anchors, info.other_topics)


def check_same(data: bytes, chunk: int) -> tuple[int, str | None]:
    """Both readers on ``data``; asserts the chunks are the epochs; returns (epochs, error)."""
    ref_info, epochs, ref_error = RangeLogInfo("x.mcap"), [], None
    try:
        for e in iter_mcap_epochs(io.BufferedReader(io.BytesIO(data)), "x.mcap", ref_info):
            epochs.append(e)
    except UwbError as err:
        ref_error = str(err)
    info, tables, error = RangeLogInfo("x.mcap"), [], None
    anchors_then = []
    try:
        for table in iter_mcap_range_tables(io.BufferedReader(io.BytesIO(data)), "x.mcap", info, chunk):
            tables.append(table)
            anchors_then.append(list(info.anchors))
    except UwbError as err:
        error = str(err)
    assert error == ref_error
    assert [len(t) for t in tables[:-1]] == [chunk] * (len(tables) - 1) and all(len(t) for t in tables)
    assert sum(len(t) for t in tables) == len(epochs)
    seen: dict[str, None] = {}
    start = 0
    for table, anchors in zip(tables, anchors_then):
        part = epochs[start: start + len(table)]
        start += len(table)
        for e in part:
            seen.update(dict.fromkeys(e.ranges))
        assert table.anchors == list(seen) == anchors  # every anchor seen so far, in first-seen order
        assert table.t.tolist() == [e.t for e in part]
        assert table.tags == [e.tag for e in part] and table.points == [e.point for e in part]
        want = np.array([[e.ranges.get(a, math.nan) for a in table.anchors] for e in part]).reshape(table.ranges.shape)
        assert np.array_equal(table.ranges, want, equal_nan=True)
        assert table.seq is not None and table.seq.dtype == np.int64
        assert table.seq.tolist() == [_int64(epoch_seq(e)) for e in part]
    if error is None:  # after an error the topic counts may differ (a chunk is counted whole before it is decoded)
        assert _state(info) == _state(ref_info)
    else:
        assert info.anchors == ref_info.anchors and info.mcap.damage == ref_info.mcap.damage
    return len(epochs), error


def _int64(seq: int | None) -> int:
    """A sequence number as the int64 column holds it: -1 for none; one past int64 by its low 62 bits (all
    that TimeCheck uses of it is its value modulo 256)."""
    return -1 if seq is None else seq if -2**63 <= seq < 2**63 else seq % 2**62


def _recorded(tmp_path, capture: str, *args: str) -> bytes:
    out = tmp_path / "rec.mcap"
    r = run_uwb("record", "--input", str(CAPTURES / capture), *args, "-o", str(out))
    assert r.returncode == 0, r.stderr
    return out.read_bytes()


@pytest.mark.parametrize("chunk", [4096, 64, 7, 1])
def test_the_sample_walk(chunk):
    assert check_same((SAMPLES / "sim" / "walk.mcap").read_bytes(), chunk) == (600, None)


@pytest.mark.parametrize("capture,args", [("trek1000_tag_t0.txt", ()), ("20170412_101500RTLS_log.txt", ()),
                                          ("dwm1001_lec.txt", ()),
                                          ("trek1000_lab.tsv", ("--format", "table", "--date", "2024-05-02",
                                                                "--point", "P1"))])
def test_recorded_devices_raw_device_fields_and_points(tmp_path, capture, args):
    data = _recorded(tmp_path, capture, *args)
    n, error = check_same(data, 50)
    assert n > 190 and error is None
    info = RangeLogInfo("x")
    seq = np.concatenate([t.seq for t in iter_mcap_range_tables(io.BytesIO(data), "x", info, 50)])
    if capture.startswith("trek1000_tag") or capture.startswith("2017"):
        assert (seq >= 0).all()  # TREK1000 and RTLS reports carry a sequence number
    assert info.other_topics == {t: ti.messages for t, ti in info.mcap.topics.items() if t != TOPIC_RANGES}


def test_simulated_tags_dropouts_and_a_gap(tmp_path):
    r = run_uwb("simulate", "-d", str(tmp_path), "--tags", "3", "--anchors", "5", "--dropout", "0.2",
                "--epoch-loss", "0.05", "--gap", "20:6", "--duration", "60", "--log-format", "mcap")
    assert r.returncode == 0, r.stderr
    data = (tmp_path / "walk.mcap").read_bytes()
    for chunk in (4096, 333):
        n, error = check_same(data, chunk)
        assert n > 1000 and error is None


class _Log:
    """A range log written message by message with the real mcap writer (bytes as given), small chunks."""

    def __init__(self, chunk_size: int = 600, ranges: bool = True) -> None:
        from mcap.writer import Writer

        self.out = io.BytesIO()
        self.writer = Writer(self.out, chunk_size=chunk_size)
        self.writer.start(profile="", library="test")
        schema = self.writer.register_schema(RANGES_SCHEMA_NAME, "jsonschema", json.dumps(RANGES_SCHEMA).encode())
        self.channel = self.writer.register_channel(TOPIC_RANGES if ranges else "/other", "json", schema)
        self.k = 0

    def add(self, payload: bytes | dict, channel: int | None = None) -> None:
        data = payload if isinstance(payload, bytes) else json.dumps(payload).encode()
        self.k += 1
        self.writer.add_message(self.channel if channel is None else channel, self.k * 10**8, data, self.k * 10**8)

    def bytes(self) -> bytes:
        self.writer.finish()
        return self.out.getvalue()


def _good(k: int, **extra) -> dict:
    return {"t": 100.0 + k / 10, "tag": "T0", "ranges": {"A0": 1.0 + k / 7, "A1": 2.5}, **extra}


ODD = {  # message k of 40 is this one, in a log of good epochs: a value the per-epoch reader takes (or refuses)
    "int time": _good(0, t=101),
    "tag with blanks": {**_good(0), "tag": " T1 "},
    "a new anchor late": {**_good(0), "ranges": {"A2": 3.0, "A0": 1.0}},
    "int range": {**_good(0), "ranges": {"A0": 2, "A1": 2.5}},
    "no ranges": {**_good(0), "ranges": {}},
    "point": _good(0, point=" P3 "),
    "blank point": _good(0, point="  "),
    "device seq": _good(0, device={"seq": 7}, raw="mc 0f"),
    "device seq bool": _good(0, device={"seq": True}),
    "device seq float": _good(0, device={"seq": 7.0}),
    "device seq huge": _good(0, device={"seq": 2**70 + 5}),
    "device seq negative": _good(0, device={"seq": -9}),
    "empty device": _good(0, device={}),
    "non-ascii raw": _good(0, raw="\u00e9t\u00e9"),
    "whitespace around": b' {"t": 1.0, "tag": "T0", "ranges": {"A0": 1.5}} ',
    "negative range": {**_good(0), "ranges": {"A0": -1.0}},
    "huge range": {**_good(0), "ranges": {"A0": 1e7}},
    "string range": {**_good(0), "ranges": {"A0": "1.5"}},
    "bool time": _good(0, t=True),
    "NaN time": b'{"t": NaN, "tag": "T0", "ranges": {}}',
    "time out of range": _good(0, t=2e10),
    "missing tag": {"t": 1.0, "ranges": {}},
    "list tag": {**_good(0), "tag": ["T0"]},
    "bad tag": {**_good(0), "tag": "T 0"},
    "reserved anchor": {**_good(0), "ranges": {"tag": 1.0}},
    "point not a string": _good(0, point=3),
    "raw not a string": _good(0, raw=[1]),
    "device not an object": _good(0, device=[1]),
    "not an object": b"[1, 2]",
    "not JSON": b'{"t": 1.0,',
    "two values": b'{"t": 1.0, "tag": "T0", "ranges": {}},{"t": 2.0, "tag": "T0", "ranges": {}}',
    "empty": b"",
    "lone surrogate raw": b'{"t": 1.0, "tag": "T0", "ranges": {"A0": 1.5}, "raw": "\\ud800"}',
    "byte order mark": b'\xef\xbb\xbf{"t": 1.0, "tag": "T0", "ranges": {"A0": 1.5}}',
    "duplicate key": b'{"t": 1.0, "t": 2.0, "tag": "T0", "ranges": {"A0": 1.5, "A0": 2.5}}',
    "range past float": b'{"t": 1.0, "tag": "T0", "ranges": {"A0": 1e400}}',
    "time of 20 digits": b'{"t": 1.0000000000000000001, "tag": "T0", "ranges": {"A0": 1.5}}',
}


@pytest.mark.parametrize("odd", list(ODD))
@pytest.mark.parametrize("at", [0, 17, 39])
def test_odd_messages_and_errors_at_the_same_point(odd, at):
    log = _Log()
    for k in range(40):
        log.add(ODD[odd] if k == at else _good(k))
    data = log.bytes()
    for chunk in (4096, 10, 3):
        check_same(data, chunk)


def test_two_bad_payloads_that_join_into_good_json_are_still_errors():
    """'[1' and '2],3' joined by a comma are the JSON [[1,2],3], two values: each alone is not JSON (and, as
    the per-epoch reader, no epoch of that MCAP chunk comes before the error)."""
    log = _Log(chunk_size=10**6)
    for payload in (b'{"t": 1.0, "tag": "T0", "ranges": {}}', b"[1", b"2],3"):
        log.add(payload)
    data = log.bytes()
    assert check_same(data, 10) == (0, "x.mcap: message 2 on /uwb/ranges (log time 0.200000000 s) is not valid JSON")
    [batch] = list(iter_mcap_payloads(io.BytesIO(data), "x", McapReadState(), (TOPIC_RANGES,)))
    with pytest.raises(UwbError, match="message 2 on"):
        decode_payloads(batch, "x")


@pytest.mark.parametrize("chunk", [4096, 60])
def test_other_topics_and_a_foreign_file(chunk):
    log = _Log()
    schema = log.writer.register_schema("camera", "jsonschema", b"{}")
    camera = log.writer.register_channel("/camera", "json", schema)
    for k in range(30):
        log.add(_good(k))
        log.add(b"not json at all", channel=camera)  # never decoded
    assert check_same(log.bytes(), chunk) == (30, None)
    foreign = _Log(ranges=False)
    foreign.add(b"{}")
    n, error = check_same(foreign.bytes(), chunk)
    assert n == 0 and error is not None and "not a uwb range log" in error


@given(edits=edits, cut=st.one_of(st.none(), st.integers(0, len(WALK_MCAP))), chunk=st.sampled_from([4096, 97]))
@examples(40)
def test_damaged_and_truncated_recordings_read_alike(edits, cut, chunk):
    check_same(damaged(WALK_MCAP, edits, cut), chunk)


def test_cut_inside_a_chunk_and_a_bad_chunk(tmp_path):
    from tests.io.test_mcap_damage import _chunks, _flip, _walk_mcap

    data = _walk_mcap()
    chunks = _chunks(data)
    assert check_same(data[: chunks[30][0] + 50], 64) == (300, None)  # cut inside chunk 31 of 60
    assert check_same(_flip(data, chunks[3][1]), 64) == (590, None)  # chunk 4's CRC flipped: skipped


PAYLOADS = [b'{"a": 18446744073709551616}', b"-9223372036854775809", b'"\\ud800"', b"NaN", b"1e400", b"-0",
            b'\xef\xbb\xbf{"a": 1}', b'{"a": 1, "a": 2}', b'"\xc3\xa9"', b" [1.5, -0.0, 1E-400] ",
            b"12345678901234567890.5"]


@given(st.lists(st.one_of(st.sampled_from(PAYLOADS), st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(),
    lambda kids: st.lists(kids, max_size=3) | st.dictionaries(st.text(max_size=3), kids, max_size=3), max_leaves=8)
    .map(lambda v: json.dumps(v).encode())), min_size=1, max_size=12))
@examples(200)
def test_decoded_values_are_json_loads_of_each(payloads):
    """orjson's reading (the ``json`` extra) or the scan: each payload's value is ``json.loads``'s, type for type
    (an integer stays an int past 64 bits, NaN and 1e400 read leniently)."""
    batch = [(None, k, k, p) for k, p in enumerate(payloads)]
    got = decode_payloads(batch, "x")  # type: ignore[arg-type]
    want = [json.loads(p) for p in payloads]
    assert json.dumps(got) == json.dumps(want) and repr(got) == repr(want)


@given(st.binary(max_size=60) | st.lists(st.sampled_from([b"1", b"0", b"9", b".", b"-", b",", b"\xd9", b"\x00"]),
                                         max_size=60).map(b"".join))
@examples(300)
def test_long_digit_runs_are_the_regex_s(data):
    """The orjson guard (19 digits in a row, by translate) answers what ``re.search(rb"\\d{19}")`` does."""
    import re

    from uwbcli.io.mcap_chunks import _long_digits

    assert _long_digits(data) == (re.search(rb"\d{19}", data) is not None)
    assert _long_digits(data + b"1" * 19) and not _long_digits(b"1" * 18 + b"a" + b"2" * 18)


def test_a_plain_pieces_held_keys_are_json_keys_count():
    """The chunk reader's count of the keys a plain batch holds (3 an epoch and its ranges, from the piece) is
    held_keys's, or not given (another field: held_keys then counts)."""
    from uwbcli.io.json_keys import held_keys
    from uwbcli.io.mcap_chunks import _held_keys, _Tables

    given = 0
    for odd in [*ODD.values(), _good(3), {**_good(4), "ranges": {"A1": 1.0}}]:
        if not isinstance(odd, dict):
            continue
        tables = _Tables(RangeLogInfo("x.mcap"), 4096)
        tables.tags_ok.add("T0")
        tables.anchors_ok.update({"A0": 0, "A1": 1, "A2": 2})
        messages = [_good(k) for k in range(3)] + [json.loads(json.dumps(odd))]
        held = _held_keys(messages, tables.plain(messages))
        assert held is None or held == held_keys(messages)
        given += held is not None
    assert given >= 3  # the plain batches of t, tag and ranges only
