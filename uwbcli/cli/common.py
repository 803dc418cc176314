"""What several subcommands share: a stderr console, common options, output format choice."""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, Literal, cast, get_args

import click

from uwbcli.errors import UwbError, one_line
from uwbcli.io.mcap_write_fast import COMPRESSIONS

if TYPE_CHECKING:
    from uwbcli.algorithms.robust import Loss
    from uwbcli.model import CalibrationTable
    from uwbcli.parallel import Failures


def stderr_console() -> Any:
    """A rich console on stderr (rich drops colour and animation when stderr is not a terminal)."""
    from rich.console import Console

    return Console(stderr=True, highlight=False)


def log(message: str) -> None:
    """A progress or log line on stderr (never stdout: stdout carries data)."""
    click.echo(message, err=True)


def warn(message: str) -> None:
    """A warning on stderr: one line (:func:`~uwbcli.errors.one_line`: a name in it cannot break it)."""
    click.echo(f"uwb: warning: {one_line(message)}", err=True)


def site_option(required: bool = True) -> Callable:
    return click.option(
        "--site", "site_path", required=required, metavar="SITE.json",
        help="Site file: anchors (and reference points, tag height). See docs/formats.md.",
    )


def output_option(default: str = "-", help_text: str = "Output file, or - for stdout.") -> Callable:
    return click.option("-o", "--output", "output", default=default, show_default=True, metavar="OUT",
                        help=help_text)


def force_option(help_text: str = "Replace a recording (an MCAP `uwb record` wrote) or a range log at the "
                                    "output; refused otherwise (docs/reliability.md).") -> Callable:
    """``-f/--force``: the command may replace a recording or a range log (:mod:`uwbcli.io.recording_guard`)."""
    return click.option("-f", "--force", is_flag=True, help=help_text)


OutputFormat = Literal["csv", "mcap"]  # what a track (or converted log) is written as
OUTPUT_FORMATS: tuple[str, ...] = get_args(OutputFormat)


def choose_format(path: str, explicit: str | None, default: OutputFormat = "csv",
                  choices: Sequence[str] = OUTPUT_FORMATS) -> OutputFormat:
    """``csv`` or ``mcap``: explicit ``--format`` wins, else the file extension, else ``default``; an unknown
    extension is an error naming the command's ``--format`` ``choices``."""
    if explicit:
        return cast(OutputFormat, explicit.lower())
    ext = os.path.splitext(path)[1].lower()
    if ext in (".mcap", ".csv"):
        return cast(OutputFormat, ext[1:])
    if path == "-" or not ext:
        return default
    named = f"{', '.join(choices[:-1])} or {choices[-1]}"  # choices: two or more
    raise UwbError(f"cannot tell the format from extension {ext!r}; pass --format {named}", source=path)


format_option = click.option(
    "--format", "fmt", type=click.Choice(list(OUTPUT_FORMATS), case_sensitive=False), default=None,
    help="Output format (default: from the extension; csv for stdout).",
)

mcap_compression_option = click.option(
    "--mcap-compression", "mcap_compression", type=click.Choice(list(COMPRESSIONS)), default="zstd",
    show_default=True,
    help="MCAP output: each chunk's compression (as `mcap convert --compression`). lz4: quicker to compress and "
         "decompress, a larger file; none: no compression (the largest file). uwb and mcap read all three.")


def refuse_unless_mcap(out_format: str | None, *names: str, hint: str = "--format mcap or a .mcap file") -> None:
    """A usage error (exit 2) when an MCAP-only option (parameter ``names`` of this command) was given on the
    command line but the output is ``out_format``, not MCAP (None: no output file at all; ``hint``: how to ask
    for an MCAP one)."""
    from click.core import ParameterSource

    if out_format == "mcap":
        return
    ctx = click.get_current_context()
    for param in ctx.command.params:
        if param.name in names and ctx.get_parameter_source(param.name) is ParameterSource.COMMANDLINE:
            value = ctx.params.get(param.name)
            flag = param.secondary_opts[0] if value is False and param.secondary_opts else param.opts[0]
            raise click.UsageError(f"{flag} applies to MCAP output ({hint})"
                                   + (f", not to {out_format}" if out_format else ""))


class FiniteFloat(click.FloatRange):
    """A float option: a finite decimal (no ``nan``, ``inf``, ``1_000``) within a documented range (click
    prints the range in ``--help``); anything else is a usage error (exit 2)."""

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        from uwbcli.model.numbers import parse_finite

        if isinstance(value, str):
            try:
                value = parse_finite(value)
            except ValueError as err:
                self.fail(str(err), param, ctx)
        elif isinstance(value, float) and not math.isfinite(value):
            self.fail(f"{value} is not a finite number", param, ctx)
        return super().convert(value, param, ctx)


class FiniteInt(click.IntRange):
    """An integer option: plain decimal digits (no ``1_000``) within a documented range."""

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        from uwbcli.model.numbers import parse_integer

        if isinstance(value, str):
            try:
                value = parse_integer(value)
            except ValueError as err:
                self.fail(str(err), param, ctx)
        return super().convert(value, param, ctx)


def finite(lo: float, hi: float, *, lo_open: bool = False, hi_open: bool = False) -> FiniteFloat:
    """A :class:`FiniteFloat` in ``[lo, hi]`` (ends open as asked)."""
    return FiniteFloat(min=lo, max=hi, min_open=lo_open, max_open=hi_open)


class GateValue(FiniteFloat):
    """``--gate``: K in (0, 1000], or ``off`` (no gate: ``tracking.GATE_OFF``, infinity)."""

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        if isinstance(value, str) and value.strip().lower() == "off":
            return math.inf
        return super().convert(value, param, ctx)


def integer(lo: int, hi: int) -> FiniteInt:
    return FiniteInt(min=lo, max=hi)


# The ranges every numeric option is checked against (docs/reliability.md, "Parsers and inputs")
MAX_METRES = 1e6  # a length, sigma or coordinate in metres
MAX_SECONDS = 1e7  # a duration (about 116 days)
MAX_RATE_HZ = 1000.0
MAX_SIM_EPOCHS = 2_000_000  # a simulated run: duration x rate (x tags); more does not fit in memory
POSITIVE = finite(0.0, MAX_METRES, lo_open=True)
NON_NEGATIVE = finite(0.0, MAX_METRES)
SIGNED_METRES = finite(-MAX_METRES, MAX_METRES)
FRACTION = finite(0.0, 1.0, hi_open=True)
SEED = integer(0, 2**32 - 1)
HEIGHT = finite(-1e4, 1e4)  # a tag or anchor height, m (model.site.MAX_TAG_HEIGHT_M: the API's check)
SIGMA = finite(0.0, 1e3, lo_open=True)  # a 1-sigma in metres (or m/s)


def check_simulated_epochs(duration: float, rate: float, tags: int = 1, hint: str = "--duration") -> None:
    """A usage error when a simulation would make more than :data:`MAX_SIM_EPOCHS` epochs."""
    if duration * rate * tags > MAX_SIM_EPOCHS:
        raise click.BadParameter(f"{duration:g} s x {rate:g} Hz x {tags} tag(s) is "
                                 f"{duration * rate * tags:.3g} epochs (at most {MAX_SIM_EPOCHS:,})",
                                 param_hint=hint)


class ChannelSigma(click.ParamType):
    """``--channel-sigma BIAS_M,SCALE``: the 1-sigma bias (m, 0-1000) and scale-factor error (0-1) of the
    channels' Eq. 2 errors a method does not estimate, in its reported sx, sy (``Tuning.channel_sigma``)."""

    name = "BIAS_M,SCALE"

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        if isinstance(value, tuple):
            return value
        from uwbcli.model.numbers import parse_finite

        parts = str(value).split(",")
        try:
            if len(parts) != 2:
                raise ValueError(f"{value!r} is not two numbers BIAS_M,SCALE (e.g. 0.43,0.03; 0,0: noise only)")
            bias, scale = (parse_finite(p.strip()) for p in parts)
        except ValueError as err:
            self.fail(str(err), param, ctx)
        from uwbcli.algorithms.channel_sigma import valid_channel_sigma

        if not valid_channel_sigma(bias, scale):
            self.fail(f"{value!r}: the bias sigma is 0-1000 m and the scale sigma 0 to below 1", param, ctx)
        return (bias, scale)


channel_sigma_option = click.option(
    "--channel-sigma", type=ChannelSigma(), default=None, metavar="BIAS_M,SCALE",
    help="The reported sx, sy also carry the channels' constant errors (Eq. 2) a method does not estimate: "
         "bias and scale-factor 1-sigma [default: 0.43,0.03 (Table 1) uncalibrated, 0.05,0 with --calibration]; "
         "0,0: the range noise only. With --calibration the bias sigma is also what the table leaves in the "
         "integrity test's sigma, sqrt(range sigma^2 + BIAS_M^2), the robust loss's scale and ekf-ec's start "
         "covariance, so statuses and positions follow it; uncalibrated they do not change.")


gate_option = click.option(
    "--gate", type=GateValue(min=0.0, max=1e3, min_open=True), default=None, metavar="K|off",
    help="Filters: the robust innovation gate rejects a range whose innovation, centred on its channel's "
         "running bias, exceeds K sigmas [default: on, K = 4]; off: no gate.")
robust_option = click.option(
    "--robust", type=click.Choice(["none", "huber", "cauchy"]), default=None,
    help="Robust loss of the model-free methods (and selfcal) against outliers [default: huber, with "
         "leave-one-out consensus restarts; selfcal: its own]; none: the paper's plain least squares.")


def robust_loss_value(robust: str | None) -> Loss | None:
    """``--robust`` as ``Tuning.robust_loss``: "none" is "linear" (the name every method knows)."""
    if robust is None:
        return None
    return "linear" if robust == "none" else cast("Loss", robust)


_FINITE_POSITIVE = finite(0.0, 1e6, lo_open=True)
_PROBABILITY = finite(0.0, 0.5, lo_open=True)
_NON_NEGATIVE_FINITE = finite(0.0, 1e6)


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
                     help="The consistency test's (and the robust loss's) sigma is at least this, on uncalibrated "
                          "ranges (with --calibration: sqrt(range sigma^2 + --channel-sigma's bias sigma^2), 0.11 m by "
                          "default, no floor)."),
        click.option("--site-margin", type=_NON_NEGATIVE_FINITE, default=d.MARGIN_M, show_default=True,
                     metavar="M", callback=_finite,
                     help="A fix may lie this far outside the anchors' box (or half its longer side)."),
        click.option("--max-bias", type=_FINITE_POSITIVE, default=d.MAX_BIAS_M, show_default=True, metavar="M",
                     callback=_finite, help="A fix whose estimated bias exceeds this is suspect."),
        click.option("--max-scale-error", type=_FINITE_POSITIVE, default=d.MAX_SCALE_ERROR, show_default=True,
                     metavar="E", callback=_finite,
                     help="A fix whose estimated scale-factor error exceeds this is suspect."),
        click.option("--max-common-bias", type=_FINITE_POSITIVE, default=d.MAX_COMMON_BIAS_M, show_default=True,
                     metavar="M", callback=_finite,
                     help="An ILS-C fix whose common bias exceeds this is suspect."),
        click.option("--alert-limit", type=_FINITE_POSITIVE, default=d.ALERT_LIMIT_M, show_default=True,
                     metavar="M", callback=_finite,
                     help="A fix that excluded a range is suspect unless one more fault could move it at most "
                          "this far (RAIM's protection level)."),
        click.option("--protection-limit", type=_FINITE_POSITIVE, default=d.PROTECTION_LIMIT_M, show_default=True,
                     metavar="M", callback=_finite,
                     help="A fix that excluded no range is suspect unless one fault the consistency test misses "
                          "could move it at most this far (its protection level; fixes on 3 ranges: only "
                          "on calibrated ranges)."),
        click.option("--calibration-drift", type=_NON_NEGATIVE_FINITE, default=d.CALIBRATION_DRIFT_M,
                     show_default=True, metavar="M", callback=_finite,
                     help="With --calibration: a channel's bias drift (1 sigma) since the table's session; a filter "
                          "bias state beyond 3.3 hypot(--channel-sigma's bias, this) (0.37 m) makes its fix suspect."),
        click.option("--no-swap-check", is_flag=True,
                     help="Skip the swap test (two anchors' ids exchanged in the site: every fix suspect; "
                          "docs/algorithms.md)."),
    ]
    for option in reversed(options):
        command = option(command)
    return command


def integrity_limits(integrity_alpha: float, integrity_sigma_floor: float, site_margin: float, max_bias: float,
                     max_scale_error: float, max_common_bias: float, alert_limit: float,
                     protection_limit: float, calibration_drift: float, no_swap_check: bool = False) -> Any:
    """The :class:`~uwbcli.algorithms.integrity.IntegrityLimits` of :func:`integrity_options`' values."""
    from uwbcli.algorithms.integrity import IntegrityLimits

    return IntegrityLimits(alpha=integrity_alpha, sigma_floor_m=integrity_sigma_floor, margin_m=site_margin,
                           max_bias_m=max_bias, max_scale_error=max_scale_error,
                           max_common_bias_m=max_common_bias, alert_limit_m=alert_limit,
                           protection_limit_m=protection_limit, swap_check=not no_swap_check,
                           calibration_drift_m=calibration_drift)


INTEGRITY_KEYS = ("integrity_alpha", "integrity_sigma_floor", "site_margin", "max_bias", "max_scale_error",
                  "max_common_bias", "alert_limit", "protection_limit", "no_swap_check", "calibration_drift")


# ---------------------------------------------------------------------------------------------- many files
jobs_option = click.option(
    "-j", "--jobs", type=integer(1, 1024), default=1, show_default=True, metavar="N",
    help="Run the files (and Monte-Carlo runs) in N local processes; the outputs are byte-identical to N = 1.")
def _dask_address(ctx: click.Context, param: click.Parameter, value: str | None) -> str | None:
    """``--dask ADDRESS``: an empty one is a usage error (not a silent sequential run)."""
    if value is not None and not value.strip():
        raise click.BadParameter("the Dask scheduler's address is empty (e.g. tcp://host:8786)", ctx=ctx, param=param)
    return value


dask_option = click.option(
    "--dask", "dask_address", metavar="ADDRESS", callback=_dask_address,
    help="Send the same work to the Dask scheduler at ADDRESS (tcp://host:8786; the workers need uwbcli and "
         "the files at the same paths). Needs the 'dask' extra: pip install 'uwbcli[dask]'.")
out_dir_option = click.option(
    "--out-dir", "out_dir", metavar="DIR",
    help="With several LOGs: write each one's output to DIR/<log name>.<format> (as -o DIR/).")


def point_pattern(ctx: click.Context, param: click.Parameter, value: str | None) -> Any:
    """``--point-from-filename REGEX``: compiled, or a usage error naming what is wrong."""
    from uwbcli.io.many import compile_point_pattern

    if value is None:
        return None
    try:
        return compile_point_pattern(value)
    except ValueError as err:
        raise click.BadParameter(str(err), ctx=ctx, param=param) from None


point_from_filename_option = click.option(
    "--point-from-filename", "point_regex", metavar="REGEX", callback=point_pattern,
    help="Label each file's epochs with the reference point its file name names: the group 'point' of REGEX "
         "(searched in the base name), else its first group, e.g. '(P\\d+)' or '^(?P<point>[^_.]+)'.")


def workers_of(jobs: int, dask_address: str | None) -> Any:
    """The :class:`~uwbcli.parallel.Workers` of ``--jobs`` / ``--dask``."""
    from uwbcli import parallel
    from uwbcli.io.stops import PoolStops

    parallel.STOPS = PoolStops()  # local pool workers stop as this process does (docs/many-logs.md)
    return parallel.Workers(jobs=jobs, dask=dask_address)


def worker_contexts() -> list[tuple[Any, Any]]:
    """The process-wide settings a command put in effect here, as :func:`uwbcli.parallel.run_units` contexts
    (a worker process or a Dask worker does not inherit them): the ``--ros-*`` options and the metadata record
    of the files it writes (:mod:`uwbcli.io.provenance`), and whether it may replace a recording (``--force``)."""
    from uwbcli.io.provenance import current_run, running
    from uwbcli.io.recording_guard import force_setting, forcing
    from uwbcli.io.rosbag_read import ROS_OPTIONS, ros_options

    options = ROS_OPTIONS.get()
    return ([(running, current_run()), (forcing, force_setting())]
            + ([] if options is None else [(ros_options, options)]))


def warn_calibration_site(calibration: CalibrationTable | str | None, site_path: str | None) -> None:
    """One warning when the ``--calibration`` table records (its metadata) a site other than ``--site``'s file
    (:func:`~uwbcli.io.calibration_file.site_mismatch_warning`). ``calibration``: the table a command has read
    already (read once), or its path (read here; stdin, ``-``, is not read twice)."""
    if calibration is None or calibration == "" or not site_path or "-" in (calibration, site_path):
        return
    from uwbcli.io.calibration_file import read_calibration, site_mismatch_warning

    table = read_calibration(calibration) if isinstance(calibration, str) else calibration
    line = site_mismatch_warning(table, site_path)
    if line:
        warn(line)


def report_error(err: UwbError) -> None:
    """One input's failure among several (:func:`uwbcli.parallel.run_each`): its ``uwb: error:`` line, as
    ``uwb``'s entry point writes a command's, while the other inputs carry on."""
    click.echo(f"uwb: error: {err}", err=True)


def run_logs(fn: Callable[..., Any], units: list[tuple[Any, ...]], inputs: list[str], workers: Any,
             on_done: Callable[[int, Any], None] | None = None, paths: int = 1
             ) -> tuple[list[tuple[int, Any]], Failures]:
    """:func:`uwbcli.parallel.run_each` for a command's several logs: each bad one an error line, the others
    done; the units run inside :func:`worker_contexts`; each unit's first ``paths`` items are paths as given
    (the log, then any output; ``run_each`` makes them absolute for a Dask cluster). The command calls
    :func:`exit_if_failed` at its end."""
    from uwbcli.parallel import run_each

    return run_each(fn, units, inputs, workers, on_done, worker_contexts(), report_error, paths)


def exit_if_failed(failures: Failures) -> None:
    """Exit 1 when some of a command's inputs failed (each said in its own line already): the last step of a
    command that took several logs, after every good one is done and its summary written."""
    if failures:
        raise click.exceptions.Exit(1)
