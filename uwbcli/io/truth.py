"""Truth files for ``uwb bench``: a trajectory CSV (``t,x,y[,z]`` or ``t,tag,x,y[,z]``) and a reference path
CSV (``x,y`` polyline). One reader and one writer for each.

Trajectory: ``t`` in seconds (same clock as the range log), coordinates in metres; a ``tag`` column gives
each tag its own trajectory (without it one trajectory serves every tag). Per tag, rows out of time order are
sorted and rows with identical times are averaged if they agree within 1 cm (the reader reports both as notes;
further apart they are an error). Path: ``x,y`` vertices
of a polyline in order (repeat the first vertex at the end to close a loop).
"""

from __future__ import annotations

import csv
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from uwbcli.errors import UwbError
from uwbcli.io.rangelog_csv import numbered_rows, parse_number
from uwbcli.io.rangelog_write import format_number
from uwbcli.io.site import check_coordinate
from uwbcli.io.streams import display_name, open_binary_input, open_text_output
from uwbcli.io.textlines import csv_text
from uwbcli.model import check_id

if TYPE_CHECKING:
    import numpy as np


def write_truth_csv(path: str, t: np.ndarray, xyz: np.ndarray, tags: Sequence[str] | None = None) -> None:
    """Write a trajectory: one row per sample; a tag column when ``tags`` is given; z when xyz has 3 columns."""
    dim = xyz.shape[1]
    header = ["t"] + (["tag"] if tags is not None else []) + ["x", "y", "z"][:dim]
    with open_text_output(path) as out:
        writer = csv.writer(out, lineterminator="\n")
        writer.writerow(header)
        for i in range(len(t)):
            row = [format_number(t[i])] + ([tags[i]] if tags is not None else [])
            row.extend(format_number(round(float(v), 6)) for v in xyz[i])
            writer.writerow(row)


def write_path_csv(path: str, xy: np.ndarray) -> None:
    """Write a reference path: an ``x,y`` polyline, one vertex per row."""
    with open_text_output(path) as out:
        writer = csv.writer(out, lineterminator="\n")
        writer.writerow(["x", "y"])
        for x, y in xy:
            writer.writerow([format_number(round(float(x), 6)), format_number(round(float(y), 6))])


# ---------------------------------------------------------------------------------------------- readers

TRAJECTORY_HEADERS = (("t", "x", "y"), ("t", "x", "y", "z"), ("t", "tag", "x", "y"), ("t", "tag", "x", "y", "z"))
PATH_HEADER = ("x", "y")


@dataclass
class TruthTrajectory:
    """A truth trajectory as read: per tag (``None`` = one trajectory for every tag), sorted by time.

    ``notes`` says what the reader repaired (rows sorted, duplicate times averaged); the CLI prints them as
    warnings. ``xyz`` has 2 or 3 columns.
    """

    source: str
    tracks: dict[str | None, tuple[np.ndarray, np.ndarray]]  # tag -> (t (n,), xyz (n, dim))
    dim: int
    rows: int
    notes: list[str] = field(default_factory=list)

    @property
    def has_tags(self) -> bool:
        return None not in self.tracks


def _cells(path: str) -> Iterator[tuple[int, list[str]]]:
    """(line number, cells) of every non-empty CSV row; the header first."""
    with open_binary_input(path) as stream, csv_text(stream, display_name(path)) as text:
        reader = csv.reader(text)
        for line, row in numbered_rows(reader, display_name(path)):
            if not row or (len(row) == 1 and not row[0].strip()):
                continue
            cells = [c.strip() for c in row]
            if cells[0].startswith("\ufeff"):
                cells[0] = cells[0][1:]
            yield line, cells


def _header(path: str, expected: str) -> tuple[str, Iterator[tuple[int, list[str]]], list[str], tuple[str, ...]]:
    """(display name, the remaining rows, the header as written, lower-cased) of a CSV; an empty file is one
    error line saying which header was ``expected``."""
    source = display_name(path)
    rows = _cells(path)
    try:
        _, header = next(rows)
    except StopIteration:
        raise UwbError(f"empty file: expected a header {expected}", source=source) from None
    return source, rows, header, tuple(h.lower() for h in header)


def read_truth_csv(path: str, reference_path: str = "pass it with --path") -> TruthTrajectory:
    """Read a trajectory ``t,x,y[,z]`` or ``t,tag,x,y[,z]`` (``t`` in seconds, coordinates in metres).

    Per tag, rows out of time order are sorted (a note says how many were out of order), and rows with
    identical times are averaged into one sample (a note says how many) when they agree within
    :data:`DUPLICATE_TOLERANCE_M`; rows of one time further apart are an error naming the line and the time.
    Every other defect is a :class:`UwbError` naming the file and line (``reference_path``: the hint for an
    ``x,y`` reference path given instead, as :func:`read_path_csv`'s ``trajectory``).
    """
    import numpy as np

    source, rows, header, head = _header(path, "'t,x,y[,z]' or 't,tag,x,y[,z]'")
    if head == PATH_HEADER:
        raise UwbError(f"header 'x,y' is a reference path, not a trajectory: {reference_path}", source=source, line=1)
    if head not in TRAJECTORY_HEADERS:
        raise UwbError(f"header must be 't,x,y[,z]' or 't,tag,x,y[,z]', found {','.join(header)!r}",
                       source=source, line=1)
    has_tag = "tag" in head
    first = 2 if has_tag else 1
    names = head[first:]
    width = len(head)
    per_tag: dict[str | None, tuple[list[float], list[list[float]]]] = {}
    per_line: dict[str | None, list[int]] = {}  # each sample's line in the file, for a conflict's error
    count = 0
    for line, cells in rows:
        if len(cells) != width:
            raise UwbError(f"has {len(cells)} fields, the header has {width}", source=source, line=line)
        t = parse_number(cells[0], source, line, "t")
        tag: str | None = None
        if has_tag:
            tag = cells[1]
            if not tag:
                raise UwbError("empty tag", source=source, line=line, field="tag")
            check_id(tag, "tag", source=source, line=line, field="tag")
        coords = [check_coordinate(parse_number(c, source, line, n), source, n, line)
                  for c, n in zip(cells[first:], names)]
        ts, xs = per_tag.setdefault(tag, ([], []))
        ts.append(t)
        xs.append(coords)
        per_line.setdefault(tag, []).append(line)
        count += 1
    if count == 0:
        raise UwbError("has a header but no samples", source=source)
    notes: list[str] = []
    tracks: dict[str | None, tuple[np.ndarray, np.ndarray]] = {}
    for tag, (ts, xs) in per_tag.items():
        times = np.asarray(ts, dtype=float)
        xyz = np.asarray(xs, dtype=float)
        label = f"tag {tag}: " if tag is not None else ""
        backwards = int(np.count_nonzero(np.diff(times) < 0))
        line_of = np.asarray(per_line[tag])
        if backwards:
            order = np.argsort(times, kind="stable")
            times, xyz, line_of = times[order], xyz[order], line_of[order]
            notes.append(f"{source}: {label}{backwards} sample(s) out of time order; sorted by t")
        unique, inverse, counts = np.unique(times, return_inverse=True, return_counts=True)
        if len(unique) < len(times):
            _agree(source, label, times, xyz, line_of, unique, inverse)
            sums = np.zeros((len(unique), xyz.shape[1]))
            np.add.at(sums, inverse, xyz)
            xyz = sums / counts[:, None]
            notes.append(f"{source}: {label}{len(times) - len(unique)} sample(s) repeat an earlier time; "
                         f"samples with the same t (all within {DUPLICATE_TOLERANCE_M * 100:g} cm) averaged")
            times = unique
        tracks[tag] = (times, xyz)
    return TruthTrajectory(source=source, tracks=tracks, dim=len(names), rows=count, notes=notes)


DUPLICATE_TOLERANCE_M = 0.01
"""Rows of one tag with the same ``t`` are averaged only if every coordinate agrees within this (1 cm): a
repeated row, or one written again with fewer decimals (a logger rounding to the cm), changes no score by more
than a few mm, far below UWB's ~0.1 m errors; rows further apart are two different positions at one time (a
merged file, a clock that stepped back), and which one is the truth cannot be known, so it is an error."""


def _agree(source: str, label: str, times: np.ndarray, xyz: np.ndarray, lines: np.ndarray, unique: np.ndarray,
           inverse: np.ndarray) -> None:
    """Raise a :class:`UwbError` naming the first row whose repeated time has a position more than
    :data:`DUPLICATE_TOLERANCE_M` from an earlier row's (by coordinate)."""
    import numpy as np

    low = np.full((len(unique), xyz.shape[1]), np.inf)
    high = np.full((len(unique), xyz.shape[1]), -np.inf)
    np.minimum.at(low, inverse, xyz)
    np.maximum.at(high, inverse, xyz)
    bad = np.flatnonzero(((high - low) > DUPLICATE_TOLERANCE_M).any(axis=1))
    if not len(bad):
        return
    rows = np.flatnonzero(np.isin(inverse, bad))  # the conflicting groups' rows, sorted by time then file order
    group = rows[inverse[rows] == inverse[rows[0]]]  # the earliest conflicting time's rows, in file order
    a, b = next((i, j) for k, j in enumerate(group) for i in group[:k]
                if np.abs(xyz[j] - xyz[i]).max() > DUPLICATE_TOLERANCE_M)  # the first row off an earlier one
    gap = float(np.abs(xyz[b] - xyz[a]).max())
    raise UwbError(f"{label}t={format_number(float(times[a]))} appears twice with positions {gap:.3g} m apart "
                   f"(line {int(lines[a])} and here; rows of one time are averaged only within "
                   f"{DUPLICATE_TOLERANCE_M * 100:g} cm){'' if len(bad) == 1 else f'; {len(bad)} times conflict'}",
                   source=source, line=int(lines[b]))


def read_path_csv(path: str, at_least: int = 2, what: str = "a path", trajectory: str = "pass it with --truth"
                  ) -> np.ndarray:
    """Read a reference path: header ``x,y``, one polyline vertex per row, at least 2 distinct vertices; (k, 2).
    (The same file of positions for other uses: ``at_least`` distinct rows, ``what`` they are, ``trajectory`` the
    hint for a trajectory file given instead: `uwb plan --candidates`.)"""
    import numpy as np

    source, rows, header, head = _header(path, "'x,y'")
    if head != PATH_HEADER:
        hint = f": this is a trajectory, {trajectory}" if head in TRAJECTORY_HEADERS else ""
        raise UwbError(f"header must be 'x,y', found {','.join(header)!r}{hint}", source=source, line=1)
    vertices = []
    for line, cells in rows:
        if len(cells) != 2:
            raise UwbError(f"has {len(cells)} fields, the header has 2", source=source, line=line)
        vertices.append([check_coordinate(parse_number(cell, source, line, name), source, name, line)
                         for cell, name in zip(cells, "xy")])
    out = np.asarray(vertices, dtype=float).reshape(-1, 2)
    distinct = len(np.unique(out, axis=0))  # a path of one point repeated has no length: errors to a point
    if distinct < at_least:
        rows_note = f" ({len(vertices)} rows)" if distinct < len(vertices) else ""
        raise UwbError(f"{what} needs at least {at_least} {'distinct vertices' if at_least > 1 else 'row'}, has "
                       f"{distinct}{rows_note}", source=source)
    return out
