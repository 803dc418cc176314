"""What several subcommands share: a stderr console, common options, output format choice."""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Literal, cast, get_args

import click

from uwbcli.errors import UwbError

if TYPE_CHECKING:
    from uwbcli.algorithms.robust import Loss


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
    "--robust", type=click.Choice(["none", "huber", "cauchy"]), default=None,
    help="Robust loss of the model-free methods (and selfcal) against outliers [default: huber, with "
         "leave-one-out consensus restarts; selfcal: its own]; none: the paper's plain least squares.")


def robust_loss_value(robust: str | None) -> Loss | None:
    """``--robust`` as ``Tuning.robust_loss``: "none" is "linear" (the name every method knows)."""
    if robust is None:
        return None
    return "linear" if robust == "none" else cast("Loss", robust)


_FINITE_POSITIVE = click.FloatRange(min=0.0, min_open=True, max=1e6)
_PROBABILITY = click.FloatRange(min=0.0, max=0.5, min_open=True)
_NON_NEGATIVE_FINITE = click.FloatRange(min=0.0, max=1e6)


def _finite(ctx: click.Context, param: click.Parameter, value: float) -> float:
    import math

    if value is not None and not math.isfinite(value):
        raise click.BadParameter(f"{value} is not a finite number", ctx=ctx, param=param)
    return value


def integrity_options(command: Callable) -> Callable:
    """``--integrity-alpha``, ``--integrity-sigma-floor``, ``--site-margin``, ``--max-bias``, ``--max-scale-error``:
    the limits of the integrity test every fix passes to be ``ok`` (:class:`IntegrityLimits`; validated
    finite and in range, exit 2 otherwise). Read them with :func:`integrity_limits`."""
    from uwbcli.algorithms import integrity as d

    options = [
        click.option("--integrity-alpha", type=_PROBABILITY, default=d.ALPHA, show_default=True, metavar="P",
                     callback=_finite,
                     help="False-alarm probability of the chi-square consistency test of a fix."),
        click.option("--integrity-sigma-floor", type=_NON_NEGATIVE_FINITE, default=d.SIGMA_FLOOR_M,
                     show_default=True, metavar="M", callback=_finite,
                     help="The consistency test's (and the robust loss's) sigma is at least this."),
        click.option("--site-margin", type=_NON_NEGATIVE_FINITE, default=d.MARGIN_M, show_default=True,
                     metavar="M", callback=_finite,
                     help="A fix may lie this far outside the anchors' box (or half its longer side)."),
        click.option("--max-bias", type=_FINITE_POSITIVE, default=d.MAX_BIAS_M, show_default=True, metavar="M",
                     callback=_finite, help="A fix whose estimated bias exceeds this is suspect."),
        click.option("--max-scale-error", type=_FINITE_POSITIVE, default=d.MAX_SCALE_ERROR, show_default=True,
                     metavar="E", callback=_finite,
                     help="A fix whose estimated scale-factor error exceeds this is suspect."),
    ]
    for option in reversed(options):
        command = option(command)
    return command


def integrity_limits(integrity_alpha: float, integrity_sigma_floor: float, site_margin: float, max_bias: float,
                     max_scale_error: float) -> Any:
    """The :class:`~uwbcli.algorithms.integrity.IntegrityLimits` of :func:`integrity_options`' values."""
    from uwbcli.algorithms.integrity import IntegrityLimits

    return IntegrityLimits(alpha=integrity_alpha, sigma_floor_m=integrity_sigma_floor, margin_m=site_margin,
                           max_bias_m=max_bias, max_scale_error=max_scale_error)


INTEGRITY_KEYS = ("integrity_alpha", "integrity_sigma_floor", "site_margin", "max_bias", "max_scale_error")
