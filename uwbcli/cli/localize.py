"""`uwb localize`: a range log (file or - for stdin, MCAP or CSV) to a track (CSV or MCAP)."""

from __future__ import annotations

import os
import signal
import time
from typing import TYPE_CHECKING, Any

import click

from uwbcli.algorithms import METHOD_NAMES
from uwbcli.algorithms.base import Tuning
from uwbcli.cli.common import (
    HEIGHT,
    INTEGRITY_KEYS,
    SIGMA,
    channel_sigma_option,
    choose_format,
    dask_option,
    exit_if_failed,
    finite,
    force_option,
    gate_option,
    integrity_limits,
    integrity_options,
    jobs_option,
    log,
    mcap_compression_option,
    out_dir_option,
    output_option,
    refuse_unless_mcap,
    robust_loss_value,
    robust_option,
    run_logs,
    site_option,
    warn,
    warn_calibration_site,
    workers_of,
)
from uwbcli.cli.localize_summary import print_summary, warn_missing
from uwbcli.cli.parsing import Command
from uwbcli.cli.ros_options import ros_read_options
from uwbcli.errors import UwbError, reader_left

if TYPE_CHECKING:
    from uwbcli.io.mcap_write_fast import Compression
    from uwbcli.localize import LocalizeSummary
    from uwbcli.localize.files import LocalizeJob
    from uwbcli.parallel import Workers

_D = Tuning()

def _live_address(ctx: click.Context, param: click.Parameter, value: str | None) -> str | None:
    if value is not None:
        from uwbcli.io.live import parse_address

        try:
            parse_address(value)
        except ValueError as err:
            raise click.BadParameter(str(err)) from None
    return value


live_option = click.option(
    "--live", "live_address", metavar="[HOST:]PORT", default=None, callback=_live_address,
    help="Also serve the track, anchors, ranges and statuses to Foxglove over its WebSocket protocol on "
         "HOST:PORT (HOST defaults to 127.0.0.1; Foxglove's usual port is 8765), while writing OUT; needs the "
         "'live' extra. Rows then go out as epochs arrive.")

smooth_option = click.option(
    "--smooth", is_flag=True,
    help="Filters: Rauch-Tung-Striebel smoothing of the whole log (offline; LOG - is read to its end first).")


TRACK_FORMATS = ["csv", "mcap", "ros2", "ros1", "tum"]
_EXTENSIONS = {".tum": "tum", ".bag": "ros1"}


def track_format(output: str, explicit: str | None) -> str:
    """--format, else .tum / .bag, else :func:`choose_format` (csv, mcap)."""
    if explicit:
        return explicit.lower()
    return _EXTENSIONS.get(os.path.splitext(output)[1].lower()) or choose_format(output, None, choices=TRACK_FORMATS)


def method_family(method: str) -> str:
    from uwbcli.localize import method_class

    return method_class(method).family


@click.command("localize", cls=Command, epilog="""\b
Examples:
  uwb localize walk.mcap --site site.json --algo ckf-c -o track.csv
  uwb localize walk.csv --site site.json --algo dsrm --calibration cal.json -o track.mcap
  uwb record --port /dev/ttyACM0 -o - | uwb localize - --site site.json --algo ekf-c
  uwb localize 'logs/*.mcap' --site site.json --algo ckf-c -o tracks/ --jobs 4
See `uwb methods` for the methods and docs/algorithms.md for their equations.""")
@click.argument("log_paths", metavar="LOG...", nargs=-1, required=True)
@site_option()
@click.option("--algo", "method", required=True, type=click.Choice(METHOD_NAMES), help="Localization method.")
@click.option("--calibration", "calibration_path", metavar="CAL.json",
              help="Calibration table: each channel's ranges are compensated with Eq. 5 first.")
@click.option("--tag-height", type=HEIGHT, default=None, metavar="M",
              help="Tag height (m) for 3D anchors; default: the site's tag_height.")
@output_option()
@force_option()
@click.option("--format", "fmt", type=click.Choice(TRACK_FORMATS, case_sensitive=False), default=None,
              help="Output format (default: from the extension: .csv, .mcap (Foxglove), .tum, .bag (ros1); csv "
                   "for stdout). ros2: a ROS 2 MCAP bag; ros1: a ROS 1 bag; tum: one TUM file per tag "
                   "(docs/ros.md).")
@click.option("--range-sigma", type=SIGMA, default=_D.range_sigma_m, show_default=True, metavar="M",
              help="1-sigma ranging noise (R = sigma^2 I).")
@channel_sigma_option
@click.option("--accel-psd", type=finite(0.0, 1e6, lo_open=True), default=_D.accel_psd, show_default=True, metavar="Q",
              help="Filters: white-acceleration PSD of the constant-velocity model (m^2/s^3).")
@click.option("--bias-prior", type=finite(-1e3, 1e3), default=None, metavar="M",
              help="Bias filters: initial bias (default: ILS-C's at the first fix; on calibrated ranges, "
                   "ekf-c and ckf-c: 0).")
@click.option("--bias-sigma", type=SIGMA, default=_D.bias_sigma_m, show_default=True, metavar="M",
              help="Bias filters: 1-sigma of the initial bias.")
@click.option("--bias-walk", type=finite(0.0, 1e3), default=_D.bias_walk, show_default=True, metavar="PSD",
              help="Bias filters: bias random-walk PSD (m^2/s).")
@click.option("--velocity-sigma", type=SIGMA, default=_D.velocity_sigma_mps, show_default=True, metavar="M/S",
              help="Filters: 1-sigma of the initial velocity.")
@smooth_option
@live_option
@gate_option
@robust_option
@click.option("--solve-z", is_flag=True,
              help="ils, ils-c: full 3D, the tag height is an unknown too (anchors at different heights; 4 "
                   "ranges, 5 with the bias); adds a z column.")
@click.option("-q", "--quiet", is_flag=True, help="No progress bar (selfcal, --smooth) on a terminal.")
@integrity_options
@ros_read_options
@mcap_compression_option
@click.option("--foxglove/--no-foxglove", default=True, show_default=True,
              help="MCAP output: the Foxglove topics (/uwb/pose, /uwb/uncertainty, /uwb/path, /uwb/anchors) beside "
                   "/uwb/track; --no-foxglove: /uwb/track alone (a smaller, faster file for scripts).")
@out_dir_option
@jobs_option
@dask_option
def command(log_paths: tuple[str, ...], site_path: str, method: str, calibration_path: str | None,
            tag_height: float | None, output: str, fmt: str | None, range_sigma: float,
            channel_sigma: tuple[float, float] | None, accel_psd: float,
            bias_prior: float | None, bias_sigma: float, bias_walk: float, velocity_sigma: float, smooth: bool,
            live_address: str | None, gate: float | None, robust: str | None, solve_z: bool, quiet: bool,
            mcap_compression: Compression, foxglove: bool, out_dir: str | None, jobs: int, dask_address: str | None,
            force: bool, **integrity: Any) -> None:  # the integrity limits and --no-swap-check
    """Estimate a position per epoch from LOG with one method; a row per input epoch.

    LOG is a range log (MCAP or CSV, told apart by its bytes) or - for stdin. Rows are written as soon as
    each epoch is done, so this works live behind `uwb record -o -`. Warnings and a summary go to stderr.

    --smooth (filters) is offline: the whole log is read first (also from -, so behind `uwb record -o -`
    the rows come out only when the stream ends), then a Rauch-Tung-Striebel pass smooths every tag's track.
    The batch method selfcal likewise reads the whole log (a file or -) before it writes a row.

    Several LOGs (or quoted globs, expanded here and sorted) need an output folder: -o DIR/ or --out-dir
    DIR, each track written to DIR/<log name>.csv (or .mcap with --format mcap); --jobs N runs N at once,
    --dask ADDRESS on a Dask cluster (docs/many-logs.md). A bad LOG among several is one error line naming
    it and leaves its output as it was; the others are done, and the exit code is 1 at the end.

    An existing file at the output is replaced when the track is complete, except a recording (an MCAP that
    `uwb record` wrote): refused unless --force.
    """
    from uwbcli.cli.progress import solved_then_rows
    from uwbcli.io.many import expand_inputs, output_folder
    from uwbcli.io.site import read_site_for_ranges
    from uwbcli.io.stops import Stopped, interruption, signal_of, writing
    from uwbcli.io.streams import (
        is_stream,
        open_binary_output,
        open_text_output,
        refuse_input_as_output,
        refuse_stdin_twice,
        stop_keeps_partial,
    )
    from uwbcli.io.track import CsvTrackWriter, write_track_block
    from uwbcli.localize import LocalizeRun, SmoothNeedsFilterError, check_smooth

    inputs = expand_inputs(log_paths)
    refuse_stdin_twice([*inputs, site_path, calibration_path])
    folder = output_folder(output, out_dir, inputs)
    tuning = Tuning(range_sigma_m=range_sigma, accel_psd=accel_psd, bias_prior_m=bias_prior,
                    bias_sigma_m=bias_sigma, bias_walk=bias_walk, velocity_sigma_mps=velocity_sigma,
                    gate_sigma=gate, robust_loss=robust_loss_value(robust), solve_z=solve_z,
                    integrity=integrity_limits(**{k: integrity[k] for k in INTEGRITY_KEYS}),
                    channel_sigma=channel_sigma)
    if solve_z and method not in ("ils", "ils-c"):
        raise click.UsageError(f"--solve-z applies to ils and ils-c, not to {method}")
    if robust is not None and method_family(method) == "filter":
        warn(f"--robust: {method} is a filter; the loss is used for its first fix only (its outlier defence "
             "is --gate)")
    # the site and the calibration read once, here: a bad one is one error (not one per log), stdin read once
    site = read_site_for_ranges(site_path, tag_height)
    if solve_z and site.dim == 2:  # (ils.py would say "their z spread 0.00 m": a 2D site has no z at all)
        raise UwbError("needs anchors with z (the site's anchors are 2D)", field="--solve-z")
    _warn_unused_tuning(method, site, tuning)
    calibration = None
    if calibration_path:
        from uwbcli.io.calibration_file import read_calibration

        calibration = read_calibration(calibration_path)
        warn_calibration_site(calibration, site_path)
    if folder is not None:
        try:
            check_smooth(method, smooth)
        except SmoothNeedsFilterError as err:  # a usage error (exit 2), as for one log
            raise click.UsageError(err.message) from None
        from uwbcli.localize.files import LocalizeJob

        _many(inputs, folder, fmt, LocalizeJob(site, method, tuning, calibration, tag_height, smooth,
                                               mcap_compression=mcap_compression, foxglove=foxglove),
              [site_path, calibration_path], workers_of(jobs, dask_address))
        return
    log_path = inputs[0]
    refuse_input_as_output(output, [log_path, site_path, calibration_path])
    try:
        # rows one by one, flushed, when the log arrives as it happens (a pipe, FIFO, device) or the output
        # is awaited; a regular file in and out goes in chunks at full speed (the rows are the same)
        loc = LocalizeRun(site, method, tuning, calibration, tag_height, smooth=smooth,
                          streaming=is_stream(log_path, 0) or is_stream(output, 1) or live_address is not None)
    except SmoothNeedsFilterError as err:  # the library's rule, a usage error here (exit 2)
        raise click.UsageError(err.message) from None
    fmt = track_format(output, fmt)
    refuse_unless_mcap(fmt, "mcap_compression", "foxglove")
    live = loc.mode == "live"
    start = time.perf_counter()

    def missing() -> None:
        warn_missing(loc.new_missing_channels(), calibration)
        swapped = loc.new_swap_warning() if live else None  # live: once the swap test is made (else: the summary)
        if swapped:
            warn(swapped)

    live_view = None
    if live_address is not None:
        from uwbcli.io.live import LiveView

        live_view = LiveView(live_address, site, loc.columns, loc.tag_height)
        log(f"uwb: localize: live view on {live_view.url} (Foxglove: Open connection, Foxglove WebSocket)")

    def run(writer) -> None:
        """Every block of rows, each written whole (a stop signal waits for the block); the format is closed
        (CSV flushed, MCAP summary written) on a stop too, so the rows so far make a valid file."""
        if live_view is not None:
            from uwbcli.io.live import Tee

            writer = Tee(writer, live_view)
        try:
            blocks = solved_then_rows(lambda progress: loc.blocks(
                log_path, on_epoch=live_view.epoch if live_view is not None else None, progress=progress),
                f"uwb localize: {method}", quiet, show=loc.mode == "offline")
            for block in blocks:
                if live:  # as they are found; else once, after the last block (a table matching nothing: an error)
                    missing()
                with writing():
                    write_track_block(writer, block)
                    rows[0] += len(block["t"])
            missing()
        except BaseException as err:  # Ctrl-C, SIGTERM, SIGHUP: keep what was computed (no row: the old file)
            if interruption(err) is None:
                raise
            if keep_rows():
                with writing():
                    writer.finish()
            raise Stopped(interruption(err) or signal.SIGINT) from None
        with writing():
            writer.finish()

    rows = [0]  # rows written: a stop before the first leaves the output path as it was (every format)
    keeps_partial = stop_keeps_partial(log_path, output)  # not over an earlier track when the log is a file

    def keep_rows() -> bool:
        return rows[0] > 0 and keeps_partial

    stopped: BaseException | None = None
    try:
        if fmt in ("ros2", "ros1", "tum"):  # written whole at the end (io/track_ros.py)
            from uwbcli.io.track_ros import ros_track_writer

            run(ros_track_writer(fmt, output, site, loc.tag_height, [log_path, site_path, calibration_path]))
        elif fmt == "mcap":
            from uwbcli.io.track_mcap import McapTrackWriter

            with open_binary_output(output, keep_partial=keep_rows) as stream:
                run(McapTrackWriter(stream, site, loc.columns, loc.tag_height, 1.0 if live else None,
                                    compression=mcap_compression, foxglove=foxglove))
        else:
            with open_text_output(output, keep_partial=keep_rows) as out:
                run(CsvTrackWriter(out, loc.columns, flush_each_row=live))
    except KeyboardInterrupt as err:  # the summary first, then the exit code of the signal
        stopped = err
    except Exception as err:
        if reader_left(err):  # stdout's reader left (| head): exit 0
            stopped = err
        elif interruption(err) is not None:  # a stop signal that surfaced as another error
            stopped = Stopped(interruption(err) or signal.SIGINT)
        else:
            raise
    finally:
        if live_view is not None:
            live_view.close()
    note = ""
    if isinstance(stopped, KeyboardInterrupt):
        kept = ("the rows so far are kept" if keep_rows() else
                f"{output} left as it was: the log is a file, run again for the whole track" if rows[0] else
                "no row yet, the output left as it was" if output == "-" else f"no row yet, {output} left as it was")
        note = f" (stopped by {signal.Signals(signal_of(stopped)).name}: {kept})"
    elif stopped is not None:
        note = " (stdout was closed)"
    print_summary(loc.summary, time.perf_counter() - start, note)
    if stopped is not None:
        raise stopped


_MOTION_OPTIONS = ("accel_psd", "velocity_sigma", "gate")  # the constant-velocity model's (filters; selfcal: q)
_BIAS_OPTIONS = ("bias_prior", "bias_sigma", "bias_walk")  # a bias state's (ekf-c, ckf-c, ekf-ec)


def _warn_unused_tuning(method: str, site: Any, tuning: Tuning) -> None:
    """One warning per tuning option given on the command line that ``method`` does not use (its track is the
    same whatever the value), as ``--robust`` on a filter is warned: a value that changes nothing is not taken
    for one that did."""
    from click.core import ParameterSource

    from uwbcli.localize.methods import track_columns

    family = method_family(method)
    unused = {"model-free": _MOTION_OPTIONS + _BIAS_OPTIONS, "batch": _MOTION_OPTIONS[1:] + _BIAS_OPTIONS}.get(family)
    if unused is None:  # a filter: the bias options need a bias state
        has_bias = any(c == "bias" or c.startswith("bias_") for c in track_columns(method, site, tuning))
        unused = () if has_bias else _BIAS_OPTIONS
    ctx = click.get_current_context()
    for flag in [p.opts[0] for p in ctx.command.params  # given on the command line, not defaults
                 if p.name in unused and ctx.get_parameter_source(p.name) is ParameterSource.COMMANDLINE]:
        warn(f"{flag}: {method} does not use it; the track is the same without it")


def _many(inputs: list[str], folder: str, fmt: str | None, job: LocalizeJob, read: list[str | None],
          workers: Workers) -> None:
    """Each log to folder/<name>.<format>, run as ``workers`` says; the summaries in input order. ``read``: the
    other files the command read (no output may be one of them)."""
    from dataclasses import replace

    from uwbcli.io.many import output_paths
    from uwbcli.localize.files import localize_file

    fmt = choose_format("", fmt)
    if fmt in ("ros2", "ros1", "tum"):  # localize_file writes CSV or MCAP: these were CSV under a .tum name
        raise click.UsageError(f"--format {fmt} writes one log's track (-o FILE); with -o DIR/ each track is csv "
                               "or mcap")
    refuse_unless_mcap(fmt, "mcap_compression", "foxglove")
    outputs = output_paths(inputs, folder, fmt, read)
    job = replace(job, fmt=fmt)
    start = time.perf_counter()
    from uwbcli.io.site import geometry_warnings

    site_notes = geometry_warnings(job.site)  # about the one site all logs share: said once, not once a log
    for line in site_notes:
        warn(line)

    def done(i: int, result: tuple[LocalizeSummary, float]) -> None:
        s, given = result[0], inputs[i]  # the log named as given, not as a Dask unit was sent it (absolute)
        s.source = workers.as_given(s.source, given) if s.source else s.source
        s.damage, s.notes = ([workers.as_given(line, given) for line in lines] for lines in (s.damage, s.notes))
        print_summary(s, result[1], f" -> {outputs[i]}", missing=True, table=job.calibration, said=site_notes)

    units = [(p, o, job) for p, o in zip(inputs, outputs)]
    _, failures = run_logs(localize_file, units, inputs, workers, done, paths=2)
    log(f"uwb: localize: {len(inputs) - len(failures)} log(s) -> {folder} {workers.running(len(inputs))}, "
        f"{time.perf_counter() - start:.2f} s{failures.note(len(inputs))}")
    exit_if_failed(failures)
