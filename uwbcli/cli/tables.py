"""The one home of the tables every command prints (bench, calibrate, info, survey, plan).

``--table auto`` (the default): on a terminal, a rich table that fits the terminal's width: when the columns do
not fit side by side they are stacked in several tables, each repeating the first (key) column, and a cell that
is still too wide wraps; nothing is ever cut to ``0.6...``. Not on a terminal: the same in plain ASCII (no box
drawing), as wide as ``COLUMNS`` when that is set, else one line per row. ``tsv``, ``markdown`` and ``json`` are
for scripts: the cells only (markdown adds the title and caption; json is a list of objects, numbers as numbers,
``-`` as null).
"""

from __future__ import annotations

import json
import math
import os
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import IO, Any, Literal, cast, get_args

import click

TableStyle = Literal["auto", "tsv", "markdown", "json"]
TABLE_STYLES: tuple[str, ...] = get_args(TableStyle)


def table_option(where: str = "") -> Callable:
    """``--table auto|tsv|markdown|json``; ``where`` says where the table goes (for the help)."""
    return click.option(
        "--table", "table_style", type=click.Choice(list(TABLE_STYLES), case_sensitive=False), default="auto",
        show_default=True,
        help="How the table is printed: auto (fits the terminal; plain ASCII when not a terminal), or tsv, "
             "markdown, json for scripts" + (f" ({where})" if where else "") + ".")


@dataclass
class TextTable:
    """Headers, rows of cells (strings), a title above and a caption below; ``left`` columns are left-aligned
    (the first always is)."""

    headers: list[str]
    rows: list[list[str]]
    title: str = ""
    caption: str = ""
    left: set[int] = field(default_factory=set)
    notes: list[str] = field(default_factory=list)  # lines printed after the table (auto and markdown)

    def is_left(self, i: int) -> bool:
        return i == 0 or i in self.left


def _number(cell: str) -> Any:
    if cell.strip() in ("-", ""):
        return None
    try:
        value = float(cell)
    except ValueError:
        return cell
    if not math.isfinite(value):
        return cell
    return int(value) if cell.strip().lstrip("-").isdigit() else value


def to_tsv(table: TextTable) -> str:
    clean = [[c.replace("\t", " ").replace("\n", " ") for c in r] for r in [table.headers, *table.rows]]
    return "".join("\t".join(r) + "\n" for r in clean)


def to_markdown(table: TextTable) -> str:
    def row(cells: Sequence[str]) -> str:
        return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |\n"

    out = f"**{table.title}**\n\n" if table.title else ""
    out += row(table.headers)
    out += "|" + "|".join("---" if table.is_left(i) else "---:" for i in range(len(table.headers))) + "|\n"
    out += "".join(row(r) for r in table.rows)
    for text in (table.caption, *table.notes):
        if text:
            out += f"\n{text}\n"
    return out


def json_rows(table: TextTable) -> list[dict[str, Any]]:
    """The rows as objects keyed by the headers: numbers as numbers, ``-`` (or empty) as None."""
    return [dict(zip(table.headers, map(_number, r))) for r in table.rows]


def to_json(table: TextTable) -> str:
    return json.dumps(json_rows(table), indent=2, ensure_ascii=False) + "\n"


def _widths(table: TextTable) -> list[int]:
    from rich.cells import cell_len

    return [max([cell_len(h)] + [cell_len(r[i]) for r in table.rows if i < len(r)])
            for i, h in enumerate(table.headers)]


def column_groups(widths: Sequence[int], width: int | None, per_column: int, edge: int) -> list[list[int]]:
    """Columns packed left to right into groups whose rendered width fits ``width`` (``per_column`` extra
    characters per column, ``edge`` per table); every group after the first repeats column 0."""
    if width is None or len(widths) <= 1:
        return [list(range(len(widths)))]
    groups: list[list[int]] = [[0]]
    used = edge + widths[0] + per_column
    for i in range(1, len(widths)):
        need = widths[i] + per_column
        if used + need > width and len(groups[-1]) > 1:
            groups.append([0])
            used = edge + widths[0] + per_column
        groups[-1].append(i)
        used += need
    return groups


def _wrap(text: str, width: int | None) -> list[str]:
    import textwrap

    if not text:
        return []
    return textwrap.wrap(text, width) if width else [text]


def to_plain(table: TextTable, width: int | None = None) -> str:
    """Plain ASCII columns (two spaces apart, a dashed rule under the headers), stacked to fit ``width``."""
    from rich.cells import cell_len

    widths = _widths(table)
    lines = _wrap(table.title, width)
    for group in column_groups(widths, width, per_column=2, edge=-2):  # two spaces between columns
        if lines:
            lines.append("")

        def line(cells: Sequence[str], group: list[int] = group) -> str:
            parts = []
            for i in group:
                c = cells[i] if i < len(cells) else ""
                pad = " " * (widths[i] - cell_len(c))
                parts.append(c + pad if table.is_left(i) else pad + c)
            return "  ".join(parts).rstrip()

        lines.append(line(table.headers))
        lines.append("  ".join("-" * widths[i] for i in group))
        lines.extend(line(r) for r in table.rows)
    for text in (table.caption, *table.notes):
        lines.extend(_wrap(text, width))
    return "\n".join(lines) + "\n"


def print_rich(table: TextTable, stream: IO[str], width: int) -> None:
    """Rich tables on a terminal ``width`` wide, stacked so that they fit; cells wrap rather than being cut."""
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    console = Console(file=stream, highlight=False, width=width)
    groups = column_groups(_widths(table), width, per_column=3, edge=1)
    for k, group in enumerate(groups):
        title = escape(table.title) + (f" ({k + 1}/{len(groups)})" if len(groups) > 1 else "")
        last = k == len(groups) - 1
        rich_table = Table(title=title if table.title else None, title_justify="left",
                           caption=escape(table.caption) if last and table.caption else None,
                           caption_justify="left")
        for i in group:
            rich_table.add_column(escape(table.headers[i]), justify="left" if table.is_left(i) else "right",
                                  overflow="fold")
        for r in table.rows:
            rich_table.add_row(*(escape(r[i]) if i < len(r) else "" for i in group))
        console.print(rich_table)
    for note in table.notes:
        console.print(escape(note))


def render(table: TextTable, style: TableStyle, width: int | None = None) -> str:
    """The table as text in ``style`` (``auto``: plain ASCII within ``width``, what a pipe gets)."""
    if style == "tsv":
        return to_tsv(table)
    if style == "markdown":
        return to_markdown(table)
    if style == "json":
        return to_json(table)
    return to_plain(table, width)


def _columns_env() -> int | None:
    try:
        value = int(os.environ.get("COLUMNS", ""))
    except ValueError:
        return None
    return value if value > 0 else None


def print_tables(tables: dict[str, TextTable], style: str = "auto", *, err: bool = False) -> None:
    """Several tables one after another (a blank line between); ``json``: one object of their rows by name."""
    if style.lower() == "json":
        stream = sys.stderr if err else sys.stdout
        stream.write(json.dumps({k: json_rows(t) for k, t in tables.items()}, indent=2, ensure_ascii=False) + "\n")
        stream.flush()
        return
    for k, table in enumerate(tables.values()):
        if k:
            (sys.stderr if err else sys.stdout).write("\n")
        print_table(table, style, err=err)


def print_table(table: TextTable, style: str = "auto", *, err: bool = False) -> None:
    """Print ``table`` to stdout (``err``: stderr) in ``style``; ``auto`` fits a terminal's width."""
    stream = sys.stderr if err else sys.stdout
    chosen = cast(TableStyle, style.lower())
    terminal = chosen == "auto" and stream.isatty()
    if terminal:
        import shutil

        print_rich(table, stream, shutil.get_terminal_size().columns)
        return
    stream.write(render(table, chosen, width=_columns_env()))
    stream.flush()
