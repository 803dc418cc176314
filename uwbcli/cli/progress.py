"""The one home of progress on stderr: a rich bar with ETA on a terminal, plain lines (or nothing) elsewhere.

The stages never import rich: they take a callback ``progress(done, total, line)`` (a unit of work finished:
a method benched, a Monte Carlo run) that :class:`ProgressBar` provides. On a terminal the bar shows
``done/total``, elapsed time and ETA, and is cleared at the end; when stderr is not a terminal the ``line`` of
each step is logged instead (one line per unit, so a log file still says what ran); ``quiet`` silences both.
One long solve (selfcal: ``localize --algo selfcal``, ``calibrate --from-walk``; ``survey``) reports its
weighted parts (:mod:`uwbcli.algorithms.progress`) to :func:`solve_bar`: a percentage, the stage, elapsed time
and ETA on a terminal, nothing elsewhere (:func:`solved_then_rows` until a batch method's first row; work that
reports nothing, ``localize --smooth``, shows a pulsing bar with the elapsed time there).
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, Any, TypeVar

from uwbcli.cli.common import log

if TYPE_CHECKING:
    from uwbcli.algorithms.progress import Progress

T = TypeVar("T")
_END = object()


def on_terminal() -> bool:
    """Whether stderr is a terminal (where a bar may be drawn)."""
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):
        return False


class ProgressBar:
    """``with ProgressBar("uwb bench", quiet) as bar: run(..., progress=bar.update)``.

    ``lines``: off a terminal, log each update's line (else nothing); ``counts``: show ``done/total`` (else a
    percentage: for units that mean nothing to a reader, such as a solve's per mille)."""

    def __init__(self, name: str, quiet: bool = False, *, lines: bool = True, counts: bool = True) -> None:
        self.name = name
        self.quiet = quiet
        self.lines = lines
        self.counts = counts
        self._progress: Any = None
        self._task: Any = None

    def __enter__(self) -> ProgressBar:
        if not self.quiet and on_terminal():
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TaskProgressColumn,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            from uwbcli.cli.common import stderr_console

            done = MofNCompleteColumn() if self.counts else TaskProgressColumn()
            self._progress = Progress(TextColumn("{task.description}"), BarColumn(), done,
                                      TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
                                      console=stderr_console(), transient=True, redirect_stdout=False,
                                      redirect_stderr=False)
            self._progress.start()
            self._task = self._progress.add_task(self.name, total=None)
        return self

    def update(self, done: int, total: int, line: str = "") -> None:
        """The stage's callback: ``done`` of ``total`` units finished; ``line`` says what (logged off a terminal)."""
        if self.quiet:
            return
        if self._progress is not None:
            description = f"{self.name}: {line}" if line else self.name
            self._progress.update(self._task, completed=done, total=total, description=description)
        elif line and self.lines:
            log(f"{self.name}: {line}")

    def __exit__(self, *exc: object) -> None:
        if self._progress is not None:
            self._progress.stop()
            self._progress = None


def solve_bar(name: str, quiet: bool = False) -> ProgressBar:
    """The bar of one long solve: ``with solve_bar("uwb survey", quiet) as bar: survey(..., progress=bar.update)``
    (a percentage, the stage, elapsed time, ETA; nothing off a terminal)."""
    return ProgressBar(name, quiet, lines=False, counts=False)


def solved_then_rows(rows: Callable[[Progress], Iterator[T]], name: str, quiet: bool = False,
                     show: bool = True) -> Iterator[T]:
    """``rows(progress)`` unchanged, with :func:`solve_bar` shown (when ``show``) until the first row arrives:
    a batch method (selfcal) reports its solve to ``progress`` before it yields anything."""
    if not show:
        yield from rows(lambda done, total, line: None)
        return
    with solve_bar(name, quiet) as bar:
        it = rows(bar.update)
        first = next(it, _END)
    if first is _END:
        return
    yield first  # type: ignore[misc]
    yield from it
