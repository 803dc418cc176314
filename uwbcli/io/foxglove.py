"""Foxglove scene messages (JSON, valid against the official schemas in foxglove-sdk ``schemas/jsonschema``).

One home for what a 3D panel shows: the anchors (a sphere and a label each), each tag's path (a line, written
in segments so that a long walk stays linear in size), each fix's 1-sigma uncertainty ellipse (a flat
sphere scaled by the track's ``sx``/``sy``: the methods give the x and y standard deviations only, no
correlation, so the ellipse is axis-aligned), and the tags' poses. Every SceneEntity carries all of the
primitive arrays the schema requires (empty when unused). Used by the track MCAP writer, bench's MCAP and
the live view, so all three show the same scene.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from uwbcli.io.schemas import (
    TOPIC_ANCHORS,
    TOPIC_PATH,
    TOPIC_POSE,
    TOPIC_TRACK,
    TOPIC_UNCERTAINTY,
    TRACK_SCHEMA_NAME,
    foxglove_time,
)

FRAME_ID = "uwb"
_PRIMITIVES = ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models")
_PALETTE = ((0.12, 0.47, 0.71), (0.17, 0.63, 0.17), (0.84, 0.15, 0.16), (0.58, 0.40, 0.74),
            (0.55, 0.34, 0.29), (0.89, 0.47, 0.76), (0.50, 0.50, 0.50), (0.74, 0.74, 0.13))
TRUTH_COLOR = {"r": 1.0, "g": 1.0, "b": 1.0, "a": 1.0}


def color(index: int, alpha: float = 1.0) -> dict[str, float]:
    """The ``index``-th colour of a small palette (tags, methods), as a ``foxglove.Color``."""
    r, g, b = _PALETTE[index % len(_PALETTE)]
    return {"r": r, "g": g, "b": b, "a": alpha}


def quaternion_z(yaw: float) -> dict[str, float]:
    """A rotation by ``yaw`` radians about z, as a ``foxglove.Quaternion``."""
    return {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}


def point(x: float, y: float, z: float) -> dict[str, float]:
    return {"x": float(x), "y": float(y), "z": float(z)}


def entity(entity_id: str, t: float, **primitives: list[dict[str, Any]]) -> dict[str, Any]:
    """A ``foxglove.SceneEntity`` in frame ``uwb`` that stays until replaced (same id) or deleted."""
    out: dict[str, Any] = {"timestamp": foxglove_time(t), "frame_id": FRAME_ID, "id": entity_id,
                           "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": True, "metadata": []}
    for name in _PRIMITIVES:
        out[name] = primitives.pop(name, [])
    if primitives:
        raise ValueError(f"not a SceneEntity primitive: {sorted(primitives)}")
    return out


def scene_update(*entities: dict[str, Any]) -> dict[str, Any]:
    """A ``foxglove.SceneUpdate`` adding (or replacing) ``entities``."""
    return {"deletions": [], "entities": list(entities)}


def anchors_scene(anchors: dict[str, Any], t: float) -> dict[str, Any]:
    """The anchors: an orange sphere and a white label each."""
    spheres, texts = [], []
    for anchor_id, coords in anchors.items():
        pose = {"position": point(coords[0], coords[1], coords[2] if len(coords) > 2 else 0.0),
                "orientation": quaternion_z(0.0)}
        spheres.append({"pose": pose, "size": point(0.25, 0.25, 0.25),
                        "color": {"r": 1.0, "g": 0.45, "b": 0.1, "a": 1.0}})
        texts.append({"pose": pose, "billboard": True, "font_size": 14.0, "scale_invariant": True,
                      "color": {"r": 1.0, "g": 1.0, "b": 1.0, "a": 1.0}, "text": anchor_id})
    return scene_update(entity("anchors", t, spheres=spheres, texts=texts))


def pose_in_frame(t: float, x: float, y: float, z: float, yaw: float = 0.0) -> dict[str, Any]:
    """A ``foxglove.PoseInFrame`` (frame ``uwb``)."""
    return {"timestamp": foxglove_time(t), "frame_id": FRAME_ID,
            "pose": {"position": point(x, y, z), "orientation": quaternion_z(yaw)}}


def line_strip(points: list[tuple[float, float, float]], rgba: dict[str, float], thickness: float = 0.04
               ) -> dict[str, Any]:
    """A ``foxglove.LinePrimitive`` (line strip, thickness in metres)."""
    return {"type": 0, "pose": {"position": point(0, 0, 0), "orientation": quaternion_z(0.0)},
            "thickness": thickness, "scale_invariant": False, "points": [point(*p) for p in points],
            "color": rgba, "colors": [], "indices": []}


def ellipse(t: float, entity_id: str, x: float, y: float, z: float, sx: float, sy: float,
            rgba: dict[str, float]) -> dict[str, Any]:
    """The 1-sigma ellipse of a fix: a flat sphere, semi-axes ``sx`` and ``sy`` (metres)."""
    sphere = {"pose": {"position": point(x, y, z), "orientation": quaternion_z(0.0)},
              "size": point(2 * sx, 2 * sy, 0.01), "color": rgba}
    return scene_update(entity(entity_id, t, spheres=[sphere]))


class PathSegments:
    """A tag's path as SceneUpdate line segments: :meth:`add` collects the fixes and, once ``every_s`` of
    log time has passed, returns a segment entity (ids ``path-<tag>-<k>``, each kept) that starts at the
    previous segment's last point, so the whole path is drawn without re-sending it."""

    def __init__(self, tag: str, rgba: dict[str, float], every_s: float = 1.0, prefix: str = "path") -> None:
        self.tag, self.rgba, self.every_s, self.prefix = tag, rgba, every_s, prefix
        self._points: list[tuple[float, float, float]] = []
        self._start_t: float | None = None
        self._count = 0

    def add(self, t: float, x: float, y: float, z: float) -> dict[str, Any] | None:
        self._points.append((x, y, z))
        if self._start_t is None:
            self._start_t = t
        if t - self._start_t >= self.every_s:
            return self.segment(t)
        return None

    def segment(self, t: float) -> dict[str, Any] | None:
        """The segment of the points collected so far (None if it has fewer than two)."""
        if len(self._points) < 2:
            return None
        entity_id = f"{self.prefix}-{self.tag}-{self._count}"
        message = scene_update(entity(entity_id, t, lines=[line_strip(self._points, self.rgba)]))
        self._count += 1
        self._points = self._points[-1:]
        self._start_t = t
        return message


Publish = Callable[[str, str, dict[str, Any], int], None]  # (topic, schema name, message, log time ns)


class TrackScene:
    """A track, row by row, handed to ``publish`` (an MCAP writer, the live server): each row on
    ``/uwb/track``; per fix its pose (``/uwb/pose/<tag>``), its path segment once a second
    (``/uwb/path/<tag>``) and its 1-sigma ellipse when the row has ``sx``, ``sy`` (``/uwb/uncertainty/<tag>``);
    the anchors (``/uwb/anchors``) before the first row. Rows come as JSON values (NaN as None)."""

    def __init__(self, anchors: dict[str, Any], z: float, publish: Publish) -> None:
        self.anchors, self.z, self.publish = anchors, z, publish
        self._paths: dict[str, PathSegments] = {}
        self._last: tuple[float, int] | None = None

    def write_anchors(self, t: float, log_time: int) -> None:
        self.publish(TOPIC_ANCHORS, "foxglove.SceneUpdate", anchors_scene(self.anchors, t), log_time)

    def row(self, message: dict[str, Any], t: float, log_time: int) -> None:
        if self._last is None:
            self.write_anchors(t, log_time)
        self._last = (t, log_time)
        self.publish(TOPIC_TRACK, TRACK_SCHEMA_NAME, message, log_time)
        x, y, tag = message.get("x"), message.get("y"), str(message.get("tag"))
        if x is None or y is None:
            return
        vx, vy = message.get("vx"), message.get("vy")
        yaw = math.atan2(vy, vx) if vx is not None and vy is not None and math.hypot(vx, vy) > 0.05 else 0.0
        self.publish(f"{TOPIC_POSE}/{tag}", "foxglove.PoseInFrame", pose_in_frame(t, x, y, self.z, yaw), log_time)
        path = self._paths.get(tag)
        if path is None:
            path = self._paths[tag] = PathSegments(tag, color(len(self._paths)))
        segment = path.add(t, x, y, self.z)
        if segment is not None:
            self.publish(f"{TOPIC_PATH}/{tag}", "foxglove.SceneUpdate", segment, log_time)
        sx, sy = message.get("sx"), message.get("sy")
        if sx is not None and sy is not None:
            self.publish(f"{TOPIC_UNCERTAINTY}/{tag}", "foxglove.SceneUpdate",
                         ellipse(t, f"sigma-{tag}", x, y, self.z, sx, sy, {**path.rgba, "a": 0.35}), log_time)

    def finish(self) -> None:
        """The last, partial second of each path."""
        if self._last is None:
            return
        t, log_time = self._last
        for tag, path in self._paths.items():
            segment = path.segment(t)
            if segment is not None:
                self.publish(f"{TOPIC_PATH}/{tag}", "foxglove.SceneUpdate", segment, log_time)
