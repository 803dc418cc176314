"""The files ``uwb simulate -d DIR`` writes, and the refusal to write them over files already there."""

from __future__ import annotations

import os

from uwbcli.errors import UwbError
from uwbcli.simulate.scenario import LogFormats, SimMode

ANCHOR_RANGES_FILE = "anchor_ranges.mcap"  # `--anchor-ranges`: what `uwb survey` reads beside the walk


def simulated_file_names(mode: SimMode, log_formats: LogFormats = "both", anchor_ranges: bool = False) -> list[str]:
    """The names written into the folder, in the order they are written: site.json, the log (``walk`` or
    ``calibration`` .mcap / .csv), truth.csv, path.csv (walk), errors.json, anchor_ranges.mcap (``anchor_ranges``)."""
    formats = ("mcap", "csv") if log_formats == "both" else (log_formats,)
    return ["site.json", *(f"{mode}.{fmt}" for fmt in formats), "truth.csv", *(["path.csv"] if mode == "walk" else []),
            "errors.json", *([ANCHOR_RANGES_FILE] if anchor_ranges else [])]


def refuse_existing_files(out_dir: str, names: list[str], force: bool) -> None:
    """Before anything is simulated or written: a file already in ``out_dir`` under one of ``names`` (the user's
    site.json, a recording, an earlier simulation) is replaced only with ``force``; refused, one line naming the
    first such file. A special file (a FIFO, a link to ``/dev/null``) is written in place as before, not refused."""
    if force:
        return
    for name in names:
        path = os.path.join(out_dir, name)
        if os.path.isfile(path):
            raise UwbError(f"exists (uwb simulate writes {', '.join(names)} into {out_dir}): pass --force to "
                           "overwrite them, or choose another -d", source=path)
