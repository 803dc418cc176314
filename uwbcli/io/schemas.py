"""JSON schemas of every MCAP channel uwb writes (each channel carries its schema, as MCAP asks).

Topic names are part of the contract between stages (docs/formats.md).
"""

from __future__ import annotations

from typing import Any

TOPIC_RANGES = "/uwb/ranges"  # one message per ranging epoch per tag
TOPIC_RAW_RANGES = "/uwb/raw_ranges"  # TREK1000 `mr` lines: raw (uncorrected) tag-anchor ranges
TOPIC_ANCHOR_RANGES = "/uwb/anchor_ranges"  # TREK1000 `ma` lines: anchor-anchor ranges
TOPIC_DEVICE_LOG = "/uwb/device_log"  # other device lines kept verbatim (foxglove.Log)
TOPIC_TRACK = "/uwb/track"  # localize output: the full estimate per epoch
TOPIC_POSE = "/uwb/pose"  # + "/<tag>": foxglove.PoseInFrame per fix, one topic per tag
TOPIC_ANCHORS = "/uwb/anchors"  # foxglove.SceneUpdate: the anchors
TOPIC_PATH = "/uwb/path"  # + "/<tag>": foxglove.SceneUpdate line segments, the tag's path
TOPIC_UNCERTAINTY = "/uwb/uncertainty"  # + "/<tag>": foxglove.SceneUpdate, the fix's 1-sigma ellipse
# The ROS message types ranges are read from by default (docs/ros.md; rosbag_read.KNOWN_TYPES maps each, a test
# checks they agree): an MCAP whose summary names one is a range log (recording_guard, without the bag reader)
ROS_RANGE_TYPES = ("sensor_msgs/msg/Range", "uwb_ros/msg/RangeStamped", "localizer_dwm1001/msg/Anchor",
                   "dwm1001c_ros/msg/UWBMeas")
TOPIC_TRUTH = "/uwb/truth"  # + "/<tag>": foxglove.PoseInFrame, the truth at each fix's time (bench --mcap)

RANGES_SCHEMA_NAME = "uwb.Ranges"
ANCHOR_RANGES_SCHEMA_NAME = "uwb.AnchorRanges"
RAW_RANGES_SCHEMA_NAME = "uwb.RawRanges"
TRACK_SCHEMA_NAME = "uwb.TrackPoint"

_DEVICE_FIELDS: dict[str, Any] = {
    "type": "object",
    "description": "The device's own fields for this report (TREK1000: mask, seq, nranges, tick, ...)",
    "additionalProperties": True,
}
_RANGES_FIELD: dict[str, Any] = {"type": "object", "additionalProperties": {"type": "number"}}


def _object_schema(title: str, description: str, properties: dict[str, Any], required: list[str]) -> dict[str, Any]:
    return {"title": title, "description": description, "type": "object", "properties": properties,
            "required": required}


RANGES_SCHEMA = _object_schema(
    RANGES_SCHEMA_NAME, "One ranging epoch of one tag: ranges in metres to each anchor that answered",
    {"t": {"type": "number", "description": "epoch time, seconds (device or host clock)"},
     "tag": {"type": "string"},
     "point": {"type": "string", "description": "surveyed reference point the tag stood on"},
     "ranges": _RANGES_FIELD,
     "raw": {"type": "string", "description": "the device line(s) this epoch was parsed from"},
     "device": _DEVICE_FIELDS},
    ["t", "tag", "ranges"])

ANCHOR_RANGES_SCHEMA = _object_schema(
    ANCHOR_RANGES_SCHEMA_NAME, "Anchor-anchor ranges in metres, keyed 'A0-A1'",
    {"t": {"type": "number"}, "ranges": _RANGES_FIELD, "raw": {"type": "string"}, "device": _DEVICE_FIELDS},
    ["t", "ranges"])

RAW_RANGES_SCHEMA = _object_schema(
    RAW_RANGES_SCHEMA_NAME, "One report of one tag's raw (not bias-corrected) ranges in metres, e.g. TREK1000 `mr`",
    {"t": {"type": "number", "description": "report time, seconds (same base as /uwb/ranges)"},
     "tag": {"type": "string"},
     "ranges": _RANGES_FIELD,
     "raw": {"type": "string", "description": "the device line(s) this report was parsed from"},
     "device": _DEVICE_FIELDS},
    ["t", "tag", "ranges"])

TRACK_SCHEMA: dict[str, Any] = {
    "title": TRACK_SCHEMA_NAME,
    "description": "One localize output row: t, tag, x, y and the method's extra columns (NaN as null)",
    "type": "object",
    "properties": {
        "t": {"type": "number"},
        "tag": {"type": "string"},
        "x": {"type": ["number", "null"]},
        "y": {"type": ["number", "null"]},
        "status": {"type": "string"},
    },
    "required": ["t", "tag", "x", "y"],
    "additionalProperties": {"type": ["number", "string", "null"]},
}

_TIME = {
    "type": "object",
    "title": "time",
    "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0}},
}
_VECTOR3 = {
    "type": "object",
    "title": "foxglove.Vector3",
    "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}},
}
_QUATERNION = {
    "type": "object",
    "title": "foxglove.Quaternion",
    "properties": {k: {"type": "number"} for k in ("x", "y", "z", "w")},
}
_POSE = {
    "type": "object",
    "title": "foxglove.Pose",
    "properties": {"position": _VECTOR3, "orientation": _QUATERNION},
}
_COLOR = {
    "type": "object",
    "title": "foxglove.Color",
    "properties": {k: {"type": "number"} for k in ("r", "g", "b", "a")},
}

_PRIMITIVES = ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models")
_SCENE_ENTITY = {  # the official schema's fields and required list; primitives summarised (foxglove-sdk schemas)
    "type": "object",
    "title": "foxglove.SceneEntity",
    "properties": {
        "timestamp": _TIME,
        "frame_id": {"type": "string"},
        "id": {"type": "string"},
        "lifetime": {"type": "object", "title": "duration"},
        "frame_locked": {"type": "boolean"},
        "metadata": {"type": "array", "items": {"type": "object", "title": "foxglove.KeyValuePair"}},
        "spheres": {"type": "array", "items": {"type": "object", "title": "foxglove.SpherePrimitive",
                                               "properties": {"pose": _POSE, "size": _VECTOR3, "color": _COLOR}}},
        "lines": {"type": "array", "items": {"type": "object", "title": "foxglove.LinePrimitive"}},
        **{name: {"type": "array", "items": {"type": "object"}}
           for name in ("arrows", "cubes", "cylinders", "triangles", "texts", "models")},
    },
    "required": ["timestamp", "frame_id", "id", "lifetime", "frame_locked", "metadata", *_PRIMITIVES],
}

FOXGLOVE_SCHEMAS: dict[str, dict[str, Any]] = {
    "foxglove.PoseInFrame": {
        "title": "foxglove.PoseInFrame",
        "description": "A timestamped pose for an object or reference frame in 3D space",
        "type": "object",
        "properties": {"timestamp": _TIME, "frame_id": {"type": "string"}, "pose": _POSE},
        "required": ["timestamp", "frame_id", "pose"],
    },
    "foxglove.SceneUpdate": {
        "title": "foxglove.SceneUpdate",
        "description": "An update to the entities displayed in a 3D scene",
        "type": "object",
        "properties": {
            "deletions": {"type": "array", "items": {"type": "object"}},
            "entities": {"type": "array", "items": _SCENE_ENTITY},
        },
        "required": ["deletions", "entities"],
    },
    "foxglove.Log": {
        "title": "foxglove.Log",
        "description": "A log message",
        "type": "object",
        "properties": {
            "timestamp": _TIME,
            "level": {"type": "integer", "description": "1 debug, 2 info, 3 warning, 4 error, 5 fatal"},
            "message": {"type": "string"},
            "name": {"type": "string"},
            "file": {"type": "string"},
            "line": {"type": "integer", "minimum": 0},
        },
        "required": ["timestamp", "level", "message", "name", "file", "line"],
    },
}

SCHEMAS: dict[str, dict[str, Any]] = {
    RANGES_SCHEMA_NAME: RANGES_SCHEMA,
    ANCHOR_RANGES_SCHEMA_NAME: ANCHOR_RANGES_SCHEMA,
    RAW_RANGES_SCHEMA_NAME: RAW_RANGES_SCHEMA,
    TRACK_SCHEMA_NAME: TRACK_SCHEMA,
    **FOXGLOVE_SCHEMAS,
}


def foxglove_time(t_seconds: float) -> dict[str, int]:
    """Seconds to Foxglove's ``{"sec", "nsec"}`` (negative times clamp to 0)."""
    ns = max(0, int(round(t_seconds * 1e9)))
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}
