"""`uwb convert`: a range log between CSV and MCAP, keeping every value."""

from __future__ import annotations

from collections.abc import Iterable
from typing import TYPE_CHECKING

import click

from uwbcli.cli.common import choose_format, format_option, log, output_option, site_option, warn

if TYPE_CHECKING:
    from uwbcli.model import Epoch


@click.command("convert")
@click.argument("log_path", metavar="LOG")
@output_option()
@format_option
@site_option(required=False)
def command(log_path: str, output: str, fmt: str | None, site_path: str | None) -> None:
    """Convert a range log (MCAP or CSV, a file or -) to CSV or MCAP.

    t, tag, point, every range and the raw device lines are kept exactly (floats round-trip).
    CSV columns follow the site's anchor order with --site, else the order anchors first appear.
    Device fields and log times exist only in MCAP; from CSV, log time = t.

    \b
      uwb convert walk.mcap -o walk.csv
      awk -F, 'NR==1 || $3 < 5' walk.csv | uwb convert - -o near-A0.mcap
    """
    from uwbcli.io.rangelog import RangeLogInfo, csv_anchor_columns, read_range_log, require_epochs, write_range_log
    from uwbcli.io.site import read_site
    from uwbcli.io.streams import refuse_input_as_output

    refuse_input_as_output(output, [log_path, site_path])
    out_format = choose_format(output, fmt, default="csv")
    info = RangeLogInfo(log_path)
    epochs = require_epochs(read_range_log(log_path, info), info)  # no epochs: exit 1, no output file
    site = read_site(site_path) if site_path else None
    if out_format == "mcap":
        count = _write_mcap(epochs, output, info.format, site.anchors if site else None)
    else:
        buffered = list(epochs)  # CSV needs every anchor column in its header
        site_anchors = site.anchor_ids if site else None
        columns = csv_anchor_columns(buffered, site_anchors, info.anchors)
        count = write_range_log(buffered, output, "csv", columns)
    for line in info.damage_warnings():  # damaged chunks skipped (the later ones were read)
        warn(line)
    note = " (input was cut short: kept every complete chunk)" if info.mcap.truncated else ""
    log(f"uwb convert: {count} epochs {info.format} -> {out_format}{note}")


def _write_mcap(epochs: Iterable[Epoch], output: str, in_format: str,
                anchors: dict[str, tuple[float, ...]] | None = None) -> int:
    """Stream epochs to MCAP; stopped by a signal (a live pipe in), the epochs so far make a valid file (its
    summary written, renamed into place), the summary line says so, and the signal's exit code follows."""
    from uwbcli.io.rangelog import mcap_range_log_writer
    from uwbcli.io.stops import interruption, writing
    from uwbcli.io.streams import open_binary_output

    count = 0
    try:
        with open_binary_output(output, keep_partial=True) as stream, mcap_range_log_writer(stream, anchors) as writer:
            for epoch in epochs:
                with writing():
                    writer.write(epoch)
                count += 1
    except BaseException as err:
        if interruption(err) is not None:
            log(f"uwb convert: {count} epochs {in_format} -> mcap (stopped: the epochs so far are kept)")
        raise
    return count
