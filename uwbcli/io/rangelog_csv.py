"""The CSV range log's rows, two ways to the same values: the careful reader (one row at a time, every rule
checked where it can fail, the error naming its line and column) and the chunk reader (issue 18: a chunk of
lines split and converted a column at a time, when the chunk holds nothing unusual).

A chunk is *plain* when it is printable ASCII with no blank, no quote, no lone CR, every line has the header's
cell count, every number cell is only digits, ``.``, ``e``/``E`` and signs (no ``nan``, ``inf``, ``0x``, ``_``)
of at most ``MAX_NUMBER_TEXT`` characters, and every value passes the field rules. Anything else, or any doubt,
and the chunk goes through the careful reader, which gives the exact error at the exact line (the rows before it
first, as a shorter chunk). A chunk with a quote (a ``raw`` column's device lines): a quoted cell may span lines,
so the careful reader takes the rest of the log. Both give ``float(text)`` of the same text: bit for bit equal.
"""

from __future__ import annotations

import csv
import re
from collections import Counter
from collections.abc import Callable, Iterable, Iterator
from itertools import chain, islice, repeat
from typing import Any

from uwbcli.errors import UwbError
from uwbcli.io.epoch_fields import MAX_RANGE_M, MAX_TIME_S, check_anchor_id, check_range, check_tag, check_time
from uwbcli.model import Epoch, RangeTable, check_id
from uwbcli.model.numbers import MAX_NUMBER_TEXT, parse_finite
from uwbcli.model.record import FrozenRecord

_UNUSUAL = re.compile(r"[^\n!#-~]")  # outside printable ASCII, a blank, a quote (CR LF made LF first)
_NOT_NUMBER = re.compile(r"[^0-9.eE+-]")  # a number cell's characters


def parse_number(text: str, source: str, line: int, column: str) -> float:
    """A finite float from a CSV cell (no ``1_000``, ``nan``, ``inf``), or a UwbError naming the file, line
    and column."""
    try:
        return parse_finite(text)
    except ValueError as err:
        raise UwbError(str(err), source=source, line=line, field=column) from None


def csv_rows(reader: Any, source: str, first_line: int = 0) -> Iterator[list[str]]:
    """The rows of a ``csv.reader``; its errors (a field over the csv module's 131,072-character limit, a NUL
    byte, a bad quote) are one :class:`UwbError` naming the line (the reader's count after ``first_line``),
    never a ``_csv.Error`` traceback."""
    while True:
        try:
            row = next(reader)
        except StopIteration:
            return
        except csv.Error as err:
            text = str(err)
            if "field larger than field limit" in text:
                text = f"a field is longer than {csv.field_size_limit()} characters"
            raise UwbError(f"not a valid CSV row: {text}", source=source, line=first_line + reader.line_num) from None
        yield row


def numbered_rows(reader: Any, source: str, first_line: int = 0) -> Iterator[tuple[int, list[str]]]:
    """(line, row) of :func:`csv_rows`, the line the row starts on: a quote left open runs a row over many lines,
    and its error names where it opened (the reader's count is where the row ended: a stray quote on line 2 was
    reported at the file's last line)."""
    start = first_line + reader.line_num + 1
    for row in csv_rows(reader, source, first_line):
        yield start, row
        start = first_line + reader.line_num + 1


class CsvLayout(FrozenRecord):
    """What the header of a wide CSV range log says: its anchor columns, and whether a point and a raw column
    come with them."""

    anchors: list[str]
    has_point: bool
    has_raw: bool

    def __init__(self, anchors: list[str], has_point: bool, has_raw: bool) -> None:
        self._init(anchors=anchors, has_point=has_point, has_raw=has_raw)

    @property
    def width(self) -> int:
        return 2 + self.has_point + len(self.anchors) + self.has_raw

    @property
    def first_anchor(self) -> int:
        return 2 + self.has_point


def csv_layout(header: list[str], source: str) -> CsvLayout:
    """The header row's layout, checked (``t,tag[,point],<anchor ids>[,raw]``; a BOM and blanks dropped)."""
    header = [h.strip() for h in header]
    if header[:1] and header[0].startswith("\ufeff"):
        header[0] = header[0][1:]
    if header[:2] != ["t", "tag"]:
        raise UwbError(f"header must start with 't,tag', found {','.join(header[:2])!r}", source=source, line=1)
    if header[2:4] == ["x", "y"] and header[-1] == "status":  # docs/formats.md's track: t,tag,x,y,...,status
        raise UwbError("a track (uwb localize's output: t,tag,x,y,...,status), not a range log: give the range log "
                       "it was made from", source=source, line=1)
    has_point = len(header) > 2 and header[2] == "point"
    has_raw = header[-1] == "raw"
    anchor_cols = header[2 + has_point: len(header) - has_raw]
    if not anchor_cols:
        raise UwbError("header names no anchor column", source=source, line=1)
    for name in anchor_cols:
        check_anchor_id(name, source, 1)
    duplicates = [a for a, n in Counter(anchor_cols).items() if n > 1]  # not list.count a column: 1e5 took 267 s
    if duplicates:
        raise UwbError(f"anchor column {min(duplicates)!r} appears twice", source=source, line=1)
    return CsvLayout(list(anchor_cols), has_point, has_raw)


def csv_epoch(row: list[str], line: int, layout: CsvLayout, source: str) -> Epoch | None:
    """One row as an :class:`Epoch`, every field checked (None for a blank row); errors name the line and column."""
    if not row or (len(row) == 1 and not row[0].strip()):
        return None
    width = layout.width
    if len(row) != width:
        raise UwbError(f"has {len(row)} fields, the header has {width}", source=source, line=line)
    cell = row[0]
    try:  # the common cell inline: parse_finite's rules and |t| <= MAX_TIME_S, else the checks that say why
        t = float(cell)
        if not (-MAX_TIME_S <= t <= MAX_TIME_S and len(cell) <= MAX_NUMBER_TEXT and "_" not in cell):
            raise ValueError(cell)
    except ValueError:
        t = parse_number(cell, source, line, "t")
        check_time(t, cell.strip(), source, line)
    tag = check_tag(row[1], source, line)
    ranges: dict[str, float] = {}
    first = layout.first_anchor
    for anchor, cell in zip(layout.anchors, row[first: first + len(layout.anchors)]):
        cell = cell.strip()
        if cell:
            try:  # the common cell inline: parse_finite's rules, 0 <= r <= MAX_RANGE_M
                value = float(cell)
                if 0.0 <= value <= MAX_RANGE_M and len(cell) <= MAX_NUMBER_TEXT and "_" not in cell:
                    ranges[anchor] = value
                    continue
            except ValueError:
                pass
            ranges[anchor] = check_range(parse_number(cell, source, line, anchor), cell, source, line, anchor)
    point = row[2].strip() or None if layout.has_point else None
    if point is not None:
        check_id(point, "point", source=source, line=line, field="point")
    raw = row[-1] or None if layout.has_raw else None
    return Epoch(t=t, tag=tag, ranges=ranges, point=point, raw=raw)


def csv_range_tables(lines: Iterator[str], layout: CsvLayout, source: str, line: int, chunk: int
                     ) -> Iterator[RangeTable]:
    """The rows after the header (``line`` lines read so far) as tables of at most ``chunk`` epochs, their
    anchors the header's; a plain chunk converted a column at a time, any other through :func:`csv_epoch`."""
    while True:
        block = list(islice(lines, chunk))
        if not block:
            return
        text = "".join(block)
        if '"' in text:  # a quoted cell may go on over lines: carefully, to the end
            yield from _careful(chain(block, lines), layout, source, line, chunk)
            return
        table = _plain(text, len(block), layout, source)
        if table is None:
            yield from _careful(iter(block), layout, source, line, chunk)
        else:
            yield table
        line += len(block)


def _careful(lines: Iterable[str], layout: CsvLayout, source: str, line: int, chunk: int) -> Iterator[RangeTable]:
    """Row by row (:func:`csv_epoch`), in tables of ``chunk`` epochs; at an error, the epochs before it first."""
    reader = csv.reader(lines)
    epochs: list[Epoch] = []
    try:
        for row_line, row in numbered_rows(reader, source, line):
            epoch = csv_epoch(row, row_line, layout, source)
            if epoch is not None:
                epochs.append(epoch)
                if len(epochs) == chunk:
                    yield RangeTable.from_epochs(epochs, layout.anchors)
                    epochs = []
    except UwbError:
        if epochs:
            yield RangeTable.from_epochs(epochs, layout.anchors)
        raise
    if epochs:
        yield RangeTable.from_epochs(epochs, layout.anchors)


def _numbers(cells: list[str], empty_ok: bool) -> list[float] | None:
    """``float`` of each cell (NaN for an empty one when ``empty_ok``), or None if a cell is not a plain number."""
    if _NOT_NUMBER.search("".join(cells)) or max(map(len, cells), default=0) > MAX_NUMBER_TEXT:
        return None
    try:
        if "" not in cells:
            return list(map(float, cells))
        if not empty_ok:
            return None
        nan = float("nan")
        return [float(c) if c else nan for c in cells]
    except ValueError:  # '1e', '1.2.3', '+-1', ...
        return None


def _plain(text: str, count: int, layout: CsvLayout, source: str) -> RangeTable | None:
    """A chunk's ``count`` lines as a table when the chunk is plain (see the module), else None."""
    import numpy as np

    if "\r" in text:
        if text.count("\r") != text.count("\r\n"):
            return None
        text = text.replace("\r\n", "\n")
    if not layout.has_raw:  # the cells from the chunk's bytes (:mod:`uwbcli.io.csv_cells`), when it can
        data = text.encode("ascii", "replace")  # a non-ASCII character is a '?' here, refused by the check below
        table = _plain_bytes(np.frombuffer(data if data.endswith(b"\n") else data + b"\n", np.uint8), count,
                             layout, source)
        if table is not None:
            return table
    if _UNUSUAL.search(text):
        return None
    rows = text.split("\n")
    if rows[-1] == "":
        rows.pop()
    width = layout.width
    if len(rows) != count or set(map(str.count, rows, repeat(","))) != {width - 1}:
        return None
    cells = ",".join(rows).split(",")
    t = _numbers(cells[0::width], empty_ok=False)
    if t is None:
        return None
    times = np.array(t, dtype=float)
    tags = cells[1::width]
    points: list[str | None] = [p or None for p in cells[2::width]] if layout.has_point else [None] * count
    if not _plain_columns(times, set(tags), {p for p in points if p is not None}, source):
        return None
    if layout.has_raw and max(map(len, cells[width - 1::width])) > csv.field_size_limit():
        return None
    first = layout.first_anchor
    return _table(times, tags, points, layout, lambda j: _numbers(cells[first + j::width], empty_ok=True))


def _plain_bytes(data: Any, count: int, layout: CsvLayout, source: str) -> RangeTable | None:
    """:func:`_plain` from the chunk's bytes (uint8, ending with a newline; no raw column), or None if it cannot
    tell (the chunk then goes the string way, which may still find it plain)."""
    import numpy as np

    from uwbcli.io import csv_cells

    # printable ASCII (no blank: 33-126) or a newline, and no quote (checked before); a '?' may stand for a
    # non-ASCII character
    if np.count_nonzero((data - np.uint8(33)) > 93) != count or np.count_nonzero(data == 63):
        return None
    bounds = csv_cells.cell_bounds(data, count, layout.width)
    if bounds is None:
        return None
    starts, ends = bounds
    times = csv_cells.number_column(data, starts[:, 0], ends[:, 0], empty_ok=False)
    if times is None:
        return None
    tags, distinct_tags = csv_cells.text_column(data, starts[:, 1], ends[:, 1])
    points: list[str | None] = [None] * count
    distinct_points: set[str] = set()
    if layout.has_point:
        cells, distinct = csv_cells.text_column(data, starts[:, 2], ends[:, 2])
        points, distinct_points = [p or None for p in cells], set(distinct) - {""}
    if not _plain_columns(times, distinct_tags, distinct_points, source):
        return None
    first = layout.first_anchor
    return _table(times, tags, points, layout,
                  lambda j: csv_cells.number_column(data, starts[:, first + j], ends[:, first + j], empty_ok=True))


def _plain_columns(times: Any, tags: Iterable[str], points: Iterable[str], source: str) -> bool:
    """Whether a chunk's times are within bounds and its distinct ``tags`` and ``points`` are ids as they are
    (else the chunk is not plain: the careful reader names what is wrong)."""
    import numpy as np

    if not (np.abs(times) <= MAX_TIME_S).all():
        return False
    try:
        for tag in tags:
            if check_tag(tag, source, None) != tag:
                return False
        for point in points:
            check_id(point, "point")
    except UwbError:
        return False
    return True


def _table(times: Any, tags: list[str], points: list[str | None], layout: CsvLayout,
           column: Callable[[int], Any]) -> RangeTable | None:
    """The chunk's table, its range columns ``column(j)`` (None: not plain), or None if a column is not
    plain or a range is out of bounds."""
    import numpy as np

    ranges = np.empty((len(tags), len(layout.anchors)))
    for j in range(len(layout.anchors)):
        values = column(j)
        if values is None:
            return None
        ranges[:, j] = values
    with np.errstate(invalid="ignore"):
        if not (np.isnan(ranges) | ((ranges >= 0.0) & (ranges <= MAX_RANGE_M))).all():
            return None
    return RangeTable(t=times, tags=tags, anchors=list(layout.anchors), ranges=ranges, points=points)
