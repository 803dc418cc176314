"""`uwb convert`: a range log between CSV and MCAP, keeping every value."""

from __future__ import annotations

from collections.abc import Iterable
from typing import TYPE_CHECKING

import click

from uwbcli.cli.common import (
    choose_format,
    dask_option,
    exit_if_failed,
    force_option,
    format_option,
    jobs_option,
    log,
    mcap_compression_option,
    out_dir_option,
    output_option,
    refuse_unless_mcap,
    run_logs,
    site_option,
    warn,
    workers_of,
)
from uwbcli.cli.parsing import Command
from uwbcli.cli.ros_options import ros_read_options

if TYPE_CHECKING:
    from uwbcli.io.convert import Converted
    from uwbcli.io.mcap_write_fast import Compression
    from uwbcli.io.rangelog import RangeLogInfo
    from uwbcli.model import Epoch


@click.command("convert", cls=Command)
@click.argument("log_paths", metavar="LOG...", nargs=-1, required=True)
@output_option()
@force_option()
@format_option
@site_option(required=False)
@mcap_compression_option
@ros_read_options
@out_dir_option
@jobs_option
@dask_option
def command(log_paths: tuple[str, ...], output: str, fmt: str | None, site_path: str | None,
            mcap_compression: Compression, out_dir: str | None, jobs: int, dask_address: str | None,
            force: bool) -> None:
    """Convert a range log (MCAP or CSV, a file or -) to CSV or MCAP.

    t, tag, point, every range and the raw device lines are kept exactly (floats round-trip).
    CSV columns follow the site's anchor order with --site, else the order anchors first appear.
    Device fields and log times exist only in MCAP; from CSV, log time = t.

    \b
      uwb convert walk.mcap -o walk.csv
      awk -F, 'NR==1 || $3 < 5' walk.csv | uwb convert - -o near-A0.mcap
      uwb convert 'logs/*.csv' --format mcap -o mcap/ --jobs 4     # each to mcap/<name>.mcap

    Several LOGs (or quoted globs) need an output folder: -o DIR/ or --out-dir DIR (docs/many-logs.md); a bad
    one is one error line naming it (its output left as it was), the others are converted, exit 1 at the end.
    An existing file at the output is replaced, except a recording (an MCAP that `uwb record` wrote) or a range
    log other than an MCAP uwb convert or simulate wrote (a CSV range log, a ROS bag): refused unless --force
    (a recording's device lines and log times, or a log's only copy, would be lost).
    """
    from uwbcli.io.convert import Converted, convert_file
    from uwbcli.io.many import expand_inputs, output_folder, output_paths
    from uwbcli.io.rangelog import RangeLogInfo, read_range_log, require_epochs
    from uwbcli.io.site import read_site
    from uwbcli.io.streams import refuse_input_as_output, refuse_stdin_twice

    inputs = expand_inputs(log_paths)
    refuse_stdin_twice([*inputs, site_path])  # before the site is read from it
    folder = output_folder(output, out_dir, inputs)
    site_anchors = read_site(site_path).anchor_ids if site_path else None
    if folder is not None:
        out_format = choose_format("", fmt, default="csv")
        refuse_unless_mcap(out_format, "mcap_compression")  # before output_paths makes the folder
        outputs = output_paths(inputs, folder, out_format, [site_path], range_log=True)
        workers = workers_of(jobs, dask_address)
        units = [(p, o, out_format, site_anchors, mcap_compression) for p, o in zip(inputs, outputs)]
        _, failures = run_logs(convert_file, units, inputs, workers,
                               lambda i, done: _report(done, out_format, f" -> {outputs[i]}"), paths=2)
        log(f"uwb convert: {len(inputs) - len(failures)} log(s) -> {folder} {workers.running(len(inputs))}"
            f"{failures.note(len(inputs))}")
        exit_if_failed(failures)
        return
    log_path = inputs[0]
    refuse_input_as_output(output, [log_path, site_path], range_log=True)
    out_format = choose_format(output, fmt, default="csv")
    refuse_unless_mcap(out_format, "mcap_compression")
    if out_format == "csv":  # CSV needs every anchor column in its header: read whole
        _report(convert_file(log_path, output, out_format, site_anchors), out_format)
        return
    info = RangeLogInfo(log_path)
    epochs = require_epochs(read_range_log(log_path, info), info)  # no epochs: exit 1, no output file
    count = _write_mcap(epochs, output, info, read_site(site_path).anchors if site_path else None,
                        mcap_compression)
    _report(Converted(count, info.format, bool(info.mcap.truncated), info.damage_warnings()), out_format)


def _report(done: Converted, out_format: str, where: str = "") -> None:
    for line in done.warnings:  # damaged chunks skipped (the later ones were read)
        warn(line)
    note = " (input was cut short: kept every complete chunk)" if done.truncated else ""
    log(f"uwb convert: {done.epochs} epochs {done.in_format} -> {out_format}{note}{where}")


def _write_mcap(epochs: Iterable[Epoch], output: str, info: RangeLogInfo,
                anchors: dict[str, tuple[float, ...]] | None = None, compression: Compression = "zstd") -> int:
    """Stream epochs to MCAP; stopped by a signal (a live pipe in), the epochs so far make a valid file (its
    summary written, renamed into place), the summary line says so (with ``info``'s format, known once the
    reading began), and the signal's exit code follows."""
    from uwbcli.io.rangelog_write import mcap_range_log_writer
    from uwbcli.io.stops import interruption, writing
    from uwbcli.io.streams import open_binary_output, stop_keeps_partial

    count = 0
    keeps_partial = stop_keeps_partial(info.source, output)  # not over an earlier file when the log is a file
    try:
        with (open_binary_output(output, keep_partial=lambda: count > 0 and keeps_partial, range_log=True) as stream,
              mcap_range_log_writer(stream, anchors, compression) as writer):
            for epoch in epochs:
                with writing():
                    writer.write(epoch)
                count += 1
    except BaseException as err:
        if interruption(err) is not None:
            kept = ("the epochs so far are kept" if count and keeps_partial else
                    f"{output} left as it was: the log is a file, run again" if count else
                    f"no epoch yet, {output} left as it was")
            log(f"uwb convert: {count} epochs {info.format} -> mcap (stopped: {kept})")
        raise
    return count
