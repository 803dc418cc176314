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
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any, BinaryIO, Literal

from uwbcli.errors import UwbError
from uwbcli.io.epoch_fields import (
    MAX_RANGE_M,
    MAX_TIME_S,
    check_anchor_id,
    check_range,
    check_tag,
    check_time,
    epoch_from_message,
)
from uwbcli.io.mcap_read import McapReadState, iter_mcap_messages
from uwbcli.io.ros_types import is_ros2_dir, ros_kind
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
from uwbcli.model import Epoch, RangeTable, check_id
from uwbcli.model.numbers import MAX_NUMBER_TEXT, parse_finite

UWB_TOPICS = (TOPIC_RANGES, TOPIC_RAW_RANGES, TOPIC_ANCHOR_RANGES, TOPIC_DEVICE_LOG, TOPIC_TRACK, TOPIC_ANCHORS)
UWB_TOPIC_PREFIXES = tuple(f"{t}/" for t in (TOPIC_POSE, TOPIC_PATH, TOPIC_UNCERTAINTY, TOPIC_TRUTH))

# The two range-log formats (either is accepted wherever a range log is read)
RangeLogFormat = Literal["csv", "mcap"]


@dataclass
class RangeLogInfo:
    """What a read found besides epochs: the format, MCAP metadata and truncation, CSV anchor columns."""

    source: str
    format: RangeLogFormat | Literal["", "ros1", "ros2"] = ""  # "" until the read has begun
    anchors: list[str] = field(default_factory=list)
    mcap: McapReadState = field(default_factory=McapReadState)
    other_topics: dict[str, int] = field(default_factory=dict)  # messages per topic other than /uwb/ranges
    allow_foreign: bool = False  # an MCAP with no uwb topic at all is listed (`uwb info`), not an error
    ros_topics: dict[str, dict[str, Any]] = field(default_factory=dict)  # a ROS bag's range topics: type, map

    def damage_warnings(self) -> list[str]:
        """One line per damaged part of an MCAP: which chunk, where, why, the epochs lost (empty if sound)."""
        lines = [f"{self.source}: {d.describe(self.mcap.chunks, TOPIC_RANGES)}" for d in self.mcap.damage]
        if self.mcap.orphans:
            lines.append(f"{self.source}: {self.mcap.orphans} messages on channels whose channel record was lost "
                         "in the damage: skipped")
        return lines

    def warnings(self) -> list[str]:
        """:meth:`damage_warnings`, then one line if the file was cut short: what the CLI prints after a read."""
        lines = self.damage_warnings()
        if self.mcap.truncated:
            lines.append(f"{self.source}: the file is cut short (a crash or a cut pipe): every complete chunk "
                         "was read")
        return lines


def is_uwb_topic(topic: str) -> bool:
    """A topic uwb writes (docs/formats.md); every other topic of an MCAP is foreign: counted, never decoded."""
    return topic in UWB_TOPICS or topic.startswith(UWB_TOPIC_PREFIXES)


def parse_number(text: str, source: str, line: int, column: str) -> float:
    """A finite float from a CSV cell (no ``1_000``, ``nan``, ``inf``), or a UwbError naming the file, line
    and column."""
    try:
        return parse_finite(text)
    except ValueError as err:
        raise UwbError(str(err), source=source, line=line, field=column) from None


def csv_rows(reader: Any, source: str) -> Iterator[list[str]]:
    """The rows of a ``csv.reader``; its errors (a field over the csv module's 131,072-character limit, a NUL
    byte, a bad quote) are one :class:`UwbError` naming the line, never a ``_csv.Error`` traceback."""
    while True:
        try:
            row = next(reader)
        except StopIteration:
            return
        except csv.Error as err:
            text = str(err)
            if "field larger than field limit" in text:
                text = f"a field is longer than {csv.field_size_limit()} characters"
            raise UwbError(f"not a valid CSV row: {text}", source=source, line=reader.line_num) from None
        yield row


def iter_csv_epochs(lines: Iterable[str], source: str, info: RangeLogInfo | None = None) -> Iterator[Epoch]:
    """Parse a wide CSV range log, validating every row; errors name the line and column."""
    reader = csv.reader(lines)
    rows = csv_rows(reader, source)
    try:
        header = next(rows)
    except StopIteration:
        raise UwbError("empty file: expected a header 't,tag[,point],<anchor ids>'", source=source) from None
    header = [h.strip() for h in header]
    if header[:1] and header[0].startswith("\ufeff"):
        header[0] = header[0][1:]
    if header[:2] != ["t", "tag"]:
        raise UwbError(f"header must start with 't,tag', found {','.join(header[:2])!r}", source=source, line=1)
    has_point = len(header) > 2 and header[2] == "point"
    has_raw = header[-1] == "raw"
    anchor_cols = header[2 + has_point: len(header) - has_raw]
    if not anchor_cols:
        raise UwbError("header names no anchor column", source=source, line=1)
    for name in anchor_cols:
        check_anchor_id(name, source, 1)
    duplicates = {a for a in anchor_cols if anchor_cols.count(a) > 1}
    if duplicates:
        raise UwbError(f"anchor column {sorted(duplicates)[0]!r} appears twice", source=source, line=1)
    if info is not None:
        info.anchors = list(anchor_cols)
        info.format = "csv"
    first_anchor = 2 + has_point
    width = len(header)
    for row in rows:
        line = reader.line_num
        if not row or (len(row) == 1 and not row[0].strip()):
            continue
        if len(row) != width:
            raise UwbError(f"has {len(row)} fields, the header has {width}", source=source, line=line)
        cell = row[0]
        try:  # the common cell inline: parse_finite's rules and |t| <= MAX_TIME_S, else the checks that say why
            t = float(cell)
            if not (-MAX_TIME_S <= t <= MAX_TIME_S and len(cell) <= MAX_NUMBER_TEXT and "_" not in cell):
                raise ValueError(cell)
        except ValueError:
            t = parse_number(cell, source, line, "t")
            check_time(t, cell.strip(), source, line)
        tag = check_tag(row[1], source, line)
        ranges: dict[str, float] = {}
        for anchor, cell in zip(anchor_cols, row[first_anchor: first_anchor + len(anchor_cols)]):
            cell = cell.strip()
            if cell:
                try:  # the common cell inline: parse_finite's rules, 0 <= r <= MAX_RANGE_M
                    value = float(cell)
                    if 0.0 <= value <= MAX_RANGE_M and len(cell) <= MAX_NUMBER_TEXT and "_" not in cell:
                        ranges[anchor] = value
                        continue
                except ValueError:
                    pass
                ranges[anchor] = check_range(parse_number(cell, source, line, anchor), cell, source, line, anchor)
        point = row[2].strip() or None if has_point else None
        if point is not None:
            check_id(point, "point", source=source, line=line, field="point")
        raw = row[-1] or None if has_raw else None
        yield Epoch(t=t, tag=tag, ranges=ranges, point=point, raw=raw)


def iter_mcap_epochs(stream: BinaryIO, source: str, info: RangeLogInfo | None = None) -> Iterator[Epoch]:
    """The epochs of an MCAP range log (topic ``/uwb/ranges``), streaming, in stream order, each checked by
    the CSV reader's rules (:mod:`uwbcli.io.epoch_fields`). Other topics are counted, not decoded; damaged
    chunks are skipped and reported in ``info.mcap`` (:meth:`RangeLogInfo.warnings`). A file none of whose
    topics is uwb's is an error naming its topics (unless ``info.allow_foreign``)."""
    info = info if info is not None else RangeLogInfo(source)
    info.format = "mcap"
    seen: dict[str, None] = {}
    state = info.mcap
    for m in iter_mcap_messages(stream, source, state, topics=(TOPIC_RANGES,)):
        epoch = epoch_from_message(m.message, lambda m=m: f"{source}: message {m.index} on {m.topic} (log time "  # type: ignore[misc]
                                   f"{m.log_time_ns / 1e9:.9f} s)", RANGES_SCHEMA_NAME, m.log_time_ns)
        for a in epoch.ranges:
            if a not in seen:
                seen[a] = None
                info.anchors.append(a)
        yield epoch
    info.other_topics = {t: ti.messages for t, ti in state.topics.items() if t != TOPIC_RANGES}
    if state.topics and not any(is_uwb_topic(t) for t in state.topics) and not info.allow_foreign:
        topics = ", ".join(f"{t.topic} ({t.schema or 'no schema'}, {t.message_encoding}, {t.messages} messages)"
                           for t in state.topics.values())
        raise UwbError(f"not a uwb range log: no {TOPIC_RANGES} topic; its topics: {topics}", source=source)


def iter_stream_epochs(stream: io.BufferedReader, source: str, info: RangeLogInfo | None = None) -> Iterator[Epoch]:
    """Epochs from an open binary stream: MCAP if it starts with the magic bytes, else CSV."""
    if is_mcap(stream):
        yield from iter_mcap_epochs(stream, source, info)
    else:
        text = io.TextIOWrapper(stream, encoding="utf-8", errors="replace", newline="")
        try:
            yield from iter_csv_epochs(text, source, info)
        finally:
            text.detach()


def read_range_log(path: str, info: RangeLogInfo | None = None) -> Iterator[Epoch]:
    """Stream the epochs of a range log (MCAP or CSV, a path or ``-``; or a ROS bag: a ROS 1 ``.bag``, a ROS 2
    MCAP or sqlite3 file or bag directory, :mod:`uwbcli.io.rosbag_read`)."""
    source = display_name(path)
    info = info if info is not None else RangeLogInfo(source)
    info.source = source
    if path != "-" and is_ros2_dir(path):
        from uwbcli.io.rosbag_read import read_ros_bag

        yield from read_ros_bag(path, None, "dir", source, info)
        return
    with open_binary_input(path) as stream:
        kind = ros_kind(stream)
        if kind is None:
            yield from iter_stream_epochs(stream, source, info)
        elif kind == "mcap" and not stream.seekable():  # stdin: told apart in a file
            from uwbcli.io.rosbag_read import spooled

            with spooled(stream, kind) as copy, open(copy, "rb") as spool:
                yield from _ros2_mcap(str(copy), spool, source, info)
        elif kind == "mcap":
            yield from _ros2_mcap(path, stream, source, info)
        else:
            from uwbcli.io.rosbag_read import read_ros_bag

            yield from read_ros_bag(path, stream, kind, source, info)


def _ros2_mcap(path: str, stream: BinaryIO, source: str, info: RangeLogInfo) -> Iterator[Epoch]:
    """An MCAP of profile ``ros2``: a ROS 2 bag when every channel is CDR; else uwb's reader (a uwb log
    recorded beside ROS topics: read, the ROS topics listed as foreign; no uwb topic: the error listing
    the topics). Told by a first pass that counts the channels' messages without decoding them; ``stream``
    must be seekable."""
    from uwbcli.io.rosbag_read import read_ros_bag

    state = McapReadState()
    for _ in iter_mcap_messages(stream, source, state, topics=()):
        pass
    stream.seek(0)
    if any(ti.message_encoding != "cdr" for ti in state.topics.values()):
        yield from iter_mcap_epochs(stream, source, info)
    else:
        yield from read_ros_bag(path, stream, "mcap", source, info)


def no_epochs_reason(info: RangeLogInfo) -> str:
    """Why a log that was read to its end gave no epoch, in a few words (for ``<file>: no epochs: ...``)."""
    if info.format == "csv":
        return "the CSV has a header but no rows"
    if info.format == "mcap":
        if info.other_topics:
            other = ", ".join(f"{n} on {topic}" for topic, n in info.other_topics.items())
            hint = ""
            if any("device_log" in topic for topic in info.other_topics):
                hint = " (a recording that kept only device lines: see `uwb info` and docs/hardware.md)"
            return f"the MCAP has no {TOPIC_RANGES} message, only {other}{hint}"
        return f"the MCAP has no {TOPIC_RANGES} message"
    if info.format in ("ros1", "ros2"):
        if not info.ros_topics:
            topics = ", ".join(f"{t.topic} ({t.schema})" for t in info.mcap.topics.values()) or "none"
            return (f"no topic of a known range type (name one with --ros-topic, docs/ros.md); its topics: "
                    f"{topics}")
        return "its range topics hold no range"
    return "the log holds no epoch"


def require_epochs(epochs: Iterable[Epoch], info: RangeLogInfo) -> Iterator[Epoch]:
    """The epochs unchanged; at the end, a :class:`UwbError` if there was none (a run that would write nothing
    fails inside its output's block, so an atomic output leaves any existing file alone)."""
    count = 0
    for epoch in epochs:
        count += 1
        yield epoch
    if not count:
        raise UwbError(f"no epochs: {no_epochs_reason(info)}", source=info.source)


def load_range_table(paths: str | Iterable[str], anchors: Iterable[str] | None = None,
                     infos: list[RangeLogInfo] | None = None) -> RangeTable:
    """Read one or more range logs whole into arrays (anchor columns: ``anchors`` or every one seen). Streamed:
    the epochs go into the table's arrays as they are read (no list of them)."""
    if isinstance(paths, str):
        paths = [paths]

    def epochs() -> Iterator[Epoch]:
        for path in paths:
            info = RangeLogInfo(display_name(path))
            if infos is not None:
                infos.append(info)
            yield from read_range_log(path, info)

    return RangeTable.from_epochs(epochs(), anchors)


# ---------------------------------------------------------------------------------------------- writers
