"""The one table renderer (uwbcli/cli/tables.py): never a cell cut, within the width when a column fits it."""

from __future__ import annotations

import io
import json

from hypothesis import given
from hypothesis import strategies as st

from tests.conftest import examples
from uwbcli.cli.tables import TextTable, column_groups, print_rich, render

CELL = st.text(alphabet="abcxyz0123456789.-± ", min_size=1, max_size=12).map(str.strip).filter(bool)


@st.composite
def tables(draw):
    n = draw(st.integers(1, 14))
    headers = [f"h{i}" + draw(st.text(alphabet="m %/", max_size=6)) for i in range(n)]
    rows = draw(st.lists(st.lists(CELL, min_size=n, max_size=n), min_size=1, max_size=6))
    return TextTable(headers, rows, title="a title", caption="a caption that may be long " * 3)


@examples(150)
@given(tables(), st.integers(30, 200))
def test_plain_keeps_every_cell_and_fits(table, width):
    text = render(table, "auto", width)
    assert text.isascii() or "±" in text
    for row in table.rows:
        for cell in row:
            assert cell in text
    widest = max(len(c) for r in [table.headers, *table.rows] for c in r)
    if 2 * widest + 2 <= width:  # the key column and any other fit side by side
        assert max(len(line) for line in text.splitlines()) <= width


@examples(60)
@given(tables(), st.integers(40, 160))
def test_rich_keeps_every_cell_and_fits(table, width):
    out = io.StringIO()
    print_rich(table, out, width)
    text = out.getvalue()
    assert max(len(line) for line in text.splitlines()) <= width
    assert "…" not in text
    flat = text.replace("│", " ").replace("┃", " ")
    for row in table.rows:
        for cell in row:
            if 3 * len(cell) + 8 < width:  # a cell that fits one line is on one line
                assert cell in flat


def test_groups_repeat_the_key_column():
    assert column_groups([6, 10, 10, 10], 30, per_column=2, edge=-2) == [[0, 1, 2], [0, 3]]
    assert column_groups([6, 10, 10, 10], None, per_column=2, edge=-2) == [[0, 1, 2, 3]]
    assert column_groups([6, 50], 20, per_column=2, edge=-2) == [[0, 1]]  # a group always has a column


def test_script_styles():
    t = TextTable(["method", "RMSE m", "rejected"], [["ils", "0.705", "266"], ["ekf-c", "0.376", "-"]])
    assert render(t, "tsv") == "method\tRMSE m\trejected\nils\t0.705\t266\nekf-c\t0.376\t-\n"
    assert json.loads(render(t, "json")) == [{"method": "ils", "RMSE m": 0.705, "rejected": 266},
                                             {"method": "ekf-c", "RMSE m": 0.376, "rejected": None}]
    md = render(t, "markdown").splitlines()
    assert md[:3] == ["| method | RMSE m | rejected |", "|---|---:|---:|", "| ils | 0.705 | 266 |"]
