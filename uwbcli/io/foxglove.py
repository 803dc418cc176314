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
from bisect import bisect_left
from collections.abc import Callable
from itertools import compress, repeat
from typing import TYPE_CHECKING, Any

from uwbcli.io.mcap_bulk import HEAD, block_body, join, messages, places, spread, template
from uwbcli.io.mcap_io import json_bytes, json_int_bytes, json_number_bytes
from uwbcli.io.mcap_write_fast import RECORD_HEAD
from uwbcli.io.schemas import (
    TOPIC_ANCHORS,
    TOPIC_PATH,
    TOPIC_POSE,
    TOPIC_TRACK,
    TOPIC_UNCERTAINTY,
    TRACK_SCHEMA_NAME,
    foxglove_time,
)

if TYPE_CHECKING:
    import numpy as np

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
        self._points: list[tuple[Any, ...]] = []  # (x, y, z), or with its JSON text 4th (the block path)
        self._start_t: float | None = None
        self._count = 0

    def add(self, t: float, x: float, y: float, z: float) -> dict[str, Any] | None:
        done = self.add_many([t], [(x, y, z)])
        return done[0][1] if done else None

    def add_many(self, ts: list[float], points: list[tuple[Any, ...]],
                 make: Callable[[int, float, list], Any] | None = None, ordered: bool = False) -> list[tuple[int, Any]]:
        """:meth:`add` of each fix in turn: the segments it returned, each with the number of its fix (each made
        by ``make(count, t, points)`` instead of :meth:`message` when given). ``ordered``: ``ts`` never goes
        back, so each segment's last fix is found by bisection (the same fix: ``t - start`` grows with ``t``)."""
        out = []
        k, n = 0, len(ts)
        while k < n:
            if self._start_t is None:
                self._start_t = ts[k]
            start, every = self._start_t, self.every_s
            if ordered:
                j = bisect_left(ts, start + every, k)
                while j > k and ts[j - 1] - start >= every:
                    j -= 1
                while j < n and not ts[j] - start >= every:
                    j += 1
            else:
                j = k
                while j < n and not ts[j] - start >= every:
                    j += 1
            self._points.extend(points[k:j + 1])
            if j < n:
                segment = self.segment(ts[j], make)
                if segment is not None:
                    out.append((j, segment))
            k = j + 1
        return out

    def segment(self, t: float, make: Callable[[int, float, list], Any] | None = None) -> Any:
        """The segment of the points collected so far (None if it has fewer than two)."""
        if len(self._points) < 2:
            return None
        message = (make or self.message)(self._count, t, self._points)
        self._count += 1
        self._points = self._points[-1:]
        self._start_t = t
        return message

    def message(self, count: int, t: float, points: list[tuple[Any, ...]]) -> dict[str, Any]:
        """The ``count``-th segment: a line through ``points``."""
        return scene_update(entity(f"{self.prefix}-{self.tag}-{count}", t,
                                   lines=[line_strip([p[:3] for p in points], self.rgba)]))


def _headings(vx: np.ndarray, vy: np.ndarray) -> np.ndarray:
    """Where :meth:`TrackScene.row` gives a fix a heading: both finite and ``math.hypot(vx, vy) > 0.05``
    (numpy's hypot may differ from math's in the last bit: the speeds that near 0.05 are math's)."""
    import numpy as np

    with np.errstate(invalid="ignore"):
        speed = np.hypot(vx, vy)
        near = np.flatnonzero(np.abs(speed - 0.05) < 1e-9)
        fast = speed > 0.05  # NaN: not
    for k in near.tolist():
        fast[k] = math.hypot(float(vx[k]), float(vy[k])) > 0.05
    return np.flatnonzero(fast & np.isfinite(vx) & np.isfinite(vy))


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
        self._templates: dict[str, tuple[list[bytes], list[str]]] = {}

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


    def _template(self, kind: str, tag: str) -> tuple[list[bytes], list[str]]:
        """The JSON of a pose, ellipse or path segment message (``kind``) as :func:`uwbcli.io.mcap_bulk.template`
        parts and slots: the message built by :func:`pose_in_frame`, :func:`ellipse`, :meth:`PathSegments.message`
        with stand-in values."""
        key = kind if kind == "pose" else f"{kind}/{tag}"
        done = self._templates.get(key)
        if done is not None:
            return done
        x, y, qz, qw, sx, sy = (float(f"{k}.{k}e-300") for k in range(1, 7))
        sec, nsec, count = 9007199254740993, 9007199254740994, 9007199254740995
        slots = {"sec": str(sec), "nsec": str(nsec)}
        if kind == "pose":
            message = pose_in_frame(0.0, x, y, self.z)
            message["pose"]["orientation"] = {**message["pose"]["orientation"], "z": qz, "w": qw}
            stamped = message
            slots.update({"x": repr(x), "y": repr(y), "qz": repr(qz), "qw": repr(qw)})
        elif kind == "ellipse":
            rgba = {**self._paths[tag].rgba, "a": 0.35}
            message = ellipse(0.0, f"sigma-{tag}", x, y, self.z, sx / 2, sy / 2, rgba)
            stamped = message["entities"][0]
            slots.update({"x": repr(x), "y": repr(y), "sx": repr(sx), "sy": repr(sy)})
        elif kind == "point":
            message = stamped = point(x, y, self.z)
            slots = {"x": repr(x), "y": repr(y)}
        else:
            message = self._paths[tag].message(count, 0.0, [(x, y, self.z)])
            stamped = message["entities"][0]
            slots.update({"count": str(count), "points": json_bytes(point(x, y, self.z)).decode()})
        if "sec" in slots:
            stamped["timestamp"] = {**stamped["timestamp"], "sec": sec, "nsec": nsec}
        done = self._templates[key] = template(json_bytes(message).decode(), slots)
        return done

    def _segment_maker(self, tag: str) -> Callable[[int, float, list], bytes]:
        """``make`` for :meth:`PathSegments.add_many`: a segment's record room and JSON bytes from the template;
        each point its JSON bytes when it has them (4th item), else from ``repr`` of its x and y."""
        parts, order = self._template("path", tag)
        point_parts, _ = self._template("point", "")

        def make(count: int, t: float, points: list[tuple]) -> bytes:  # z: always self.z
            stamp = foxglove_time(t)
            values = {"sec": b"%d" % stamp["sec"], "nsec": b"%d" % stamp["nsec"], "count": b"%d" % count,
                      "points": b",".join([p[3] if len(p) > 3 else
                                           join(point_parts, [repr(p[0]).encode(), repr(p[1]).encode()], b"")
                                           for p in points])}
            return join(parts, [values[name] for name in order])

        return make

    def encode_block(self, track: list[bytes], t: np.ndarray, log_times: np.ndarray, tags: list[str],
                     xy: tuple[np.ndarray, np.ndarray], v: tuple[np.ndarray, np.ndarray] | None,
                     sigma: tuple[np.ndarray, np.ndarray] | None,
                     xy_texts: tuple[list[bytes], list[bytes]] | None = None) -> tuple[list, Any, Any, Any, Any] | None:
        """:meth:`row` of each row of a block, as :meth:`McapJsonWriter.write_body`'s arguments (topics, which,
        log times, lengths, body). ``track``: the rows' ``/uwb/track`` messages, each after its record room
        (:data:`uwbcli.io.mcap_bulk.HEAD`); ``log_times``: the rows' (int64); ``xy``, ``v`` (vx, vy), ``sigma``
        (sx, sy): float arrays (not finite: none; ``v``, ``sigma`` None: not columns of the track); ``xy_texts``:
        x and y as JSON bytes, when the caller has them. None, with nothing changed, for a block :meth:`row`
        would refuse or that has no row."""
        import numpy as np

        n = len(track)
        if n == 0:
            return None
        x, y = xy
        fix = np.isfinite(x) & np.isfinite(y)
        ring = np.zeros(n, dtype=bool) if sigma is None else fix & np.isfinite(sigma[0]) & np.isfinite(sigma[1])
        with np.errstate(over="ignore"):
            size = (2 * sigma[0][ring], 2 * sigma[1][ring]) if sigma is not None else None
        stamp = np.rint(t * 1e9)  # foxglove_time: the same rounding as round()
        if size is not None and not (np.isfinite(size[0]).all() and np.isfinite(size[1]).all()):
            return None  # an ellipse JSON cannot hold
        if not (stamp[fix] < 2.0 ** 63).all():
            return None
        try:
            anchors = json_bytes(anchors_scene(self.anchors, float(t[0]))) if self._last is None else None
        except (ValueError, TypeError):
            return None
        ns = np.maximum(stamp[fix], 0).astype(np.int64)
        secs, nsecs = json_int_bytes(ns // 1_000_000_000), json_int_bytes(ns % 1_000_000_000)
        rows = np.flatnonzero(fix)
        row_list = rows.tolist()
        t_fix = t[fix].tolist()
        ordered = bool((np.diff(t[fix]) >= 0).all())  # per tag too, then
        fix_tags = [tags[i] for i in row_list] if len(row_list) < n else list(tags)
        for tag in dict.fromkeys(fix_tags):
            if tag not in self._paths:
                self._paths[tag] = PathSegments(tag, color(len(self._paths)))
        still = quaternion_z(0.0)  # a heading's JSON: its sin and cos (finite), as quaternion_z computes them
        turn = np.full(len(rows), still["z"]), np.full(len(rows), still["w"])
        if v is not None:
            heading = _headings(v[0][fix], v[1][fix])
            if len(heading):
                vx, vy = v[0][fix][heading].tolist(), v[1][fix][heading].tolist()
                half = (np.array(list(map(math.atan2, vy, vx))) / 2).tolist()  # halving is exact
                turn[0][heading], turn[1][heading] = list(map(math.sin, half)), list(map(math.cos, half))
        if xy_texts is None:
            x_texts, y_texts = json_number_bytes(x[fix]), json_number_bytes(y[fix])
        elif len(row_list) == n:
            x_texts, y_texts = xy_texts
        else:
            x_texts, y_texts = [xy_texts[0][i] for i in row_list], [xy_texts[1][i] for i in row_list]
        texts = {"sec": secs, "nsec": nsecs, "x": x_texts, "y": y_texts, "qz": json_number_bytes(turn[0]),
                 "qw": json_number_bytes(turn[1])}
        parts, order = self._template("pose", "")
        poses = messages(parts, [texts[name] for name in order])
        topics: list[tuple[str, str]] = [(TOPIC_TRACK, TRACK_SCHEMA_NAME)]
        topic_ids: dict[str, int] = {}

        def topic(name: str, schema: str) -> int:
            if name not in topic_ids:
                topic_ids[name] = len(topics)
                topics.append((name, schema))
            return topic_ids[name]

        present, which = np.zeros((n, 4), dtype=bool), np.zeros((n, 4), np.int64)  # track, pose, path, ellipse
        present[:, 0] = True
        present[rows, 1] = True
        pose_topic = {tag: topic(f"{TOPIC_POSE}/{tag}", "foxglove.PoseInFrame") for tag in dict.fromkeys(fix_tags)}
        if len(pose_topic) == 1:
            which[rows, 1] = [*pose_topic.values()]
        elif pose_topic:
            which[rows, 1] = list(map(pose_topic.__getitem__, fix_tags))
        point_parts, _ = self._template("point", "")
        points = list(zip(x[fix].tolist(), y[fix].tolist(), repeat(self.z),
                          messages(point_parts, [x_texts, y_texts], b"")))
        paths = [b""] * n
        for tag, ks in places(fix_tags).items():
            whole = len(ks) == len(points)  # one tag
            done = self._paths[tag].add_many(t_fix if whole else [t_fix[k] for k in ks],
                                             points if whole else [points[k] for k in ks], self._segment_maker(tag),
                                             ordered)
            if done:
                path_rows = [row_list[ks[k]] for k, _ in done]
                for row, (_, segment) in zip(path_rows, done):
                    paths[row] = segment
                present[path_rows, 2] = True
                which[path_rows, 2] = topic(f"{TOPIC_PATH}/{tag}", "foxglove.SceneUpdate")
        ellipses: list[bytes] = [b""] * n
        if size is not None and ring.any():
            ring_fix = ring[fix].tolist()
            texts["sx"], texts["sy"] = json_number_bytes(size[0]), json_number_bytes(size[1])
            for name in ("sec", "nsec", "x", "y"):
                texts[name] = list(compress(texts[name], ring_fix))
            ring_rows = np.flatnonzero(ring)
            ring_list = ring_rows.tolist()
            ring_tags = list(tags) if len(ring_list) == n else list(map(tags.__getitem__, ring_list))
            for tag, mine in places(ring_tags).items():
                parts, order = self._template("ellipse", tag)
                whole = len(mine) == len(ring_list)
                made = messages(parts, [texts[name] if whole else [texts[name][k] for k in mine] for name in order])
                if whole:
                    ellipses = spread(n, ring_list, made)
                for k, message in zip([] if whole else mine, made):
                    ellipses[ring_list[k]] = message
                present[ring_rows[mine], 3] = True
                which[ring_rows[mine], 3] = topic(f"{TOPIC_UNCERTAINTY}/{tag}", "foxglove.SceneUpdate")
        first = b"" if anchors is None else HEAD + anchors
        lengths, body = block_body([track, spread(n, row_list, poses), paths, ellipses], first)
        keys = np.flatnonzero(present)
        which, lengths, times = which.ravel()[keys], lengths[keys] - RECORD_HEAD, log_times[keys >> 2]
        if anchors is not None:
            topics.append((TOPIC_ANCHORS, "foxglove.SceneUpdate"))
            which = np.concatenate([[len(topics) - 1], which])
            lengths = np.concatenate([[len(anchors)], lengths])
            times = np.concatenate([log_times[:1], times])
        self._last = (float(t[-1]), int(log_times[-1]))
        return topics, which, times, lengths, body
