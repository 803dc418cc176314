"""What a recording counts: the live :class:`Status` (the status line) and the final :class:`RecordStats`
(the summary line and the ``uwb.record`` metadata record). The parser's own counters ride along."""

from __future__ import annotations

import datetime as dt
import time
from collections import Counter, deque
from dataclasses import dataclass, field
from typing import Any, Literal

from uwbcli import __version__
from uwbcli.io.timecheck import TimeCheck

RATE_WINDOW_S = 5.0

# Why a recording stopped ("" while it runs)
StopReason = Literal["", "end of input", "duration", "count", "stopped"]


@dataclass
class Status:
    """A live snapshot for the status line."""

    elapsed_s: float
    connected: bool
    rates: dict[str, float]
    epochs: dict[str, int]
    anchors: list[str]
    dropped: int
    bad_lines: int
    reconnects: int
    resets: int
    time_anomalies: str = ""  # TimeCheck.short(): backward jumps, long gaps, seq wraps ('' when none)
    log_dropped: int = 0  # device log lines not stored (over the garbage budget), counted

    def line(self, source: str) -> str:
        """The status line: per tag rate and count, anchors heard, drops, bad lines, resets, reconnects."""
        tags = " ".join(f"{t} {self.rates.get(t, 0.0):.1f}/s ({n})"
                        for t, n in sorted(self.epochs.items())) or "no epochs yet"
        state = "recording" if self.connected else "port lost, retrying"
        return (f"{source} {state} {self.elapsed_s:.0f} s | {tags} | anchors {' '.join(self.anchors) or '-'} | "
                f"drops {self.dropped} | bad lines {self.bad_lines} | resets {self.resets} | "
                f"reconnects {self.reconnects}" + (f" | time: {self.time_anomalies}" if self.time_anomalies else "")
                + (f" | log lines not stored {self.log_dropped}" if self.log_dropped else ""))


class RateMeter:
    """Epochs per second per tag over the last :data:`RATE_WINDOW_S` seconds (monotonic clock)."""

    def __init__(self, window_s: float = RATE_WINDOW_S) -> None:
        self.window_s = window_s
        self._windows: dict[str, deque[float]] = {}

    def _trim(self, window: deque[float], now: float) -> None:
        while window and window[0] < now - self.window_s:
            window.popleft()

    def tick(self, tag: str) -> None:
        window = self._windows.setdefault(tag, deque())
        now = time.monotonic()
        window.append(now)
        self._trim(window, now)

    def rates(self, elapsed_s: float) -> dict[str, float]:
        """Rates now; ``elapsed_s`` (since the start) shortens the window at the start of a recording."""
        now = time.monotonic()
        rates = {}
        for tag, window in self._windows.items():
            self._trim(window, now)
            span = min(self.window_s, max(1e-9, elapsed_s))
            rates[tag] = len(window) / span
        return rates


@dataclass
class RecordStats:
    """What a recording kept and counted; ``counters`` are the parser's."""

    source: str
    format: str
    live: bool
    started: float = 0.0
    stopped: float = 0.0
    epochs: Counter = field(default_factory=Counter)
    anchors: dict[str, None] = field(default_factory=dict)
    raw_ranges: int = 0
    anchor_ranges: int = 0
    device_log: int = 0
    device_log_dropped: int = 0  # device log lines over the garbage budget: counted, not stored
    device_log_dropped_bytes: int = 0
    filtered: int = 0  # epochs of other tags (--tag)
    not_kept: int = 0  # epochs after --count / --duration was reached
    disconnects: int = 0
    reconnects: int = 0
    gap_s: float = 0.0
    first_t: float | None = None
    last_t: float | None = None
    stop_reason: StopReason = ""
    counters: Counter = field(default_factory=Counter)
    time: TimeCheck = field(default_factory=TimeCheck)  # backward jumps, long gaps, seq wraps of kept epochs
    bad_sample: bytearray = field(default_factory=bytearray)  # the first bad lines (why no epoch: a hint)

    @property
    def total_epochs(self) -> int:
        return sum(self.epochs.values())

    def kept(self, tag: str, anchors: Any, t: float, seq: int | None = None) -> None:
        """Count one epoch written: its tag, the anchors it ranged to, its time (checked for time anomalies
        with its sequence number, when the device gives one)."""
        self.time.step(tag, t, seq)
        self.epochs[tag] += 1
        for a in anchors:
            self.anchors.setdefault(a, None)
        if self.first_t is None:
            self.first_t = t
        self.last_t = t

    def metadata(self, extra: dict[str, Any] | None = None) -> dict[str, Any]:
        """The ``uwb.record`` metadata record: flat keys (MCAP metadata is string to string)."""
        def iso(t):
            return dt.datetime.fromtimestamp(t, dt.timezone.utc).isoformat(timespec="milliseconds")
        meta: dict[str, Any] = {
            "uwb_version": __version__,
            "source": self.source,
            "format": self.format,
            "mode": "live" if self.live else "capture",
            "time_base": "host receive time (Unix s)" if self.live else f"{self.format} device time",
            "started": iso(self.started),
            "stopped": iso(self.stopped),
            "wall_duration_s": round(self.stopped - self.started, 3),
            "epochs": self.total_epochs,
            "epochs_per_tag": dict(self.epochs),
            "anchors": list(self.anchors),
            "first_t": self.first_t,
            "last_t": self.last_t,
            "raw_ranges": self.raw_ranges,
            "anchor_ranges": self.anchor_ranges,
            "device_log": self.device_log,
            "device_log_dropped": self.device_log_dropped,
            "device_log_dropped_bytes": self.device_log_dropped_bytes,
            "filtered_epochs": self.filtered,
            "not_kept_epochs": self.not_kept,
            "disconnects": self.disconnects,
            "reconnects": self.reconnects,
            "gap_s": round(self.gap_s, 3),
            "stop_reason": self.stop_reason,
            "time_backward_jumps": self.time.backward.count,
            "time_backward_largest_s": round(self.time.backward.largest_s, 6),
            "time_long_gaps": self.time.gaps.count,
            "time_long_gap_largest_s": round(self.time.gaps.largest_s, 6),
            "time_seq_wraps": self.time.wraps.count,
            "time_seq_wrap_reports_missed": self.time.wraps.extra,
            "counters": dict(self.counters),
        }
        for key, value in self.counters.items():
            meta.setdefault(f"device.{key}", value)
        meta.update(extra or {})
        return {k: ("" if v is None else v) for k, v in meta.items()}

    def summary(self) -> str:
        """One line: what was kept and every counter that matters."""
        c = self.counters
        tags = ", ".join(f"{t} {n}" for t, n in sorted(self.epochs.items())) or "none"
        parts = [
            f"{self.total_epochs} epochs ({tags})",
            f"anchors {' '.join(self.anchors) or 'none'}",
            f"{c['dropped']} dropped in {c['seq_gaps']} seq gaps",
            f"{c['bad_lines']} bad lines",
            f"{c['resets']} resets",
            f"{self.reconnects} reconnects" + (f" ({self.gap_s:.1f} s without port)" if self.disconnects else ""),
        ]
        if self.raw_ranges or self.anchor_ranges:
            parts.append(f"{self.raw_ranges} raw, {self.anchor_ranges} anchor-anchor")
        if self.device_log:
            parts.append(f"{self.device_log} device log")
        if self.device_log_dropped:
            parts.append(f"{self.device_log_dropped} device log lines not stored (over the garbage budget, "
                         f"{self.device_log_dropped_bytes} bytes)")
        if self.filtered:
            parts.append(f"{self.filtered} of other tags skipped")
        if self.not_kept:
            parts.append(f"{self.not_kept} past the limit")
        parts.extend(self.time.warnings())
        return "; ".join(parts) + f" in {self.stopped - self.started:.1f} s"
