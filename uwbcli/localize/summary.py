"""What a localize run did (:class:`LocalizeSummary`, filled by :class:`~uwbcli.localize.run.LocalizeRun`), and
its modes."""

from __future__ import annotations

from typing import Literal

from uwbcli.model.record import Record

Mode = Literal["chunked", "live", "offline"]
NO_FIX_NOTE = ("no fix: every row is waiting_for_fix (no epoch's snapshot fix passed the integrity test a filter "
               "starts from): a wrong site file or a mis-surveyed anchor? `uwb doctor LOG --site SITE` checks the site")
FEW_RANGES_NOTE = ("no fix: every row is waiting_for_fix: no epoch has {n} ranges, the fewest a 2D fix needs (at most "
                   "{most}): too few anchors in range, or in the site file?")


def summary_notes(site_notes: list[str], notes: list[str], statuses: dict[str, int], most_ranges: int | None = None
                  ) -> list[str]:
    """A summary's notes: the site's first, then the run's (each once), then why there is no fix at all, if so
    (``most_ranges``: the most ranges an epoch had; fewer than MIN_RANGES is the reason, else the site is)."""
    from uwbcli.algorithms.geometry import MIN_RANGES

    out = site_notes + [n for n in notes if n not in site_notes]
    if statuses and set(statuses) == {"waiting_for_fix"}:
        few = most_ranges is not None and most_ranges < MIN_RANGES
        out.append(FEW_RANGES_NOTE.format(n=MIN_RANGES, most=most_ranges) if few else NO_FIX_NOTE)
    return out


class LocalizeSummary(Record):
    """What a localize run did, for its summary line: filled by :class:`LocalizeRun` as the rows go."""

    method: str
    smooth: bool
    mode: Mode
    epochs: int = 0
    tags: list[str]
    fixes: int = 0
    missing_channels: list[tuple[str, str]]
    source: str | None = None  # the log's display name, once it is being read
    truncated: bool = False  # a log cut short (MCAP or bag): only its complete epochs were used
    damage: list[str]  # damaged MCAP chunks skipped, one line each
    time_warnings: list[str]  # backward jumps, long gaps, seq wraps (one line each)
    statuses: dict[str, int]  # rows per status ("ok", "suspect", ...)
    notes: list[str]  # what the method found (e.g. selfcal's verdict), one line each

    def __init__(self, method: str, smooth: bool, mode: Mode, epochs: int = 0, tags: list[str] | None = None,
                 fixes: int = 0, missing_channels: list[tuple[str, str]] | None = None, source: str | None = None,
                 truncated: bool = False, damage: list[str] | None = None, time_warnings: list[str] | None = None,
                 statuses: dict[str, int] | None = None, notes: list[str] | None = None) -> None:
        self.method = method
        self.smooth = smooth
        self.mode = mode
        self.epochs = epochs
        self.tags = [] if tags is None else tags
        self.fixes = fixes
        self.missing_channels = [] if missing_channels is None else missing_channels
        self.source = source
        self.truncated = truncated
        self.damage = [] if damage is None else damage
        self.time_warnings = [] if time_warnings is None else time_warnings
        self.statuses = {} if statuses is None else statuses
        self.notes = [] if notes is None else notes

    def status_counts(self) -> dict[str, int]:
        """Rows per status, ``ok`` first, then the others by count (what the summary line lists)."""
        return dict(sorted(self.statuses.items(), key=lambda kv: (kv[0] != "ok", -kv[1], kv[0])))

    @property
    def name(self) -> str:
        """The method as the summary names it: ``ckf-c``, or ``ckf-c+rts`` smoothed."""
        return self.method + ("+rts" if self.smooth else "")

    @property
    def fix_share(self) -> float | None:
        """Fixes per epoch (None without epochs)."""
        return self.fixes / self.epochs if self.epochs else None
