"""What a localize run says on stderr when it is done: its warnings and its summary line (one log, or each of
several)."""

from __future__ import annotations

from collections.abc import Collection
from typing import TYPE_CHECKING

from uwbcli.cli.common import log, warn

if TYPE_CHECKING:
    from uwbcli.localize import LocalizeSummary
    from uwbcli.model.calibration import CalibrationTable


def warn_missing(channels: list[tuple[str, str]], table: CalibrationTable | None, log: str | None = None) -> None:
    """One line for the channels the calibration ``table`` lacks, if any (model.calibration: loaded
    only then); ``log``: the log it is about, named first (one of many logs, as bench names it)."""
    if channels:
        from uwbcli.model.calibration import missing_channels_warning

        line = missing_channels_warning(channels, table=table)
        if line:
            warn(f"{log}: {line}" if log else line)


def print_summary(s: LocalizeSummary, seconds: float, note: str = "", missing: bool = False,
                  table: CalibrationTable | None = None, said: Collection[str] = ()) -> None:
    """A run's warnings (``missing``: also the channels the calibration ``table`` lacks; ``said``: notes already
    warned, as the site's with several logs) and its summary line."""
    if missing:
        warn_missing(s.missing_channels, table, s.source)
    for line in s.notes:  # what the method found (selfcal's verdict)
        if line not in said:
            warn(line)
    for line in s.damage:
        warn(line)
    if s.truncated:
        warn(f"{s.source} was cut short: used its {s.epochs} complete epochs")
    for line in s.time_warnings:
        warn(f"{s.source}: {line}")
    share = f" ({100.0 * s.fixes / s.epochs:.1f}%)" if s.epochs else ""
    counts = "".join(f", {n} {status}" for status, n in s.status_counts().items() if status != "ok")
    log(f"uwb: localize {s.name}: {s.epochs} epochs, {len(s.tags)} tag(s), {s.fixes} fixes{share}{counts}, "
        f"{seconds:.2f} s{note}")
