"""Ranging epochs and whole range logs as arrays (no I/O; ``uwbcli.io`` reads and writes them)."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

from uwbcli.model.record import Record

if TYPE_CHECKING:  # numpy is imported lazily so that `uwb --help` stays fast
    import numpy as np


class Epoch(Record):
    """One ranging epoch of one tag: what one device report (or one CSV row) holds.

    ``ranges`` maps anchor id to metres; an anchor without a range is absent. ``raw`` is the device line(s)
    the epoch was parsed from (None for data that never was a device line); ``device`` holds the device's
    own fields (mask, sequence number, range count, tick, ...). ``log_time_ns`` is the host receive time.
    """

    t: float
    tag: str
    ranges: dict[str, float]
    point: str | None
    raw: str | None
    device: dict[str, Any] | None
    log_time_ns: int | None

    def __init__(self, t: float, tag: str, ranges: dict[str, float], point: str | None = None, raw: str | None = None,
                 device: dict[str, Any] | None = None, log_time_ns: int | None = None) -> None:
        self.t = t
        self.tag = tag
        self.ranges = ranges
        self.point = point
        self.raw = raw
        self.device = device
        self.log_time_ns = log_time_ns

    def to_message(self) -> dict[str, Any]:
        """The JSON message of topic ``/uwb/ranges`` (schema in ``uwbcli.io.schemas``)."""
        msg: dict[str, Any] = {"t": self.t, "tag": self.tag, "ranges": self.ranges}
        if self.point is not None:
            msg["point"] = self.point
        if self.raw is not None:
            msg["raw"] = self.raw
        if self.device:
            msg["device"] = self.device
        return msg

    @classmethod
    def from_message(cls, msg: Mapping[str, Any], log_time_ns: int | None = None) -> Epoch:
        return cls(
            t=float(msg["t"]),
            tag=str(msg["tag"]),
            ranges={str(k): float(v) for k, v in msg["ranges"].items()},
            point=msg.get("point"),
            raw=msg.get("raw"),
            device=msg.get("device"),
            log_time_ns=log_time_ns,
        )


class RangeTable(Record):
    """A whole range log as arrays: ``ranges[i, j]`` is epoch i's range to ``anchors[j]`` (NaN = none).

    ``tags`` and ``points`` are per-epoch strings (points None where unlabelled). Epochs keep file order.
    ``seq`` is each epoch's device sequence number (int64, -1 where the device gave none; None: no epoch has
    one), what :class:`uwbcli.io.timecheck.TimeCheck` reads.
    """

    t: np.ndarray
    tags: list[str]
    anchors: list[str]
    ranges: np.ndarray
    points: list[str | None]
    seq: np.ndarray | None

    def __init__(self, t: np.ndarray, tags: list[str], anchors: list[str], ranges: np.ndarray,
                 points: list[str | None], seq: np.ndarray | None = None) -> None:
        self.t = t
        self.tags = tags
        self.anchors = anchors
        self.ranges = ranges
        self.points = points
        self.seq = seq

    def __len__(self) -> int:
        return len(self.tags)

    @classmethod
    def from_epochs(cls, epochs: Iterable[Epoch], anchors: Iterable[str] | None = None) -> RangeTable:
        """Collect epochs; the anchor columns are ``anchors`` or every anchor seen, in first-seen order.

        Streams: each epoch goes into flat per-column buffers as it comes (8 bytes a value; tags and points
        shared strings), so a reader's epochs are never all held at once (issue 14: memory of whole logs)."""
        from array import array

        import numpy as np

        known = anchors is None  # every anchor of an epoch then has a column
        anchor_ids: list[str] = [] if anchors is None else list(anchors)
        column = {a: j for j, a in enumerate(anchor_ids)}
        cols: list[array[float]] = [array("d") for _ in anchor_ids]
        t: array[float] = array("d")
        tags: list[str] = []
        points: list[str | None] = []
        names: dict[str, str] = {}  # one string object per distinct tag / point
        seqs: array[int] | None = None  # made at the first epoch with a sequence number
        nan = math.nan
        for e in epochs:
            n = len(t)
            if e.device is not None or seqs is not None:
                s = epoch_seq(e)
                if s is not None and seqs is None:
                    seqs = array("q", [-1]) * n
                if seqs is not None:
                    seqs.append(-1 if s is None else s)
            for a, r in e.ranges.items():
                j = column.get(a)
                if j is None:
                    if not known:
                        continue
                    j = column[a] = len(anchor_ids)
                    anchor_ids.append(a)
                    cols.append(array("d", [nan]) * n)
                col = cols[j]
                if len(col) == n:
                    col.append(r)
            for col in cols:
                if len(col) == n:
                    col.append(nan)
            t.append(e.t)
            tags.append(names.setdefault(e.tag, e.tag))
            points.append(None if e.point is None else names.setdefault(e.point, e.point))
        n = len(t)
        ranges = np.empty((n, len(anchor_ids)))
        for j, col in enumerate(cols):
            ranges[:, j] = np.frombuffer(col, dtype=float) if n else 0.0
        seq = np.frombuffer(seqs, dtype=np.int64).copy() if seqs is not None else None
        return cls(t=np.array(t, dtype=float), tags=tags, anchors=anchor_ids, ranges=ranges, points=points,
                   seq=seq)

    def epochs(self) -> Iterable[Epoch]:
        for i in range(len(self.tags)):
            row = self.ranges[i]
            yield Epoch(
                t=float(self.t[i]),
                tag=self.tags[i],
                ranges={a: float(r) for a, r in zip(self.anchors, row) if not math.isnan(r)},
                point=self.points[i],
            )

    def tag_ids(self) -> list[str]:
        """Tags in first-seen order."""
        return list(dict.fromkeys(self.tags))

    def select_tag(self, tag: str) -> RangeTable:
        import numpy as np

        idx = np.array([i for i, g in enumerate(self.tags) if g == tag], dtype=int)
        return RangeTable(
            t=self.t[idx],
            tags=[tag] * len(idx),
            anchors=list(self.anchors),
            ranges=self.ranges[idx],
            points=[self.points[i] for i in idx],
            seq=self.seq[idx] if self.seq is not None else None,
        )


def epoch_seq(epoch: Epoch) -> int | None:
    """The report's sequence number when the device gave one (TREK1000 ``mc``), else None."""
    device = epoch.device or {}
    seq = device.get("seq") if isinstance(device, dict) else None
    return seq if isinstance(seq, int) and not isinstance(seq, bool) else None


def horizontal_ranges(ranges: np.ndarray, anchor_z: np.ndarray, tag_height: float) -> np.ndarray:
    """3D ranges to horizontal ones: sqrt(max(r^2 - (z_a - h)^2, 0)); NaN stays NaN."""
    import numpy as np

    return np.sqrt(np.maximum(ranges ** 2 - (anchor_z - tag_height) ** 2, 0.0))


def tag_rows(tags: Sequence[str]) -> dict[str, np.ndarray]:
    """Each tag's rows of a column of tags (ascending indices), the tags in first-seen order (as
    :meth:`RangeTable.tag_ids`). By one sort, not a comparison of the whole column per tag (rows x tags:
    a log of 5,000 tags of one epoch each spent seconds in those)."""
    import numpy as np

    listed = list(tags)
    if listed and listed.count(listed[0]) == len(listed):  # one tag (most logs and every live epoch): no sort
        return {str(listed[0]): np.arange(len(listed))}
    names = np.asarray(listed, dtype=str)
    if not len(names):
        return {}
    uniq, first, inverse = np.unique(names, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    order = np.argsort(inverse, kind="stable")
    parts = np.split(order, np.cumsum(np.bincount(inverse))[:-1])
    return {str(uniq[k]): parts[k] for k in np.argsort(first).tolist()}
