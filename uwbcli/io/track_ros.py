"""Tracks for ROS and evo: a ROS 2 bag (MCAP, ``ros2`` profile, CDR), a ROS 1 bag, TUM trajectory files.

Every trusted fix (a row with x and y whose status is ``ok``, or that has no status) is a pose: position
(x, y, z), z the track's z column when it has one, else the tag height (or 0); orientation a yaw from the
velocity (|v| > 0.05 m/s, as the Foxglove pose), else none. A fix that failed a check (gated, suspect, ...)
is left out, as ``uwb bench`` leaves it out of its scores: evo's APE on these files is bench's RMSE.

- ``ros2`` / ``ros1``: ``/uwb/pose/<tag>`` a ``geometry_msgs/msg/PoseStamped`` per fix (header stamp = t,
  frame ``uwb``); ``/uwb/path/<tag>`` one ``nav_msgs/msg/Path`` of the tag's fixes, at its last fix's time;
  ``/uwb/anchors`` a ``visualization_msgs/msg/MarkerArray`` (a sphere and a label per anchor) at the first
  row's time. Log time = t. The bag is built whole when the run ends (or stops), then written through the
  output rule of :mod:`uwbcli.io.streams` (atomic, ``-`` for stdout).
- ``tum``: ``timestamp tx ty tz qx qy qz qw`` per fix, numbers written with ``repr`` (they read back
  exactly), one file per tag: ``-o track.tum`` is the file for a single tag; with several tags each gets
  ``track.<tag>.tum`` (the tag before the extension). Stdout holds one tag only.
"""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from uwbcli.errors import UwbError
from uwbcli.io.diskfull import write_error
from uwbcli.io.rangelog_write import format_number
from uwbcli.io.ros_types import message, ros_time, rosbags, seconds_to_ns, typestore
from uwbcli.io.streams import OutputFile, open_binary_output, open_text_output, refuse_input_as_output
from uwbcli.model import Site

FRAME_ID = "uwb"
ROS_TRACK_FORMATS = ("ros2", "ros1", "tum")
MIN_SPEED_FOR_HEADING = 0.05  # m/s


def _number(value: Any) -> float | None:
    if value is None or isinstance(value, str):
        return None
    number = float(value)
    return number if math.isfinite(number) else None


def row_pose(row: dict[str, Any], z: float) -> tuple[float, float, float, float, float, float, float] | None:
    """(x, y, z, qx, qy, qz, qw) of a row, or None for a row without a trusted fix (no x, y; a status not ok)."""
    x, y = _number(row.get("x")), _number(row.get("y"))
    if x is None or y is None or row.get("status", "ok") not in ("ok", None):
        return None
    row_z = _number(row.get("z"))
    vx, vy = _number(row.get("vx")), _number(row.get("vy"))
    yaw = math.atan2(vy, vx) if vx is not None and vy is not None and math.hypot(vx, vy) > MIN_SPEED_FOR_HEADING \
        else 0.0
    return x, y, z if row_z is None else row_z, 0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)


def tum_paths(output: str, tags: Sequence[str]) -> dict[str, str]:
    """The file of each tag: ``output`` itself for one tag, else ``<stem>.<tag><ext>``."""
    if len(tags) <= 1:
        return {tag: output for tag in tags}
    if output == "-":
        raise UwbError(f"the track has {len(tags)} tags ({', '.join(tags)}) and a TUM file holds one: give -o "
                       "FILE.tum (one FILE.<tag>.tum per tag)")
    stem, ext = os.path.splitext(output)
    return {tag: f"{stem}.{tag}{ext}" for tag in tags}


class _Buffered:
    """Rows kept per tag as poses (t, pose); the file is written by :meth:`finish`."""

    def __init__(self, output: str, site: Site, tag_height: float | None, inputs: Sequence[str | None]) -> None:
        self.output = output
        self.site = site
        self.z = float(tag_height if tag_height is not None else site.tag_height or 0.0)
        self.inputs = list(inputs)
        self.first_t: float | None = None
        self.poses: dict[str, list[tuple[float, tuple[float, ...]]]] = {}
        self._finished = False

    def write(self, row: dict[str, Any]) -> None:
        t = float(row["t"])
        if self.first_t is None:
            self.first_t = t
        pose = row_pose(row, self.z)
        tag_poses = self.poses.setdefault(str(row["tag"]), [])
        if pose is not None:
            tag_poses.append((t, pose))

    def write_block(self, block: dict[str, Any]) -> None:
        from uwbcli.io.track import block_rows

        for row in block_rows(block):
            self.write(row)

    def flush(self) -> None:  # the file is written whole at the end
        pass

    def finish(self) -> None:
        if not self._finished:
            self._finished = True
            self._write()

    def _write(self) -> None:
        raise NotImplementedError


class TumTrackWriter(_Buffered):
    """One TUM trajectory file per tag (:func:`tum_paths`)."""

    def _write(self) -> None:
        """Every tag's file opened (checked: a folder, a recording, an input there) before any is written, and
        committed together: one that cannot be written leaves every path as it was."""
        paths = tum_paths(self.output, list(self.poses))
        for path in paths.values():
            if path != self.output:
                refuse_input_as_output(path, self.inputs)
        if list(paths.values()) == ["-"]:
            with open_text_output("-") as stdout:
                stdout.write(self._text(next(iter(paths))))
            return
        outs: list[OutputFile] = []
        try:
            for path in paths.values():
                outs.append(OutputFile(path, binary=False))
            for part, tag in zip(outs, paths):
                part.handle.write(self._text(tag).encode("utf-8"))
            for part in outs:
                part.commit()
        except OSError as err:
            raise write_error(err, outs[-1].path if outs else self.output) from None
        finally:
            for part in outs:
                part.close()

    def _text(self, tag: str) -> str:
        return "".join(" ".join([format_number(t), *(repr(v) for v in pose)]) + "\n" for t, pose in self.poses[tag])


class RosBagTrackWriter(_Buffered):
    """A ROS 2 MCAP bag (``ros_version`` 2) or a ROS 1 bag (1) of poses, paths and anchor markers."""

    def __init__(self, output: str, site: Site, tag_height: float | None, inputs: Sequence[str | None],
                 ros_version: int) -> None:
        super().__init__(output, site, tag_height, inputs)
        self.ros_version = ros_version
        rosbags(f"--format ros{ros_version}")
        self.store = typestore(ros_version)

    def _header(self, t: float) -> Any:
        return message(self.store, "std_msgs/msg/Header", stamp=ros_time(self.store, seconds_to_ns(t)),
                       frame_id=FRAME_ID)

    def _pose(self, t: float, pose: tuple[float, ...]) -> Any:
        s = self.store
        x, y, z, qx, qy, qz, qw = pose
        return message(s, "geometry_msgs/msg/PoseStamped", header=self._header(t), pose=message(
            s, "geometry_msgs/msg/Pose", position=message(s, "geometry_msgs/msg/Point", x=x, y=y, z=z),
            orientation=message(s, "geometry_msgs/msg/Quaternion", x=qx, y=qy, z=qz, w=qw)))

    def _markers(self, t: float) -> Any:
        s = self.store
        markers = []
        for i, (anchor, coords) in enumerate(self.site.anchors.items()):
            position = message(s, "geometry_msgs/msg/Point", x=float(coords[0]), y=float(coords[1]),
                               z=float(coords[2]) if len(coords) > 2 else 0.0)
            pose = message(s, "geometry_msgs/msg/Pose", position=position,
                           orientation=message(s, "geometry_msgs/msg/Quaternion", w=1.0))
            for kind, scale, rgba, text in ((2, 0.25, (1.0, 0.45, 0.1, 1.0), ""), (9, 0.3, (1.0, 1.0, 1.0, 1.0),
                                                                                     anchor)):
                markers.append(message(
                    s, "visualization_msgs/msg/Marker", header=self._header(t), ns="anchors", id=2 * i + (kind == 9),
                    type=kind, action=0, pose=pose, frame_locked=True, text=text,
                    scale=message(s, "geometry_msgs/msg/Vector3", x=scale, y=scale, z=scale),
                    color=message(s, "std_msgs/msg/ColorRGBA", r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])))
        return message(s, "visualization_msgs/msg/MarkerArray", markers=markers)

    def _write(self) -> None:
        with tempfile.TemporaryDirectory(prefix="uwb-bag-") as tmp:
            bag = Path(tmp) / "track"
            self._build(bag)
            built = bag if self.ros_version == 1 else next(bag.glob("*.mcap"))
            with open(built, "rb") as src, open_binary_output(self.output) as out:
                while chunk := src.read(1 << 20):
                    out.write(chunk)

    def _build(self, bag: Path) -> None:
        s = self.store
        if self.ros_version == 1:
            from rosbags.rosbag1 import Writer as Writer1

            writer: Any = Writer1(bag)
            serialize = s.serialize_ros1
        else:
            from rosbags.rosbag2 import StoragePlugin, Writer

            writer = Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP)
            serialize = s.serialize_cdr
        messages: list[tuple[int, str, str, Any]] = []  # log time, topic, type, message
        if self.first_t is not None and self.site.anchors:
            messages.append((self._ns(self.first_t), "/uwb/anchors", "visualization_msgs/msg/MarkerArray",
                             self._markers(self.first_t)))
        for tag, poses in self.poses.items():
            stamped = [self._pose(t, pose) for t, pose in poses]
            messages.extend((self._ns(t), f"/uwb/pose/{tag}", "geometry_msgs/msg/PoseStamped", m)
                            for (t, _), m in zip(poses, stamped))
            if poses:
                path = message(s, "nav_msgs/msg/Path", header=self._header(poses[-1][0]), poses=stamped)
                messages.append((self._ns(poses[-1][0]), f"/uwb/path/{tag}", "nav_msgs/msg/Path", path))
        messages.sort(key=lambda m: m[0])
        with writer:
            connections: dict[str, Any] = {}
            for log_time, topic, msgtype, msg in messages:
                if topic not in connections:
                    connections[topic] = writer.add_connection(topic, msgtype, typestore=s)
                writer.write(connections[topic], log_time, serialize(msg, msgtype))

    @staticmethod
    def _ns(t: float) -> int:
        return max(0, seconds_to_ns(t))


def ros_track_writer(fmt: str, output: str, site: Site, tag_height: float | None,
                     inputs: Sequence[str | None]) -> TumTrackWriter | RosBagTrackWriter:
    """The writer of ``fmt`` (one of :data:`ROS_TRACK_FORMATS`)."""
    if fmt == "tum":
        return TumTrackWriter(output, site, tag_height, inputs)
    return RosBagTrackWriter(output, site, tag_height, inputs, 2 if fmt == "ros2" else 1)
