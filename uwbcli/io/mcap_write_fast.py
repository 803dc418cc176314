"""The fast path of :class:`uwbcli.io.mcap_io.McapJsonWriter` into mcap's ``Writer``: messages added with the
very bytes and bookkeeping of ``Writer.add_message`` in a few calls per chunk, and chunks compressed as the
file's :data:`Compression` says (zstd by one compressor at :data:`ZSTD_LEVEL`: mcap's own is level 3, a new
context per chunk; lz4 and none as mcap's). Each step reads mcap's private state and falls back to mcap's own
method when this mcap version keeps it otherwise."""

from __future__ import annotations

import functools
import struct
from collections.abc import Callable
from itertools import chain
from typing import Any, Literal, get_args

Compression = Literal["zstd", "lz4", "none"]  # a chunk's compression (the names of `mcap convert --compression`)
COMPRESSIONS: tuple[str, ...] = get_args(Compression)

_MESSAGE_HEAD = struct.Struct("<BQHIQQ")  # a Message record's opcode, length, channel, sequence, log and publish time


@functools.cache
def _packed_index() -> Any:
    """mcap's ``MessageIndex`` whose ``write`` is one ``struct`` pack: the same bytes (mcap's writes 8 bytes a
    call: 2 us a message when a chunk ends)."""
    from mcap.opcode import Opcode
    from mcap.records import MessageIndex

    class PackedMessageIndex(MessageIndex):
        def write(self, stream: Any) -> None:
            """``records`` holds (log time, offset) tuples and, from :func:`_records_adder`, (k, 2) ``<u8``
            arrays of k of them, in message order."""
            pieces, n, run = [], 0, []
            for record in [*self.records, None]:
                if isinstance(record, tuple):
                    run.append(record)
                    continue
                if run:
                    pieces.append(struct.pack(f"<{2 * len(run)}Q", *chain.from_iterable(run)))
                    n, run = n + len(run), []
                if record is not None:
                    pieces.append(record.tobytes())
                    n += len(record)
            stream.write(struct.pack("<BQHI", int(Opcode.MESSAGE_INDEX), 6 + 16 * n, self.channel_id, 16 * n)
                         + b"".join(pieces))

    return PackedMessageIndex


def _message_adder(writer: Any) -> Callable[..., None]:
    """``writer.add_message`` (mcap's ``Writer``) with the same bytes and bookkeeping in fewer Python calls: one
    ``struct`` pack and one buffer write per message instead of a record object and six writes (10 us a
    message). Falls back to ``add_message`` itself when this mcap version keeps its state otherwise."""
    from mcap.opcode import Opcode

    statistics: Any = getattr(writer, "_Writer__statistics", None)
    chunks: Any = getattr(writer, "_Writer__chunk_builder", None)
    chunk_size: Any = getattr(writer, "_Writer__chunk_size", None)
    finalize: Any = getattr(writer, "_Writer__maybe_finalize_chunk", None)
    buffer: Any = getattr(getattr(chunks, "record_writer", None), "_buffer", None)
    if None in (statistics, chunks, chunk_size, finalize, buffer) or not hasattr(chunks, "message_indices"):
        return writer.add_message
    head, opcode = _MESSAGE_HEAD.pack, int(Opcode.MESSAGE)
    counts = statistics.channel_message_counts

    def add_message(channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0) -> None:
        if statistics.message_count == 0 or log_time < statistics.message_start_time:
            statistics.message_start_time = log_time
        if log_time > statistics.message_end_time:
            statistics.message_end_time = log_time
        counts[channel_id] += 1
        statistics.message_count += 1
        out = chunks.record_writer._buffer  # a new BytesIO after each chunk
        if chunks.num_messages == 0 or log_time < chunks.message_start_time:
            chunks.message_start_time = log_time
        if log_time > chunks.message_end_time:
            chunks.message_end_time = log_time
        index = chunks.message_indices.get(channel_id)
        if not index:
            index = chunks.message_indices[channel_id] = _packed_index()(channel_id=channel_id, records=[])
        index.records.append((log_time, out.tell()))
        chunks.num_messages += 1
        out.write(head(opcode, 22 + len(data), channel_id, sequence, log_time, publish_time))
        out.write(data)
        if out.tell() > chunk_size:
            finalize()

    return add_message


RECORD_HEAD = _MESSAGE_HEAD.size  # 31: a Message record's bytes before its data


def _record_heads() -> Any:
    """A numpy dtype of :data:`_MESSAGE_HEAD` (packed, little-endian): a run's record heads made at once."""
    import numpy as np

    return np.dtype([("op", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"), ("log", "<u8"),
                     ("publish", "<u8")])


def first_seen(values: Any) -> Any:
    """The distinct values of a non-negative int array (channel or topic numbers: a few) in the order of their
    first place; no sort of the array (np.unique's is 4 % of a track's MCAP writing)."""
    return first_places(values)[0]


def first_places(values: Any) -> tuple[Any, Any]:
    """(:func:`first_seen` of ``values``, the place of each one's first occurrence), both int64 arrays."""
    import numpy as np

    distinct = np.flatnonzero(np.bincount(values)) if len(values) else np.zeros(0, np.int64)
    if len(distinct) > 64:
        distinct, places = np.unique(values, return_index=True)
    else:
        places = np.array([int(np.argmax(values == v)) for v in distinct.tolist()], np.int64)
    order = np.argsort(places, kind="stable")
    return distinct[order], places[order]


def record_ends(lengths: Any) -> Any:
    """Where each of a run's Message records ends in its body (int64, a 0 first): the data ``lengths`` each after
    :data:`RECORD_HEAD` bytes, summed."""
    import numpy as np

    ends = np.zeros(len(lengths) + 1, np.int64)
    np.cumsum(lengths + RECORD_HEAD, out=ends[1:])
    return ends


def _records_adder(writer: Any) -> Callable[[Any, Any, Any, Any, Any, Any], None]:
    """``add_records(channels, log_times, sequences, lengths, ends, body)``: the Message records of a run of
    messages (publish time = log time) added as :func:`_message_adder` of each would (the very bytes, chunk ends,
    indexes, statistics) in a few numpy calls per chunk. ``body`` (a writable uint8 array) holds each message's
    record: :data:`RECORD_HEAD` bytes, filled here, then its ``lengths[k]`` bytes of data; ``ends``: the
    records' :func:`record_ends`. Message by message when this mcap version keeps its state otherwise."""
    import numpy as np
    from mcap.opcode import Opcode

    one = _message_adder(writer)
    statistics: Any = getattr(writer, "_Writer__statistics", None)
    chunks: Any = getattr(writer, "_Writer__chunk_builder", None)
    chunk_size: Any = getattr(writer, "_Writer__chunk_size", None)
    finalize: Any = getattr(writer, "_Writer__maybe_finalize_chunk", None)
    heads_type, head_bytes = _record_heads(), np.arange(RECORD_HEAD)

    def fill(channels: Any, log_times: Any, sequences: Any, lengths: Any, ends: Any, body: Any) -> None:
        heads = np.empty(len(lengths), heads_type)
        heads["op"], heads["length"], heads["channel"] = int(Opcode.MESSAGE), lengths + (RECORD_HEAD - 9), channels
        heads["sequence"], heads["log"], heads["publish"] = sequences, log_times, log_times
        body[ends[:-1, None] + head_bytes] = heads.view(np.uint8).reshape(-1, RECORD_HEAD)

    if one == writer.add_message or None in (statistics, chunks, chunk_size, finalize):

        def add_each(channels: Any, log_times: Any, sequences: Any, lengths: Any, ends: Any, body: Any) -> None:
            add_one_by_one(one, channels, log_times, sequences, ends, body)  # mcap writes its own record heads

        return add_each
    counts = statistics.channel_message_counts

    def add_records(channels: Any, log_times: Any, sequences: Any, lengths: Any, ends: Any, body: Any) -> None:
        fill(channels, log_times, sequences, lengths, ends, body)
        i, n = 0, len(lengths)
        while i < n:
            out = chunks.record_writer._buffer  # a new BytesIO after each chunk
            base = out.tell() - int(ends[i])
            j = min(int(np.searchsorted(ends, chunk_size - base, side="right")), n)  # full after message j - 1
            j = max(j, i + 1)
            times = log_times[i:j]
            first, last = int(times.min()), int(times.max())
            if statistics.message_count == 0 or first < statistics.message_start_time:
                statistics.message_start_time = first
            statistics.message_end_time = max(statistics.message_end_time, last)
            if chunks.num_messages == 0 or first < chunks.message_start_time:
                chunks.message_start_time = first
            chunks.message_end_time = max(chunks.message_end_time, last)
            indexes = chunks.message_indices
            run = channels[i:j]
            offsets = ends[i:j] + base
            single = len(run) and run[0] == run[-1] and (run == run[0]).all()
            for channel in ([int(run[0])] if single else first_seen(run).tolist()):
                mine: Any = slice(None) if single else run == channel
                index = indexes.get(channel)
                if not index:
                    index = indexes[channel] = _packed_index()(channel_id=channel, records=[])
                pairs = np.empty((len(run) if single else int(np.count_nonzero(mine)), 2), "<u8")
                pairs[:, 0], pairs[:, 1] = times[mine], offsets[mine]
                index.records.append(pairs)
                counts[channel] += len(pairs)
            statistics.message_count += j - i
            chunks.num_messages += j - i
            out.write(body[ends[i]:ends[j]])
            if out.tell() > chunk_size:
                finalize()
            i = j

    return add_records


def add_one_by_one(add_message: Callable[..., None], channels: Any, log_times: Any, sequences: Any, ends: Any,
                   body: Any) -> None:
    """A run's messages (their records' room in ``body`` ending at ``ends``, :func:`record_ends`) handed to
    ``add_message`` (mcap's ``Writer.add_message`` or :func:`_message_adder`'s) one at a time."""
    ends = ends.tolist()
    for k, (channel, log_time, sequence) in enumerate(zip(channels.tolist(), log_times.tolist(), sequences.tolist())):
        add_message(channel, log_time, body[ends[k] + RECORD_HEAD:ends[k + 1]].tobytes(), log_time, sequence)


ZSTD_LEVEL = 1  # a chunk's zstd level: on a track's JSON, level 1 is 1.3x faster than mcap's 3 and 8 % smaller


def compressor(compression: Compression) -> tuple[str, Callable[[bytes], bytes]]:
    """A chunk's ``compression`` field and its compressor: zstd at :data:`ZSTD_LEVEL` by one compressor kept for
    the file (mcap's: ``zstandard.compress``, level 3, a new context per chunk); lz4 as mcap's
    (``lz4.frame.compress``, its defaults); none: the records themselves (field "")."""
    if compression == "zstd":
        import zstandard

        return "zstd", zstandard.ZstdCompressor(level=ZSTD_LEVEL).compress
    if compression == "lz4":
        import lz4.frame

        return "lz4", lz4.frame.compress
    if compression == "none":
        return "", bytes
    raise ValueError(f"MCAP compression {compression!r} is not one of {', '.join(COMPRESSIONS)}")


def _chunk_finisher(writer: Any, compression: Compression) -> Callable[[], None] | None:
    """mcap's ``Writer.__finalize_chunk`` with :func:`compressor`'s (for zstd: at :data:`ZSTD_LEVEL`, one
    compressor kept for the file): the same records otherwise. None when this mcap version keeps its state
    otherwise (its own then)."""
    import zlib

    from mcap.records import Chunk, ChunkIndex
    from mcap.writer import IndexType

    names = ("chunk_builder", "statistics", "record_builder", "stream", "index_types", "chunk_indices",
             "enable_crcs", "flush")
    state: dict[str, Any] = {name: getattr(writer, f"_Writer__{name}", None) for name in names}
    if None in state.values() or not callable(getattr(writer, "_Writer__finalize_chunk", None)):
        return None
    builder, stream, records, flush = (state[k] for k in ("chunk_builder", "stream", "record_builder", "flush"))
    chunk_compression, compress = compressor(compression)

    def finalize() -> None:
        if builder.num_messages == 0:
            return
        state["statistics"].chunk_count += 1
        data = builder.end()
        packed = compress(data)
        chunk = Chunk(compression=chunk_compression, data=packed, message_start_time=builder.message_start_time,
                      message_end_time=builder.message_end_time,
                      uncompressed_crc=zlib.crc32(data) if state["enable_crcs"] else 0, uncompressed_size=len(data))
        flush()
        start = stream.tell()
        chunk.write(records)
        index = ChunkIndex(message_start_time=chunk.message_start_time, message_end_time=chunk.message_end_time,
                           chunk_start_offset=start, chunk_length=records.count, message_index_offsets={},
                           message_index_length=0, compression=chunk_compression, compressed_size=len(packed),
                           uncompressed_size=len(data))
        flush()
        index_start = stream.tell()
        if state["index_types"] & IndexType.MESSAGE:
            for channel, message_index in builder.message_indices.items():
                index.message_index_offsets[channel] = index_start + records.count
                message_index.write(records)
        index.message_index_length = records.count
        flush()
        state["chunk_indices"].append(index)
        builder.reset()

    return finalize
