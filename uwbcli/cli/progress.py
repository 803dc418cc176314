"""The one home of progress on stderr: a rich bar with ETA on a terminal, plain lines (or nothing) elsewhere.

The stages never import rich: they take a callback ``progress(done, total, line)`` (a unit of work finished:
a method benched, a Monte Carlo run) that :class:`ProgressBar` provides. On a terminal the bar shows
``done/total``, elapsed time and ETA, and is cleared at the end; when stderr is not a terminal the ``line`` of
each step is logged instead (one line per unit, so a log file still says what ran); ``quiet`` silences both.
Work that cannot be counted (one batch solve: selfcal, ``calibrate --from-walk``, ``survey``) gets
:func:`activity`, a spinner with the elapsed time on a terminal and nothing otherwise.
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any, TypeVar

from uwbcli.cli.common import log

T = TypeVar("T")
_END = object()


def on_terminal() -> bool:
    """Whether stderr is a terminal (where a bar may be drawn)."""
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):
        return False


class ProgressBar:
    """``with ProgressBar("uwb bench", quiet) as bar: run(..., progress=bar.update)``."""

    def __init__(self, name: str, quiet: bool = False) -> None:
        self.name = name
        self.quiet = quiet
        self._progress: Any = None
        self._task: Any = None

    def __enter__(self) -> ProgressBar:
        if not self.quiet and on_terminal():
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            from uwbcli.cli.common import stderr_console

            self._progress = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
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
        elif line:
            log(f"{self.name}: {line}")

    def __exit__(self, *exc: object) -> None:
        if self._progress is not None:
            self._progress.stop()
            self._progress = None


@contextmanager
def activity(text: str, quiet: bool = False) -> Iterator[None]:
    """A spinner with the elapsed time on a terminal while one uncountable piece of work runs (cleared after)."""
    if quiet or not on_terminal():
        yield
        return
    from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

    from uwbcli.cli.common import stderr_console

    with Progress(SpinnerColumn(), TextColumn("{task.description}"), TimeElapsedColumn(), console=stderr_console(),
                  transient=True, redirect_stdout=False, redirect_stderr=False) as progress:  # stdout carries data
        progress.add_task(text, total=None)
        yield


def first_then_rest(rows: Iterator[T], text: str, quiet: bool = False, show: bool = True) -> Iterator[T]:
    """``rows`` unchanged, with :func:`activity` shown (when ``show``) until the first one arrives: what a
    batch method (selfcal, ``--smooth``) computes before it yields anything."""
    if show:
        with activity(text, quiet):
            first = next(rows, _END)
        if first is _END:
            return
        yield first  # type: ignore[misc]
    yield from rows
