"""samples/ros/walk_ros2.mcap: samples/sim/walk.csv as a ROS 2 bag (MCAP storage), written with rosbags.

One sensor_msgs/msg/Range per range on /uwb/range_<anchor> (header.frame_id = the anchor, header.stamp = the
epoch's t, log time = t), the way a per-anchor ROS range driver publishes. Usage:
    python samples/make_ros_bag.py samples/sim/walk.csv samples/ros/walk_ros2.mcap     (needs uwbcli[ros])
"""

from __future__ import annotations

import csv
import shutil
import sys
import tempfile
from decimal import Decimal
from pathlib import Path

from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore


def main(walk_csv: str, out: str) -> None:
    store = get_typestore(Stores.ROS2_HUMBLE)
    Time, Header, Range = (store.types[n] for n in ("builtin_interfaces/msg/Time", "std_msgs/msg/Header",
                                                    "sensor_msgs/msg/Range"))
    with open(walk_csv, newline="") as f:
        rows = list(csv.reader(f))
    anchors = rows[0][2:]
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "walk"
        with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
            conns = {a: writer.add_connection(f"/uwb/range_{a}", "sensor_msgs/msg/Range", typestore=store)
                     for a in anchors}
            for row in rows[1:]:
                ns = int(Decimal(row[0]) * 10**9)  # exact: float(t) * 1e9 is off by up to 128 ns
                for anchor, cell in zip(anchors, row[2:]):
                    if cell:
                        msg = Range(header=Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id=anchor),
                                    radiation_type=0, field_of_view=0.0, min_range=0.0,
                                    max_range=100.0, range=float(cell))
                        writer.write(conns[anchor], ns, store.serialize_cdr(msg, "sensor_msgs/msg/Range"))
        shutil.copyfile(next(bag.glob("*.mcap")), out)


if __name__ == "__main__":
    main(*sys.argv[1:3])
