"""What a localize run did (:class:`LocalizeSummary`, filled by :class:`~uwbcli.localize.run.LocalizeRun`), and
its modes."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

Mode = Literal["chunked", "live", "offline"]


@dataclass
class LocalizeSummary:
    """What a localize run did, for its summary line: filled by :class:`LocalizeRun` as the rows go."""

    method: str
    smooth: bool
    mode: Mode
    epochs: int = 0
    tags: list[str] = field(default_factory=list)
    fixes: int = 0
    missing_channels: list[tuple[str, str]] = field(default_factory=list)
    source: str | None = None  # the log's display name, once it is being read
    truncated: bool = False  # a cut-off MCAP: only its complete epochs were used
    damage: list[str] = field(default_factory=list)  # damaged MCAP chunks skipped, one line each
    time_warnings: list[str] = field(default_factory=list)  # backward jumps, long gaps, seq wraps (one line each)
    statuses: dict[str, int] = field(default_factory=dict)  # rows per status ("ok", "suspect", ...)
    notes: list[str] = field(default_factory=list)  # what the method found (e.g. selfcal's verdict), one line each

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
