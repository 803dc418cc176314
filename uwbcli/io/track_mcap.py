"""The track's MCAP writer, :class:`McapTrackWriter` (the format: :mod:`uwbcli.io.track`): ``/uwb/track`` and
the Foxglove scene of :class:`uwbcli.io.foxglove.TrackScene` (or ``/uwb/track`` alone, :class:`TrackOnly`), a
row at a time or a block at a time (the same bytes)."""

from __future__ import annotations

import math
import time
from typing import Any, BinaryIO

from uwbcli.io.foxglove import Publish, TrackScene
from uwbcli.io.mcap_bulk import block_body, messages
from uwbcli.io.mcap_io import McapJsonWriter
from uwbcli.io.mcap_write_fast import RECORD_HEAD, Compression
from uwbcli.io.schemas import TOPIC_TRACK, TRACK_SCHEMA_NAME
from uwbcli.io.track import WRITE_BLOCK_ROWS, block_rows
from uwbcli.model import Site
from uwbcli.model.track import TEXT_COLUMNS


def _json_value(value: Any) -> Any:
    if isinstance(value, str) or value is None:
        return value
    value = float(value)
    return None if not math.isfinite(value) else value


def track_message(row: dict[str, Any], columns: list[str]) -> dict[str, Any]:
    """A row as its ``/uwb/track`` JSON message (NaN as null)."""
    return {c: _json_value(row.get(c)) for c in columns}


class TrackOnly:
    """:class:`uwbcli.io.foxglove.TrackScene`'s part for a track without the Foxglove topics (``uwb localize
    --no-foxglove``): each row on ``/uwb/track``, nothing else."""

    def __init__(self, publish: Publish) -> None:
        self.publish = publish

    def row(self, message: dict[str, Any], t: float, log_time: int) -> None:
        self.publish(TOPIC_TRACK, TRACK_SCHEMA_NAME, message, log_time)

    def encode_block(self, track: list[bytes], t: Any, log_times: Any, *unused: Any) -> tuple[list, Any, Any, Any, Any]:
        """:meth:`row` of each row of a block as :meth:`McapJsonWriter.write_body`'s arguments (``track``: the
        rows' messages, each after its record room, as :meth:`TrackScene.encode_block` takes them)."""
        import numpy as np

        lengths, body = block_body([track])
        which = np.zeros(len(track), np.int64)
        return [(TOPIC_TRACK, TRACK_SCHEMA_NAME)], which, log_times, lengths - RECORD_HEAD, body

    def finish(self) -> None:
        pass


class McapTrackWriter:
    """Rows to MCAP (``/uwb/track`` and the scene of :class:`uwbcli.io.foxglove.TrackScene`, or with
    ``foxglove=False`` the track alone); ``flush()`` about once a second when live: :meth:`write` does it itself
    when ``flush_interval_s`` is set. ``compression``: the chunks' (:data:`uwbcli.io.mcap_write_fast.COMPRESSIONS`)."""

    def __init__(self, stream: BinaryIO, site: Site, columns: list[str], tag_height: float | None = None,
                 flush_interval_s: float | None = None, *, compression: Compression = "zstd",
                 foxglove: bool = True) -> None:
        self.mcap = McapJsonWriter(stream, compression=compression)
        self.site = site
        self.columns = list(columns)
        self._track_parts = self._track_template()  # once a writer: every block's messages are built on it
        self.z = float(tag_height if tag_height is not None else site.tag_height or 0.0)
        self._interval = flush_interval_s
        self._last_flush = time.monotonic()
        self._last_log_time = 0
        self.scene: TrackScene | TrackOnly = (TrackScene(site.anchors, self.z, self._publish) if foxglove
                                              else TrackOnly(self._publish))

    def _publish(self, topic: str, schema: str, message: dict[str, Any], log_time: int) -> None:
        self.mcap.write(topic, schema, message, log_time_ns=log_time)

    def _log_time(self, t: float) -> int:
        ns = max(0, int(round(t * 1e9)), self._last_log_time)
        self._last_log_time = ns
        return ns

    def write(self, row: dict[str, Any]) -> None:
        t = float(row["t"])
        log_time = self._log_time(t)
        self.scene.row(track_message(row, self.columns), t, log_time)
        if self._interval is not None and time.monotonic() - self._last_flush >= self._interval:
            self.flush()

    def write_block(self, block: dict[str, Any]) -> None:
        """:meth:`write` of each row of ``block`` (the run's columns: "t" a float array, "tag" and "status"
        lists of str, the others float arrays, NaN as none), the very bytes, built column-wise
        (:mod:`uwbcli.io.mcap_bulk`); row by row when live (``flush_interval_s``) or when a row is one
        :meth:`write` refuses (it then says why)."""
        import numpy as np

        t = block["t"]
        n = len(t)
        if n > WRITE_BLOCK_ROWS:  # a whole log's block (--smooth) in slices, as the CSV writer writes it
            for a in range(0, n, WRITE_BLOCK_ROWS):
                self.write_block({c: values[a:a + WRITE_BLOCK_ROWS] for c, values in block.items()})
            return
        encoded = None
        if n and self._interval is None and "tag" in self.columns and self._last_log_time < 2 ** 63:
            stamp = np.rint(np.asarray(t, dtype=float) * 1e9)
            texts = _json_columns(block, self.columns, n)
            if texts is not None and (np.abs(stamp) < 2.0 ** 63).all():  # NaN fails too
                log_times = np.maximum.accumulate(np.maximum(stamp.astype(np.int64), max(self._last_log_time, 0)))
                track = messages(self._track_parts, texts)

                def floats(*names: str) -> Any:
                    if all(c in self.columns and c in block for c in names):
                        return tuple(block[c] for c in names)
                    return None

                xy = floats("x", "y") or (np.full(n, np.nan), np.full(n, np.nan))
                xy_texts = ((texts[self.columns.index("x")], texts[self.columns.index("y")])
                            if "x" in self.columns and "y" in self.columns else None)
                encoded = self.scene.encode_block(track, np.asarray(t, dtype=float), log_times, block["tag"], xy,
                                                  floats("vx", "vy"), floats("sx", "sy"), xy_texts)
        if encoded is None:
            for row in block_rows(block):
                self.write(row)
            return
        self.mcap.write_body(*encoded)
        self._last_log_time = int(encoded[2][-1])

    def _track_template(self) -> list[bytes]:
        """The constant parts of a ``/uwb/track`` message, around each column's value."""
        from uwbcli.io.mcap_io import json_string

        names = [json_string(c) for c in self.columns]
        return [f"{{{names[0]}:".encode()] + [f",{name}:".encode() for name in names[1:]] + [b"}"]

    def flush(self) -> None:
        self.mcap.flush()
        self._last_flush = time.monotonic()

    def finish(self) -> None:
        self.scene.finish()
        self.mcap.finish()


def _json_columns(block: dict[str, Any], columns: list[str], n: int) -> list[list[bytes]] | None:
    """Each column's JSON texts (bytes) in a ``/uwb/track`` message (:func:`track_message`), or None for a block
    whose columns are not of the contract's types."""
    import numpy as np

    from uwbcli.io.mcap_io import json_number_bytes, json_string

    texts: list[list[bytes]] = []
    for c in columns:
        values = block.get(c)
        if values is None:
            texts.append([b"null"] * n)
        elif c in TEXT_COLUMNS and isinstance(values, list) and set(map(type, values)) <= {str}:
            encoded = {v: json_string(v).encode() for v in set(values)}
            texts.append(list(map(encoded.__getitem__, values)))
        elif c not in TEXT_COLUMNS and isinstance(values, np.ndarray) and values.dtype == np.float64:
            texts.append(json_number_bytes(values))
        else:
            return None
    return texts
