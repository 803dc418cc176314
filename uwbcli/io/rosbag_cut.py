"""ROS 2 MCAP bags cut short, and bag directories without their ``metadata.yaml``: what the bag holds up to the cut.

A crash or a power loss during ``ros2 bag record`` (storage ``mcap``) leaves a file without its summary and footer,
and often no ``metadata.yaml`` (rosbag2 writes it when the recording ends). rosbags refuses such a bag whole ("File
end magic is invalid"). :class:`CutMcapReader` reads it the way uwb reads its own cut MCAPs: every complete chunk,
and every message outside chunks, through uwb's MCAP record reader (:func:`uwbcli.io.mcap_read.iter_mcap_payloads`,
which frames records without seeking and stops at the first incomplete one), each CDR message decoded by rosbags'
deserialiser with the bag's own message definitions (its schema records) or, when it has none, the default
typestore's (:func:`uwbcli.io.ros_types.typestore`). It stands in for rosbags' ``AnyReader`` in
:func:`uwbcli.io.rosbag_read.iter_ros_epochs` (``connections``, ``messages``, ``deserialize``, ``close``); the
messages come in file order (a recorder writes them as they arrive), the cut and the messages kept go to the read's
:class:`uwbcli.io.mcap_state.McapReadState`, so the same warning line as for a uwb MCAP is printed.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Iterator
from io import BytesIO
from pathlib import Path
from typing import Any, NamedTuple

from uwbcli.errors import UwbError
from uwbcli.io.mcap_state import McapDamage, McapReadState
from uwbcli.io.recording_guard import MCAP_MAGIC
from uwbcli.io.ros_types import ROS1_MAGIC, mcap_files, typestore

_IDL_SEP = "=" * 80 + "\n"


class Connection(NamedTuple):
    """What ``iter_ros_epochs`` uses of a rosbags connection."""

    topic: str
    msgtype: str


def _ros1_unindexed(path: Path) -> bool:
    """Whether the ROS 1 bag's header gives no index (0: the recorder never finished), one past its end, or an
    index whose records do not run whole to the end of the file (cut inside it)."""
    with open(path, "rb") as stream:
        stream.seek(len(ROS1_MAGIC))
        first = next(_ros1_records(stream.read), None)
        size = stream.seek(0, os.SEEK_END)
        if first is None or first[0].get("op") != b"\x03":
            return False
        index = int.from_bytes(first[0].get("index_pos", b"")[:8], "little")
        if index == 0 or index >= size:
            return True
        stream.seek(index)
        end = index
        for _ in _ros1_records(stream.read):
            end = stream.tell()
        return end != size


def _cut_at(path: Path, state: McapReadState) -> int | None:
    """Where the file read into ``state`` is cut: the end of its complete records, or (its summary cut) its size;
    None if it ends with the MCAP magic, as a finished file does."""
    if state.truncated:
        return state.cut_at
    with open(path, "rb") as stream:
        size = stream.seek(0, os.SEEK_END)
        stream.seek(max(size - len(MCAP_MAGIC), 0))
        return None if stream.read() == MCAP_MAGIC else size


class CutMcapReader:
    """rosbags' ``AnyReader`` for ROS 2 MCAP files that may be cut short (see the module); ``state`` receives the
    cut, the chunks and the damage of the read (its topics are counted by the caller). ``firsts``: each file's first
    pass (its topics, definitions and cut, without decoding), if the caller made them; else made here."""

    def __init__(self, paths: list[Path], source: str, state: McapReadState,
                 firsts: list[McapReadState] | None = None) -> None:
        from uwbcli.io.mcap_read import iter_mcap_payloads

        self.paths, self.source, self.state = paths, source, state
        if firsts is None:
            firsts = []
            for path in paths:
                firsts.append(McapReadState())
                with open(path, "rb") as stream:
                    for _ in iter_mcap_payloads(stream, source, firsts[-1], topics=(), encoding="cdr"):
                        pass
        self.cut = any(_cut_at(path, first) is not None for path, first in zip(paths, firsts))
        topics: dict[str, Connection] = {}
        texts: dict[str, tuple[str, str]] = {}
        for first in firsts:
            for info in first.topics.values():
                if info.message_encoding == "cdr":
                    topics.setdefault(info.topic, Connection(info.topic, info.schema))
            texts.update(first.schema_texts)
        self.connections = list(topics.values())
        self.store = _store(texts, source)

    def messages(self, connections: list[Connection]) -> Iterator[tuple[Connection, int, bytes]]:
        from uwbcli.io.mcap_read import iter_mcap_payloads

        by_topic = {c.topic: c for c in connections}
        for path in self.paths:
            state = McapReadState()
            with open(path, "rb") as stream:
                for batch in iter_mcap_payloads(stream, self.source, state, topics=by_topic, encoding="cdr"):
                    for topic, _, log_ns, payload in batch:
                        yield by_topic[topic.topic], log_ns, payload
            whole = self.state
            several = len(self.paths) > 1  # the lines name the file
            whole.chunks += state.chunks
            whole.damage.extend(d.replace(file=path.name) if several else d for d in state.damage)
            whole.orphans += state.orphans
            if (cut := _cut_at(path, state)) is not None:
                whole.truncated, whole.cut_at = True, cut
                whole.cut_file = path.name if several else None
            if state.last_log_ns is not None:
                whole.last_log_ns = state.last_log_ns

    def deserialize(self, raw: bytes, msgtype: str) -> Any:
        return _deserialize(self.store.deserialize_cdr, raw, msgtype)

    def close(self) -> None:
        pass


def mended_reader(path: Path, kind: str, source: str, info: Any, why: str = "", first: McapReadState | None = None
                  ) -> CutMcapReader | CutRos1Reader | None:
    """A reader of what a bag rosbags refused holds, or None (not a case this module mends): a ROS 2 MCAP file cut
    short, a ROS 1 bag without its index (:class:`CutRos1Reader`), or a bag directory holding ``.mcap`` files
    whose ``metadata.yaml`` is missing or does not read (a note in ``info.notes`` says so), or one of whose files
    is cut. ``info``: the read's RangeLogInfo; ``why``: rosbags' reason (one line); ``first``: the MCAP file's first
    pass, if the caller made one (:func:`uwbcli.io.rangelog._ros2_mcap`): not read again."""
    if kind == "mcap":
        reader = CutMcapReader([path], source, info.mcap, None if first is None else [first])
        return reader if reader.cut else None
    if kind == "ros1":
        return CutRos1Reader(path, source, info.mcap) if _ros1_unindexed(path) else None
    if kind != "dir":
        return None
    files = mcap_files(str(path))
    if not files:
        return None
    names = ", ".join(f.name for f in files)
    reader = CutMcapReader(files, source, info.mcap)
    if not (path / "metadata.yaml").is_file():
        info.notes.append(f"the bag directory has no metadata.yaml (a recording that ended in a crash?): read "
                          f"its .mcap file(s) instead: {names}")
    elif not reader.cut:
        info.notes.append(f"the bag's metadata.yaml does not read (cut short?{': ' + why if why else ''}): read its "
                          f".mcap file(s) instead: {names}")
    return reader


_U32 = struct.Struct("<I")
_MAX_HEADER = 1 << 20  # a ROS 1 record header (a few fields) or a record's data (a chunk: ~768 kB) claiming more:
_MAX_DATA = 1 << 30  # ... damage, where the readable part ends


def _ros1_fields(header: bytes) -> dict[str, bytes]:
    """A ROS 1 record header's fields (``name=value``, each after its u32 length)."""
    fields, off = {}, 0
    while off + 4 <= len(header):
        (n,) = _U32.unpack_from(header, off)
        name, _, value = header[off + 4: off + 4 + n].partition(b"=")
        fields[name.decode("latin-1")] = value
        off += 4 + n
    return fields


def _ros1_records(read: Any) -> Iterator[tuple[dict[str, bytes], bytes]]:
    """The complete records (header fields, data) that ``read(n)`` gives, to the first incomplete one."""
    while True:
        head = read(4)
        if len(head) < 4 or (n := _U32.unpack(head)[0]) > _MAX_HEADER:
            return
        header = read(n)
        size = read(4)
        if len(header) < n or len(size) < 4 or (m := _U32.unpack(size)[0]) > _MAX_DATA:
            return
        data = read(m)
        if len(data) < m:
            return
        yield _ros1_fields(header), data


class CutRos1Reader:
    """rosbags' ``AnyReader`` for a ROS 1 bag without its index (cut short: a crash during ``rosbag record``, or an
    index past the end of the file): its complete chunks, in file order, decoded with each connection's own message
    definition. ``state`` receives the cut and the chunks."""

    def __init__(self, path: Path, source: str, state: McapReadState) -> None:
        self.path, self.source, self.state = path, source, state
        self.by_id: dict[int, Connection] = {}
        self.texts: dict[str, str] = {}
        self._connections()
        self.connections = list({c.topic: c for c in self.by_id.values()}.values())
        self.store = _store({name: ("ros1msg", text) for name, text in self.texts.items()}, source, 1)

    def _connections(self) -> None:
        """The connection records (first pass): those outside chunks (the index at the end, when it is there), then
        those of the chunks whose index data records (op 4, one per connection in the chunk) name a connection not
        yet known, or that have none (the last chunk before a cut): only those chunks are decompressed."""
        from rosbags.rosbag1.reader import decompressors

        chunks: list[tuple[int, int, str, set[int] | None]] = []  # data offset, size, compression, connections
        with open(self.path, "rb") as stream:
            stream.seek(len(ROS1_MAGIC))
            for fields, data in _ros1_records(stream.read):
                op = fields.get("op", b"")
                if op == b"\x05":
                    chunks.append((stream.tell() - len(data), len(data),
                                   fields.get("compression", b"").decode("latin-1"), None))
                elif op == b"\x04" and chunks:
                    conns = chunks[-1][3] if chunks[-1][3] is not None else set()
                    conns.add(int.from_bytes(fields.get("conn", b"")[:4], "little"))
                    chunks[-1] = (*chunks[-1][:3], conns)
                elif op == b"\x07":
                    self._connection(fields, data)
            for offset, size, compression, named in chunks:
                if named is not None and named <= self.by_id.keys():
                    continue
                stream.seek(offset)
                try:
                    inner = BytesIO(decompressors[compression](stream.read(size)))
                except Exception:  # not decompressed: the second pass says so
                    continue
                for inner_fields, inner_data in _ros1_records(inner.read):
                    if inner_fields.get("op", b"") == b"\x07":
                        self._connection(inner_fields, inner_data)
        self.by_id = dict(sorted(self.by_id.items()))  # in the order they were made (the recorder numbers them)

    def _connection(self, fields: dict[str, bytes], data: bytes) -> None:
        """A connection record's topic and type (and message definition), if its id is not known yet."""
        from rosbags.typesys.msg import normalize_msgtype

        conn = int.from_bytes(fields.get("conn", b"")[:4], "little")
        if conn in self.by_id:
            return
        info = _ros1_fields(data)
        topic = fields.get("topic", b"").decode("utf-8", "replace")
        msgtype = normalize_msgtype(info.get("type", b"").decode("utf-8", "replace"))
        self.by_id[conn] = Connection(topic, msgtype)
        if text := info.get("message_definition", b"").decode("utf-8", "replace"):
            self.texts[msgtype] = text

    def _messages(self) -> Iterator[tuple[Connection, int, bytes]]:
        from rosbags.rosbag1.reader import decompressors

        with open(self.path, "rb") as stream:
            end = stream.seek(len(ROS1_MAGIC))
            lost: dict[str, int] | None = None  # the messages of the chunk just skipped, by topic
            for fields, data in _ros1_records(stream.read):
                start, end = end, stream.tell()  # this record's offset; the end of the complete records
                op = fields.get("op", b"")
                if op == b"\x04" and lost is not None:  # the index of a skipped chunk: its messages, counted
                    known = self.by_id.get(int.from_bytes(fields.get("conn", b"")[:4], "little"))
                    topic = known.topic if known is not None else "a connection lost with it"
                    lost[topic] = lost.get(topic, 0) + int.from_bytes(fields.get("count", b"")[:4], "little")
                    continue
                lost = None
                if op == b"\x05":  # a chunk: its messages
                    self.state.chunks += 1
                    compression = fields.get("compression", b"").decode("latin-1")
                    try:
                        inner = BytesIO(decompressors[compression](data))
                    except Exception as err:  # an unknown compression, or bz2 / lz4 data that does not decompress
                        why = f"unknown compression {compression!r}" if isinstance(err, KeyError) else \
                            f"{compression} data does not decompress"
                        lost = {}
                        self.state.damage.append(McapDamage(start, why, self.state.chunks, lost=lost))
                        continue
                    records = list(_ros1_records(inner.read))
                elif op == b"\x02":  # a message outside chunks
                    records = [(fields, data)]
                else:
                    continue
                for inner_fields, inner_data in records:
                    if inner_fields.get("op", b"") != b"\x02":
                        continue
                    conn = int.from_bytes(inner_fields.get("conn", b"")[:4], "little")
                    if conn in self.by_id and len(time := inner_fields.get("time", b"")) == 8:
                        sec, nsec = struct.unpack("<II", time)
                        self.state.last_log_ns = log_ns = sec * 1_000_000_000 + nsec
                        yield self.by_id[conn], log_ns, inner_data
                    elif conn not in self.by_id:  # its connection record lost with a damaged chunk
                        self.state.orphans += 1
            self.state.truncated, self.state.cut_at = True, end

    def messages(self, connections: list[Connection]) -> Iterator[tuple[Connection, int, bytes]]:
        wanted = set(connections)
        for connection, log_ns, raw in self._messages():
            if connection in wanted:
                yield connection, log_ns, raw

    def deserialize(self, raw: bytes, msgtype: str) -> Any:
        return _deserialize(self.store.deserialize_ros1, raw, msgtype)

    def close(self) -> None:
        pass


def _deserialize(decode: Any, raw: bytes, msgtype: str) -> Any:
    from rosbags.highlevel import AnyReaderError

    try:
        return decode(raw, msgtype)
    except Exception as err:  # rosbags' SerdeError, or a struct/index error of a short message
        raise AnyReaderError(str(err) or type(err).__name__) from None


def _store(texts: dict[str, tuple[str, str]], source: str, ros_version: int = 2) -> Any:
    """A typestore of the bag's own definitions (as rosbags' AnyReader makes it), else the default one."""
    from rosbags.typesys import Stores, TypesysError, get_types_from_idl, get_types_from_msg, get_typestore

    if not texts:
        return typestore(ros_version)
    types: dict[str, Any] = {}
    try:
        for name, (encoding, text) in texts.items():
            if encoding in ("ros2msg", "ros1msg"):
                types.update(get_types_from_msg(text, name))
            elif text.startswith(f"{_IDL_SEP}IDL: "):
                for part in text.split(_IDL_SEP)[1:]:
                    types.update(get_types_from_idl(part.split("\n", 1)[1]))
            else:
                types.update(get_types_from_idl(text))
        store = get_typestore(Stores.EMPTY)
        store.register(types)
    except (TypesysError, ValueError, IndexError) as err:
        raise UwbError(f"not a readable ROS bag: its message definitions do not parse: {err}", source=source) from None
    return store
