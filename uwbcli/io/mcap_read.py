"""The MCAP reader every uwb format goes through: streaming, never seeking, and it keeps going past damage.

Records are parsed here with ``struct`` (opcode, length, fields; chunks decompressed whole and their CRC
checked), not through mcap's StreamReader and its per-record objects: about 3x faster on a range log.

What a damaged or foreign file does (docs/reliability.md, "Damaged and foreign MCAP files"):

- A chunk that does not decompress, fails its CRC, declares more than :data:`MAX_CHUNK_BYTES` (or more than
  :data:`MAX_CHUNK_RATIO` times its compressed size: a decompression bomb, refused before any byte is
  decompressed) or holds records that do not parse is skipped whole; :attr:`McapReadState.damage` names it
  (its number, byte offset, log-time range, why) and the messages it held, counted from the message index
  records that follow it. The chunks after it are read as usual.
- A record whose length cannot be right (over 1 GiB) leaves the rest of the stream unframed: reported as
  damage too, distinct from a stream that simply ends early (``truncated``: a crash, a cut pipe).
- Only the topics the caller asks for are decoded (JSON channels); every other channel is counted in
  :attr:`McapReadState.topics` with its schema and encodings, never decoded, so a camera topic or a ROS 2
  message next to the uwb topics costs nothing and fails nothing.
"""

from __future__ import annotations

import json
import os
import struct
import zlib
from collections.abc import Callable, Collection, Iterator
from dataclasses import dataclass
from typing import Any, BinaryIO

from uwbcli.errors import UwbError
from uwbcli.io.json_keys import duplicate_message, first_duplicate
from uwbcli.io.mcap_state import McapDamage, McapReadState, TopicInfo

MAX_CHUNK_BYTES = 64 << 20  # a chunk declaring more uncompressed bytes is refused (uwb writes 256 KiB chunks)
MAX_CHUNK_RATIO = 1024  # ... and so is one over 1 MiB declaring more than this many times its compressed size
_RATIO_FLOOR = 1 << 20

_MAGIC = b"\x89MCAP0\r\n"
_RECORD_SIZE_LIMIT = 1 << 30
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
_OP_MESSAGE_INDEX, _OP_METADATA, _OP_DATA_END = 0x07, 0x0C, 0x0F
_U16_U32_U64_U64 = struct.Struct("<HIQQ")  # a Message record's channel id, sequence, log and publish time
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")  # a record's opcode and length, and a Message record's fields after them
_U64 = struct.Struct("<Q")
_U32 = struct.Struct("<I")
_CHUNK_HEAD = struct.Struct("<QQQI")  # message start and end time, uncompressed size, uncompressed CRC
_ROS_SCHEMAS = ("ros2msg", "ros2idl", "omgidl")  # schema encodings whose text rosbags reads


@dataclass
class McapMessage:
    topic: str
    schema_name: str
    message: dict[str, Any]
    log_time_ns: int
    publish_time_ns: int
    index: int = 0  # 1-based, per topic, in stream order (what errors name)


class _Corrupt(Exception):
    """A record that cannot be parsed, or a chunk that fails its CRC."""


def _read_exact(stream: BinaryIO, n: int) -> bytes:
    data = stream.read(n) or b""
    parts, got = [data], len(data)
    while got < n and (more := stream.read(n - got)):
        parts.append(more)
        got += len(more)
    return data if len(parts) == 1 else b"".join(parts)


def _string(buf: bytes, off: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, off)
    end = off + 4 + n
    if end > len(buf):
        raise _Corrupt("string past the end of its record")
    return buf[off + 4: end].decode("utf-8"), end


def header_library(head: bytes) -> str | None:
    """The library an MCAP's header record names, from the file's first bytes (None: not an MCAP, or its header
    record is not all in ``head``)."""
    if len(head) < 17 or head[8] != _OP_HEADER:
        return None
    try:
        _, after = _string(head, 17)
        return _string(head, after)[0]
    except (_Corrupt, struct.error, UnicodeDecodeError):
        return None


def _string_map(buf: bytes, off: int) -> tuple[dict[str, str], int]:
    (n,) = _U32.unpack_from(buf, off)
    off += 4
    end = off + n
    out: dict[str, str] = {}
    while off < end:
        key, off = _string(buf, off)
        value, off = _string(buf, off)
        out[key] = value
    return out, end


def check_chunk_size(size: int, compressed: int, compression: str) -> None:
    """Refuse, before decompressing, a chunk whose declared size is over the limits (a decompression bomb)."""
    if size > MAX_CHUNK_BYTES:
        raise _Corrupt(f"declares {size} bytes uncompressed, over the {MAX_CHUNK_BYTES >> 20} MiB limit")
    if compression and size > _RATIO_FLOOR and size > MAX_CHUNK_RATIO * compressed:
        raise _Corrupt(f"declares {size} bytes uncompressed from {compressed}, over {MAX_CHUNK_RATIO}x")


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    """At most ``size`` bytes out, whatever the compressed frame claims."""
    if compression == "":
        return data
    if compression == "zstd":
        import zstandard

        claimed = zstandard.frame_content_size(data)
        if claimed >= 0 and claimed != size:
            raise _Corrupt(f"zstd frame claims {claimed} bytes, the chunk {size}")
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == "lz4":
        import lz4.frame

        out: bytes = lz4.frame.LZ4FrameDecompressor().decompress(data, max_length=size)
        return out
    raise _Corrupt(f"unknown chunk compression {compression!r}")


def _summary_section(stream: BinaryIO) -> bytes | None:
    """The summary section's records (schemas and channels again), if the stream can seek to them; the
    stream is left where it was. None for a pipe or a file without a usable footer."""
    try:
        if not stream.seekable():
            return None
        here = stream.tell()
    except (OSError, ValueError):
        return None
    try:
        end = stream.seek(0, 2)
        if end < 8 + 37:
            return None
        stream.seek(end - 37)
        tail = _read_exact(stream, 37)
        if tail[0] != _OP_FOOTER or tail[-8:] != _MAGIC:
            return None
        (start,) = _U64.unpack_from(tail, 9)
        if not 8 <= start < end - 37 or end - 37 - start > MAX_CHUNK_BYTES:
            return None
        stream.seek(start)
        summary = _read_exact(stream, end - 37 - start)
        (crc,) = _U32.unpack_from(tail, 25)
        if crc and zlib.crc32(tail[:25], zlib.crc32(summary)) != crc:  # through the footer's offset fields
            return None
        return summary
    except OSError:
        return None
    finally:
        stream.seek(here)


def summary_names(path: str) -> tuple[set[str], set[str]] | None:
    """The topics and schema names a regular MCAP file's summary section lists (its footer, then the summary),
    or None: no usable footer (a cut file), unreadable, records that do not parse."""
    try:  # non-blocking: a FIFO swapped in for the file is never waited on
        with os.fdopen(os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0)), "rb") as stream:
            summary = _summary_section(stream) or b""
        names: tuple[set[str], set[str]] = (set(), set())  # topics, schemas
        at = 0
        while at + 9 <= len(summary):
            op, length = struct.unpack_from("<BQ", summary, at)
            if op in (_OP_CHANNEL, _OP_SCHEMA):  # a channel's topic after its 2 ids, a schema's name after its id
                names[op == _OP_SCHEMA].add(_string(summary, at + 9 + (4 if op == _OP_CHANNEL else 2))[0])
            at += 9 + length
    except (OSError, _Corrupt, struct.error, UnicodeDecodeError):
        return None
    return names if summary else None


def iter_mcap_messages(stream: BinaryIO, source: str, state: McapReadState | None = None,
                       topics: Collection[str] | Callable[[str], bool] | None = None) -> Iterator[McapMessage]:
    """Yield the JSON messages of an MCAP stream in stream order, without seeking.

    ``topics``: the topics to decode (a collection or a predicate; None: every JSON channel). Other channels
    are counted in ``state.topics``, not decoded. A decoded message that is not valid JSON is an error naming
    the topic, index and log time. Damage is skipped and reported in ``state.damage`` (see the module doc);
    a stream that ends early yields what was complete and sets ``state.truncated``.
    """
    for batch in _batches(stream, source, state, topics, False):
        yield from batch


RawMessage = tuple[TopicInfo, int, int, bytes]  # (topic, index on it, log time ns, the JSON bytes)


def iter_mcap_payloads(stream: BinaryIO, source: str, state: McapReadState | None = None,
                       topics: Collection[str] | Callable[[str], bool] | None = None,
                       encoding: str = "json") -> Iterator[list[RawMessage]]:
    """:func:`iter_mcap_messages` undecoded: each chunk's messages as one list (the caller decodes them and
    raises :func:`not_json`); same records, state, damage, and the same error for bad JSON in a skipped chunk.
    ``encoding``: the channels' message encoding to hand out (``cdr``: a ROS 2 bag's, :mod:`uwbcli.io.rosbag_cut`;
    the JSON check of a skipped chunk is then not made)."""
    return _batches(stream, source, state, topics, True, encoding)


def describe_message(topic: str, index: int, log_time_ns: int) -> str:
    return f"message {index} on {topic} (log time {log_time_ns / 1e9:.9f} s)"  # what errors name


def not_json(raw: RawMessage, source: str) -> UwbError:
    return UwbError(f"{describe_message(raw[0].topic, raw[1], raw[2])} is not valid JSON", source=source)


def duplicate_error(raw: RawMessage, key: str, source: str) -> UwbError:
    """A message that names ``key`` twice in one object (:mod:`uwbcli.io.json_keys`): its error."""
    return _duplicate_error(raw[0].topic, raw[1], raw[2], key, source)


def _duplicate_error(topic: str, index: int, log_time_ns: int, key: str, source: str) -> UwbError:
    return UwbError(f"{describe_message(topic, index, log_time_ns)}: {duplicate_message(key)}", source=source)


def _batches(stream: BinaryIO, source: str, state: McapReadState | None,
             topics: Collection[str] | Callable[[str], bool] | None, raw: bool,
             encoding: str = "json") -> Iterator[list[Any]]:
    state = state if state is not None else McapReadState()
    wanted: Callable[[str], bool] = ((lambda topic: True) if topics is None else topics if callable(topics)
                                     else set(topics).__contains__)
    schemas: dict[int, tuple[str, str]] = {}
    channels: dict[int, tuple[TopicInfo, bool]] = {}  # id -> (topic info, decoded)
    by_id: dict[int, str] = {}
    loads = json.loads
    payloads: list[bytes] = []  # the decoded messages' texts, as ``out``: checked for repeated keys per chunk
    unpack_message = _U16_U32_U64_U64.unpack_from
    unpack_head = _MESSAGE_HEAD.unpack_from

    def records(buf: bytes, off: int, end: int, out: list[Any]) -> None:
        """The records in buf[off:end] (a chunk's, or one top-level record); messages appended to ``out``."""
        while off < end:
            if off + 31 <= end:  # room for a Message record's head: read in one call (other records: op, length)
                op, length, channel_id, _, log_time, publish_time = unpack_head(buf, off)
                body = off + 9
                off = body + length
                if off > end:
                    raise _Corrupt("a record past the end")
            else:
                if off + 9 > end:
                    raise _Corrupt("a record header past the end")
                op = buf[off]
                (length,) = _U64.unpack_from(buf, off + 1)
                body = off + 9
                off = body + length
                if off > end:
                    raise _Corrupt("a record past the end")
                if op == _OP_MESSAGE:
                    channel_id, _, log_time, publish_time = unpack_message(buf, body)
            if op == _OP_MESSAGE:
                chan = channels.get(channel_id)
                if chan is None:
                    state.orphans += 1
                    continue
                info, decode = chan
                info.messages += 1
                if not decode:
                    continue
                if raw:
                    out.append((info, info.messages, log_time, buf[body + 22: off]))
                    continue
                payload = buf[body + 22: off]
                try:
                    message = loads(payload)
                except (ValueError, RecursionError):
                    raise not_json((info, info.messages, log_time, b""), source) from None
                payloads.append(payload)
                out.append(McapMessage(info.topic, info.schema, message, log_time, publish_time, info.messages))
            elif op == _OP_SCHEMA:
                (schema_id,) = struct.unpack_from("<H", buf, body)
                name, after = _string(buf, body + 2)
                schema_encoding, after = _string(buf, after)
                schemas[schema_id] = (name, schema_encoding)
                if schema_encoding in _ROS_SCHEMAS:  # a ROS message definition (text): rosbag_cut's types
                    state.schema_texts[name] = (schema_encoding, _string(buf, after)[0])
            elif op == _OP_CHANNEL:
                channel_id, schema_id = struct.unpack_from("<HH", buf, body)
                topic, after = _string(buf, body + 4)
                message_encoding, _ = _string(buf, after)
                if channel_id in channels:
                    continue
                schema, schema_encoding = schemas.get(schema_id, ("", ""))
                known = state.topics.get(topic)
                if known is None:
                    known = state.topics[topic] = TopicInfo(topic, schema, schema_encoding, message_encoding)
                channels[channel_id] = (known, message_encoding == encoding and wanted(topic))
                by_id[channel_id] = topic
            elif op == _OP_HEADER:
                _, after = _string(buf, body)
                state.library, _ = _string(buf, after)
            elif op == _OP_METADATA:
                name, after = _string(buf, body)
                state.metadata[name], _ = _string_map(buf, after)

    def chunk_messages(record: bytes, out: list[Any]) -> list[Any]:
        _, _, size, crc = _CHUNK_HEAD.unpack_from(record, 0)
        compression, off = _string(record, 28)
        (n,) = _U64.unpack_from(record, off)
        payload = record[off + 8: off + 8 + n]
        if len(payload) != n:
            raise _Corrupt("compressed data past the end of the chunk")
        check_chunk_size(size, n, compression)
        try:
            data = _decompress(compression, payload, size)
        except _Corrupt:
            raise
        except Exception:  # zstd / lz4 errors: the compressed bytes are damaged
            raise _Corrupt(f"{compression} data does not decompress") from None
        if len(data) != size:
            raise _Corrupt(f"decompresses to {len(data)} bytes, the chunk declares {size}")
        if crc and zlib.crc32(data) != crc:
            raise _Corrupt("CRC mismatch")
        records(data, 0, len(data), out)
        return out

    if _read_exact(stream, len(_MAGIC)) != _MAGIC:
        raise UwbError("not an MCAP file (bad magic bytes)", source=source)
    offset = len(_MAGIC)
    last: McapDamage | None = None  # a skipped chunk, while the message indexes after it are counted
    while True:
        head = _read_exact(stream, 9)
        if len(head) < 9:
            state.truncated, state.cut_at = True, offset  # no data end: the writer never finished
            return
        op = head[0]
        (length,) = _U64.unpack_from(head, 1)
        if length > _RECORD_SIZE_LIMIT:
            state.damage.append(McapDamage(offset, f"a record (opcode 0x{op:02x}) claims {length} bytes",
                                           rest_lost=True))
            return
        if op in (_OP_DATA_END, _OP_FOOTER):  # every message is before the data end
            state.complete = True
            return
        record = _read_exact(stream, length)
        if len(record) < length:
            state.truncated, state.cut_at = True, offset
            return
        at, offset = offset, offset + 9 + length
        if op != _OP_MESSAGE_INDEX:
            last = None
        out: list[Any] = []
        payloads.clear()
        try:
            if op == _OP_CHUNK:
                state.chunks += 1
                chunk_messages(record, out)
                state.last_log_ns = _CHUNK_HEAD.unpack_from(record, 0)[1]
            elif op == _OP_MESSAGE_INDEX:
                if last is not None and last.lost is not None and len(record) >= 6:
                    channel_id, n = struct.unpack_from("<HI", record, 0)
                    topic = by_id.get(channel_id, f"channel {channel_id}")
                    last.lost[topic] = last.lost.get(topic, 0) + n // 16
                continue
            elif op in (_OP_MESSAGE, _OP_SCHEMA, _OP_CHANNEL, _OP_HEADER, _OP_METADATA):
                records(head + record, 0, 9 + length, out)
                if op == _OP_MESSAGE and length >= 22:
                    state.last_log_ns = _U64.unpack_from(record, 6)[0]
            else:
                continue
        except (_Corrupt, struct.error, UnicodeDecodeError) as err:
            # decoded one by one, these would have raised before the damage (JSON's: a CDR payload is not checked)
            for message in out if raw and encoding == "json" else ():
                try:
                    loads(message[3])
                except (ValueError, RecursionError):
                    raise not_json(message, source) from None
            reason = str(err) if isinstance(err, _Corrupt) else "its fields do not parse"
            if op == _OP_CHUNK:
                start, end = _CHUNK_HEAD.unpack_from(record, 0)[:2] if len(record) >= 28 else (None, None)
                last = McapDamage(at, reason, state.chunks, start, end, lost={})
            else:
                last = McapDamage(at, reason)
            state.damage.append(last)
            if len(state.damage) == 1:  # the channels of the chunks after it may have been in it
                summary = _summary_section(stream)
                if summary:
                    try:
                        records(summary, 0, len(summary), [])
                    except (_Corrupt, struct.error, UnicodeDecodeError):
                        pass
            continue
        repeat = first_duplicate(payloads, [m.message for m in out]) if payloads else None
        if repeat is not None:  # the messages before the first that names a key twice, then its error
            i, key = repeat
            if i:
                yield out[:i]
            raise _duplicate_error(out[i].topic, out[i].index, out[i].log_time_ns, key, source)
        if out:
            yield out

