"""The MCAP writer's fast message path writes the very bytes mcap's own ``Writer.add_message`` writes."""

from __future__ import annotations

import io
import json

import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.conftest import examples
from uwbcli.errors import UwbError
from uwbcli.io import mcap_write_fast
from uwbcli.io.mcap_io import McapJsonWriter, iter_mcap_messages
from uwbcli.io.schemas import RANGES_SCHEMA_NAME, TRACK_SCHEMA_NAME


def _write(fast: bool, chunk_size: int, compression: str) -> bytes:
    out = io.BytesIO()
    writer = McapJsonWriter(out, chunk_size=chunk_size, compression=compression, fast=fast)
    for k in range(700):
        t_ns = 1_700_000_000_000_000_000 + k * 100_000_000 - (3_000_000_000 if k == 300 else 0)  # one back in time
        writer.write("/uwb/ranges", RANGES_SCHEMA_NAME, {"t": t_ns / 1e9, "tag": f"T{k % 3}",
                                                          "ranges": {"A0": 1.0 + k / 7, "A1": 2.5}},
                     log_time_ns=t_ns)
        if k % 2:
            writer.write("/uwb/track", TRACK_SCHEMA_NAME, {"t": t_ns / 1e9, "tag": "T0", "x": k * 0.1, "y": None,
                                                          "status": "ok"}, log_time_ns=t_ns, publish_time_ns=t_ns + 5)
        if k in (10, 450):
            writer.flush()
        if k == 200:
            writer.metadata("note", {"k": k, "text": "mid-log"})
    writer.finish()
    return out.getvalue()


@pytest.mark.parametrize("chunk_size,compression", [(256 * 1024, "zstd"), (2000, "zstd"), (2000, "none"),
                                                   (256 * 1024, "lz4"), (2000, "lz4"), (256 * 1024, "none")])
def test_fast_path_bytes_equal_mcaps_writer(chunk_size, compression, monkeypatch):
    """Every compression through the fast path (its chunk finisher too) gives mcap's own writer's bytes."""
    monkeypatch.setattr(mcap_write_fast, "ZSTD_LEVEL", 3)  # mcap's own level: then every byte is mcap's
    fast, plain = _write(True, chunk_size, compression), _write(False, chunk_size, compression)
    assert fast == plain
    messages = list(iter_mcap_messages(io.BytesIO(fast), "fast.mcap"))
    assert len(messages) == 700 + 350 and messages[2].message["x"] == pytest.approx(0.1)


def _records(data: bytes) -> list:
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    return [r for r in StreamReader(io.BytesIO(data), emit_chunks=True).records if not isinstance(r, Chunk)]


@pytest.mark.parametrize("chunk_size", [256 * 1024, 2000])
def test_level_1_chunks_hold_mcaps_records(chunk_size):
    """At uwb's zstd level the chunks are other bytes, each (CRC checked) the very records mcap's writer puts in
    it, and every record outside the chunks is the same but for the chunk indexes' offsets and sizes."""
    from mcap.reader import make_reader
    from mcap.records import ChunkIndex, Footer, MetadataIndex, SummaryOffset
    from mcap.stream_reader import StreamReader

    fast, plain = _write(True, chunk_size, "zstd"), _write(False, chunk_size, "zstd")
    assert fast != plain and mcap_write_fast.ZSTD_LEVEL == 1
    read = [list(make_reader(io.BytesIO(data), validate_crcs=True).iter_messages(log_time_order=False))
            for data in (fast, plain)]
    assert [(c.topic, m) for _, c, m in read[0]] == [(c.topic, m) for _, c, m in read[1]] and len(read[0]) == 1050
    chunked = [list(StreamReader(io.BytesIO(data), validate_crcs=True).records) for data in (fast, plain)]
    moved = (ChunkIndex, MetadataIndex, SummaryOffset, Footer)  # offsets into the file: other numbers
    kept = [[r for r in records if not isinstance(r, moved)] for records in chunked]
    assert kept[0] == kept[1]
    sizes = [[(r.uncompressed_size, r.compression) for r in records if isinstance(r, ChunkIndex)]
             for records in map(_records, (fast, plain))]
    assert sizes[0] == sizes[1] and len(sizes[0]) >= 1 and sizes[0][0][1] == "zstd"


TOPICS = [("/uwb/track", TRACK_SCHEMA_NAME), ("/uwb/pose/T0", "foxglove.PoseInFrame"),
          ("/uwb/ranges", RANGES_SCHEMA_NAME), ("/uwb/path/T1", "foxglove.SceneUpdate")]


def _one_by_one(batches: list, fast: bool, chunk_size: int, compression: str) -> bytes:
    out = io.BytesIO()
    writer = McapJsonWriter(out, chunk_size=chunk_size, compression=compression, fast=fast)
    for batch, flush in batches:
        for w, data, ns in batch:
            writer.write(*TOPICS[w], json.loads(data), log_time_ns=ns)
        if flush:
            writer.flush()
    writer.finish()
    return out.getvalue()


def _write_body(writer: McapJsonWriter, which: list[int], datas: list[bytes], times: list[int]) -> None:
    """``write_body`` of messages already JSON, laid out as the track's writer lays a block out."""
    import numpy as np

    from uwbcli.io.mcap_bulk import HEAD, block_body

    lengths, body = block_body([[HEAD + data for data in datas]])
    held = 0 <= min(times) and max(times) < 2**64  # else Python ints: the writer's own check refuses them
    writer.write_body(TOPICS, np.asarray(which, np.int64), np.asarray(times, np.uint64 if held else object),
                      lengths - len(HEAD), body)


def _in_bulk(batches: list, fast: bool, chunk_size: int, compression: str) -> bytes:
    out = io.BytesIO()
    writer = McapJsonWriter(out, chunk_size=chunk_size, compression=compression, fast=fast)
    for batch, flush in batches:
        if batch:
            which, datas, times = map(list, zip(*batch))
            _write_body(writer, which, datas, times)
        if flush:
            writer.flush()
    writer.finish()
    return out.getvalue()


_JSON = st.recursive(st.none() | st.booleans() | st.integers(-10**6, 10**6) | st.floats(allow_nan=False,
                                                                                         allow_infinity=False)
                     | st.text(max_size=20), lambda kids: st.lists(kids, max_size=4)
                     | st.dictionaries(st.text(max_size=4), kids, max_size=4), max_leaves=10)


@given(batches=st.lists(st.tuples(st.lists(st.tuples(st.integers(0, len(TOPICS) - 1),
                                                     _JSON.map(lambda v: json.dumps({"v": v}, separators=(",", ":"))
                                                               .encode()),
                                                     st.integers(0, 2**64 - 1) | st.integers(10**18, 10**18 + 10**9)),
                                           max_size=40), st.booleans()), max_size=6),
       chunk_size=st.sampled_from([64, 700, 256 * 1024]), compression=st.sampled_from(["zstd", "lz4", "none"]),
       fast=st.booleans())
@examples(80)
def test_bulk_records_equal_one_by_one(batches, chunk_size, compression, fast):
    """``write_body`` (a run's records in numpy) gives the very bytes of ``write`` of each
    message: topics first used mid-run, times out of order and up to 2^64 - 1, chunk ends inside and between
    runs, flushes; mcap's reader reads it with its CRC checks."""
    from mcap.reader import make_reader

    want = _one_by_one(batches, fast, chunk_size, compression)
    got = _in_bulk(batches, fast, chunk_size, compression)
    assert got == want
    read = list(make_reader(io.BytesIO(got), validate_crcs=True).iter_messages(log_time_order=False))
    sent = [(TOPICS[w][0], data, ns) for batch, _ in batches for w, data, ns in batch]
    assert [(c.topic, m.data, m.log_time) for _, c, m in read] == sent
    sequences: dict[str, int] = {}
    for _, c, m in read:  # each topic numbered on from 0
        assert m.sequence == sequences.get(c.topic, 0) and m.publish_time == m.log_time
        sequences[c.topic] = m.sequence + 1


def test_a_bulk_log_time_past_mcap_is_the_same_error():
    out = io.BytesIO()
    writer = McapJsonWriter(out)
    with pytest.raises(UwbError, match="outside what MCAP can hold"):
        _write_body(writer, [0, 1], [b"{}", b"{}"], [5, 2**64])
    with pytest.raises(UwbError, match="outside what MCAP can hold"):
        _write_body(writer, [0], [b"{}"], [-1])
    writer.finish()
    assert list(iter_mcap_messages(io.BytesIO(out.getvalue()), "refused.mcap")) == []  # nothing was written


@given(st.lists(st.integers(0, 40) | st.integers(0, 300), max_size=300))
@examples(150)
def test_first_places_are_the_distinct_values_in_the_order_of_their_first_places(values):
    import numpy as np

    got, places = mcap_write_fast.first_places(np.array(values, dtype=np.int64))
    assert got.tolist() == list(dict.fromkeys(values))
    assert places.tolist() == [values.index(v) for v in got.tolist()]
    assert mcap_write_fast.first_seen(np.array(values, dtype=np.int64)).tolist() == got.tolist()
