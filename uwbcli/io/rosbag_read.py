"""ROS 1 bags and ROS 2 bags (MCAP or sqlite3 storage) as range logs, through ``rosbags`` (the ``ros`` extra).

Which topics are read (docs/ros.md): every topic of a known type (:data:`KNOWN_TYPES`), or, when
``--ros-topic`` names topics, only those. A topic map says where the range, the tag id and the anchor id are
in the message (a field path such as ``header.frame_id``, or ``@ID`` for a fixed id), which time stamps it
(``header``: the header stamp; ``log``: the bag's receive time) and, for a message holding a list of ranges,
the list field (``items``; the other paths are then relative to an item). An id may also be ``topic:N``, the
N-th part of the topic name (``/T1/range_A0`` with ``topic:1``: ``T1``), for a message that names no tag.

Grouping single ranges into epochs (per tag, in the bag's time order, as the DecaRangeRTLS reader groups
its RR lines): a range joins the tag's open epoch unless its anchor already has a range in that epoch or its
time is more than ``window_s`` from the epoch's first range; then the open epoch is complete and the range
opens the next. An epoch's t is its first range's time. A message with a list of ranges is one epoch.

Every value goes through the range-log rules (:mod:`uwbcli.io.epoch_fields`): a finite, non-negative range,
ids by the id rule; an error names the topic, the message's index on it and its log time.
``sensor_msgs/Range`` follows REP 117: an infinite range is "no reading" (skipped and counted), not an error.
A range that is a float32 value (sensor_msgs/Range's is a float32) is read as its shortest decimal (3.471, not
3.4709999561309814), which is what the device printed.
"""

from __future__ import annotations

import math
import os
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, BinaryIO

from uwbcli.errors import UwbError
from uwbcli.io.epoch_fields import check_anchor_id, check_range, check_tag, check_time
from uwbcli.io.mcap_state import McapReadState
from uwbcli.io.ros_types import (  # noqa: F401  (ROS1_MAGIC .. ros_kind: told apart there, named here too)
    KNOWN_MSG_DEFS,
    ROS1_MAGIC,
    SQLITE_MAGIC,
    is_ros2_dir,
    ns_to_seconds,
    reader_error,
    ros_kind,
    rosbags,
    shortest_float32,
    stamp_ns,
    typestore,
    window_note,
    zero_stamp_note,
)
from uwbcli.io.stops import received
from uwbcli.model import Epoch

DEFAULT_WINDOW_S = 0.05


@dataclass(frozen=True)
class TopicMap:
    """Where a message's range, tag and anchor are (field paths, or ``@ID``) and which time it carries."""

    range: str | None = None
    tag: str | None = None
    anchor: str | None = None
    time: str | None = None  # "header" or "log"
    items: str | None = None  # a list field: one range per item, the paths relative to the item
    rep117: bool = False  # sensor_msgs/Range: an infinite range is no reading

    def merged(self, other: TopicMap) -> TopicMap:
        """This map with every field ``other`` sets replaced."""
        return replace(self, **{k: v for k, v in vars(other).items() if v is not None and k != "rep117"})

    def describe(self) -> str:
        parts = [f"{k}={v}" for k in ("items", "range", "tag", "anchor", "time") if (v := getattr(self, k))]
        return ",".join(parts)


# The types read by default; the tag of a message that names none is --ros-tag
KNOWN_TYPES: dict[str, TopicMap] = {
    "sensor_msgs/msg/Range": TopicMap(range="range", anchor="header.frame_id", rep117=True),
    "uwb_ros/msg/RangeStamped": TopicMap(range="range", tag="from_id", anchor="to_id"),
    "localizer_dwm1001/msg/Anchor": TopicMap(range="distance", anchor="id"),  # no header: log time
    "dwm1001c_ros/msg/UWBMeas": TopicMap(items="measurements", range="dist", anchor="id"),
}
assert all(t in KNOWN_MSG_DEFS or t.startswith("sensor_msgs/") for t in KNOWN_TYPES)

_MAP_KEYS = ("range", "tag", "anchor", "time", "items")


@dataclass(frozen=True)
class RosReadOptions:
    """The ``--ros-*`` options: topic maps by topic, the default tag, the default time source, the window."""

    topics: dict[str, TopicMap] = field(default_factory=dict)
    tag: str = "T0"
    time: str = "header"
    window_s: float = DEFAULT_WINDOW_S


ROS_OPTIONS: ContextVar[RosReadOptions | None] = ContextVar("ROS_OPTIONS", default=None)


@contextmanager
def ros_options(options: RosReadOptions) -> Iterator[None]:
    """Every ROS bag read inside the block uses ``options``."""
    token = ROS_OPTIONS.set(options)
    try:
        yield
    finally:
        ROS_OPTIONS.reset(token)


def parse_topic_map(spec: str) -> tuple[str, TopicMap]:
    """``TOPIC[:key=value,...]`` (keys range, tag, anchor, time, items) -> (topic, map); ValueError if bad."""
    topic, _, rest = spec.partition(":")
    if not topic.startswith("/"):
        raise ValueError(f"{spec!r}: a topic starts with '/' (TOPIC:range=FIELD,anchor=FIELD,...)")
    values: dict[str, Any] = {}
    for item in filter(None, (p.strip() for p in rest.split(","))):
        key, eq, value = item.partition("=")
        if not eq or key not in _MAP_KEYS or not value:
            raise ValueError(f"{item!r}: expected key=value with a key of {', '.join(_MAP_KEYS)}")
        if key == "time" and value not in ("header", "log"):
            raise ValueError(f"time={value}: the time source is 'header' or 'log'")
        values[key] = value
    return topic, TopicMap(**values)


_SUFFIX = {"ros1": ".bag", "sqlite3": ".db3", "mcap": ".mcap"}


@contextmanager
def bag_path(path: str, stream: BinaryIO, kind: str) -> Iterator[Path]:
    """A path rosbags can open: the file itself when its name ends as rosbags expects, else a copy of the
    stream (stdin, a pipe, another name) in a temporary directory, removed afterwards."""
    if path != "-" and os.path.isfile(path) and path.endswith(_SUFFIX[kind]):
        yield Path(path)
        return
    with spooled(stream, kind) as copy:
        yield copy


@contextmanager
def spooled(stream: BinaryIO, kind: str) -> Iterator[Path]:
    """The rest of ``stream`` copied to a temporary file named as rosbags expects (removed afterwards)."""
    from uwbcli.io.scratch import scratch_dir  # removed on every exit, a run stopped early too

    with scratch_dir("uwb-bag-") as tmp:
        copy = tmp / f"input{_SUFFIX[kind]}"
        with open(copy, "wb") as out:  # a private scratch copy, not an output
            shutil.copyfileobj(stream, out, 1 << 20)
        yield copy


def _field(msg: Any, path: str, where: str | None) -> Any:
    value = msg
    for name in path.split("."):
        if not hasattr(value, name):
            raise UwbError(f"the message has no field {path!r}", source=where, field=path)
        value = getattr(value, name)
    return value


def topic_part(spec: str, topic: str, where: str | None) -> str:
    """``topic:N``: the N-th part (1-based) of the topic name (``/T1/range_A0``, ``topic:1`` -> ``T1``)."""
    parts = [p for p in topic.split("/") if p]
    n = int(spec.removeprefix("topic:"))
    if not 1 <= n <= len(parts):
        raise UwbError(f"{spec}: topic {topic} has {len(parts)} parts", source=where)
    return parts[n - 1]


def is_topic_part(spec: str) -> bool:
    return spec.startswith("topic:") and spec[6:].isdigit()


def _id(msg: Any, path: str | None, default: str, what: str, topic: str) -> str:
    """An id: ``default`` (no path), ``@ID``, ``topic:N``, or a field's value (a string or an integer)."""
    if path is None:
        return default
    if path.startswith("@"):
        return path[1:]
    if is_topic_part(path):
        return topic_part(path, topic, None)
    value = _field(msg, path, None)
    if isinstance(value, bool) or not isinstance(value, (str, int)) and not hasattr(value, "__index__"):
        raise UwbError(f"{what} field {path!r} holds {type(value).__name__}, not an id", field=path)
    if isinstance(value, str):
        return value[1:] if value.startswith("/") else value  # a ROS 1 frame id's leading slash (/A0)
    return str(int(value))


def _owner(msg: Any, item: Any, path: str | None) -> Any:
    """Whose field ``path`` is: a list item's when it has that field, else the message's."""
    if item is msg or not path or path.startswith("@") or is_topic_part(path):
        return msg
    return item if hasattr(item, path.split(".")[0]) else msg


def _range_value(msg: Any, path: str, rep117: bool, where: str | None) -> float | None:
    value = _field(msg, path, where)
    if isinstance(value, bool) or not isinstance(value, (int, float)) and not hasattr(value, "__float__"):
        raise UwbError(f"range field {path!r} holds {type(value).__name__}, not a number", source=where,
                       field=path)
    number = float(value)
    if math.isinf(number) and rep117:
        return None  # REP 117: no reading
    if not math.isfinite(number):
        raise UwbError(f"range {number} is not a finite number", source=where, field=path)
    return check_range(shortest_float32(number), repr(number), where, None, path)


@dataclass
class _Open:
    t: float
    log_ns: int
    ranges: dict[str, float]
    last: float = 0.0  # the time of its latest range


def _maps(connections: list[Any], options: RosReadOptions, source: str) -> dict[str, TopicMap]:
    """The map of every topic read: the named ones (merged over their type's), else every known type's."""
    types = {c.topic: c.msgtype for c in connections}
    for topic in options.topics:
        if topic not in types:
            have = ", ".join(f"{t} ({m})" for t, m in sorted(types.items())) or "none"
            raise UwbError(f"--ros-topic {topic}: no such topic in the bag; its topics: {have}", source=source)
    chosen = options.topics or {t: TopicMap() for t, m in types.items() if m in KNOWN_TYPES}
    maps: dict[str, TopicMap] = {}
    for topic, given in chosen.items():
        base = KNOWN_TYPES.get(types[topic], TopicMap())
        merged = base.merged(given)
        if merged.range is None or merged.anchor is None:
            raise UwbError(f"topic {topic} ({types[topic]}) is not a known range type: name its fields with "
                           f"--ros-topic '{topic}:range=FIELD,anchor=FIELD[,tag=FIELD|@ID][,time=header|log]'",
                           source=source)
        maps[topic] = merged
    return maps


def iter_ros_epochs(path: Path, source: str, kind: str, info: Any, first: McapReadState | None = None
                    ) -> Iterator[Epoch]:
    """The epochs of the ROS bag at ``path`` (a ``.bag``, ``.mcap``, ``.db3`` file or a bag directory);
    ``info`` a :class:`uwbcli.io.rangelog.RangeLogInfo` (not imported: rangelog imports this module); ``first``:
    what a first pass over an MCAP file learned (its topics, definitions and cut), for a cut one's reader."""
    rosbags(f"reading a {'ROS 1' if kind == 'ros1' else 'ROS 2'} bag", source)
    from rosbags.highlevel import AnyReader

    from uwbcli.io.mcap_read import TopicInfo

    options = ROS_OPTIONS.get() or RosReadOptions()
    is1 = kind == "ros1"
    info.format = "ros1" if is1 else "ros2"
    reader: Any
    try:
        if kind == "mcap" and first is not None and first.damage:  # rosbags stops at a damaged chunk: uwb's
            from uwbcli.io.rosbag_cut import CutMcapReader  # record reader skips it (a warning) and reads on

            reader = CutMcapReader([path], source, info.mcap, [first])
        else:
            reader = AnyReader([path], default_typestore=typestore(1 if is1 else 2))
            reader.open()
    except (UwbError, KeyboardInterrupt):
        raise
    except Exception as err:  # rosbags' errors, or anything its parsers raise on damaged bytes (a KeyError,
        from uwbcli.io.rosbag_cut import mended_reader  # an OverflowError, an AssertionError, a MemoryError)

        if received() is not None:  # a stop signal inside the reader's C code: the stop's doing
            raise
        why = reader_error(err)
        reader = mended_reader(path, kind, source, info, why, first)  # cut short, or its metadata.yaml lost
        if reader is None:
            raise UwbError(f"not a readable ROS bag: {why}", source=source) from None
    try:
        connections = list(reader.connections)
        for c in connections:
            info.mcap.topics.setdefault(c.topic, TopicInfo(c.topic, c.msgtype, "ros1msg" if is1 else "ros2msg",
                                                           "ros1" if is1 else "cdr", 0))
        maps = _maps(connections, options, source)
        for topic, m in maps.items():
            info.ros_topics[topic] = {"type": info.mcap.topics[topic].schema, "ranges": 0, "skipped": 0,
                                      "map": m.describe()}
        yield from _epochs(_read_messages(reader, connections, source), reader, maps, options, source, info)
    finally:
        reader.close()
    info.other_topics = {t: ti.messages for t, ti in info.mcap.topics.items() if t not in maps}


def _read_messages(reader: Any, connections: list[Any], source: str) -> Iterator[Any]:
    """``reader.messages()``, any error of its parsers on damaged bytes (a size field, a corrupt sqlite3 page, an
    unindexed MCAP out of order ...) one line, after the epochs before it (yielded already)."""
    messages = reader.messages(connections=connections)
    while True:
        try:
            item = next(messages)
        except StopIteration:
            return
        except (UwbError, KeyboardInterrupt):
            raise
        except Exception as err:
            if received() is not None:  # a stop signal inside the reader's C code: the stop's doing
                raise
            why = reader_error(err)
            raise UwbError(f"not a readable ROS bag: {why}", source=source) from None
        yield item


def _epochs(messages: Iterator[Any], reader: Any, maps: dict[str, TopicMap], options: RosReadOptions,
            source: str, info: Any) -> Iterator[Epoch]:
    open_epochs: dict[str, _Open] = {}
    window = options.window_s

    def close(tag: str) -> Epoch:
        e = open_epochs.pop(tag)
        split[0] += 1
        return Epoch(t=e.t, tag=tag, ranges=e.ranges, log_time_ns=e.log_ns)

    defaults: dict[str, str] = {}  # the tag of a topic's messages that name none
    stamped: dict[str, list[int]] = {}  # a topic timed by its headers: [messages, zero stamps]
    split = [0, 0, 0.0]  # epochs grouped; of them closed by the window before an anchor they lacked; its largest gap
    for connection, log_ns, raw in messages:
        topic = connection.topic
        topic_info = info.mcap.topics[topic]
        topic_info.messages += 1
        m = maps.get(topic)
        if m is None:
            continue

        def where(n: int = topic_info.messages, topic: str = topic, log_ns: int = log_ns) -> str:
            return f"{source}: message {n} on {topic} (log time {log_ns / 1e9:.9f} s)"

        try:
            msg = reader.deserialize(raw, connection.msgtype)
        except Exception as err:  # rosbags' SerdeError, a struct / index / key / overflow error of damaged bytes
            raise UwbError(f"does not decode as {connection.msgtype}: {err}", source=where()) from None
        try:
            default_tag = defaults.get(topic)
            if default_tag is None:
                default_tag = defaults[topic] = topic_part(options.tag, topic, None) \
                    if is_topic_part(options.tag) else options.tag
            use_header = (m.time or options.time) == "header" and hasattr(msg, "header")
            stamp = stamp_ns(_field(msg, "header.stamp", None)) if use_header else log_ns
            if use_header:  # messages, zero stamps
                counts = stamped.setdefault(topic, [0, 0])
                counts[0] += 1
                counts[1] += stamp == 0
            t = ns_to_seconds(stamp)
            check_time(t, repr(t), None, None)
            items = _field(msg, m.items, None) if m.items else [msg]
            if not isinstance(items, (list, tuple)):
                raise UwbError(f"items field {m.items!r} holds {type(items).__name__}, not a list of "
                               "messages", field=m.items)
            found: list[tuple[str, str, float]] = []
            for item in items:
                tag = check_tag(_id(_owner(msg, item, m.tag), m.tag, default_tag, "tag", topic), None, None)
                anchor = check_anchor_id(_id(item, m.anchor, "", "anchor", topic), None, None, "anchor id")
                value = _range_value(item, m.range or "", m.rep117, None)
                if value is None:
                    info.ros_topics[topic]["skipped"] += 1
                    continue
                found.append((tag, anchor, value))
        except UwbError as err:
            raise UwbError(err.message, source=where(), field=err.field) from None
        info.ros_topics[topic]["ranges"] += len(found)
        if m.items:  # a list of ranges: one epoch per tag it names
            by_tag: dict[str, dict[str, float]] = {}
            for tag, anchor, value in found:
                by_tag.setdefault(tag, {})[anchor] = value
            for tag, ranges in by_tag.items():
                if tag in open_epochs:
                    yield close(tag)
                yield Epoch(t=t, tag=tag, ranges=ranges, log_time_ns=log_ns)
            continue
        for tag, anchor, value in found:
            e = open_epochs.get(tag)
            if e is not None and (anchor in e.ranges or abs(t - e.t) > window):
                if anchor not in e.ranges and abs(t - e.last) <= window:  # the sweep went on: not a dropout's gap
                    split[1:] = [split[1] + 1, max(split[2], abs(t - e.t))]
                yield close(tag)
                e = None
            if e is None:
                e = open_epochs[tag] = _Open(t, log_ns, {})
            e.ranges[anchor], e.last = value, t
    for tag in sorted(open_epochs, key=lambda k: open_epochs[k].t):
        yield close(tag)
    info.notes.extend(note for topic, (n, zeros) in stamped.items() if (note := zero_stamp_note(topic, n, zeros)))
    info.notes.extend(note for note in [window_note(int(split[0]), int(split[1]), split[2], window)] if note)


def read_ros_bag(path: str, stream: BinaryIO | None, kind: str, source: str, info: Any,
                 first: McapReadState | None = None) -> Iterator[Epoch]:
    """The epochs of a ROS bag given as a path (a bag directory: ``stream`` None) or an open stream (``first``: see
    :func:`iter_ros_epochs`)."""
    if stream is None:
        yield from iter_ros_epochs(Path(path), source, "dir", info)
        return
    with bag_path(path, stream, kind) as p:
        yield from iter_ros_epochs(p, source, kind, info, first)
