"""MCAP with JSON messages: one writer and one reader that every MCAP format of uwb goes through.

The writer registers each topic with its JSON schema on first use, names the library ``uwbcli <version>``,
works on pipes (see :class:`uwbcli.io.streams.TellingWriter`) and can ``flush()`` a chunk so a live reader
downstream sees it and a crash loses at most what came after. The reader never seeks: it reads files and
pipes alike, yields messages in stream order, and a file cut short (no summary, a partial record) still
yields every complete chunk, telling the caller it was truncated.
"""

from __future__ import annotations

import json
import struct
import time
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any, BinaryIO

from uwbcli import __version__
from uwbcli.errors import UwbError
from uwbcli.io.schemas import SCHEMAS

LIBRARY = f"uwbcli {__version__}"


def _json_bytes(obj: Any) -> bytes:
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()


class McapJsonWriter:
    """Write JSON messages to MCAP topics; each topic's schema comes from :data:`SCHEMAS`."""

    def __init__(self, stream: BinaryIO, *, chunk_size: int = 256 * 1024, compress: bool = True) -> None:
        from mcap.writer import CompressionType, Writer

        self._writer = Writer(
            stream,
            chunk_size=chunk_size,
            compression=CompressionType.ZSTD if compress else CompressionType.NONE,
        )
        self._writer.start(profile="", library=LIBRARY)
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
        channel_id = self.channel(topic, schema_name)
        if log_time_ns is None:
            log_time_ns = time.time_ns()
        self._writer.add_message(
            channel_id=channel_id,
            log_time=log_time_ns,
            publish_time=log_time_ns if publish_time_ns is None else publish_time_ns,
            data=_json_bytes(message),
            sequence=self._sequence[topic],
        )
        self._sequence[topic] += 1
        self.message_count += 1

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


@dataclass
class McapMessage:
    topic: str
    schema_name: str
    message: dict[str, Any]
    log_time_ns: int
    publish_time_ns: int


@dataclass
class McapReadState:
    """What the reader learned besides the messages: header library, metadata, truncation."""

    library: str | None = None
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    truncated: bool = False
    complete: bool = False  # the end of the data section was reached


_MAGIC = b"\x89MCAP0\r\n"
_RECORD_SIZE_LIMIT = 1 << 30
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
_OP_METADATA, _OP_DATA_END = 0x0C, 0x0F
_U16_U32_U64_U64 = struct.Struct("<HIQQ")  # a Message record's channel id, sequence, log and publish time
_U64 = struct.Struct("<Q")
_U32 = struct.Struct("<I")


class _Corrupt(Exception):
    """A record that cannot be parsed (or a chunk that fails its CRC): the stream ends there."""


def _read_exact(stream: BinaryIO, n: int) -> bytes:
    data = stream.read(n) or b""
    if len(data) == n:
        return data
    parts = [data]
    got = len(data)
    while got < n:
        more = stream.read(n - got)
        if not more:
            break
        parts.append(more)
        got += len(more)
    return b"".join(parts)


def _string(buf: bytes, off: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, off)
    end = off + 4 + n
    if end > len(buf):
        raise _Corrupt("string past the end of its record")
    return buf[off + 4: end].decode("utf-8"), end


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


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(data)
    raise _Corrupt(f"unknown chunk compression {compression!r}")


def iter_mcap_messages(stream: BinaryIO, source: str, state: McapReadState | None = None) -> Iterator[McapMessage]:
    """Yield every JSON message of an MCAP stream in stream order, without seeking.

    A stream that ends early (a crash, a cut pipe) yields what was complete and sets ``state.truncated``.
    A message that is not valid JSON is an error naming the topic and sequence.

    The records are parsed here with ``struct`` (opcode, length, fields; chunks decompressed whole and their
    CRC checked), not through mcap's StreamReader and its per-record objects: about 3x faster on a range log.
    Records other than header, schema, channel, message, chunk, metadata, data end and footer are skipped.
    """
    state = state if state is not None else McapReadState()
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str]] = {}
    loads = json.loads
    unpack_message = _U16_U32_U64_U64.unpack_from

    def messages(buf: bytes, off: int, end: int) -> Iterator[McapMessage]:
        """The records in buf[off:end] (a chunk's, or one top-level record)."""
        while off < end:
            if off + 9 > end:
                raise _Corrupt("a record header past the end")
            op = buf[off]
            (length,) = _U64.unpack_from(buf, off + 1)
            body = off + 9
            off = body + length
            if off > end:
                raise _Corrupt("a record past the end")
            if op == _OP_MESSAGE:
                channel_id, sequence, log_time, publish_time = unpack_message(buf, body)
                chan = channels.get(channel_id)
                if chan is None:
                    raise UwbError(f"message on unknown channel id {channel_id}", source=source)
                try:
                    message = loads(buf[body + 22: off])
                except ValueError:
                    raise UwbError(f"message {sequence} on {chan[0]} is not valid JSON", source=source) from None
                yield McapMessage(chan[0], chan[1], message, log_time, publish_time)
            elif op == _OP_SCHEMA:
                (schema_id,) = struct.unpack_from("<H", buf, body)
                schemas[schema_id], _ = _string(buf, body + 2)
            elif op == _OP_CHANNEL:
                channel_id, schema_id = struct.unpack_from("<HH", buf, body)
                topic, _ = _string(buf, body + 4)
                channels[channel_id] = (topic, schemas.get(schema_id, ""))
            elif op == _OP_HEADER:
                _, after = _string(buf, body)
                state.library, _ = _string(buf, after)
            elif op == _OP_METADATA:
                name, after = _string(buf, body)
                state.metadata[name], _ = _string_map(buf, after)

    if _read_exact(stream, len(_MAGIC)) != _MAGIC:
        raise UwbError("not an MCAP file (bad magic bytes)", source=source)
    try:
        while True:
            head = _read_exact(stream, 9)
            if len(head) < 9:
                state.truncated = True  # no data end: the writer never finished
                return
            op = head[0]
            (length,) = _U64.unpack_from(head, 1)
            if length > _RECORD_SIZE_LIMIT:
                state.truncated = True
                return
            if op in (_OP_DATA_END, _OP_FOOTER):  # every message is before the data end
                state.complete = True
                return
            record = _read_exact(stream, length)
            if len(record) < length:
                state.truncated = True
                return
            if op == _OP_CHUNK:
                _, _, size, crc = struct.unpack_from("<QQQI", record, 0)
                compression, off = _string(record, 28)
                (n,) = _U64.unpack_from(record, off)
                try:
                    data = _decompress(compression, record[off + 8: off + 8 + n], size)
                except _Corrupt:
                    raise
                except Exception:  # a corrupt chunk: keep what came before it
                    raise _Corrupt("chunk does not decompress") from None
                if len(data) != size or (crc and zlib.crc32(data) != crc):
                    raise _Corrupt("chunk CRC mismatch")
                yield from messages(data, 0, len(data))
            elif op in (_OP_MESSAGE, _OP_SCHEMA, _OP_CHANNEL, _OP_HEADER, _OP_METADATA):
                yield from messages(head + record, 0, 9 + length)
    except (_Corrupt, struct.error, UnicodeDecodeError):
        state.truncated = True
        return
