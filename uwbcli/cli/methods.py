"""`uwb methods`: the localization methods (name, family, equations, output columns, summary) and tuning."""

from __future__ import annotations

import click

from uwbcli.cli.parsing import Command


@click.command("methods", cls=Command)
def command() -> None:
    """List the localization methods with their output columns, and the tuning defaults."""
    from uwbcli.algorithms.base import Tuning
    from uwbcli.localize import BASE_COLUMNS, method_catalogue
    from uwbcli.model.record import field_names

    rows = [("name", "family", "equations", f"columns after {','.join(BASE_COLUMNS)}", "summary")]
    for m in method_catalogue():
        rows.append((m.name, m.family, m.equations, ",".join(m.columns), m.summary))
    widths = [max(len(r[k]) for r in rows) for k in range(4)]
    for r in rows:
        click.echo("  ".join(r[k].ljust(widths[k]) for k in range(4)) + "  " + r[4])
    click.echo("")
    click.echo("tuning (uwb localize options) and defaults:")
    for name in field_names(Tuning):
        click.echo(f"  {name} = {getattr(Tuning(), name)!r}")
