"""``uwb record``: a board over a serial port (or a capture file) to an MCAP range log."""

from __future__ import annotations

import signal
import sys
import threading
import time
from typing import TYPE_CHECKING, Any, get_args

import click

from uwbcli.cli.common import (
    MAX_SECONDS,
    dask_option,
    exit_if_failed,
    finite,
    integer,
    jobs_option,
    log,
    mcap_compression_option,
    out_dir_option,
    output_option,
    point_from_filename_option,
    run_logs,
    warn,
    workers_of,
)
from uwbcli.cli.parsing import Command
from uwbcli.errors import UwbError
from uwbcli.record.inputs import FormatChoice

if TYPE_CHECKING:
    import re

    from uwbcli.io.mcap_write_fast import Compression
    from uwbcli.record import Status

PLAIN_STATUS_EVERY_S = 5.0


def print_ports() -> None:
    """``--list-ports``: one row a port on stdout, a count on stderr."""
    from uwbcli.record import list_serial_ports

    ports = list_serial_ports()
    for p in ports:
        click.echo("\t".join([p.device, p.ids, p.guess or "-", p.description]))
    boards = sum(bool(p.guess) for p in ports)
    log(f"uwb record: {len(ports)} serial port(s), {boards} look like a UWB board"
        + ("" if ports else " (is the board plugged in? see docs/hardware.md)"))


class StatusView:
    """Live status on stderr: a rich Live line on a terminal, else a plain line every few seconds."""

    def __init__(self, source: str, enabled: bool) -> None:
        self.source = source
        self.enabled = enabled
        self.live: Any = None
        self._last_plain = time.monotonic()
        if enabled and sys.stderr.isatty():
            from rich.live import Live

            from uwbcli.cli.common import stderr_console

            self.live = Live("", console=stderr_console(), refresh_per_second=4, transient=True,
                             redirect_stdout=False, redirect_stderr=False)
            self.live.start()

    def __call__(self, status: Status) -> None:
        if not self.enabled:
            return
        line = status.line(self.source)
        if self.live is not None:
            self.live.update(line)
        elif time.monotonic() - self._last_plain >= PLAIN_STATUS_EVERY_S:
            self._last_plain = time.monotonic()
            log(f"uwb record: {line}")

    def close(self) -> None:
        if self.live is not None:
            self.live.stop()
            self.live = None


def _check_id_option(ctx: click.Context, param: click.Parameter, value: str | None) -> str | None:
    """``--tag`` / ``--point``: an id of the documented character set (docs/formats.md), or a usage error."""
    from uwbcli.model import id_problem

    problem = id_problem(value, str(param.name)) if value is not None else None
    if problem:
        raise click.BadParameter(problem, ctx=ctx, param=param)
    return value


def _check_time_option(ctx: click.Context, param: click.Parameter, value: str | None) -> str | None:
    """``--start`` / ``--date``: checked (finite, 1970 to 2199) before anything is opened: a usage error."""
    from uwbcli.record.inputs import parse_date, parse_start

    try:
        (parse_start if param.name == "start" else parse_date)(value)
    except UwbError as err:
        raise click.BadParameter(err.message.split(": ", 1)[-1], ctx=ctx, param=param) from None
    return value


@click.command("record", cls=Command)
@click.option("--port", metavar="PORT", help="Serial device or pyserial URL (loop://, socket://host:port, rfc2217://...).")
@click.option("--input", "input_paths", metavar="FILE", multiple=True,
              help="A capture instead of a port: serial text capture, DecaRangeRTLS log or DWM1001 lec output; - "
                   "for stdin. Several (repeated, a quoted glob, or more files after it): each to DIR/<name>.mcap "
                   "with -o DIR/ or --out-dir DIR; a bad one is one error line (no output), the others are "
                   "recorded, exit 1 at the end.")
@click.argument("more_inputs", nargs=-1, metavar="[FILE]...")
@click.option("--list-ports", is_flag=True, help="List serial ports (data on stdout), marking likely UWB boards.")
@click.option("--baud", type=integer(50, 20_000_000), default=115200, show_default=True, help="Baud rate (8N1).")
@output_option(default="-", help_text="MCAP range log to write, or - for stdout (a pipe).")
@click.option("--format", "fmt", type=click.Choice(get_args(FormatChoice)), default="auto",
              show_default=True, help="Line format (auto: detected from a capture's content; trek1000 for a port).")
@click.option("--point", metavar="ID", callback=_check_id_option,
              help="Label every epoch with this surveyed reference point (calibration).")
@click.option("--tag", metavar="T0", callback=_check_id_option, help="Keep only this tag's epochs.")
@click.option("--duration", type=finite(0.0, MAX_SECONDS), metavar="S",
              help="Stop after S seconds (host time live, epoch time in a capture).")
@click.option("--count", type=integer(1, 10**12), metavar="N", help="Stop after N epochs kept.")
@click.option("--start", metavar="TIME", callback=_check_time_option,
              help="Capture time origin (Unix seconds or ISO 8601, 1970 to 2199) for TREK1000 ticks "
              "and DWM1001 captures [default: 0].")
@click.option("--date", "date_text", metavar="YYYY-MM-DD", callback=_check_time_option,
              help="Date of a DecaRangeRTLS log whose file name has none, or of a table's HHMMSSmmm times (1970 to "
              "2199) [default: 1970-01-01].")
@click.option("--period", type=finite(0.001, 3600.0), default=0.1, show_default=True,
              help="Seconds between DWM1001 lec records in a capture (which has no time).")
@click.option("--columns", metavar="SPEC", help="--format table: each column's role, comma-separated: time, tag, "
              "an anchor id, - (skip); ROLE=NAME picks a header's column [default: time,tag,A0,A1,A2,A3].")
@click.option("--delimiter", type=click.Choice(["auto", "tab", "comma", "semicolon", "space"]), default="auto",
              show_default=True, help="--format table: the column separator.")
@click.option("--time-format", type=click.Choice(["hhmmssmmm", "s", "ms", "iso"]), default="hhmmssmmm",
              show_default=True, help="--format table: time of day (with --date), seconds, ms or ISO 8601.")
@click.option("--units", type=click.Choice(["mm", "m"]), default="mm", show_default=True,
              help="--format table: the ranges' unit.")
@click.option("--site", "site_path", metavar="SITE.json",
              help="Site file: its anchors go into the log (/uwb/anchors) so Foxglove shows them with the ranges.")
@click.option("-q", "--quiet", is_flag=True, help="No start line or live status (the summary is still printed).")
@click.option("-f", "--force", is_flag=True, help="Overwrite an existing output file (refused otherwise).")
@mcap_compression_option
@point_from_filename_option
@out_dir_option
@jobs_option
@dask_option
def command(port: str | None, input_paths: tuple[str, ...], more_inputs: tuple[str, ...], list_ports: bool, baud: int,
            output: str, fmt: FormatChoice,
            point: str | None, tag: str | None, duration: float | None, count: int | None, start: str | None,
            date_text: str | None, period: float, columns: str | None, delimiter: str, time_format: str, units: str,
            site_path: str | None, quiet: bool, force: bool, mcap_compression: Compression,
            point_regex: re.Pattern[str] | None, out_dir: str | None, jobs: int, dask_address: str | None) -> None:
    """Record a board over a serial port (or a capture file) to an MCAP range log.

    \b
      uwb record --port /dev/ttyACM0 -o walk.mcap
      uwb record --port /dev/ttyACM0 --point P03 --duration 60 -o p03.mcap
      uwb record --input 20170412_101500RTLS_log.txt -o walk.mcap
      uwb record --input lab.tsv --format table --date 2024-05-02 -o walk.mcap
      uwb record --port /dev/ttyACM0 -o - | uwb localize - --site site.json --algo ekf-c
      uwb record --input 'captures/p*.txt' --point-from-filename '(P\\d+)' -o sessions/ --jobs 4

    Ctrl-C (or SIGTERM, SIGHUP) stops and closes the file with its summary. An existing output file is
    never overwritten without --force, nor the capture named as the output. Live epochs carry the host
    receive time (Unix seconds). See docs/hardware.md for the boards and the counters.
    """
    if more_inputs and not input_paths:
        raise click.UsageError(f"unexpected argument {more_inputs[0]!r} (captures follow --input)")
    if list_ports:
        if port or input_paths:
            raise click.UsageError("--list-ports takes no --port or --input")
        print_ports()
        return
    if bool(port) == bool(input_paths):
        raise click.UsageError("give one of --port PORT, --input FILE or --list-ports")
    table = {"columns": columns, "delimiter": delimiter, "time_format": time_format, "units": units}
    input_path = None
    if input_paths:
        from uwbcli.io.many import expand_inputs, output_folder, point_from_filename

        inputs = expand_inputs([*input_paths, *more_inputs])
        folder = output_folder(output, out_dir, inputs)
        if folder is not None:
            _many(inputs, folder, fmt, point, point_regex, tag, duration, count, start, date_text, period, table,
                  force, workers_of(jobs, dask_address), mcap_compression)
            return
        input_path = inputs[0]
        if point_regex is not None:
            point = point_from_filename(point_regex, input_path) if point is None else point
    elif point_regex is not None:
        raise click.UsageError("--point-from-filename needs --input (a live port has no file name)")

    from uwbcli.record import RecordOptions, open_capture, open_port
    from uwbcli.record.files import no_epoch_message, record_to
    from uwbcli.record.output import check_record_output

    target = check_record_output(output, [input_path, port, site_path], force)  # before the input is opened
    anchors = None
    if site_path:
        from uwbcli.io.site import read_site

        anchors = read_site(site_path).anchors
    options = RecordOptions(point=point, tag=tag, duration=duration, count=count, compression=mcap_compression)
    out_name = "<stdout>" if output == "-" else output
    stop = threading.Event()

    def on_signal(signum: int, frame: Any) -> None:
        stop.set()
        if signum == signal.SIGINT:  # a second Ctrl-C interrupts at once
            signal.signal(signal.SIGINT, signal.default_int_handler)

    if port:
        rec = open_port(port, baud, fmt)
    else:
        rec = open_capture(input_path, fmt, start, date_text, period, table)  # type: ignore[arg-type]
    source = rec.source
    if input_path and not rec.metadata.get("start") and not rec.metadata.get("date"):
        warn(f"{source.name}: the capture's times start at 1970-01-01 (it has no date): pass --start TIME (or "
             "--date YYYY-MM-DD for a DecaRangeRTLS log) so that Foxglove and time checks see the real date")
    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    view = StatusView(source.name, enabled=source.live and not quiet)

    def started() -> None:
        if not quiet:
            log(f"uwb record: reading {source.name} ({rec.describe}) -> {out_name}"
                + ("; Ctrl-C to stop" if source.live else ""))

    try:
        stats = record_to(rec, output, target, options, stop, view, started, view.close, anchors=anchors)
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
        rec.close()
    if not stats.total_epochs:
        log(f"uwb record: {stats.summary()}")
        raise UwbError(no_epoch_message(stats, rec.format, output, getattr(rec.parser, "first_problem", "")),
                       source=source.name)
    log(f"uwb record: {stats.summary()} -> {out_name}")


def _many(inputs: list[str], folder: str, fmt: FormatChoice, point: str | None, point_regex: re.Pattern[str] | None,
          tag: str | None, duration: float | None, count: int | None, start: str | None, date_text: str | None,
          period: float, table: dict[str, Any], force: bool, workers: Any, compression: Compression = "zstd") -> None:
    """Each capture to folder/<name>.mcap (its point from its name with --point-from-filename)."""
    from uwbcli.io.many import output_paths, point_from_filename
    from uwbcli.record import RecordOptions
    from uwbcli.record.files import record_file
    from uwbcli.record.output import check_record_output

    outputs = output_paths(inputs, folder, "mcap", range_log=True)
    for path, out in zip(inputs, outputs):  # every refusal (an existing file without --force) before any work
        check_record_output(out, [path], force)
    units = []
    for path, out in zip(inputs, outputs):
        label = point_from_filename(point_regex, path) if point_regex is not None and point is None else point
        units.append((path, out, fmt, start, date_text, period,
                      RecordOptions(point=label, tag=tag, duration=duration, count=count, compression=compression),
                      force, table))
    _, failures = run_logs(record_file, units, inputs, workers, lambda i, line: log(f"uwb record: {inputs[i]}: {line}"),
                           paths=2)
    log(f"uwb record: {len(inputs) - len(failures)} capture(s) -> {folder} {workers.running(len(inputs))}"
        f"{failures.note(len(inputs))}")
    exit_if_failed(failures)
