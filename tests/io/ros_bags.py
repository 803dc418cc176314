"""Test helpers: ROS bags built with rosbags' own writers (ROS 1, ROS 2 MCAP, ROS 2 sqlite3) from range epochs."""

from __future__ import annotations

import csv
from collections.abc import Iterable
from decimal import Decimal
from pathlib import Path

from tests.conftest import SAMPLES

Ranges = tuple[float, str, dict[str, float]]  # t, tag, ranges by anchor


def walk_epochs(limit: int | None = None) -> list[Ranges]:
    """The epochs of samples/sim/walk.csv (t, tag, ranges)."""
    with open(SAMPLES / "sim" / "walk.csv", newline="") as f:
        rows = list(csv.reader(f))
    header = rows[0]
    out = [(float(r[0]), r[1], {a: float(v) for a, v in zip(header[2:], r[2:]) if v}) for r in rows[1:]]
    return out[:limit]


def _ns(t: float) -> int:
    """Exact nanoseconds of the decimal t (t * 1e9 is off by up to 128 ns at Unix times)."""
    return int(Decimal(repr(t)) * 10**9)


def _store(ros1: bool, msg_defs: dict[str, str] | None):
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    for name, text in (msg_defs or {}).items():
        store.register(get_types_from_msg(text, name))
    return store


class BagWriter:
    """One bag of kind ``ros1`` (``.bag``), ``mcap`` or ``sqlite3`` (a ROS 2 bag directory)."""

    def __init__(self, path: Path, kind: str, msg_defs: dict[str, str] | None = None) -> None:
        self.kind = kind
        self.ros1 = kind == "ros1"
        self.store = _store(self.ros1, msg_defs)
        if self.ros1:
            from rosbags.rosbag1 import Writer

            self.writer = Writer(path)
        else:
            from rosbags.rosbag2 import StoragePlugin, Writer

            plugin = StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3
            self.writer = Writer(path, version=9, storage_plugin=plugin)
        self.path = path
        self.connections: dict[str, object] = {}

    def __enter__(self) -> BagWriter:
        self.writer.open()
        return self

    def __exit__(self, *exc) -> None:
        self.writer.close()

    def stamp(self, t: float):
        ns = _ns(t)
        return self.store.types["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)

    def header(self, t: float, frame_id: str = ""):
        Header = self.store.types["std_msgs/msg/Header"]
        if self.ros1:
            return Header(seq=0, stamp=self.stamp(t), frame_id=frame_id)
        return Header(stamp=self.stamp(t), frame_id=frame_id)

    def write(self, topic: str, msgtype: str, msg, log_time_ns: int) -> None:
        if topic not in self.connections:
            self.connections[topic] = self.writer.add_connection(topic, msgtype, typestore=self.store)
        data = (self.store.serialize_ros1 if self.ros1 else self.store.serialize_cdr)(msg, msgtype)
        self.writer.write(self.connections[topic], log_time_ns, data)

    def sensor_range(self, topic: str, t: float, anchor: str, value: float, log_time_ns: int | None = None) -> None:
        Range = self.store.types["sensor_msgs/msg/Range"]
        msg = Range(header=self.header(t, anchor), radiation_type=2, field_of_view=0.0, min_range=0.0,
                    max_range=100.0, range=value)
        self.write(topic, "sensor_msgs/msg/Range", msg, _ns(t) if log_time_ns is None else log_time_ns)


def write_range_bag(path: Path, kind: str, epochs: Iterable[Ranges]) -> Path:
    """``sensor_msgs/Range`` per anchor topic ``/uwb/range_<anchor>`` (frame id = anchor); returns the path
    to give `uwb`: the .bag, the .mcap file inside an MCAP bag directory, or the sqlite3 bag directory."""
    with BagWriter(path, kind) as bag:
        for t, _tag, ranges in epochs:
            for anchor, value in ranges.items():
                bag.sensor_range(f"/uwb/range_{anchor}", t, anchor, value)
    if kind == "mcap":
        return next(path.glob("*.mcap"))
    return path
