"""`uwb bench --mcap`: every method's track and the truth in one MCAP, to compare them in Foxglove.

Topics (the scene of :mod:`uwbcli.io.foxglove`, all valid against the official Foxglove schemas):
``/uwb/anchors``; per method and tag ``/uwb/pose/<tag>/<method>`` (``foxglove.PoseInFrame`` per fix) and
``/uwb/path/<tag>/<method>`` (line segments, one a second, a colour per method); the truth, when it is a
trajectory, on ``/uwb/truth/<tag>`` (``foxglove.PoseInFrame`` at each truth sample; ``all`` for a truth
without tags) and ``/uwb/path/<tag>/truth`` (white). A reference path or reference points are drawn once on
``/uwb/truth/reference``. Messages are written in log-time order; the ``uwb`` metadata record is the run's.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, BinaryIO

from uwbcli.bench.result import BenchResult
from uwbcli.io import foxglove as fox
from uwbcli.io.mcap_io import McapJsonWriter
from uwbcli.io.schemas import TOPIC_PATH, TOPIC_POSE, TOPIC_TRUTH

if TYPE_CHECKING:
    from uwbcli.io.mcap_write_fast import Compression

Event = tuple[int, int, str, str, dict[str, Any]]  # (log time ns, order, topic, schema, message)


def _ns(t: float) -> int:
    return max(0, int(round(t * 1e9)))


def _track_events(name: str, t: Any, tags: list[Any], xy: Any, z: float, rgba: dict[str, float],
                  pose_topic: str, events: list[Event]) -> None:
    """Poses and path segments of one track (``name`` the method, or ``truth``) into ``events``."""
    paths: dict[str, fox.PathSegments] = {}
    last_t = 0.0
    for ti, tag, (x, y) in zip(t, tags, xy):
        if not (math.isfinite(x) and math.isfinite(y)):
            continue
        tag, ti = str(tag), float(ti)
        last_t = max(last_t, ti)
        events.append((_ns(ti), len(events), pose_topic.format(tag=tag), "foxglove.PoseInFrame",
                       fox.pose_in_frame(ti, x, y, z)))
        path = paths.get(tag)
        if path is None:
            path = paths[tag] = fox.PathSegments(f"{tag}-{name}", rgba)
        segment = path.add(ti, x, y, z)
        if segment is not None:
            events.append((_ns(ti), len(events), f"{TOPIC_PATH}/{tag}/{name}", "foxglove.SceneUpdate", segment))
    for tag, path in paths.items():
        segment = path.segment(last_t)
        if segment is not None:
            events.append((_ns(last_t), len(events), f"{TOPIC_PATH}/{tag}/{name}", "foxglove.SceneUpdate", segment))


def write_bench_mcap(result: BenchResult, stream: BinaryIO, compression: Compression = "zstd") -> int:
    """Write the MCAP of a bench (see the module docstring; chunks ``compression``'s); returns the number of
    messages."""
    z = float(result.tag_height or 0.0)
    events: list[Event] = []
    for i, m in enumerate(result.methods):
        _track_events(m.name, m.t, m.tags, m.xy, z, fox.color(i), f"{TOPIC_POSE}/{{tag}}/{m.name}", events)
    if result.truth_t is not None and result.truth_xy is not None:
        tags = [tag or "all" for tag in (result.truth_tags or [None] * len(result.truth_t))]
        _track_events("truth", result.truth_t, tags, result.truth_xy[:, :2], z, fox.TRUTH_COLOR,
                      f"{TOPIC_TRUTH}/{{tag}}", events)
    start = min((e[0] for e in events), default=0)
    reference = _reference_scene(result, z, start / 1e9)
    if reference is not None:
        events.append((start, -1, f"{TOPIC_TRUTH}/reference", "foxglove.SceneUpdate", reference))
    anchors = dict(zip(result.anchor_ids, (tuple(map(float, a)) for a in result.anchors)))
    events.append((start, -2, "/uwb/anchors", "foxglove.SceneUpdate", fox.anchors_scene(anchors, start / 1e9)))
    events.sort(key=lambda e: (e[0], e[1]))
    writer = McapJsonWriter(stream, compression=compression)
    for log_time, _, topic, schema, message in events:
        writer.write(topic, schema, message, log_time_ns=log_time)
    writer.finish()
    return len(events)


def _reference_scene(result: BenchResult, z: float, t: float) -> dict[str, Any] | None:
    """A reference path (a white line) or reference points (white spheres), when that is the truth."""
    if result.path_xy is not None and len(result.path_xy) > 1:
        points = [(float(x), float(y), z) for x, y in result.path_xy[:, :2]]
        return fox.scene_update(fox.entity("reference", t, lines=[fox.line_strip(points, fox.TRUTH_COLOR)]))
    if result.points_xy:
        spheres = [{"pose": {"position": fox.point(p[0], p[1], z), "orientation": fox.quaternion_z(0.0)},
                    "size": fox.point(0.15, 0.15, 0.15), "color": fox.TRUTH_COLOR} for p in result.points_xy.values()]
        return fox.scene_update(fox.entity("reference", t, spheres=spheres))
    return None
