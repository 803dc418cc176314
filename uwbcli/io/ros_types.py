"""ROS message types for the bag readers and writers, through ``rosbags`` (the optional ``ros`` extra).

The one home of: importing rosbags (one clear line when the extra is missing), the typestores (ROS 2 Humble /
ROS 1 Noetic plus the UWB range messages of :data:`KNOWN_MSG_DEFS`, registered from their ``.msg`` text, for
bags that carry no definitions), building a message with every field not given at its default, and ROS time.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any, BinaryIO

from uwbcli.errors import UwbError
from uwbcli.io.recording_guard import MCAP_MAGIC

# Message definitions of the UWB range types read by default (docs/ros.md), as their packages publish them;
# a bag's own embedded definitions take precedence over these.
KNOWN_MSG_DEFS: dict[str, str] = {
    # MILUV (decargroup/miluv) and uwb_ros: one two-way range between two transceivers
    "uwb_ros/msg/RangeStamped": "std_msgs/Header header\nint32 from_id\nint32 to_id\nfloat64 range\n"
                                "float64 covariance\n",
    # 20chix/dwm1001_ros (localizer_dwm1001): one anchor and its distance to the tag, a topic per anchor
    "localizer_dwm1001/msg/Anchor": "string id\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 distance\n",
    # brozb/dwm1001_ros (dwm1001c_ros): every anchor the tag ranged to in one update
    "dwm1001c_ros/msg/Anchor": "string id\ngeometry_msgs/Point location\nfloat64 dist\n",
    "dwm1001c_ros/msg/UWBMeas": "dwm1001c_ros/Anchor[] measurements\n",
}


ROS1_MAGIC = b"#ROSBAG V2.0\n"
SQLITE_MAGIC = b"SQLite format 3\x00"


def ros_kind(stream: BinaryIO) -> str | None:
    """``"ros1"`` (a ROS 1 bag), ``"sqlite3"`` (a ROS 2 sqlite3 bag), ``"mcap"`` (a ROS 2 MCAP: profile ``ros2``)
    from the first bytes of a buffered stream (peeked, not consumed), or None. Told apart here (light), so that a CSV
    or uwb MCAP log does not load the bags' reader (:mod:`uwbcli.io.rosbag_read`)."""
    peek = getattr(stream, "peek", None)
    if peek is None:
        return None
    head = b""
    for _ in range(8):  # a pipe may deliver the first bytes in pieces
        more = peek(64)[:64]
        if len(more) <= len(head):
            break
        head = more
        if len(head) >= 32:
            break
    if head.startswith(ROS1_MAGIC):
        return "ros1"
    if head.startswith(SQLITE_MAGIC):
        return "sqlite3"
    if head.startswith(MCAP_MAGIC) and len(head) >= 8 + 9 + 4 and head[8] == 0x01:
        n = int.from_bytes(head[17:21], "little")
        return "mcap" if n == 4 and head[21:25] == b"ros2" else None
    return None


def is_ros2_dir(path: str) -> bool:
    """A ROS 2 bag directory: its metadata.yaml, or (a recording that crashed before writing it) the ``.mcap`` files
    of one recording (:func:`mcap_files`: one file, or ``<stem>_<N>.mcap`` of one stem) whose first is a ROS 2 MCAP
    (profile ``ros2``: a folder of uwb's own MCAP logs is not a bag, nor one of separate recordings)."""
    if not os.path.isdir(path):
        return False
    if os.path.exists(os.path.join(path, "metadata.yaml")):
        return True
    files = mcap_files(path)
    stems = {m.group(1) if (m := re.fullmatch(r"(.+)_\d+\.mcap", f.name)) else None for f in files}
    if not files or len(files) > 1 and (len(stems) > 1 or None in stems):
        return False
    try:
        with open(files[0], "rb") as f:
            return ros_kind(f) == "mcap"
    except OSError:
        return False


def mcap_files(directory: str) -> list[Path]:
    """The ``.mcap`` files (not directories) of a bag directory, in recording order (``bag_0``, ``bag_1``, ...,
    ``bag_10``)."""
    try:
        names = [n for n in os.listdir(directory) if n.endswith(".mcap") and os.path.isfile(os.path.join(directory, n))]
    except OSError:
        return []
    key = lambda n: [int(p) if p.isdigit() else p for p in re.split(r"(\d+)", n)]  # noqa: E731
    return [Path(directory) / n for n in sorted(names, key=key)]


def rosbags(what: str = "a ROS bag", source: str | None = None) -> Any:
    """The ``rosbags`` package, or a UwbError saying which extra to install."""
    try:
        import rosbags as module
        import rosbags.typesys  # noqa: F401
    except ImportError:
        raise UwbError(f"{what} needs the 'ros' extra: pip install 'uwbcli[ros]'", source=source) from None
    return module


def typestore(ros_version: int, extra: dict[str, str] | None = None) -> Any:
    """A typestore of ROS 2 Humble (2) or ROS 1 Noetic (1) with :data:`KNOWN_MSG_DEFS` (and ``extra``,
    type name -> ``.msg`` text) registered."""
    rosbags()
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE if ros_version == 2 else Stores.ROS1_NOETIC)
    types: dict[str, Any] = {}
    for name, text in {**KNOWN_MSG_DEFS, **(extra or {})}.items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


_BASE_DEFAULTS = {"string": "", "bool": False, "float32": 0.0, "float64": 0.0}
_NUMPY_TYPES = {"byte": "uint8", "char": "uint8"}  # ROS names numpy spells otherwise


def _default(store: Any, node: tuple[Any, Any]) -> Any:
    import numpy as np
    from rosbags.interfaces import Nodetype

    kind, detail = node
    if kind == Nodetype.BASE:
        return _BASE_DEFAULTS.get(detail[0], 0)
    if kind == Nodetype.NAME:
        return message(store, detail)
    (inner_kind, inner), length = detail
    if kind == Nodetype.ARRAY and inner_kind == Nodetype.BASE and inner[0] != "string":
        return np.zeros(length, dtype=_NUMPY_TYPES.get(inner[0], inner[0]))
    if kind == Nodetype.ARRAY:
        return [_default(store, (inner_kind, inner)) for _ in range(length)]
    if inner_kind == Nodetype.BASE and inner[0] != "string":  # a sequence of numbers: a numpy array
        return np.zeros(0, dtype=_NUMPY_TYPES.get(inner[0], inner[0]))
    return []


def message(store: Any, typename: str, **fields: Any) -> Any:
    """A message of ``typename``: the fields given, every other field at its default (0, "", empty)."""
    cls = store.types[typename]
    values = {name: fields[name] if name in fields else _default(store, node)
              for name, node in store.fielddefs[typename][1]}
    return cls(**values)


def ros_time(store: Any, ns: int) -> Any:
    """A ``builtin_interfaces/msg/Time`` (seconds and nanoseconds) from nanoseconds."""
    return message(store, "builtin_interfaces/msg/Time", sec=int(ns // 1_000_000_000),
                   nanosec=int(ns % 1_000_000_000))


def seconds_to_ns(t: float) -> int:
    """Nanoseconds of ``t`` seconds, exact for the decimal ``repr(t)`` prints (``t * 1e9`` is off by up to
    128 ns at Unix times: a float64 that large is spaced 256 apart)."""
    from decimal import Decimal

    return int((Decimal(repr(float(t))) * 1_000_000_000).to_integral_value())


def ns_to_seconds(ns: int) -> float:
    """Seconds from nanoseconds, the float nearest the exact decimal (``ns / 1e9`` rounds twice)."""
    if ns < 0:
        return ns / 1e9
    return float(f"{ns // 1_000_000_000}.{ns % 1_000_000_000:09d}")


def stamp_ns(stamp: Any) -> int:
    """Nanoseconds from a ROS time (``sec`` / ``nanosec``)."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def zero_stamp_note(topic: str, messages: int, zeros: int) -> str | None:
    """The warning for a topic whose header stamps are 0 (``zeros`` of ``messages``; None for none): a driver that
    did not set it (ROS's unset time), whose epochs are at t=0 (the receive times, ``--ros-time log``, are the
    bag's own); a few of them look like a spliced log's jumps back, which the time checks say alone."""
    if not zeros:
        return None
    if zeros < messages:
        return (f"topic {topic}: {zeros} of {messages} header stamps are 0 (the driver did not set them?): their "
                "epochs are at t=0; --ros-time log reads the bag's receive time")
    return (f"topic {topic}: every header stamp is 0 ({messages} messages: the driver did not set it?): their "
            "epochs are all at t=0; --ros-time log reads the bag's receive time")


def shortest_float32(number: float) -> float:
    """A float32 value (sensor_msgs/Range's range) as its shortest decimal: 3.471, not 3.4709999561309814;
    any other float unchanged."""
    import numpy as np

    single = np.float32(number)
    return float(str(single)) if float(single) == number else number


# what a bag `uwb localize --format ros2|ros1` wrote is (io/track_ros.py), when it is given as a range log
ROS_TRACK = "a track `uwb localize --format ros2|ros1` wrote (a pose per ok fix, for evo, RViz and Foxglove)"
ROS_TRACK_TYPES = {"/uwb/pose/": "geometry_msgs/msg/PoseStamped", "/uwb/path/": "nav_msgs/msg/Path",
                   "/uwb/anchors": "visualization_msgs/msg/MarkerArray"}  # topic (or its prefix): type


def is_ros_track(topics: dict[str, str]) -> bool:
    """A bag (``topics``: topic -> message type) holding a ``/uwb/pose/<tag>`` pose topic and nothing but the
    topics of uwb's ROS track (:data:`ROS_TRACK_TYPES`)."""
    def kind(topic: str) -> str:
        return topic if topic == "/uwb/anchors" else topic[:topic.rfind("/") + 1]

    return any(kind(t) == "/uwb/pose/" for t in topics) and \
        all(ROS_TRACK_TYPES.get(kind(t)) == msgtype for t, msgtype in topics.items())


def reader_error(err: Exception) -> str:
    """What a reader's error says, in one line (a YAML error spans several, with a caret); a built-in error's
    type first (``KeyError: 1006632961``, ``MemoryError``), which alone says little."""
    text = " ".join(str(err).split())
    if type(err).__module__ == "builtins":
        return f"{type(err).__name__}: {text}" if text else type(err).__name__
    return text or type(err).__name__


SPLIT_SHARE = 0.05  # epochs closed by the window before an anchor they lacked: a warning from this share on


def window_note(epochs: int, split: int, largest_s: float, window_s: float) -> str | None:
    """The warning for single-range messages whose epochs the ``--ros-window`` closed before a range to an
    anchor they lacked, within the window of their latest range (a sweep of the anchors longer than the window
    splits every epoch: no fix; a range that dropped out is not counted: its anchor comes with the next sweep), or
    None below :data:`SPLIT_SHARE` of the epochs."""
    if not epochs or split < SPLIT_SHARE * epochs:
        return None
    return (f"{split} of {epochs} epochs were closed by --ros-window {window_s:g} s before a range to an anchor they "
            f"lacked (up to {largest_s:.3g} s after the epoch's first range): if one sweep of the anchors takes "
            "longer, pass a larger --ros-window")
