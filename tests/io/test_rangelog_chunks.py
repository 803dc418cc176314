"""Range chunks (issue 18): `read_range_chunks` and the CSV chunk parser give exactly the epochs, values (bit for
bit), errors (message, line, field, and the epochs before them) and `RangeLogInfo` of the careful reader."""

from __future__ import annotations

import io
import math
import struct

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.conftest import SAMPLES, examples
from uwbcli.errors import UwbError
from uwbcli.io.rangelog import (
    RangeLogInfo,
    iter_csv_epochs,
    iter_csv_range_tables,
    read_range_chunks,
    read_range_log,
)
from uwbcli.io.rangelog_write import CsvRangeLogWriter, mcap_range_log_writer
from uwbcli.model import Epoch, RangeTable

GOOD_NUMBERS = ["3.409", "0", "-0.0", "12", "0.5", ".5", "5.", "1e2", "2.5E-1", "+1.25", "007.1", "1765584000.000252",
                "1765584000.0997362", "0.30000000000000004", "123456789012345678", "1e-320"]
BAD_NUMBERS = ["nan", "inf", "-inf", "1_0", " 1", "1 ", "1e999", "-1", "0x10", "1.2.3", "e5", ".", "-", "1e", "+-1",
               "\u0661", "1" * 70, "1e10", "Infinity", "1\t"]
GOOD_TAGS = ["T0", "T1", "tag_2", "a.b-c"]
BAD_TAGS = ["", " T0", "T/0", "x" * 40, "..", "T\u00e9"]


def _bits(x: float) -> bytes:
    return struct.pack("<d", x)


def _rows_of_tables(tables: list[RangeTable]) -> list[tuple]:
    rows = []
    for table in tables:
        assert table.ranges.shape == (len(table), len(table.anchors))
        for i in range(len(table)):
            ranges = {a: _bits(r) for a, r in zip(table.anchors, table.ranges[i].tolist()) if not math.isnan(r)}
            rows.append((_bits(float(table.t[i])), table.tags[i], ranges, table.points[i]))
    return rows


def _rows_of_epochs(epochs: list[Epoch]) -> list[tuple]:
    return [(_bits(e.t), e.tag, {a: _bits(r) for a, r in e.ranges.items()}, e.point) for e in epochs]


def _careful(lines: list[str]) -> tuple[list[tuple], str | None, RangeLogInfo]:
    info = RangeLogInfo("c.csv")
    epochs: list[Epoch] = []
    try:
        for e in iter_csv_epochs(iter(lines), "c.csv", info):
            epochs.append(e)
    except UwbError as err:
        return _rows_of_epochs(epochs), str(err), info
    return _rows_of_epochs(epochs), None, info


def _chunked(lines: list[str], chunk: int) -> tuple[list[tuple], str | None, RangeLogInfo, list[RangeTable]]:
    info = RangeLogInfo("c.csv")
    tables: list[RangeTable] = []
    try:
        for table in iter_csv_range_tables(iter(lines), "c.csv", info, chunk):
            assert 0 < len(table) <= chunk and table.anchors == info.anchors
            tables.append(table)
    except UwbError as err:
        return _rows_of_tables(tables), str(err), info, tables
    return _rows_of_tables(tables), None, info, tables


def _cell(draw, good: list[str], bad: list[str], odd: float, empty: bool = False) -> str:
    if draw(st.floats(0, 1)) < odd:
        return draw(st.sampled_from(bad))
    if empty and draw(st.booleans()):
        return ""
    if draw(st.booleans()):
        return draw(st.sampled_from(good))
    return repr(draw(st.floats(0.0, 1e5, allow_nan=False)))


@st.composite
def csv_logs(draw) -> tuple[list[str], int]:
    """A CSV range log's lines (a header with or without point and raw), mostly plain rows, some with a bad or
    odd cell, a wrong cell count, a blank line, a quote, CR LF endings; and a chunk size."""
    anchors = draw(st.lists(st.sampled_from(["A0", "A1", "A2", "A3", "B7"]), min_size=1, max_size=4, unique=True))
    point, raw = draw(st.booleans()), draw(st.booleans())
    header = ["t", "tag"] + (["point"] if point else []) + anchors + (["raw"] if raw else [])
    end = draw(st.sampled_from(["\n", "\n", "\r\n"]))
    odd = draw(st.sampled_from([0.0, 0.0, 0.01, 0.1]))
    lines = [",".join(header) + end]
    for _ in range(draw(st.integers(0, 60))):
        cells = [_cell(draw, GOOD_NUMBERS + ["1765584000.25"], BAD_NUMBERS + [""], odd),
                 draw(st.sampled_from(GOOD_TAGS)) if draw(st.floats(0, 1)) >= odd else draw(st.sampled_from(BAD_TAGS))]
        if point:
            cells.append(draw(st.sampled_from(["", "P01", "S01_T0"])) if draw(st.floats(0, 1)) >= odd else "P 1")
        cells += [_cell(draw, GOOD_NUMBERS, BAD_NUMBERS, odd, empty=True) for _ in anchors]
        if raw:
            cells.append(draw(st.sampled_from(["", "mr0f", "x;y"])) if draw(st.floats(0, 1)) >= odd
                         else '"mr 1,2"')
        if draw(st.floats(0, 1)) < odd:
            cells = cells[:-1] if draw(st.booleans()) else cells + ["1"]
        lines.append(",".join(cells) + end if draw(st.floats(0, 1)) >= odd else "\n")
    if lines[-1].endswith("\n") and draw(st.booleans()):
        lines[-1] = lines[-1].rstrip("\r\n")  # the last line without its line end
    return lines, draw(st.sampled_from([1, 3, 7, 16, 4096]))


@examples(150)
@given(csv_logs())
def test_csv_chunks_are_the_careful_readers_epochs_values_and_errors(log):
    lines, chunk = log
    want, want_error, want_info = _careful(lines)
    got, got_error, got_info, _ = _chunked(lines, chunk)
    assert got == want
    assert got_error == want_error
    assert (got_info.anchors, got_info.format) == (want_info.anchors, want_info.format)


def test_a_plain_chunk_is_converted_at_once_and_a_bad_line_keeps_the_rows_before_it():
    lines = ["t,tag,A0,A1\n"] + [f"{k * 0.1!r},T0,{1 + k * 0.01!r},\n" for k in range(10)] + ["1.1,T0,nan,2\n"]
    rows, error, _, tables = _chunked(lines, 4)
    assert [len(t) for t in tables] == [4, 4, 2]  # the last chunk: the two rows before line 12
    assert error == "c.csv:12: A0: 'nan' is not a finite number"
    assert len(rows) == 10 and np.isnan(tables[0].ranges[:, 1]).all()


def _write_csv(path, epochs: list[Epoch], anchors: list[str]) -> None:
    with open(path, "w", newline="") as out:
        writer = CsvRangeLogWriter(out, anchors, with_point=False)
        for e in epochs:
            writer.write(e)


def _walk(n: int, tags: tuple[str, ...] = ("T0",)) -> list[Epoch]:
    rng = np.random.default_rng(7)
    epochs = []
    for k in range(n):
        ranges = {a: float(r) for a, r in zip(["A0", "A1", "A2"], rng.random(3) * 9) if rng.random() > 0.1}
        epochs.append(Epoch(t=1.7e9 + 0.1 * k, tag=tags[k % len(tags)], ranges=ranges,
                            device={"seq": k % 256} if k % 5 else None))
    return epochs


@pytest.mark.parametrize("fmt", ["csv", "mcap"])
def test_read_range_chunks_is_read_range_log_in_chunks(tmp_path, fmt):
    epochs = _walk(1000, ("T0", "T1"))
    path = tmp_path / f"log.{fmt}"
    if fmt == "csv":
        _write_csv(path, epochs, ["A0", "A1", "A2"])
    else:
        with open(path, "wb") as f, mcap_range_log_writer(f) as writer:
            for e in epochs:
                writer.write(e)
    info_chunks, info_epochs = RangeLogInfo(str(path)), RangeLogInfo(str(path))
    tables = list(read_range_chunks(str(path), info_chunks, chunk=300))
    read = list(read_range_log(str(path), info_epochs))
    assert [len(t) for t in tables] == [300, 300, 300, 100]
    assert _rows_of_tables(tables) == _rows_of_epochs(read)
    assert (info_chunks.anchors, info_chunks.format) == (info_epochs.anchors, info_epochs.format)
    seq = np.concatenate([t.seq if t.seq is not None else np.full(len(t), -1) for t in tables])
    want = [e.device["seq"] if e.device else -1 for e in read]
    assert seq.tolist() == want if fmt == "mcap" else (seq == -1).all()


def test_mcap_chunks_have_the_anchors_seen_so_far(tmp_path):
    epochs = [Epoch(t=float(k), tag="T0", ranges={"A0": 1.0} if k < 3 else {"A0": 1.0, "A9": 2.0}) for k in range(6)]
    path = tmp_path / "log.mcap"
    with open(path, "wb") as f, mcap_range_log_writer(f) as writer:
        for e in epochs:
            writer.write(e)
    tables = list(read_range_chunks(str(path), chunk=2))
    assert [t.anchors for t in tables] == [["A0"], ["A0", "A9"], ["A0", "A9"]]
    assert np.isnan(tables[1].ranges[0, 1]) and tables[1].ranges[1, 1] == 2.0


@pytest.mark.parametrize("name", ["sim/walk.csv", "lias/dynamic-ranges.csv", "lias/static-ranges.csv"])
def test_the_shipped_csv_logs_read_the_same_in_chunks(name):
    path = str(SAMPLES / name)
    assert _rows_of_tables(list(read_range_chunks(path, chunk=500))) == _rows_of_epochs(list(read_range_log(path)))


def test_a_quoted_raw_column_goes_the_careful_way_to_the_end():
    text = 't,tag,A0,raw\n0.1,T0,1.5,\n0.2,T0,2.5,"mr 0f\n2nd line"\n0.3,T0,3.5,x\n0.4,T0,-1,\n'
    lines = io.StringIO(text, newline="").readlines()
    rows, error, _, tables = _chunked(lines, 2)
    assert error == "c.csv:6: A0: range -1 is negative" == _careful(lines)[1]
    assert len(rows) == 3
