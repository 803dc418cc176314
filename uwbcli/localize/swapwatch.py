"""When a run makes the swap test (:mod:`.swapcheck`) and what it does with the verdict: :class:`SwapWatch` runs it
once in a localize run or a bench, on a file's first :data:`SWAP_WINDOW` epochs (no row is written before it),
or, live, on the first :data:`~.swapcheck.SWAP_EPOCHS` epochs with 3 ranges (twice as many while the tag has
hardly moved), however the reader's blocks cut the log; then a swapped pair makes every ``ok`` ``suspect``
(live: from the row of the test's last epoch; the rows before keep their status).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

from uwbcli.algorithms.base import mark_suspect
from uwbcli.localize.swapcheck import SWAP_EPOCHS, SWAP_WINDOW, SWAPPED, SwapResult, ranged_swap_test

if TYPE_CHECKING:
    import numpy as np

    from uwbcli.localize.ranges import PreparedRanges

MIN_EPOCHS = 100  # epochs with 3 ranges or more: fewer are not tested
MAX_ANCHORS = 16  # ranged anchors: a larger site is not tested (its pairs cost O(m^2) fits)


class SwapWatch:
    """The swap test of one run (see the module): fed the ranges of each block in log order (:meth:`feed`), it
    tests once it has enough epochs, and from then on :meth:`statuses` turns ``ok`` into :data:`SWAPPED` when a
    pair looks swapped. ``result``: the test's (None: not made yet, or nothing testable)."""

    def __init__(self, anchor_ids: list[str], anchors_xy: np.ndarray, live: bool = False,
                 horizontal: Callable[[np.ndarray], np.ndarray] | None = None,
                 calibrated: Callable[[int], bool] | None = None) -> None:
        self.anchor_ids, self.anchors_xy = list(anchor_ids), anchors_xy
        self.calibrated = calibrated  # are the log's first n rows calibrated for every channel? (n: to the test's
        # last row: a table lacking a channel that first ranges after it is no ground to doubt the table)
        self.live = live  # False: the first block fed is a file's first chunk (or a whole table): test on it
        self.horizontal = horizontal  # slant ranges fed: their horizontal reduction (RangePreparer.horizontal)
        self.decided = False
        self.result: SwapResult | None = None
        self.warned = False  # the warning was given (new_warning)
        self.late = False  # tested at the end of a live log (finish): every row was written before
        self._rows: list[np.ndarray] = []
        self._count = 0
        self._seen = 0
        self._fed = 0  # rows fed so far
        self.before = 0  # live: the rows before the test's last epoch (they keep their status)
        self._cut = 0  # the row of the block just fed from which the verdict applies (live: the test's last epoch)
        self._need = SWAP_EPOCHS if live else MIN_EPOCHS  # epochs with 3 ranges before the (next) test

    def feed(self, ranges: np.ndarray) -> None:
        """Add a block's ranges in log order (the epochs with 3 ranges or more count) until the test is made:
        live, on the first :data:`SWAP_EPOCHS` of them (again on the first twice as many while the tag has hardly
        moved, up to the window), however the blocks cut the log; else on the first block (a file's first chunk
        or a whole table, up to :data:`SWAP_WINDOW` epochs) when it has :data:`MIN_EPOCHS` of them (the next
        ones otherwise, up to the window). Live, the verdict applies from the row that completed the test's
        epochs (:attr:`before` rows precede it): a reader thread's blocks follow the pipe's timing, and a test
        on a whole block once had a file piped out flag 3 % of the time (0.96-1.31 ratios on one log)."""
        import numpy as np

        self._cut = 0
        if self.decided:
            return
        start, self._fed = self._fed, self._fed + len(ranges)
        ranges = ranges[:max(SWAP_WINDOW - self._seen, 0)]
        if self.horizontal is not None:
            ranges = self.horizontal(ranges)
        self._seen += len(ranges)
        rows_of_usable = np.flatnonzero(np.isfinite(ranges).sum(axis=1) >= 3)  # the block's rows that count
        counted = self._count
        self._rows.append(ranges[rows_of_usable])
        self._count += len(rows_of_usable)
        while not self.decided and (self._count >= self._need or self._seen >= SWAP_WINDOW):
            rows = np.concatenate(self._rows)
            self._rows = [rows]
            take, self._cut = len(rows), 0
            if self.live:  # the test's epochs end at the need-th, in this block; short of it, the window's end
                take = min(self._need, len(rows))  # (or the log's) is the first row every cut of the log has
                self._cut = (int(rows_of_usable[take - counted - 1]) if take == self._need  # not yet: not the
                             else max(len(ranges) - 1, 0))  # last usable row, a block before may have written it
            if take >= MIN_EPOCHS and np.isfinite(rows[:take]).any(axis=0).sum() <= MAX_ANCHORS:
                upto = start + (self._cut + 1 if self.live else len(ranges))  # the log's rows to the test's last
                calibrated = self.calibrated is not None and self.calibrated(upto)
                self.result = ranged_swap_test(self.anchor_ids, self.anchors_xy, rows[:take], calibrated)
            # live, a first spell where the tag hardly moved (untestable): test again on twice the epochs, until
            # the window's are all tested (a first block past the window has more than the first spell)
            self.decided = (self.result is not None or not self.live
                            or (self._seen >= SWAP_WINDOW and take == len(rows)))
            self._need = 2 * take
        if self.decided:
            self._rows = []
            self.before = start + self._cut if self.live else start

    def finish(self) -> None:
        """The end of the log: a live run that never had :data:`SWAP_EPOCHS` epochs tests the ones it had (its
        rows are written already: the warning says so)."""
        if not self.decided and self._count >= MIN_EPOCHS and self.result is None:
            self.late = True
            self._seen = SWAP_WINDOW
            self.feed(self._rows[0][:0])

    @property
    def swapped(self) -> bool:
        return self.result is not None and self.result.flagged

    def statuses(self, status: list[str]) -> list[str]:
        """``status`` (the block just fed) with every ``ok`` made :data:`SWAPPED` when the test found a swapped
        pair (or one that cannot be told from channel biases: :attr:`SwapResult.flagged`); live, in the block that
        decided, from the row that completed the test's epochs on (:meth:`feed`)."""
        import numpy as np

        if not self.swapped:
            return status
        return mark_suspect(list(status), None if not self._cut else np.arange(len(status)) >= self._cut)  # a copy

    def warning(self, source: str | None = None) -> str | None:
        """The warning line when the test found a swapped pair, or one it cannot tell from channel biases (None
        otherwise)."""
        if self.result is None or not self.result.flagged:
            return None
        if self.late:
            return self.result.warning(source, "the rows, written before the test (at the end of the stream: too few "
                                       f"epochs before), keep their status: treat them as {SWAPPED}")
        if self.live and self.before:
            return self.result.warning(source, f"every fix from row {self.before + 1} on is {SWAPPED} (the "
                                       f"{self.before} rows before the test's last epoch keep their status)")
        return self.result.warning(source)

    def new_warning(self, source: str | None = None) -> str | None:
        """:meth:`warning`, once (a live run warns as soon as the test is made; ``warned`` then says so)."""
        line = None if self.warned else self.warning(source)
        self.warned = self.warned or line is not None
        return line


def check_prepared(prepared: PreparedRanges) -> SwapWatch:
    """The swap test on a whole table's prepared ranges (its first :data:`SWAP_WINDOW` epochs, as a file's
    first chunk): what ``uwb bench`` and an offline localize run make once."""
    watch = SwapWatch(prepared.anchor_ids, prepared.anchors_xy,  # calibrated: over the epochs tested, as a file's
                      calibrated=prepared.calibrated_over)  # first chunk (a later channel not)
    watch.feed(prepared.ranges)
    return watch
