"""The recording loop: a byte source -> a device parser (``uwbcli.io.devices``) -> an MCAP range log.

What goes where: each range report of a tag is an :class:`~uwbcli.model.Epoch` on ``/uwb/ranges``; raw
ranges (TREK1000 ``mr``) on ``/uwb/raw_ranges``; anchor-anchor ranges (``ma``) on ``/uwb/anchor_ranges``;
every other line (unknown, truncated, status) and the recorder's own notices (port lost, reopened, board
reset) on ``/uwb/device_log`` as ``foxglove.Log``. Nothing received is dropped silently: what is not
kept is counted (:class:`~uwbcli.record.stats.RecordStats`).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, BinaryIO

from uwbcli.io.devices import AnchorRanges, DeviceLine, LineParser, Record, TagRanges
from uwbcli.io.devices.records import WARNING
from uwbcli.io.rangelog_write import McapRangeLogWriter
from uwbcli.io.schemas import (
    ANCHOR_RANGES_SCHEMA_NAME,
    RAW_RANGES_SCHEMA_NAME,
    TOPIC_ANCHOR_RANGES,
    TOPIC_DEVICE_LOG,
    TOPIC_RAW_RANGES,
    foxglove_time,
)
from uwbcli.model import Epoch
from uwbcli.record.sources import ByteSource, SourceLost
from uwbcli.record.stats import RateMeter, RecordStats, Status, StopReason

if TYPE_CHECKING:
    from uwbcli.io.mcap_write_fast import Compression

METADATA_NAME = "uwb.record"  # the metadata record of the counters
NOTICE_NAME = "uwb.record"  # the name of the recorder's own notices on /uwb/device_log
BAD_SAMPLE_BYTES = 64 * 1024  # the first bad lines kept to say why a recording has no epoch
# The device log (non-report lines: noise, unknown, truncated) is stored within a byte budget: a burst of
# GARBAGE_BURST_BYTES, refilled at GARBAGE_RATE_BYTES_S per second of the recording (host time live, device
# time from a capture). Lines over it are counted (device_log_dropped), not stored; notices always are.
GARBAGE_BURST_BYTES = 256 * 1024
GARBAGE_RATE_BYTES_S = 16 * 1024


@dataclass
class RecordOptions:
    """What to keep and how often to flush. ``duration``: seconds of host time (live) or of epoch time
    (capture); ``count``: epochs kept; ``tag``: keep only that tag; ``point``: label every epoch."""

    point: str | None = None
    tag: str | None = None
    duration: float | None = None
    count: int | None = None
    flush_interval: float = 1.0
    status_interval: float = 0.5
    backoff_initial: float = 0.5
    backoff_max: float = 5.0
    compression: Compression = "zstd"  # the MCAP chunks'

    def metadata(self, output: str) -> dict[str, Any]:
        """What the options add to ``uwb.record``: the point label, the tag filter, the output's name."""
        return {"point": self.point, "tag_filter": self.tag, "output": output}


def _log_time(t: float) -> int:
    return max(0, int(round(t * 1e9)))


class Recorder:
    """Pump bytes from a source through a parser into an MCAP range log until stopped or done."""

    def __init__(self, source: ByteSource, parser: LineParser, writer: McapRangeLogWriter,
                 options: RecordOptions | None = None, *, on_status: Callable[[Status], None] | None = None,
                 clock: Callable[[], float] = time.time, output: BinaryIO | None = None) -> None:
        self.source = source
        self.output = output  # the stream under the writer, flushed too (mcap buffers a raw stream itself)
        self.parser = parser
        self.writer = writer
        self.options = options or RecordOptions()
        self.on_status = on_status
        self.clock = clock
        self.live = bool(source.live)
        self.stats = RecordStats(source.name, parser.name, self.live, counters=parser.counters)
        self._done = False
        self._dirty = False
        self._last_log_time: dict[str, int] = {}
        self._last_t = 0.0
        self._rates = RateMeter()
        self._connected = True
        self._finished = False
        self._log_budget = float(GARBAGE_BURST_BYTES)
        self._log_budget_t: float | None = None

    # -- the loop --------------------------------------------------------------------------------------
    def run(self, stop: threading.Event | None = None) -> RecordStats:
        """Record until ``stop`` is set, the input ends, or ``count``/``duration`` is reached."""
        stop = stop if stop is not None else threading.Event()
        opts = self.options
        self.stats.started = self.clock()
        last_flush = last_status = time.monotonic()
        while not stop.is_set() and not self._done:
            try:
                chunk = self.source.read()
            except SourceLost as err:
                self._lost(err, stop)
                continue
            if chunk:
                self._feed(chunk)
            elif self.source.finished:
                self.stats.stop_reason = "end of input"
                break
            now = time.monotonic()
            if self.live and opts.duration is not None and self.clock() - self.stats.started >= opts.duration:
                self.stats.stop_reason = "duration"
                break
            if self._dirty and now - last_flush >= opts.flush_interval:
                self.flush()
                last_flush = now
            if self.on_status is not None and now - last_status >= opts.status_interval:
                self.on_status(self.status())
                last_status = now
        if stop.is_set() and not self.stats.stop_reason:
            self.stats.stop_reason = "stopped"
        if self.live and not self._done:
            self._drain()
        self._handle(self.parser.finish(), self.clock())
        self.flush()
        self.stats.stopped = self.clock()
        return self.stats

    def _feed(self, chunk: bytes) -> None:
        self._handle(self.parser.feed(chunk), self.clock())

    def _drain(self, budget_s: float = 0.3) -> None:
        """After a stop, take what the port already holds (nothing received is dropped)."""
        deadline = time.monotonic() + budget_s
        while time.monotonic() < deadline and not self._done:
            try:
                chunk = self.source.read()
            except SourceLost:
                return
            if not chunk:
                return
            self._feed(chunk)

    def _lost(self, err: SourceLost, stop: threading.Event) -> None:
        opts = self.options
        lost_at = self.clock()
        self.stats.disconnects += 1
        self._connected = False
        self._handle(self.parser.reopen(), lost_at)
        self._notice(f"port lost: {err}", WARNING, lost_at)
        self.source.close()
        self.flush()
        delay = opts.backoff_initial
        while not stop.is_set():
            waited = 0.0
            while waited < delay and not stop.is_set():
                if self.on_status is not None:
                    self.on_status(self.status())
                step = min(opts.status_interval, delay - waited)
                stop.wait(step)
                waited += step
            if stop.is_set():
                break
            try:
                self.source.open()
            except SourceLost:
                delay = min(delay * 2, opts.backoff_max)
                continue
            now = self.clock()
            self.stats.reconnects += 1
            self.stats.gap_s += now - lost_at
            self._connected = True
            self._notice(f"port reopened after {now - lost_at:.1f} s", WARNING, now,
                         gap={"from": lost_at, "to": now})
            return
        self.stats.gap_s += self.clock() - lost_at

    # -- records ---------------------------------------------------------------------------------------
    def _handle(self, records: Iterable[Record], host_t: float) -> None:
        for record in records:
            if self.live:
                t = host_t
            else:
                t = record.time if record.time is not None else self._last_t
            if isinstance(record, TagRanges):
                self._tag_ranges(record, t)
            elif isinstance(record, AnchorRanges):
                msg: dict[str, Any] = {"t": t, "ranges": record.ranges, "raw": record.raw, "device": record.device}
                self._write(TOPIC_ANCHOR_RANGES, ANCHOR_RANGES_SCHEMA_NAME, msg, t)
                self.stats.anchor_ranges += 1
            elif isinstance(record, DeviceLine):
                self._device_line(record, t)

    def _tag_ranges(self, r: TagRanges, t: float) -> None:
        opts = self.options
        if opts.tag is not None and r.tag != opts.tag:
            if r.kind == "ranges":
                self.stats.filtered += 1
            return
        if r.kind != "ranges":  # raw ranges are kept even past --count: they belong to kept epochs
            msg = {"t": t, "tag": r.tag, "ranges": r.ranges, "raw": r.raw, "device": r.device}
            if opts.point is not None:
                msg["point"] = opts.point
            self._write(TOPIC_RAW_RANGES, RAW_RANGES_SCHEMA_NAME, msg, t)
            self.stats.raw_ranges += 1
            return
        if self._done:
            self.stats.not_kept += 1
            return
        if not self.live and opts.duration is not None and self.stats.first_t is not None \
                and t - self.stats.first_t > opts.duration:
            self._stop("duration")
            self.stats.not_kept += 1
            return
        epoch = Epoch(t=t, tag=r.tag, ranges=dict(r.ranges), point=opts.point, raw=r.raw, device=r.device,
                      log_time_ns=_log_time(t))
        self.writer.write(epoch)
        self._dirty = True
        self._last_t = t
        seq = r.device.get("seq") if isinstance(r.device, dict) else None
        self.stats.kept(r.tag, r.ranges, t, seq if isinstance(seq, int) else None)
        commit = getattr(self.output, "commit", None)
        if commit is not None:  # the first epoch: the output file now replaces what was at its path
            commit()
        if self.live:
            self._rates.tick(r.tag)
        if opts.count is not None and self.stats.total_epochs >= opts.count:
            self._stop("count")

    def _stop(self, reason: StopReason) -> None:
        self._done = True
        self.stats.stop_reason = self.stats.stop_reason or reason

    def _device_line(self, line: DeviceLine, t: float) -> None:
        if line.bad and len(self.stats.bad_sample) < BAD_SAMPLE_BYTES:
            self.stats.bad_sample += line.text.encode("utf-8", "replace") + b"\n"
        notice = bool(line.extra.get("notice"))
        if not notice and not self._log_budget_allows(line, t):
            return
        name = NOTICE_NAME if notice else f"{self.parser.name}/{line.reason}"
        msg = {"timestamp": foxglove_time(t), "level": line.level, "message": line.text, "name": name,
               "file": self.source.name, "line": max(0, self.parser.line_number)}
        self._write(TOPIC_DEVICE_LOG, "foxglove.Log", msg, t)
        self.stats.device_log += 1

    def _log_budget_allows(self, line: DeviceLine, t: float) -> bool:
        """Whether a device line fits the garbage budget (see :data:`GARBAGE_BURST_BYTES`); counted if not."""
        size = len(line.text) + 64  # the text plus the foxglove.Log fields around it
        if self._log_budget_t is not None and t > self._log_budget_t:
            self._log_budget = min(float(GARBAGE_BURST_BYTES),
                                   self._log_budget + (t - self._log_budget_t) * GARBAGE_RATE_BYTES_S)
        if self._log_budget_t is None or t > self._log_budget_t:
            self._log_budget_t = t
        if size > self._log_budget:
            self.stats.device_log_dropped += 1
            self.stats.device_log_dropped_bytes += len(line.text)
            return False
        self._log_budget -= size
        return True

    def _notice(self, text: str, level: int, t: float, **extra: Any) -> None:
        self._device_line(DeviceLine(text, "notice", level, extra={"notice": True, **extra}), t)

    def _write(self, topic: str, schema: str, msg: dict[str, Any], t: float) -> None:
        log_time = max(_log_time(t), self._last_log_time.get(topic, 0))  # non-decreasing per channel
        self._last_log_time[topic] = log_time
        self.writer.mcap.write(topic, schema, msg, log_time_ns=log_time)
        self._dirty = True

    # -- output ----------------------------------------------------------------------------------------
    def flush(self) -> None:
        """End the MCAP chunk and push it to the stream (a crash loses at most what came after)."""
        if self._dirty:
            self.writer.flush()
            if self.output is not None:
                self.output.flush()  # stdout: through its own buffer to the pipe
            self._dirty = False

    def status(self) -> Status:
        """A snapshot for the status line (rates over the last few seconds)."""
        c = self.parser.counters
        rates = self._rates.rates(self.clock() - self.stats.started)
        return Status(
            elapsed_s=self.clock() - self.stats.started, connected=self._connected, rates=rates,
            epochs=dict(self.stats.epochs), anchors=list(self.stats.anchors), dropped=c["dropped"],
            bad_lines=c["bad_lines"], reconnects=self.stats.reconnects, resets=c["resets"],
            time_anomalies=self.stats.time.short(), log_dropped=self.stats.device_log_dropped,
        )

    def finish(self, extra: dict[str, Any] | None = None) -> RecordStats:
        """Write the ``uwb.record`` metadata and close the MCAP (its summary makes the file complete)."""
        if not self._finished:
            self._finished = True
            if not self.stats.stopped:
                self.stats.stopped = self.clock()
            self.writer.mcap.metadata(METADATA_NAME, self.stats.metadata(extra))
            self.writer.finish()
        return self.stats
