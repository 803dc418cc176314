"""The chunk cell converter (io/csv_cells.py) against the careful one, float() of each cell: bit for bit, or
None (never a different value); the cells of the form it converts are converted."""

from __future__ import annotations

import math
import struct

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from tests.conftest import examples
from uwbcli.io import csv_cells


def _bits(x: float) -> bytes:
    return struct.pack("<d", x)


def _column(cells: list[str], empty_ok: bool = True) -> np.ndarray | None:
    """number_column of a one-column chunk of ``cells`` (the last column: each cell ends with a newline)."""
    data = np.frombuffer("".join(c + "\n" for c in cells).encode("ascii"), np.uint8)
    bounds = csv_cells.cell_bounds(data, len(cells), 1)
    assert bounds is not None
    return csv_cells.number_column(data, bounds[0][:, 0], bounds[1][:, 0], empty_ok)


def _converted_form(cell: str) -> bool:
    """A cell the converter promises to convert: [-]digits[.digits], 1 to 15 digits."""
    body = cell[1:] if cell.startswith("-") else cell
    digits = body.replace(".", "", 1)
    return digits.isdigit() and digits.isascii() and 1 <= len(digits) <= 15


decimal = st.builds(lambda sign, whole, dot, frac: sign + whole + dot + frac, st.sampled_from(["", "", "-"]),
                    st.text("0123456789", max_size=12), st.sampled_from(["", ".", "."]),
                    st.text("0123456789", max_size=12))
odd = st.sampled_from(["1e5", "+1", "1.2.3", "-", ".", "--1", "1-", "1_0", "0x1", "1E-3", "12345678901234567890",
                       "9007199254740993", "1.00000000000000001", "-0", "-0.0", "0.", ".0", "9" * 17, "1" * 18])
cells = st.lists(st.one_of(decimal, odd, st.floats(-1e12, 1e12).map(repr), st.just("")), min_size=1, max_size=40)


def _float_or_none(cell: str) -> float | None:
    try:
        return float(cell) if cell else math.nan
    except ValueError:
        return None


@examples(400)
@given(cells)
def test_number_column_is_float_of_each_cell_or_none(column):
    got = _column(column)
    want = [_float_or_none(c) for c in column]
    if got is None:
        assert not all(c == "" or _converted_form(c) for c in column)  # it refused a column it promises
        return
    assert None not in want
    assert [_bits(x) for x in got.tolist()] == [_bits(x) for x in want]  # NaN from '' too: one bit pattern


def test_number_column_examples():
    cells = ["1765584000.000252", "-0", "5.", ".5", "0.30000000000000004"[:17], "", "007.10"]
    got = _column(cells)
    assert got is not None
    assert [_bits(x) for x in got.tolist()] == [_bits(float(c) if c else math.nan) for c in cells]
    assert math.copysign(1.0, got[1]) == -1.0
    assert _column(["1", ""], empty_ok=False) is None
    for bad in ["1e2", "+1", "1.2.3", "-", "1-2", "9007199254740993"]:
        assert _column(["1.5", bad]) is None, bad


@examples(100)
@given(st.lists(st.sampled_from(["T0", "T1", "tag_2", "", "a.b-c"]), min_size=1, max_size=30))
def test_text_column_is_each_cell_and_its_distinct_cells(column):
    text = "".join(f"{c},1\n" for c in column)
    data = np.frombuffer(text.encode("ascii"), np.uint8)
    bounds = csv_cells.cell_bounds(data, len(column), 2)
    assert bounds is not None
    got, distinct = csv_cells.text_column(data, bounds[0][:, 0], bounds[1][:, 0])
    assert got == column
    assert sorted(distinct) == sorted(set(column))


def test_cell_bounds_refuses_a_wrong_cell_count():
    data = np.frombuffer(b"1,2\n3\n", np.uint8)
    assert csv_cells.cell_bounds(data, 2, 2) is None
    assert csv_cells.cell_bounds(np.frombuffer(b"1\n2,3\n", np.uint8), 2, 2) is None
    starts, ends = csv_cells.cell_bounds(np.frombuffer(b"1,22\n,4\n", np.uint8), 2, 2)
    assert starts.tolist() == [[0, 2], [5, 6]] and ends.tolist() == [[1, 4], [5, 7]]
