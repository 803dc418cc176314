"""Range-log writers, CSV ("wide") and MCAP (the reader, format detection and the format's description are
:mod:`uwbcli.io.rangelog`'s). Floats are written with ``repr``, which round-trips."""

from __future__ import annotations

import csv
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from typing import IO, TYPE_CHECKING, BinaryIO

from uwbcli.errors import UwbError
from uwbcli.io.rangelog import RangeLogFormat
from uwbcli.io.schemas import RANGES_SCHEMA_NAME, TOPIC_ANCHORS, TOPIC_RANGES
from uwbcli.io.streams import open_binary_output, open_text_output
from uwbcli.model import Epoch

if TYPE_CHECKING:
    from uwbcli.io.mcap_write_fast import Compression


def format_number(value: float) -> str:
    """Shortest text that reads back to the same float (``repr``); empty for NaN."""
    return "" if value != value else repr(float(value))


class CsvRangeLogWriter:
    """Write epochs as a wide CSV; the anchor columns are fixed up front (unknown anchors are an error)."""

    def __init__(self, out: IO[str], anchors: list[str], with_point: bool, with_raw: bool = False) -> None:
        self._out = out
        self._anchors = list(anchors)
        self._with_point = with_point
        self._with_raw = with_raw
        self._writer = csv.writer(out, lineterminator="\n")
        header = ["t", "tag"] + (["point"] if with_point else []) + self._anchors + (["raw"] if with_raw else [])
        self._writer.writerow(header)

    def write(self, epoch: Epoch) -> None:
        unknown = set(epoch.ranges) - set(self._anchors)
        if unknown:
            raise UwbError(f"epoch at t={epoch.t} has a range to anchor {sorted(unknown)[0]!r} with no column")
        row = [format_number(epoch.t), epoch.tag]
        if self._with_point:
            row.append(epoch.point or "")
        row.extend(format_number(epoch.ranges[a]) if a in epoch.ranges else "" for a in self._anchors)
        if self._with_raw:
            row.append(epoch.raw or "")
        self._writer.writerow(row)

    def flush(self) -> None:
        self._out.flush()


class McapRangeLogWriter:
    """Write epochs to ``/uwb/ranges``; ``flush()`` ends the chunk (call about once a second when live). With
    ``anchors`` (a site's), a ``/uwb/anchors`` scene goes before the first epoch, so Foxglove shows them;
    ``compression``: the chunks' (:data:`uwbcli.io.mcap_write_fast.COMPRESSIONS`)."""

    def __init__(self, stream: BinaryIO, *, chunk_size: int = 256 * 1024,
                 anchors: dict[str, tuple[float, ...]] | None = None, compression: Compression = "zstd") -> None:
        from uwbcli.io.mcap_io import McapJsonWriter, log_time_ns  # not on the CSV path

        self.mcap = McapJsonWriter(stream, chunk_size=chunk_size, compression=compression)
        self._log_time_ns = log_time_ns
        self._last_log_time = 0
        self._anchors = anchors

    def write(self, epoch: Epoch) -> None:
        log_time = epoch.log_time_ns if epoch.log_time_ns is not None else self._log_time_ns(epoch.t)
        log_time = self._last_log_time = max(log_time, self._last_log_time)  # MCAP: non-decreasing per channel
        if self._anchors:
            from uwbcli.io.foxglove import anchors_scene

            self.mcap.write(TOPIC_ANCHORS, "foxglove.SceneUpdate", anchors_scene(self._anchors, log_time / 1e9),
                            log_time_ns=log_time)
            self._anchors = None
        self.mcap.write(TOPIC_RANGES, RANGES_SCHEMA_NAME, epoch.to_message(), log_time_ns=log_time)

    def flush(self) -> None:
        self.mcap.flush()

    def finish(self) -> None:
        self.mcap.finish()


@contextmanager
def mcap_range_log_writer(stream: BinaryIO, anchors: dict[str, tuple[float, ...]] | None = None,
                          compression: Compression = "zstd") -> Iterator[McapRangeLogWriter]:
    writer = McapRangeLogWriter(stream, anchors=anchors, compression=compression)
    try:
        yield writer
    finally:
        writer.finish()


def csv_anchor_columns(epochs: Sequence[Epoch], site_anchors: Sequence[str] | None = None,
                       header_anchors: Sequence[str] | None = None) -> list[str]:
    """The anchor columns of a CSV written from ``epochs``: the site's order (then any other anchor, sorted)
    when a site is given, else ``header_anchors`` (a CSV input's columns), else the order anchors first
    appear."""
    if site_anchors is not None:
        seen = {a for e in epochs for a in e.ranges}
        return list(site_anchors) + sorted(seen - set(site_anchors))
    if header_anchors:
        return list(header_anchors)
    return list(dict.fromkeys(a for e in epochs for a in e.ranges))


def write_range_log(epochs: Iterable[Epoch], path: str, fmt: RangeLogFormat,
                    anchors: Sequence[str] | None = None, compression: Compression = "zstd") -> int:
    """Write epochs to ``path`` (or ``-``) as MCAP (streamed, its chunks ``compression``'s) or CSV (read whole:
    the header needs every anchor column; ``anchors`` or :func:`csv_anchor_columns`; point and raw columns
    when any epoch has them). Returns how many epochs were written."""
    count = 0
    if fmt == "mcap":
        with (open_binary_output(path, range_log=True) as stream,
              mcap_range_log_writer(stream, compression=compression) as writer):
            for epoch in epochs:
                writer.write(epoch)
                count += 1
        return count
    buffered = list(epochs)
    columns = list(anchors) if anchors is not None else csv_anchor_columns(buffered)
    with open_text_output(path, range_log=True) as out:
        csv_writer = CsvRangeLogWriter(out, columns, with_point=any(e.point for e in buffered),
                                       with_raw=any(e.raw for e in buffered))
        for epoch in buffered:
            csv_writer.write(epoch)
    return len(buffered)
