"""Tracks (localize output), CSV and MCAP: one writer and one reader for each.

CSV: header ``t,tag,x,y,<method columns>`` (``vx,vy``, ``bias`` or ``bias_<anchor>``, ``sx,sy``, ``status``);
one row per input epoch; t written with ``repr`` (round-trips), other numbers with 6 decimals (micrometres),
NaN as an empty cell. MCAP: ``/uwb/track`` carries each row as JSON (schema ``uwb.TrackPoint``, NaN as
null); ``/uwb/pose/<tag>`` a ``foxglove.PoseInFrame`` per fix (frame ``uwb``; z = the tag height, or 0; heading
from the velocity when the method has one); ``/uwb/path/<tag>`` the path as ``foxglove.SceneUpdate`` line
segments (one a second), ``/uwb/uncertainty/<tag>`` the fix's 1-sigma ellipse (when the method gives sx, sy);
``/uwb/anchors`` a ``foxglove.SceneUpdate`` with a sphere and a label per anchor, written once before the first
row; the ``uwb`` metadata record (method, options, inputs, version). Log times are the rows' t (non-decreasing).
"""

from __future__ import annotations

import csv
import io
import math
import operator
import time
from collections.abc import Callable, Iterable, Iterator
from typing import IO, Any, BinaryIO

from uwbcli.errors import UwbError
from uwbcli.io.rangelog_write import format_number
from uwbcli.io.schemas import TOPIC_TRACK
from uwbcli.io.streams import display_name, is_mcap, open_binary_input
from uwbcli.model import Site
from uwbcli.model.track import TEXT_COLUMNS, Track

COUNT_COLUMNS = ("rejected",)  # whole numbers: written without decimals


def _text(value: Any) -> str:
    return "" if value is None else str(value)


def _time(value: Any) -> str:
    return "" if value is None or value != value else format_number(value)


def _count(value: Any) -> str:
    return "" if value is None or value != value else str(int(value))


def _decimal(value: Any) -> str:
    return "" if value is None or value != value else f"{float(value):.6f}"


def _cell_formatter(column: str) -> Callable[[Any], str]:
    """How a column's values are written (chosen once per column: this is the hot path of a long log)."""
    if column in TEXT_COLUMNS:
        return _text
    if column == "t":
        return _time
    return _count if column in COUNT_COLUMNS else _decimal


_NEEDS_QUOTES = (",", '"', "\r", "\n")  # what makes csv.writer (QUOTE_MINIMAL) quote a cell


def _row_template(columns: list[str]) -> tuple[Callable, Callable, str] | None:
    """(get, ok, template) of the fast row: ``template % get(row)`` is the line ``csv.writer`` writes with the
    per-cell formatters when ``ok(values, safe)``: t a float, every number finite (their sum minus itself is
    0: no NaN, no inf), every text cell a string known to need no quoting. None for a single column."""
    if len(columns) < 2:
        return None
    parts, numbers, texts = [], [], []
    for i, c in enumerate(columns):
        if c in TEXT_COLUMNS:
            parts.append("%s")
            texts.append(i)
        else:
            parts.append("%r" if c == "t" else "%d" if c in COUNT_COLUMNS else "%.6f")
            numbers.append(i)
    t_index = columns.index("t") if "t" in columns else None
    number_getter = operator.itemgetter(*numbers) if len(numbers) > 1 else None

    def ok(v: tuple, safe: dict[Any, None]) -> bool:
        if t_index is not None and type(v[t_index]) is not float:
            return False
        for i in texts:
            if v[i] not in safe:
                return False
        if number_getter is not None:
            total = sum(number_getter(v))  # NaN or inf in any number: total - total is not 0
        elif numbers:
            total = v[numbers[0]] + 0.0
        else:
            return True
        return total - total == 0.0

    template = ",".join(parts) + "\n"
    return operator.itemgetter(*columns), ok, template


class CsvTrackWriter:
    """Rows to CSV; ``flush_each_row`` for live use (a pipe downstream sees each epoch at once)."""

    def __init__(self, out: IO[str], columns: list[str], flush_each_row: bool = False) -> None:
        self._out = out
        self.columns = list(columns)
        self._flush = flush_each_row
        self._writer = csv.writer(out, lineterminator="\n")
        self._writer.writerow(self.columns)
        self._cells = [(c, _cell_formatter(c)) for c in self.columns]
        self._fast = _row_template(self.columns)
        self._safe: dict[Any, None] = {}  # text cells seen that need no CSV quoting
        if flush_each_row:
            out.flush()

    def write(self, row: dict[str, Any]) -> None:
        fast = self._fast
        if fast is not None:  # the common row: every number finite, text that needs no quoting
            get, ok, template = fast
            try:
                values = get(row)
                if ok(values, self._safe):
                    self._out.write(template % values)
                    if self._flush:
                        self._out.flush()
                    return
            except (KeyError, TypeError):
                pass
        get = row.get
        cells = [fmt(get(c)) for c, fmt in self._cells]
        self._writer.writerow(cells)
        if fast is not None:
            for c, cell in zip(self.columns, cells):
                if c in TEXT_COLUMNS and cell == get(c) and not any(ch in cell for ch in _NEEDS_QUOTES):
                    self._safe[cell] = None
        if self._flush:
            self._out.flush()

    def flush(self) -> None:
        self._out.flush()

    def finish(self) -> None:
        self._out.flush()


def _json_value(value: Any) -> Any:
    if isinstance(value, str) or value is None:
        return value
    value = float(value)
    return None if not math.isfinite(value) else value


def track_message(row: dict[str, Any], columns: list[str]) -> dict[str, Any]:
    """A row as its ``/uwb/track`` JSON message (NaN as null)."""
    return {c: _json_value(row.get(c)) for c in columns}


class McapTrackWriter:
    """Rows to MCAP (``/uwb/track`` and the scene of :class:`uwbcli.io.foxglove.TrackScene`); ``flush()``
    about once a second when live: :meth:`write` does it itself when ``flush_interval_s`` is set."""

    def __init__(self, stream: BinaryIO, site: Site, columns: list[str], tag_height: float | None = None,
                 flush_interval_s: float | None = None) -> None:
        from uwbcli.io.foxglove import TrackScene
        from uwbcli.io.mcap_io import McapJsonWriter

        self.mcap = McapJsonWriter(stream)
        self.site = site
        self.columns = list(columns)
        self.z = float(tag_height if tag_height is not None else site.tag_height or 0.0)
        self._interval = flush_interval_s
        self._last_flush = time.monotonic()
        self._last_log_time = 0
        self.scene = TrackScene(site.anchors, self.z, self._publish)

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

    def flush(self) -> None:
        self.mcap.flush()
        self._last_flush = time.monotonic()

    def finish(self) -> None:
        self.scene.finish()
        self.mcap.finish()


def _float_cell(text: str, source: str, line: int, column: str) -> float:
    text = text.strip()
    if not text:
        return math.nan
    try:
        return float(text)
    except ValueError:
        raise UwbError(f"{text!r} is not a number", source=source, line=line, field=column) from None


def iter_csv_track(lines: Iterable[str], source: str) -> tuple[list[str], Iterator[dict[str, Any]]]:
    """The columns and the rows of a CSV track."""
    reader = csv.reader(lines)
    try:
        header = [h.strip() for h in next(reader)]
    except StopIteration:
        raise UwbError("empty file: expected a header 't,tag,x,y,...'", source=source) from None
    if header[:4] != ["t", "tag", "x", "y"]:
        raise UwbError(f"a track header starts with 't,tag,x,y', found {','.join(header[:4])!r}",
                       source=source, line=1)

    def rows() -> Iterator[dict[str, Any]]:
        for row in reader:
            line = reader.line_num
            if not row:
                continue
            if len(row) != len(header):
                raise UwbError(f"has {len(row)} fields, the header has {len(header)}", source=source, line=line)
            yield {c: (v if c in TEXT_COLUMNS else _float_cell(v, source, line, c)) for c, v in zip(header, row)}

    return header, rows()


def read_track(path: str) -> Track:
    """Read a track written by :class:`CsvTrackWriter` or :class:`McapTrackWriter` (format from its bytes)."""
    from uwbcli.io.mcap_read import iter_mcap_messages

    source = display_name(path)
    with open_binary_input(path) as stream:
        if is_mcap(stream):
            rows = [m.message for m in iter_mcap_messages(stream, source, topics=(TOPIC_TRACK,))]
            columns = list(rows[0]) if rows else ["t", "tag", "x", "y"]
            return Track.from_rows(columns, rows)
        text = io.TextIOWrapper(stream, encoding="utf-8", errors="replace", newline="")
        try:
            columns, rows_iter = iter_csv_track(text, source)
            return Track.from_rows(columns, rows_iter)
        finally:
            text.detach()
