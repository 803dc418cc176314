"""Range logs, CSV ("wide") and MCAP: one reader and one writer for each, and format detection.

CSV: header ``t,tag[,point],<anchor ids>[,raw]``; t in seconds, tag a string, point the reference point the
tag stood on, one column per anchor (metres, empty = no range), raw the device line(s), CSV-quoted.
MCAP: one JSON message per epoch per tag on ``/uwb/ranges`` (schema ``uwb.Ranges``), log time = host
receive time. Both hold t, tag, point, ranges and raw; conversion keeps every value exactly (floats are
written with ``repr``, which round-trips). MCAP alone keeps the device fields and the log time.
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Callable, Iterable, Iterator
from contextlib import nullcontext
from itertools import islice
from typing import Any, BinaryIO, Literal, TypeVar

from uwbcli.errors import UwbError
from uwbcli.io.epoch_fields import epoch_from_message
from uwbcli.io.mcap_state import McapReadState
from uwbcli.io.rangelog_csv import (
    CsvLayout,
    csv_epoch,
    csv_layout,
    csv_range_tables,
    csv_rows,
    numbered_rows,
    parse_number,
)
from uwbcli.io.ros_types import ROS_TRACK, is_ros2_dir, is_ros_track, ros_kind
from uwbcli.io.schemas import (
    RANGES_SCHEMA_NAME,
    TOPIC_ANCHOR_RANGES,
    TOPIC_ANCHORS,
    TOPIC_DEVICE_LOG,
    TOPIC_PATH,
    TOPIC_POSE,
    TOPIC_RANGES,
    TOPIC_RAW_RANGES,
    TOPIC_TRACK,
    TOPIC_TRUTH,
    TOPIC_UNCERTAINTY,
)
from uwbcli.io.streams import display_name, is_mcap, open_binary_input
from uwbcli.io.textlines import csv_text
from uwbcli.model import Epoch, RangeTable
from uwbcli.model.record import Record

__all__ = ["RangeLogFormat", "RangeLogInfo", "csv_rows", "iter_csv_epochs", "iter_csv_range_tables",
           "iter_mcap_epochs", "iter_stream_epochs", "load_range_table", "no_epochs_reason", "parse_number",
           "read_range_chunks", "read_range_log", "require_epochs"]

UWB_TOPICS = (TOPIC_RANGES, TOPIC_RAW_RANGES, TOPIC_ANCHOR_RANGES, TOPIC_DEVICE_LOG, TOPIC_TRACK, TOPIC_ANCHORS)
UWB_TOPIC_PREFIXES = tuple(f"{t}/" for t in (TOPIC_POSE, TOPIC_PATH, TOPIC_UNCERTAINTY, TOPIC_TRUTH))

T = TypeVar("T")

# The two range-log formats (either is accepted wherever a range log is read)
RangeLogFormat = Literal["csv", "mcap"]


class RangeLogInfo(Record):
    """What a read found besides epochs: the format, MCAP metadata and truncation, CSV anchor columns."""

    source: str
    format: RangeLogFormat | Literal["", "ros1", "ros2"] = ""  # "" until the read has begun
    anchors: list[str]
    mcap: McapReadState
    other_topics: dict[str, int]  # messages per topic other than /uwb/ranges
    allow_foreign: bool = False  # an MCAP with no uwb topic at all is listed (`uwb info`), not an error
    ros_topics: dict[str, dict[str, Any]]  # a ROS bag's range topics: type, map
    cut_last_line: bool = False  # a CSV file whose last line has no line end (cut short? its last row is read)
    notes: list[str]  # what the reader mended, one line each (a ROS 2 bag directory without its metadata.yaml)

    def __init__(self, source: str, format: RangeLogFormat | Literal["", "ros1", "ros2"] = "",
                 anchors: list[str] | None = None, mcap: McapReadState | None = None,
                 other_topics: dict[str, int] | None = None, allow_foreign: bool = False,
                 ros_topics: dict[str, dict[str, Any]] | None = None, cut_last_line: bool = False,
                 notes: list[str] | None = None) -> None:
        self.source = source
        self.notes = [] if notes is None else notes
        self.cut_last_line = cut_last_line
        self.format = format
        self.anchors = [] if anchors is None else anchors
        self.mcap = McapReadState() if mcap is None else mcap
        self.other_topics = {} if other_topics is None else other_topics
        self.allow_foreign = allow_foreign
        self.ros_topics = {} if ros_topics is None else ros_topics

    def damage_warnings(self) -> list[str]:
        """One line per damaged part of an MCAP: which chunk, where, why, the epochs lost (empty if sound)."""
        epochs_topic = TOPIC_RANGES if self.format == "mcap" else None  # a ROS bag's: messages lost
        lines = [f"{self.source}: {note}" for note in self.notes]
        lines += [f"{self.source}: {d.describe(self.mcap.chunks, epochs_topic)}" for d in self.mcap.damage]
        if self.mcap.orphans:
            lines.append(f"{self.source}: {self.mcap.orphans} messages on channels whose channel record was lost "
                         "in the damage: skipped")
        if self.cut_last_line:
            lines.append(f"{self.source}: the last line has no line end: if the file was cut short (a crash, a "
                         "copy in progress) its last row's numbers may be cut too (check it, or delete the row)")
        return lines

    def mcap_done(self, source: str) -> None:
        """The end of an MCAP read: the other topics counted; a file none of whose topics is uwb's is an error
        naming its topics (unless ``allow_foreign``)."""
        state = self.mcap
        self.other_topics = {t: ti.messages for t, ti in state.topics.items() if t != TOPIC_RANGES}
        if state.topics and not any(is_uwb_topic(t) for t in state.topics) and not self.allow_foreign:
            topics = ", ".join(f"{t.topic} ({t.schema or 'no schema'}, {t.message_encoding}, {t.messages} messages)"
                               for t in state.topics.values())
            raise UwbError(f"not a uwb range log: no {TOPIC_RANGES} topic; its topics: {topics}", source=source)

    def warnings(self) -> list[str]:
        """:meth:`damage_warnings`, then one line if the file was cut short: what the CLI prints after a read."""
        lines = self.damage_warnings()
        if cut := self.mcap.cut_warning():
            lines.append(f"{self.source}: {cut}")
        return lines


def is_uwb_topic(topic: str) -> bool:
    """A topic uwb writes (docs/formats.md); every other topic of an MCAP is foreign: counted, never decoded."""
    return topic in UWB_TOPICS or topic.startswith(UWB_TOPIC_PREFIXES)


def iter_csv_epochs(lines: Iterable[str], source: str, info: RangeLogInfo | None = None) -> Iterator[Epoch]:
    """Parse a wide CSV range log, validating every row; errors name the line and column."""
    reader = csv.reader(lines)
    layout = _csv_header(csv_rows(reader, source), source, info)
    for line, row in numbered_rows(reader, source):
        epoch = csv_epoch(row, line, layout, source)
        if epoch is not None:
            yield epoch


def iter_csv_range_tables(lines: Iterable[str], source: str, info: RangeLogInfo | None = None,
                          chunk: int = 4096) -> Iterator[RangeTable]:
    """The epochs of :func:`iter_csv_epochs` as tables of at most ``chunk`` epochs (anchors: the header's),
    plain chunks converted a column at a time (:mod:`uwbcli.io.rangelog_csv`); the same values and errors."""
    lines = iter(lines)
    reader = csv.reader(lines)  # the header only (it may be quoted); the rows go on from the next line
    layout = _csv_header(csv_rows(reader, source), source, info)
    yield from csv_range_tables(lines, layout, source, reader.line_num, chunk)


def _csv_header(rows: Iterator[list[str]], source: str, info: RangeLogInfo | None) -> CsvLayout:
    try:
        header = next(rows)
    except StopIteration:
        raise UwbError("empty file: expected a header 't,tag[,point],<anchor ids>'", source=source) from None
    layout = csv_layout(header, source)
    if info is not None:
        info.anchors = list(layout.anchors)
        info.format = "csv"
    return layout


def iter_mcap_epochs(stream: BinaryIO, source: str, info: RangeLogInfo | None = None) -> Iterator[Epoch]:
    """The epochs of an MCAP range log (topic ``/uwb/ranges``), streaming, in stream order, each checked by
    the CSV reader's rules (:mod:`uwbcli.io.epoch_fields`). Other topics are counted, not decoded; damaged
    chunks are skipped and reported in ``info.mcap`` (:meth:`RangeLogInfo.warnings`). A file none of whose
    topics is uwb's is an error naming its topics (unless ``info.allow_foreign``)."""
    from uwbcli.io.mcap_read import describe_message, iter_mcap_messages  # not on the CSV path

    info = info if info is not None else RangeLogInfo(source)
    info.format = "mcap"
    seen: dict[str, None] = {}
    state = info.mcap
    for m in iter_mcap_messages(stream, source, state, topics=(TOPIC_RANGES,)):
        where = lambda m=m: f"{source}: {describe_message(m.topic, m.index, m.log_time_ns)}"  # noqa: E731
        epoch = epoch_from_message(m.message, where, RANGES_SCHEMA_NAME, m.log_time_ns)
        for a in epoch.ranges:
            if a not in seen:
                seen[a] = None
                info.anchors.append(a)
        yield epoch
    info.mcap_done(source)


def iter_stream_epochs(stream: io.BufferedReader, source: str, info: RangeLogInfo | None = None) -> Iterator[Epoch]:
    """Epochs from an open binary stream: MCAP if it starts with the magic bytes, else CSV."""
    return _stream_items(stream, source, info, iter_csv_epochs, iter_mcap_epochs)


def _same(epochs: Iterator[Epoch]) -> Iterator[Epoch]:
    return epochs


def _stream_items(stream: io.BufferedReader, source: str, info: RangeLogInfo | None,
                  from_csv: Callable[[Iterable[str], str, RangeLogInfo | None], Iterator[T]],
                  from_mcap: Callable[[BinaryIO, str, RangeLogInfo | None], Iterator[T]]) -> Iterator[T]:
    if is_mcap(stream):
        yield from from_mcap(stream, source, info)
    else:
        with csv_text(stream, source) as text:
            yield from from_csv(text, source, info)
        if info is not None and stream.seekable():  # read to its end: was the last line complete?
            stream.seek(-1, io.SEEK_END)
            info.cut_last_line = stream.read(1) not in (b"\n", b"\r")


def read_range_log(path: str, info: RangeLogInfo | None = None, stream: io.BufferedReader | None = None
                   ) -> Iterator[Epoch]:
    """Stream the epochs of a range log (MCAP or CSV, a path or ``-``; or a ROS bag: a ROS 1 ``.bag``, a ROS 2
    MCAP or sqlite3 file or bag directory, :mod:`uwbcli.io.rosbag_read`); ``stream``: read from it instead of
    opening ``path`` (``-``: a copy of stdin, :mod:`uwbcli.io.spool`)."""
    return _read(path, info, iter_csv_epochs, iter_mcap_epochs, _same, stream)


def read_range_chunks(path: str, info: RangeLogInfo | None = None, chunk: int = 4096) -> Iterator[RangeTable]:
    """The epochs of :func:`read_range_log` as consecutive tables of at most ``chunk`` epochs, in file order,
    with the same values, errors (the epochs before a bad one come first, in a shorter chunk if need be) and
    ``info``. Anchor columns: a CSV's header's (a fast parser, :mod:`uwbcli.io.rangelog_csv`); else the anchors
    seen so far, in first-seen order (a later chunk may have more: map columns by anchor id)."""
    def from_csv(lines: Iterable[str], source: str, info: RangeLogInfo | None) -> Iterator[RangeTable]:
        return iter_csv_range_tables(lines, source, info, chunk)

    def from_mcap(stream: BinaryIO, source: str, info: RangeLogInfo | None) -> Iterator[RangeTable]:
        from uwbcli.io.mcap_chunks import iter_mcap_range_tables  # not on the CSV path

        return iter_mcap_range_tables(stream, source, info if info is not None else RangeLogInfo(source), chunk)

    return _read(path, info, from_csv, from_mcap, lambda epochs: epoch_chunks(epochs, chunk))


def epoch_chunks(epochs: Iterable[Epoch], chunk: int = 4096) -> Iterator[RangeTable]:
    """Epochs as tables of at most ``chunk`` (anchors: every one seen so far, first-seen order); on an error,
    the epochs read before it come first."""
    seen: dict[str, None] = {}
    it = iter(epochs)
    while True:
        block: list[Epoch] = []
        try:
            block.extend(islice(it, chunk))
        except Exception:
            if block:
                yield _table(block, seen)
            raise
        if not block:
            return
        yield _table(block, seen)


def _table(block: list[Epoch], seen: dict[str, None]) -> RangeTable:
    for epoch in block:
        for a in epoch.ranges:
            if a not in seen:
                seen[a] = None
    return RangeTable.from_epochs(block, list(seen))


def _read(path: str, info: RangeLogInfo | None,
          from_csv: Callable[[Iterable[str], str, RangeLogInfo | None], Iterator[T]],
          from_mcap: Callable[[BinaryIO, str, RangeLogInfo | None], Iterator[T]],
          from_epochs: Callable[[Iterator[Epoch]], Iterator[T]], given: io.BufferedReader | None = None
          ) -> Iterator[T]:
    """A range log's items: ``from_csv`` of a CSV's lines, ``from_mcap`` of a uwb MCAP stream, ``from_epochs``
    of any other format's epochs (ROS bags)."""
    source = display_name(path)
    info = info if info is not None else RangeLogInfo(source)
    info.source = source
    if given is None and path != "-" and is_ros2_dir(path):
        from uwbcli.io.rosbag_read import read_ros_bag

        yield from from_epochs(read_ros_bag(path, None, "dir", source, info))
        return
    with nullcontext(given) if given is not None else open_binary_input(path) as stream:
        kind = ros_kind(stream)
        if kind is None and _binary_format(path) and not getattr(stream, "peek", lambda n: b"?")(1):
            raise UwbError(f"empty file: expected {_binary_format(path)}", source=source)
        if kind is None:
            yield from _stream_items(stream, source, info, from_csv, from_mcap)
        elif kind == "mcap" and not stream.seekable():  # stdin: told apart in a file
            from uwbcli.io.rosbag_read import spooled

            with spooled(stream, kind) as copy, open(copy, "rb") as spool:
                yield from from_epochs(_ros2_mcap(str(copy), spool, source, info))
        elif kind == "mcap":
            yield from from_epochs(_ros2_mcap(path, stream, source, info))
        else:
            from uwbcli.io.rosbag_read import read_ros_bag

            yield from from_epochs(read_ros_bag(path, stream, kind, source, info))


_BINARY_FORMATS = {".bag": "a ROS 1 bag", ".mcap": "an MCAP file", ".db3": "a ROS 2 sqlite3 bag"}


def _binary_format(path: str) -> str | None:
    """The format a binary log's name promises (``.bag``, ``.mcap``, ``.db3``), or None: what an empty file of
    that name was meant to be (not a CSV without its header)."""
    return _BINARY_FORMATS.get(os.path.splitext(path)[1].lower())


def _ros2_mcap(path: str, stream: BinaryIO, source: str, info: RangeLogInfo) -> Iterator[Epoch]:
    """An MCAP of profile ``ros2``: a ROS 2 bag when every channel is CDR; else uwb's reader (a uwb log
    recorded beside ROS topics: read, the ROS topics listed as foreign; no uwb topic: the error listing
    the topics). Told by a first pass that counts the channels' messages without decoding them; ``stream``
    must be seekable."""
    from uwbcli.io.mcap_read import iter_mcap_messages
    from uwbcli.io.rosbag_read import read_ros_bag

    state = McapReadState()
    for _ in iter_mcap_messages(stream, source, state, topics=()):
        pass
    stream.seek(0)
    if any(ti.message_encoding != "cdr" for ti in state.topics.values()):
        yield from iter_mcap_epochs(stream, source, info)
    else:
        yield from read_ros_bag(path, stream, "mcap", source, info, state)  # its first pass: a cut one's reader


def no_epochs_reason(info: RangeLogInfo) -> str:
    """Why a log that was read to its end gave no epoch, in a few words (for ``<file>: no epochs: ...``)."""
    if info.format == "csv":
        return "the CSV has a header but no rows"
    if info.format == "mcap":
        state = info.mcap
        if state.truncated or state.damage:  # the ranges were in what was lost, not absent
            lost = [f"{len(state.damage)} damaged chunk(s) skipped"] if state.damage else []
            if state.truncated:
                lost.append("the file is cut short (a crash or a cut pipe) before any complete chunk")
            return f"{'; '.join(lost)}: no {TOPIC_RANGES} message could be read"
        if info.other_topics:
            other = ", ".join(f"{n} on {topic}" for topic, n in info.other_topics.items())
            hint = ""
            if any("device_log" in topic for topic in info.other_topics):
                hint = " (a recording that kept only device lines: see `uwb info` and docs/hardware.md)"
            return f"the MCAP has no {TOPIC_RANGES} message, only {other}{hint}"
        return f"the MCAP has no {TOPIC_RANGES} message"
    if info.format in ("ros1", "ros2"):
        if info.mcap.damaged:  # the range topics' messages (or their connection records) were in what was lost
            orphans = f", {info.mcap.orphans} later messages whose connection was lost with them" \
                if info.mcap.orphans else ""
            return f"{len(info.mcap.damage)} damaged chunk(s) skipped{orphans}: no range message could be read"
        if info.mcap.truncated:
            return f"{info.mcap.cut_warning()}: no range message was in it"
        if not info.ros_topics and is_ros_track({t.topic: t.schema for t in info.mcap.topics.values()}):
            return f"not a range log: {ROS_TRACK}: give the range log it was made from"
        if not info.ros_topics:
            topics = ", ".join(f"{t.topic} ({t.schema})" for t in info.mcap.topics.values()) or "none"
            return (f"no topic of a known range type (name one with --ros-topic, docs/ros.md); its topics: "
                    f"{topics}")
        return "its range topics hold no range"
    return "the log holds no epoch"


def require_epochs(epochs: Iterable[T], info: RangeLogInfo) -> Iterator[T]:
    """The epochs (or range chunks) unchanged; at the end, a :class:`UwbError` if there was none (a run that
    would write nothing fails inside its output's block, so an atomic output leaves any existing file alone)."""
    count = 0
    for epoch in epochs:
        count += 1
        yield epoch
    if not count:
        raise UwbError(f"no epochs: {no_epochs_reason(info)}", source=info.source)


def load_range_table(paths: str | Iterable[str], anchors: Iterable[str] | None = None,
                     infos: list[RangeLogInfo] | None = None, require: bool = False) -> RangeTable:
    """Read one or more range logs whole into arrays (anchor columns: ``anchors`` or every one seen). Streamed:
    the epochs go into the table's arrays as they are read (no list of them). ``require``: a log without
    epochs is an error naming it (:func:`require_epochs`, ``uwb localize``'s), not an empty table."""
    if isinstance(paths, str):
        paths = [paths]

    def epochs() -> Iterator[Epoch]:
        for path in paths:
            info = RangeLogInfo(display_name(path))
            if infos is not None:
                infos.append(info)
            yield from require_epochs(read_range_log(path, info), info) if require else read_range_log(path, info)

    return RangeTable.from_epochs(epochs(), anchors)


# ---------------------------------------------------------------------------------------------- writers
