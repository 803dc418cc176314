"""What several subcommands share: a stderr console, common options, output format choice."""

from __future__ import annotations

import os
from typing import Any, Callable, Literal, cast, get_args

import click

from uwbcli.errors import UwbError


def stderr_console() -> Any:
    """A rich console on stderr (rich drops colour and animation when stderr is not a terminal)."""
    from rich.console import Console

    return Console(stderr=True, highlight=False)


def log(message: str) -> None:
    """A progress or log line on stderr (never stdout: stdout carries data)."""
    click.echo(message, err=True)


def warn(message: str) -> None:
    click.echo(f"uwb: warning: {message}", err=True)


def site_option(required: bool = True) -> Callable:
    return click.option(
        "--site", "site_path", required=required, metavar="SITE.json",
        help="Site file: anchors (and reference points, tag height). See docs/formats.md.",
    )


def output_option(default: str = "-", help_text: str = "Output file, or - for stdout.") -> Callable:
    return click.option("-o", "--output", "output", default=default, show_default=True, metavar="OUT",
                        help=help_text)


OutputFormat = Literal["csv", "mcap"]  # what a track (or converted log) is written as
OUTPUT_FORMATS: tuple[str, ...] = get_args(OutputFormat)


def choose_format(path: str, explicit: str | None, default: OutputFormat = "csv") -> OutputFormat:
    """``csv`` or ``mcap``: explicit ``--format`` wins, else the file extension, else ``default``."""
    if explicit:
        return cast(OutputFormat, explicit.lower())
    ext = os.path.splitext(path)[1].lower()
    if ext == ".mcap":
        return "mcap"
    if ext == ".csv":
        return "csv"
    if path == "-" or not ext:
        return default
    raise UwbError(f"cannot tell the format from extension {ext!r}; pass --format csv or --format mcap",
                   source=path)


format_option = click.option(
    "--format", "fmt", type=click.Choice(list(OUTPUT_FORMATS), case_sensitive=False), default=None,
    help="Output format (default: from the extension; csv for stdout).",
)

POSITIVE = click.FloatRange(min=0.0, min_open=True)
gate_option = click.option(
    "--gate", type=POSITIVE, default=None, metavar="K",
    help="Filters: innovation gate, reject a range whose innovation exceeds K sigmas [default: no gate].")
robust_option = click.option(
    "--robust", type=click.Choice(["huber", "cauchy"]), default=None,
    help="Model-free methods (and selfcal): robust loss against NLOS outliers; adds a `rejected` column.")
