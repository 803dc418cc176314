"""The fast path of :class:`uwbcli.io.mcap_io.McapJsonWriter` into mcap's ``Writer``: messages added with the
very bytes and bookkeeping of ``Writer.add_message`` in a few calls per chunk, and chunks compressed by one
zstd compressor at :data:`ZSTD_LEVEL` (mcap's own: level 3, a new context per chunk). Each step reads mcap's
private state and falls back to mcap's own method when this mcap version keeps it otherwise."""

from __future__ import annotations

import functools
import struct
from collections.abc import Callable
from itertools import chain
from typing import Any

_MESSAGE_HEAD = struct.Struct("<BQHIQQ")  # a Message record's opcode, length, channel, sequence, log and publish time


@functools.cache
def _packed_index() -> Any:
    """mcap's ``MessageIndex`` whose ``write`` is one ``struct`` pack: the same bytes (mcap's writes 8 bytes a
    call: 2 us a message when a chunk ends)."""
    from mcap.opcode import Opcode
    from mcap.records import MessageIndex

    class PackedMessageIndex(MessageIndex):
        def write(self, stream: Any) -> None:
            n = len(self.records)
            stream.write(struct.pack(f"<BQHI{2 * n}Q", int(Opcode.MESSAGE_INDEX), 6 + 16 * n, self.channel_id,
                                     16 * n, *chain.from_iterable(self.records)))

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


def _positions(values: list[int]) -> dict[int, list[int]]:
    """Where each value is in ``values`` (keys in the order of their first place)."""
    import numpy as np

    if len(set(values)) == 1:
        return {values[0]: list(range(len(values)))}
    array = np.array(values)
    return {v: np.flatnonzero(array == v).tolist() for v in dict.fromkeys(values)}


def _messages_adder(writer: Any) -> Callable[[list[int], list[int], list[bytes], list[int]], None]:
    """``add_messages(channels, log_times, datas, sequences)``: :func:`_message_adder` for a run of messages
    (publish time = log time), the very bytes, chunk ends and indexes, in a few calls per chunk instead of a few
    per message; message by message when this mcap version keeps its state otherwise."""
    from bisect import bisect_right
    from itertools import accumulate, starmap

    from mcap.opcode import Opcode

    one = _message_adder(writer)
    statistics: Any = getattr(writer, "_Writer__statistics", None)
    chunks: Any = getattr(writer, "_Writer__chunk_builder", None)
    chunk_size: Any = getattr(writer, "_Writer__chunk_size", None)
    finalize: Any = getattr(writer, "_Writer__maybe_finalize_chunk", None)
    if one == writer.add_message or None in (statistics, chunks, chunk_size, finalize):

        def add_each(channels: list[int], log_times: list[int], datas: list[bytes], sequences: list[int]) -> None:
            for channel, log_time, data, sequence in zip(channels, log_times, datas, sequences):
                one(channel, log_time, data, log_time, sequence)

        return add_each
    head, opcode, counts = _MESSAGE_HEAD.pack, int(Opcode.MESSAGE), statistics.channel_message_counts

    def add_messages(channels: list[int], log_times: list[int], datas: list[bytes], sequences: list[int]) -> None:
        sizes = [22 + len(d) for d in datas]
        ends = list(accumulate((9 + size for size in sizes), initial=0))  # bytes up to each message's record
        i, n = 0, len(datas)
        while i < n:
            out = chunks.record_writer._buffer  # a new BytesIO after each chunk
            base = out.tell() - ends[i]
            j = min(bisect_right(ends, chunk_size - base, lo=i + 1), n)  # the chunk is full after message j - 1
            times = log_times[i:j]
            first, last = min(times), max(times)
            if statistics.message_count == 0 or first < statistics.message_start_time:
                statistics.message_start_time = first
            statistics.message_end_time = max(statistics.message_end_time, last)
            if chunks.num_messages == 0 or first < chunks.message_start_time:
                chunks.message_start_time = first
            chunks.message_end_time = max(chunks.message_end_time, last)
            indexes = chunks.message_indices
            run = channels[i:j]
            offsets = [base + end for end in ends[i:j]]
            for channel, mine in _positions(run).items():  # in the order of their first message
                index = indexes.get(channel)
                if not index:
                    index = indexes[channel] = _packed_index()(channel_id=channel, records=[])
                index.records.extend(zip(map(times.__getitem__, mine), map(offsets.__getitem__, mine)))
                counts[channel] += len(mine)
            statistics.message_count += j - i
            chunks.num_messages += j - i
            heads = starmap(head, zip([opcode] * (j - i), sizes[i:j], run, sequences[i:j], times, times))
            out.write(b"".join(chain.from_iterable(zip(heads, datas[i:j]))))
            if out.tell() > chunk_size:
                finalize()
            i = j

    return add_messages


ZSTD_LEVEL = 1  # a chunk's zstd level: on a track's JSON, level 1 is 1.3x faster than mcap's 3 and 8 % smaller


def _chunk_finisher(writer: Any) -> Callable[[], None] | None:
    """mcap's ``Writer.__finalize_chunk`` with zstd at :data:`ZSTD_LEVEL` by one compressor kept for the file
    (mcap's: ``zstandard.compress``, level 3, a new context per chunk): the same records otherwise. None when
    this mcap version keeps its state otherwise (its own then)."""
    import zlib

    import zstandard
    from mcap.records import Chunk, ChunkIndex
    from mcap.writer import IndexType

    names = ("chunk_builder", "statistics", "record_builder", "stream", "index_types", "chunk_indices",
             "enable_crcs", "flush")
    state: dict[str, Any] = {name: getattr(writer, f"_Writer__{name}", None) for name in names}
    if None in state.values() or not callable(getattr(writer, "_Writer__finalize_chunk", None)):
        return None
    builder, stream, records, flush = (state[k] for k in ("chunk_builder", "stream", "record_builder", "flush"))
    compress = zstandard.ZstdCompressor(level=ZSTD_LEVEL).compress

    def finalize() -> None:
        if builder.num_messages == 0:
            return
        state["statistics"].chunk_count += 1
        data = builder.end()
        packed = compress(data)
        chunk = Chunk(compression="zstd", data=packed, message_start_time=builder.message_start_time,
                      message_end_time=builder.message_end_time,
                      uncompressed_crc=zlib.crc32(data) if state["enable_crcs"] else 0, uncompressed_size=len(data))
        flush()
        start = stream.tell()
        chunk.write(records)
        index = ChunkIndex(message_start_time=chunk.message_start_time, message_end_time=chunk.message_end_time,
                           chunk_start_offset=start, chunk_length=records.count, message_index_offsets={},
                           message_index_length=0, compression="zstd", compressed_size=len(packed),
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
