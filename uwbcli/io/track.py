"""Tracks (localize output), CSV and MCAP: one writer and one reader for each (the MCAP writer in
:mod:`uwbcli.io.track_mcap`).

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
from collections.abc import Callable, Iterable, Iterator
from contextlib import nullcontext
from itertools import chain
from typing import IO, Any

from uwbcli.errors import UwbError
from uwbcli.io.rangelog_write import format_number
from uwbcli.io.schemas import TOPIC_TRACK
from uwbcli.io.streams import display_name, is_mcap, open_binary_input
from uwbcli.io.textlines import csv_text
from uwbcli.model.track import TEXT_COLUMNS, Track

COUNT_COLUMNS = ("rejected",)  # whole numbers: written without decimals
# rows of a block whose text is built at once (CsvTrackWriter.write_block): a whole 1 h log's (--smooth) built
# whole took about 800 B an epoch of byte matrices and their text, the peak of `uwb localize --smooth`
WRITE_BLOCK_ROWS = 4096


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
    """Rows to CSV; ``flush_each_row`` for live use (a pipe downstream sees each epoch at once). The header goes
    out with the first row (or at :meth:`finish`): a log that fails before its first epoch (empty, a bad header,
    an anchor the site lacks) leaves stdout empty, as it leaves ``-o FILE`` unwritten, not a header-only track."""

    def __init__(self, out: IO[str], columns: list[str], flush_each_row: bool = False) -> None:
        self._out = out
        self.columns = list(columns)
        self._flush = flush_each_row
        self._writer = csv.writer(out, lineterminator="\n")
        self._header = True  # still to write
        self._cells = [(c, _cell_formatter(c)) for c in self.columns]
        self._fast = _row_template(self.columns)
        self._safe: dict[Any, None] = {}  # text cells seen that need no CSV quoting

    def _write_header(self) -> None:
        self._header = False
        self._writer.writerow(self.columns)

    def write(self, row: dict[str, Any]) -> None:
        if self._header:
            self._write_header()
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

    def write_block(self, block: dict[str, Any]) -> None:
        """A block's rows (columns of one length: ``t`` a float array, ``tag`` and ``status`` lists of str,
        the other numbers float arrays), byte for byte what :meth:`write` of each row in order writes: rows
        whose every cell the column-at-a-time text builder makes exactly (:mod:`uwbcli.io.track_text`) in runs
        built at once; other rows whose numbers are finite and text needs no quoting as one ``%`` format a run;
        every other row through :meth:`write`."""
        import numpy as np

        n = len(block["t"])
        if self._header and n:
            self._write_header()
        if n > WRITE_BLOCK_ROWS:  # a whole log's block (--smooth) in slices: its text temporaries stay bounded
            flush, self._flush = self._flush, False
            try:
                for a in range(0, n, WRITE_BLOCK_ROWS):
                    self.write_block({c: values[a:a + WRITE_BLOCK_ROWS] for c, values in block.items()})
            finally:
                self._flush = flush
            if flush:
                self._out.flush()
            return
        fast = self._fast
        if not n or fast is None:
            for row in block_rows(block):
                self.write(row)
            return
        template = fast[2]
        ok = np.ones(n, dtype=bool)
        for c in self.columns:
            values = block[c]
            if c in TEXT_COLUMNS:
                odd = {v for v in set(values) if type(v) is not str or any(ch in v for ch in _NEEDS_QUOTES)}
                if odd:
                    ok &= np.array([v not in odd for v in values], dtype=bool)
            else:
                ok &= np.isfinite(np.asarray(values, dtype=float))
        cells = self._cell_text(block) if ok.any() else None
        kind = ok.astype(np.int8) + (ok & cells[1] if cells is not None else False)  # 0 write, 1 %, 2 built
        edges = np.flatnonzero(np.diff(kind, prepend=-1, append=-1)).tolist()
        rows: list[tuple] | None = None
        write = self._out.write
        flush, self._flush = self._flush, False  # once, after the block
        try:
            for start, end in zip(edges[:-1], edges[1:]):
                if kind[start] == 2 and cells is not None:
                    write(_track_text().block_text(cells[0][start:end]))
                    continue
                if rows is None:
                    rows = list(zip(*[block[c].tolist() if hasattr(block[c], "tolist") else list(block[c])
                                      for c in self.columns]))
                if kind[start] == 1:
                    write((template * (end - start)) % tuple(chain.from_iterable(rows[start:end])))
                else:
                    for i in range(start, end):
                        self.write(dict(zip(self.columns, rows[i])))
        finally:
            self._flush = flush
        if flush:
            self._out.flush()

    def _cell_text(self, block: dict[str, Any]) -> tuple[Any, Any]:
        """The block's lines as one (n, width) byte matrix, zeros where nothing is written (columns, commas,
        newline: :mod:`uwbcli.io.track_text`), and the rows all of whose cells are exact."""
        kinds = [(c, "text" if c in TEXT_COLUMNS else "time" if c == "t" else "count" if c in COUNT_COLUMNS
                  else "fixed") for c in self.columns]
        return _track_text().block_cells(block, kinds)

    def flush(self) -> None:
        self._out.flush()

    def finish(self) -> None:
        if self._header:  # a track of no row is still a CSV with its header
            self._write_header()
        self._out.flush()


def _track_text() -> Any:
    from uwbcli.io import track_text

    return track_text


def block_rows(block: dict[str, Any]) -> Iterator[dict[str, Any]]:
    """A track block's rows in order: dicts of its columns, numbers as Python floats (what the row writers
    take)."""
    columns = list(block)
    cells = [block[c].tolist() if hasattr(block[c], "tolist") else block[c] for c in columns]
    for values in zip(*cells):
        yield dict(zip(columns, values))


def write_track_block(writer: Any, block: dict[str, Any]) -> None:
    """``writer.write_block(block)``, or its rows one by one through ``write`` for a writer without one."""
    write_block = getattr(writer, "write_block", None)
    if write_block is not None:
        write_block(block)
    else:
        for row in block_rows(block):
            writer.write(row)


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


def read_track(path: str, stream: io.BufferedReader | None = None) -> Track:
    """Read a track written by :class:`CsvTrackWriter` or :class:`McapTrackWriter` (format from its bytes), from
    ``path`` or (named ``path``) ``stream``; streaming, never seeking."""
    from uwbcli.io.mcap_read import iter_mcap_messages

    source = display_name(path)
    with nullcontext(stream) if stream is not None else open_binary_input(path) as stream:
        if is_mcap(stream):
            rows = [m.message for m in iter_mcap_messages(stream, source, topics=(TOPIC_TRACK,))]
            if not rows:  # a range log, another library's MCAP: not an empty track
                raise UwbError(f"no {TOPIC_TRACK} message: not a track in uwb's MCAP (a range log? a ROS bag's "
                               "poses are not read back)", source=source)
            columns = list(rows[0]) if rows else ["t", "tag", "x", "y"]
            return Track.from_rows(columns, rows)
        with csv_text(stream, source) as text:
            columns, rows_iter = iter_csv_track(text, source)
            return Track.from_rows(columns, rows_iter)
