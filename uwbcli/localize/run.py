"""The localize stage's entry point, :class:`LocalizeRun`: a range log in, one track row per epoch out (as blocks:
a chunk's rows as column arrays, :meth:`LocalizeRun.blocks`; or one dict a row, :meth:`LocalizeRun.rows`), and
a :class:`LocalizeSummary` (epochs, tags, fixes, missing calibration channels, the log's time anomalies) the
library fills. A log with no epochs, or a calibration table that matches none of its channels, is a
:class:`~uwbcli.errors.UwbError` raised after the last row, so that the CLI's atomic output keeps no track.

Three ways through a log, the same rows each way (each tag's estimator carries on from one chunk to the next):

- ``"chunked"`` (a file): the log's range chunks (:func:`~uwbcli.io.rangelog.read_range_chunks`, 4096 epochs)
  one at a time through each tag's vectorised ``run`` (:func:`localize_block`), its time checked per chunk;
  memory is bounded by the chunk, not the log;
- ``"live"`` (a pipe in or out): a reader thread parses epochs into a queue and each round takes every epoch
  parsed so far as one block (:func:`blocks_as_available`): a live epoch is written at once, a file in chunks;
- ``"offline"`` (``smooth``, or a batch method such as selfcal): the whole log is read first, then
  :func:`~uwbcli.localize.batch.localize_table`.

:class:`Localizer` is the streaming core (:mod:`.localizer`: one estimator per tag, created at the tag's first
epoch); :func:`localize_epochs` gives its rows one epoch at a time.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from itertools import chain
from typing import TYPE_CHECKING, Any

import numpy as np

from uwbcli.algorithms import Tuning
from uwbcli.algorithms.progress import Progress
from uwbcli.io.timecheck import TimeCheck
from uwbcli.io.track import block_rows
from uwbcli.localize.batch import localize_table
from uwbcli.localize.localizer import CHUNK, Localizer, localize_block, localize_chunks, localize_epochs
from uwbcli.localize.methods import check_smooth, method_class
from uwbcli.localize.ranges import SMALL_SITE, estimator_anchors
from uwbcli.localize.summary import LocalizeSummary, Mode, summary_notes
from uwbcli.model import Epoch, RangeTable, Site, Track

if TYPE_CHECKING:
    from uwbcli.model import CalibrationTable

__all__ = ["CHUNK", "LocalizeRun", "LocalizeSummary", "Localizer", "Mode", "blocks_as_available", "localize_block",
           "localize_chunks", "localize_epochs", "localize_as_available"]
class _ReaderFailed:
    def __init__(self, error: BaseException) -> None:
        self.error = error


_END = object()


def _tapped(epochs: Iterable[Epoch], hook: Callable[[Epoch], None]) -> Iterator[Epoch]:
    for epoch in epochs:
        hook(epoch)
        yield epoch


def localize_as_available(epochs: Iterable[Epoch], loc: Localizer, max_chunk: int = CHUNK
                          ) -> Iterator[dict[str, Any]]:
    """The rows of :func:`blocks_as_available`, in input order."""
    for block in blocks_as_available(epochs, loc, max_chunk):
        yield from block_rows(block)


def blocks_as_available(epochs: Iterable[Epoch], loc: Localizer, max_chunk: int = CHUNK,
                        time: TimeCheck | None = None) -> Iterator[dict[str, Any]]:
    """Track blocks in input order for a stream (stdin): a reader thread parses epochs into a queue, and each
    round takes every epoch parsed so far (up to ``max_chunk``) as one block (:func:`localize_block`, its time
    checked by ``time``). A live board's epoch is thus localized and written as soon as it arrives, while a
    whole file piped in goes in chunks, vectorised; the rows are the same either way (each tag's estimator
    carries on across chunks). An error while reading comes after the blocks of every epoch read before it."""
    import queue
    import signal
    import threading

    from uwbcli.io.stops import STOP_SIGNALS

    pending: queue.Queue[Any] = queue.Queue(maxsize=4 * max_chunk)

    def read() -> None:
        # the stop signals go to the consumer only: taken by this thread (blocked in a read, which Python retries
        # after EINTR outside the main thread) a stop would wake neither thread while no input comes
        if hasattr(signal, "pthread_sigmask"):
            signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
        try:
            for epoch in epochs:
                pending.put(epoch)
        except BaseException as err:  # handed to the consumer, which raises it in its own thread
            pending.put(_ReaderFailed(err))
        else:
            pending.put(_END)

    threading.Thread(target=read, name="uwb-reader", daemon=True).start()
    while True:
        while True:  # a wait with a timeout: a stop signal another thread took (foxglove-sdk's, rich's) still
            try:  # reaches this thread's handler within 0.2 s (an untimed wait is woken only by its own)
                item = pending.get(timeout=0.2)
                break
            except queue.Empty:
                continue
        block: list[Epoch] = []
        while isinstance(item, Epoch):
            block.append(item)
            if len(block) >= max_chunk:
                item = None
                break
            try:
                item = pending.get_nowait()
            except queue.Empty:
                item = None
        if block:
            table = RangeTable.from_epochs(block)
            if time is not None:
                time.steps(table.t, table.tags, table.seq)
            yield localize_block(table, loc)
        if isinstance(item, _ReaderFailed):
            raise item.error
        if item is _END:
            return


class LocalizeRun:
    """One ``uwb localize`` run: ``rows(log)`` yields the track rows (dicts with :attr:`columns`), each as soon
    as it is done (``"offline"``: once the whole log is read); :attr:`summary` says what was done so far.

    ``streaming``: the log comes from, or the rows go to, a pipe, so that rows should come out as epochs arrive
    (mode ``"live"``; a file is ``"chunked"``). Smoothing and batch methods are ``"offline"`` either way. Every
    check (method, smoothing, tag height) is made here, before any row.
    """

    def __init__(self, site: Site, method: str, tuning: Tuning | None = None,
                 calibration: CalibrationTable | None = None, tag_height: float | None = None,
                 smooth: bool = False, streaming: bool = False) -> None:
        method_class(method)
        check_smooth(method, smooth)
        self._site, self._tuning, self._calibration, self._tag_height = site, tuning, calibration, tag_height
        self._loc = Localizer(site, method, tuning, calibration, tag_height, history=False)  # flat memory
        if tuning is not None and tuning.solve_z:  # refuse coplanar anchors before any row
            prep = self._loc.prepare
            probe = self._loc.cls(prep.anchors_xy, tuning, prep.anchor_ids, anchor_dz=prep.anchor_dz)
            if hasattr(probe, "range_model"):
                probe.range_model()
        offline = smooth or method_class(method).family == "batch"  # smoothing and selfcal need the whole log
        self.mode: Mode = "offline" if offline else "live" if streaming else "chunked"
        self._track: Track | None = None
        self._most_ranges = 0  # the most ranges an epoch of the offline table had
        self._reported = 0
        self._info: Any = None
        self._time = TimeCheck()
        self._check_swaps = (tuning or Tuning()).integrity.swap_check  # swapcheck.py, by the localizer or the table
        self._summary = LocalizeSummary(method, smooth, self.mode)
        from uwbcli.io.site import geometry_warnings

        self._site_notes = geometry_warnings(site)  # collinear or coincident anchors: warned with the summary

    @property
    def columns(self) -> list[str]:
        return self._loc.columns

    @property
    def _log_source(self) -> str | None:
        """The log's name, for a line about it (None before a log is read)."""
        return self._info.source if self._info is not None else None

    @property
    def tag_height(self) -> float | None:
        """The tag height the ranges are reduced with (None on a 2D site)."""
        return self._loc.prepare.tag_height

    def rows(self, log_path: str, on_epoch: Callable[[Epoch], None] | None = None,
             progress: Progress | None = None) -> Iterator[dict[str, Any]]:
        """The rows of :meth:`blocks`, one at a time (dicts with :attr:`columns`), in input order."""
        for block in self.blocks(log_path, on_epoch, progress):
            yield from block_rows(block)

    def blocks(self, log_path: str, on_epoch: Callable[[Epoch], None] | None = None,
               progress: Progress | None = None) -> Iterator[dict[str, Any]]:
        """The track of the range log ``log_path`` (MCAP or CSV, a path or ``-``) as blocks, in input order: dicts
        of the :attr:`columns`, ``t`` a float array, ``tag`` and ``status`` lists, every other column a float
        array (NaN = none). ``"chunked"``: a block per range chunk (:func:`~uwbcli.io.rangelog.read_range_chunks`);
        ``"live"``: the epochs of the pipe that have arrived; ``"offline"``: one block once the whole log is
        read. ``on_epoch`` sees each epoch as it is read (the live view's ranges; live, from the reader thread);
        ``progress``: a batch method's ``(done, total, stage)`` while it solves, before the block."""
        from uwbcli.io.rangelog import RangeLogInfo, epoch_chunks, read_range_chunks, read_range_log, require_epochs

        info = self._info = RangeLogInfo(log_path)
        if self.mode == "chunked" and on_epoch is None:
            tables = require_epochs(read_range_chunks(log_path, info, CHUNK), info)
            first = next(tables, None)  # the CSV header is read: its anchor columns are known
            if first is None:
                return
            loc = self._chosen_localizer(log_path)
            for table in chain([first], tables):
                self._time.steps(table.t, table.tags, table.seq)
                yield localize_block(table, loc)
            loc.prepare.check_calibration()  # a table for another tag or site: an error, the output not kept
            return
        epochs = require_epochs(read_range_log(log_path, info), info)
        if on_epoch is not None:
            epochs = _tapped(epochs, on_epoch)
        if self.mode == "offline":
            table = RangeTable.from_epochs(self._time.observe(epochs))  # streamed: no list of Epochs
            self._most_ranges = int(np.isfinite(table.ranges).sum(axis=1).max(initial=0))
            track = self._track = localize_table(table, self._site, self._loc.method, self._tuning,
                                                 self._calibration, self._tag_height, smooth=self._summary.smooth,
                                                 progress=progress, source=info.source)
            if len(track):
                yield {c: track.data[c] for c in track.columns}
            return
        epochs = iter(epochs)
        first_epoch = next(epochs, None)  # the CSV header is read: its anchor columns are known
        if first_epoch is None:
            return
        loc = self._chosen_localizer(log_path)
        epochs = chain([first_epoch], epochs)
        if self.mode == "live":
            yield from blocks_as_available(epochs, loc, time=self._time)
        else:
            for table in epoch_chunks(epochs, CHUNK):
                self._time.steps(table.t, table.tags, table.seq)
                yield localize_block(table, loc)
        if loc.swap is not None:  # a live log shorter than the swap test waits for: tested at its end
            loc.swap.finish()
        loc.prepare.check_calibration()

    def _chosen_localizer(self, log_path: str) -> Localizer:
        """The run's localizer, over the anchors :meth:`_stream_anchors` chooses (cost follows the anchors that
        ranged; the rows are the same: ranges.py)."""
        chosen = self._stream_anchors(log_path)
        if chosen is not None:
            loc = self._loc
            self._loc = Localizer(self._site, loc.method, self._tuning, self._calibration, self._tag_height,
                                  history=False, anchors=chosen)
        self._loc.prepare.source = self._log_source  # an error names the log
        if self._check_swaps:
            from uwbcli.localize.swapwatch import SwapWatch

            prep = self._loc.prepare
            self._loc.swap = SwapWatch(prep.anchor_ids, prep.anchors_xy, live=self.mode == "live",
                                       horizontal=prep.horizontal if self._loc.cls.slant_ranges else None,
                                       calibrated=prep.calibrated_over)
        return self._loc

    def _stream_anchors(self, log_path: str) -> tuple[list[str], str] | None:
        """The anchors the chunked and live paths build estimators over: the CSV header's anchor columns
        (known before the first row), or, for an MCAP file, the anchors with a range in a first pass over it;
        an MCAP on stdin that is a file (``< log.mcap``) is read a first time through its own descriptor; an MCAP
        piped on stdin (or a first pass that fails) takes the whole site. None: the whole site."""
        site = self._site
        cls = self._loc.cls
        if len(site.anchors) <= SMALL_SITE or cls.family == "batch" or (self._tuning is not None
                                                                         and self._tuning.solve_z):
            return None
        info = self._info
        if info is not None and info.format == "csv":
            ranged: set[str] = set(info.anchors)
        else:
            from uwbcli.errors import UwbError
            from uwbcli.io.rangelog import read_range_log
            from uwbcli.io.streams import reread_path

            first_pass = reread_path(log_path)
            if first_pass is None:  # a pipe, a FIFO, <(...): it can be read once only
                return None
            ranged = set()
            try:
                for epoch in read_range_log(first_pass):
                    ranged.update(epoch.ranges)
            except (UwbError, OSError):
                return None
        return estimator_anchors(site.anchor_ids, site.anchor_xy(), ranged)

    @property
    def summary(self) -> LocalizeSummary:
        s = self._summary
        if self._track is not None:
            track = self._track
            s.epochs, s.tags = len(track), list(dict.fromkeys(track.data["tag"]))
            s.fixes = int(np.isfinite(track.data["x"]).sum())
            s.statuses = {}
            for status in track.data["status"]:
                s.statuses[status] = s.statuses.get(status, 0) + 1
            s.missing_channels = list(track.missing_channels)
            s.notes = list(track.notes)
        else:
            s.epochs, s.tags, s.fixes = self._loc.count, list(self._loc.tags), self._loc.fixes
            s.statuses = dict(self._loc.statuses)
            s.missing_channels, s.notes = self._loc.missing_channels, list(self._loc.prepare.notes)
            swap = self._loc.swap
            if swap is not None and not swap.warned:  # a live run warned as soon as the test was made
                s.notes += [line for line in [swap.warning(self._log_source)] if line]
        if self._info is not None:
            s.source, s.truncated = self._info.source, bool(self._info.mcap.truncated)
            s.damage = self._info.damage_warnings()
        most = self._loc.prepare.most_ranges if self._track is None else self._most_ranges
        s.notes = summary_notes(self._site_notes, s.notes, s.statuses, most)
        s.time_warnings = self._time.warnings()
        return s

    def new_swap_warning(self) -> str | None:
        """The swap test's warning (swapcheck.py), once, as soon as it found a swapped pair (live: mid-run)."""
        swap = self._loc.swap
        return swap.new_warning(self._log_source) if swap else None

    def new_missing_channels(self) -> list[tuple[str, str]]:
        """Channels found missing from the calibration table since the last call (warn once each)."""
        if self._track is None:
            return self._loc.new_missing_channels()
        new = self._track.missing_channels[self._reported:]
        self._reported += len(new)
        return new
