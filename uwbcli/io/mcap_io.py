"""MCAP with JSON messages: one writer and one reader that every MCAP format of uwb goes through.

The writer registers each topic with its JSON schema on first use, names the library ``uwbcli <version>``,
writes the ``uwb`` metadata record (:mod:`uwbcli.io.provenance`) first, works on pipes (see
:class:`uwbcli.io.streams.TellingWriter`) and can ``flush()`` a chunk so a live reader downstream sees it and a
crash loses at most what came after. The reader (:mod:`uwbcli.io.mcap_read`) never seeks: it reads files and
pipes alike, yields messages in stream order, a file cut short (no summary, a partial record) still yields every
complete chunk, telling the caller it was truncated, and a damaged chunk is skipped and reported while the
chunks after it are read.
"""

from __future__ import annotations

import functools
import json
import math
import struct
import time
from collections.abc import Callable
from itertools import chain
from typing import Any, BinaryIO

from uwbcli import __version__
from uwbcli.errors import UwbError
from uwbcli.io.mcap_read import (  # noqa: F401  (the reader's names, imported from here by callers)
    MAX_CHUNK_BYTES,
    MAX_CHUNK_RATIO,
    McapDamage,
    McapMessage,
    McapReadState,
    TopicInfo,
    iter_mcap_messages,
)
from uwbcli.io.provenance import METADATA_NAME, run_metadata
from uwbcli.io.schemas import SCHEMAS

LIBRARY = f"uwbcli {__version__}"
MAX_LOG_TIME_NS = (1 << 64) - 1  # MCAP log times are unsigned 64-bit nanoseconds: 1970 .. 2554


def log_time_ns(t_seconds: float) -> int:
    """Seconds to an MCAP log time (negative clamps to 0), or a UwbError for a time MCAP cannot hold."""
    if not math.isfinite(t_seconds):
        raise UwbError(f"time {t_seconds!r} s is not finite: MCAP cannot hold it as a log time")
    ns = max(0, int(round(t_seconds * 1e9)))
    if ns > MAX_LOG_TIME_NS:
        raise UwbError(f"time {t_seconds!r} s is past what an MCAP log time can hold (2^64 ns, the year 2554)")
    return ns


_ENCODER = json.JSONEncoder(separators=(",", ":"), allow_nan=False)  # one encoder: json.dumps with options builds
# a new one per call


def _json_bytes(obj: Any) -> bytes:
    return _ENCODER.encode(obj).encode()


json_bytes = _json_bytes  # the bytes every uwb MCAP message is (compact separators, no NaN)
json_string = json.encoder.encode_basestring_ascii  # a str's JSON text, as encoded


def json_numbers(values: Any) -> list[str]:
    """The JSON texts the encoder writes for ``values`` (a float array) taken as floats: ``repr`` of each, and
    ``null`` for NaN and inf (a message has them as None)."""
    import numpy as np

    values = np.asarray(values, dtype=float)
    texts = list(map(float.__repr__, values.tolist()))
    for i in np.flatnonzero(~np.isfinite(values)).tolist():
        texts[i] = "null"
    return texts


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


class McapJsonWriter:
    """Write JSON messages to MCAP topics; each topic's schema comes from :data:`SCHEMAS`."""

    def __init__(self, stream: BinaryIO, *, chunk_size: int = 256 * 1024, compress: bool = True,
                 fast: bool = True) -> None:
        from mcap.writer import CompressionType, Writer

        self._writer = Writer(
            stream,
            chunk_size=chunk_size,
            compression=CompressionType.ZSTD if compress else CompressionType.NONE,
        )
        self._writer.start(profile="", library=LIBRARY)
        self._add_message = _message_adder(self._writer) if fast else self._writer.add_message
        self._add_messages = _messages_adder(self._writer) if fast else None
        self.metadata(METADATA_NAME, run_metadata())  # first, so a file cut short still says what made it
        self._schema_ids: dict[str, int] = {}
        self._channel_ids: dict[str, int] = {}
        self._sequence: dict[str, int] = {}
        self.message_count = 0
        self._finished = False

    def channel(self, topic: str, schema_name: str) -> int:
        channel_id = self._channel_ids.get(topic)
        if channel_id is None:
            schema_id = self._schema_ids.get(schema_name)
            if schema_id is None:
                schema_id = self._writer.register_schema(
                    name=schema_name, encoding="jsonschema", data=_json_bytes(SCHEMAS[schema_name])
                )
                self._schema_ids[schema_name] = schema_id
            channel_id = self._writer.register_channel(topic=topic, message_encoding="json", schema_id=schema_id)
            self._channel_ids[topic] = channel_id
            self._sequence[topic] = 0
        return channel_id

    def write(self, topic: str, schema_name: str, message: dict[str, Any], log_time_ns: int | None = None,
              publish_time_ns: int | None = None) -> None:
        if log_time_ns is None:
            log_time_ns = time.time_ns()
        publish_time_ns = log_time_ns if publish_time_ns is None else publish_time_ns
        for ns in (log_time_ns, publish_time_ns):
            if not 0 <= ns <= MAX_LOG_TIME_NS:
                raise UwbError(f"log time {ns} ns on {topic} is outside what MCAP can hold (0 .. 2^64-1 ns)")
        try:
            data = _json_bytes(message)
        except (ValueError, TypeError) as err:  # NaN, inf, or a value JSON has no form for
            raise UwbError(f"message {self._sequence.get(topic, 0) + 1} on {topic} cannot be written as JSON: "
                           f"{err}") from None
        channel_id = self.channel(topic, schema_name)
        self._add_message(channel_id, log_time_ns, data, publish_time_ns, self._sequence[topic])
        self._sequence[topic] += 1
        self.message_count += 1

    def write_encoded(self, topics: list[tuple[str, str]], which: list[int], datas: list[bytes],
                      log_times: list[int]) -> None:
        """Messages already JSON (each ``datas[k]`` on ``topics[which[k]]``, a (topic, schema name) pair, at
        ``log_times[k]``, publish time the same): the bytes ``write`` of each gives, in a few calls per chunk."""
        for ns in (min(log_times, default=0), max(log_times, default=0)):
            if not 0 <= ns <= MAX_LOG_TIME_NS:
                raise UwbError(f"log time {ns} ns is outside what MCAP can hold (0 .. 2^64-1 ns)")
        ids: dict[int, int] = {}
        cuts = [0]
        for w in dict.fromkeys(which):  # each topic's first message: a channel registered there starts a run
            topic, schema = topics[w]
            if topic not in self._channel_ids:
                cuts.append(which.index(w))
            ids[w] = -1
        cuts = sorted(set(cuts)) + [len(which)]
        for start, stop in zip(cuts, cuts[1:]):
            part = which[start:stop]
            for w in dict.fromkeys(part):
                if ids[w] < 0:
                    ids[w] = self.channel(*topics[w])
            self._add_run(list(map(ids.__getitem__, part)), log_times[start:stop], datas[start:stop])

    def _add_run(self, channels: list[int], log_times: list[int], datas: list[bytes]) -> None:
        import numpy as np

        topic_of = {c: t for t, c in self._channel_ids.items()}
        numbers = np.zeros(len(channels), dtype=np.int64)
        for channel, mine in _positions(channels).items():  # each topic's messages numbered on from its last
            topic = topic_of[channel]
            first = self._sequence[topic]
            numbers[mine] = np.arange(first, first + len(mine))
            self._sequence[topic] = first + len(mine)
        sequences = numbers.tolist()
        if self._add_messages is None:
            for channel, log_time, data, sequence in zip(channels, log_times, datas, sequences):
                self._add_message(channel, log_time, data, log_time, sequence)
        else:
            self._add_messages(channels, log_times, datas, sequences)
        self.message_count += len(datas)

    def metadata(self, name: str, data: dict[str, Any]) -> None:
        """A metadata record; values are stringified (MCAP metadata is string to string)."""
        self._writer.add_metadata(name, {str(k): v if isinstance(v, str) else json.dumps(v) for k, v in data.items()})

    def flush(self) -> None:
        """End the current chunk and push it to the stream (mcap >= 1.6)."""
        self._writer.flush()

    def finish(self) -> None:
        if not self._finished:
            self._finished = True
            self._writer.finish()
