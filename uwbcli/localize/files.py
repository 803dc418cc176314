"""One log file to one track file: the work unit of ``uwb localize`` with several logs (``uwbcli.parallel``
runs it here, in a local process or on a Dask worker: plain arguments in, a picklable summary out)."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

from uwbcli.algorithms.base import Tuning
from uwbcli.localize.run import LocalizeRun, LocalizeSummary

if TYPE_CHECKING:
    from uwbcli.io.mcap_write_fast import Compression
    from uwbcli.model import CalibrationTable, Site


@dataclass(frozen=True)
class LocalizeJob:
    """Everything a run needs but the log: what ``uwb localize`` was asked, the site and calibration as read
    once by the command (picklable: records and numbers)."""

    site: Site
    method: str
    tuning: Tuning
    calibration: CalibrationTable | None = None
    tag_height: float | None = None
    smooth: bool = False
    fmt: str = "csv"  # "csv" or "mcap"
    mcap_compression: Compression = "zstd"  # MCAP: the chunks' compression
    foxglove: bool = True  # MCAP: the Foxglove topics beside /uwb/track


def localize_file(log_path: str, output: str, job: LocalizeJob) -> tuple[LocalizeSummary, float]:
    """Localize ``log_path`` into ``output`` (written atomically: a failed run leaves no file); returns the
    run's summary and the seconds it took."""
    from uwbcli.io.streams import open_binary_output, open_text_output
    from uwbcli.io.track import CsvTrackWriter, write_track_block
    from uwbcli.io.track_mcap import McapTrackWriter

    start = time.perf_counter()
    site = job.site
    loc = LocalizeRun(site, job.method, job.tuning, job.calibration, job.tag_height, smooth=job.smooth)
    if job.fmt == "mcap":
        with open_binary_output(output) as stream:
            writer: CsvTrackWriter | McapTrackWriter = McapTrackWriter(
                stream, site, loc.columns, loc.tag_height, compression=job.mcap_compression, foxglove=job.foxglove)
            for block in loc.blocks(log_path):
                write_track_block(writer, block)
            writer.finish()
    else:
        with open_text_output(output) as out:
            writer = CsvTrackWriter(out, loc.columns)
            for block in loc.blocks(log_path):
                writer.write_block(block)
            writer.finish()
    return loc.summary, time.perf_counter() - start
