"""Summary statistics of a range log (for `uwb info`): per tag rate and gaps, per anchor range counts, and
what the reader found besides epochs (format, every MCAP topic with its schema and encoding, metadata, damaged
chunks, truncation); and of a track: per tag its rows, fixes, span and statuses."""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator
from typing import TYPE_CHECKING, Any

from uwbcli.io.rangelog import RangeLogInfo, is_uwb_topic
from uwbcli.io.ros_types import ROS_TRACK, is_ros_track
from uwbcli.io.timecheck import TimeCheck, epoch_seq
from uwbcli.model import Epoch
from uwbcli.model.median import median
from uwbcli.model.track import Track

if TYPE_CHECKING:
    import io

    from uwbcli.io.spool import StdinCopy


BENCH_MCAP = "a `uwb bench --mcap` file (every method's track and the truth, for Foxglove)"


def not_range_log(info: RangeLogInfo, epochs: int, metadata: dict[str, Any]) -> str | None:
    """What a file without ranges is when uwb wrote it: a bench --mcap file (tracks and truth, for Foxglove), a
    ROS track (localize --format ros2|ros1); None for a range log, or a file uwb did not write."""
    if epochs:
        return None
    if metadata.get("uwb", {}).get("stage") == "bench":
        return BENCH_MCAP
    if info.format in ("ros1", "ros2") and not info.ros_topics and \
            is_ros_track({t.topic: t.schema for t in info.mcap.topics.values()}):
        return ROS_TRACK
    return None


def summarise(epochs: Iterable[Epoch], info: RangeLogInfo) -> dict[str, Any]:
    """One pass over the epochs; gaps are steps longer than 3x the tag's median step (each tag's forward steps in
    file order; a tag's rate is its epochs over the sum of those steps).

    ``time`` holds the file-order checks of :class:`~uwbcli.io.timecheck.TimeCheck` (backward jumps, gaps
    longer than its limit, sequence wraps); ``duration_s`` is max(t) - min(t), also for a log out of time
    order (``in_time_order`` false), whose first epoch may be later than its last."""
    import numpy as np

    times: dict[str, list[float]] = {}
    anchors: dict[str, list[float]] = {}
    points: dict[str, None] = {}
    check = TimeCheck()
    count = 0
    for e in epochs:
        count += 1
        check.step(e.tag, e.t, epoch_seq(e))
        times.setdefault(e.tag, []).append(e.t)
        for a, r in e.ranges.items():
            anchors.setdefault(a, []).append(r)
        if e.point:
            points.setdefault(e.point, None)
    tags = {}
    all_t = []
    for tag, ts in times.items():
        t = np.array(ts)
        all_t.append(t)
        dt = np.diff(t)
        dt = dt[dt >= 0]  # file order; the steps back of a spliced log are the time check's
        step = median(dt) if len(dt) else 0.0
        threshold = 3.0 * step
        gaps = dt[dt > threshold] if step > 0 else dt[:0]
        span = float(dt.sum()) if len(t) > 1 else 0.0
        tags[tag] = {"epochs": len(t), "rate_hz": (len(t) - 1) / span if span > 0 else 0.0,
                     "gap_threshold_s": threshold, "gaps": int(len(gaps)),
                     "longest_gap_s": float(dt.max()) if len(dt) else 0.0}
    flat = np.concatenate(all_t) if all_t else np.zeros(0)
    metadata = dict(info.mcap.metadata)
    return {
        "source": info.source,
        "format": info.format,
        # what a file without ranges is, when uwb wrote it (a bench --mcap file: tracks and truth, for Foxglove)
        "not_range_log": not_range_log(info, count, metadata),
        "epochs": count,
        "start_t": float(flat.min()) if len(flat) else None,
        "duration_s": float(flat.max() - flat.min()) if len(flat) else 0.0,
        "first_t": check.first_t,
        "last_t": check.last_t,
        "in_time_order": check.in_time_order,
        "time": check.as_dict(),
        "time_warnings": check.warnings(),
        "tags": tags,
        "anchors": {a: {"ranges": len(r), "min_m": float(min(r)), "max_m": float(max(r))} for a, r in anchors.items()},
        "points": list(points),
        "other_topics": dict(info.other_topics),
        "ros_topics": dict(info.ros_topics),  # a ROS bag's range topics: type, ranges mapped, skipped, map
        "metadata": metadata,
        "library": info.mcap.library,
        "truncated": info.mcap.truncated,
        "damaged": info.mcap.damaged,
        "damage": [{"chunk": d.chunk, "offset": d.offset, "start_log_time_ns": d.start_ns,
                    "end_log_time_ns": d.end_ns, "reason": d.reason, "lost": d.lost or None,
                    "rest_lost": d.rest_lost} for d in info.mcap.damage],
        "chunks": info.mcap.chunks,
        "warnings": info.warnings(),
        "topics": [{"topic": t.topic, "schema": t.schema, "schema_encoding": t.schema_encoding,
                    "message_encoding": t.message_encoding, "messages": t.messages,
                    "uwb": is_uwb_topic(t.topic) and info.format not in ("ros1", "ros2")}
                   for t in info.mcap.topics.values()],
    }


def summarise_file(log_path: str, stdin_limit: int | None = None) -> dict[str, Any]:
    """:func:`summarise` of a file or ``-`` (a foreign MCAP listed, not refused), with its anchor-anchor
    (``ma``) reports counted when it has any (a file only), and a track's summary (:func:`summarise_track`) under
    ``track`` when the file is a track (a CSV track: only that). stdin is read once, as it comes, a copy kept for
    the track's rows (:mod:`uwbcli.io.spool`, up to ``stdin_limit`` bytes: past it, a warning says so). The work
    unit of ``uwb info`` with several logs."""
    if log_path != "-":
        return _summarise(log_path, None)
    from uwbcli.io.spool import STDIN_COPY_MAX, stdin_copy

    with stdin_copy(STDIN_COPY_MAX if stdin_limit is None else stdin_limit) as copy:
        return _summarise(log_path, copy)


def _summarise(log_path: str, stdin: StdinCopy | None) -> dict[str, Any]:
    from uwbcli.io.mcap_read import header_library
    from uwbcli.io.rangelog import read_range_log
    from uwbcli.io.ros_types import ros_kind
    from uwbcli.io.schemas import TOPIC_ANCHOR_RANGES, TOPIC_TRACK
    from uwbcli.io.streams import display_name, is_mcap
    from uwbcli.io.track import read_track

    stream = stdin.stream if stdin is not None else None
    if is_csv_track(log_path, stream):  # a CSV track (not a range log): read as one, once (no copy)
        if stdin is not None:
            stdin.stop()
        return {"source": display_name(log_path), "format": "csv", "epochs": 0,
                "track": summarise_track(read_track(log_path, stream))}
    if stdin is not None and stream is not None:
        library = header_library(stream.peek(4096)) if is_mcap(stream) else None
        if not is_mcap(stream) or ros_kind(stream) or library is not None and not library.startswith("uwbcli "):
            stdin.stop()  # a CSV range log, a ROS bag, another library's MCAP (only uwb writes /uwb/track): no copy
    info = RangeLogInfo(log_path, allow_foreign=True)
    summary = summarise(_copy_stops(read_range_log(log_path, info, stream), stdin), info)
    if summary["epochs"] == 0 and TOPIC_TRACK in summary.get("other_topics", {}):
        again = stdin.reread() if stdin is not None else None
        if stdin is None or again is not None:
            summary["track"] = summarise_track(read_track(log_path, again))
        else:
            summary["warnings"].append(f"{summary['source']}: a track (/uwb/track) on stdin whose rows uwb info cannot "
                                       f"read a second time: {stdin.why_not()}: give its path")
    if TOPIC_ANCHOR_RANGES in summary["other_topics"] and log_path != "-":
        from uwbcli.io.anchor_ranges import read_anchor_ranges

        aa = read_anchor_ranges([log_path])
        summary["anchor_ranges"] = {"reports": aa.reports, "ranges": len(aa.ranges), "pairs": aa.counts()}
    return summary


def _copy_stops(epochs: Iterable[Epoch], stdin: StdinCopy | None) -> Iterator[Epoch]:
    """The epochs; stdin's copy (kept for a track's second read) stops at the first: a range log is no track."""
    for epoch in epochs:
        if stdin is not None:
            stdin.stop()
            stdin = None
        yield epoch


def is_csv_track(path: str, stream: io.BufferedReader | None = None) -> bool:
    """Whether a file (or ``stream``, peeked, not consumed) starts with a track's header (``t,tag,x,y``) rather than
    a range log's."""
    if stream is not None:
        head = stream.peek(4096)
    elif not os.path.isfile(path):  # a FIFO (`<(...)`) is not read here: its bytes are for the one read
        return False
    else:
        try:
            with open(path, "rb") as f:
                head = f.readline(4096)
        except OSError:  # stdin without its stream, a directory (a ROS 2 bag), a file that does not open
            return False
    return head.lstrip(b"\xef\xbb\xbf").startswith(b"t,tag,x,y")


def summarise_track(track: Track) -> dict[str, Any]:
    """What ``uwb info`` says of a track (localize output, CSV or MCAP): per tag its rows, fixes (rows with a
    position), time span and status counts; the method's columns."""
    import numpy as np

    t = np.asarray(track.data.get("t", []), dtype=float)
    x = np.asarray(track.data.get("x", []), dtype=float)
    tags_col = track.data.get("tag", [])
    statuses = track.data.get("status", [""] * len(track))
    tags: dict[str, dict[str, Any]] = {}
    for tag in dict.fromkeys(tags_col):
        rows = np.array([v == tag for v in tags_col], dtype=bool)
        counts: dict[str, int] = {}
        for status, keep in zip(statuses, rows):
            if keep and status:
                counts[status] = counts.get(status, 0) + 1
        tt = t[rows]
        tags[tag] = {"rows": int(rows.sum()), "fixes": int(np.isfinite(x[rows]).sum()),
                     "start_t": float(tt.min()) if len(tt) else None,
                     "duration_s": float(tt.max() - tt.min()) if len(tt) else 0.0, "statuses": counts}
    return {"rows": len(track), "columns": list(track.columns),
            "duration_s": float(t.max() - t.min()) if len(t) else 0.0, "tags": tags}
