"""Stop requests (SIGINT, SIGTERM, SIGHUP) that never land in the middle of a write.

:func:`install` (the CLI's entry point calls it) makes each of the three signals raise :class:`Stopped` (a
:class:`KeyboardInterrupt`, so code that handles Ctrl-C handles the others the same way), except inside a
:func:`writing` block: there the signal is noted and raised when the block ends, so an output record (a CSV
row, an MCAP message, the rename of a finished file) is written whole or not at all. A blocked read (stdin,
a queue) is interrupted at once, as before; so is a write stuck on a full pipe, by a second signal.
"""

from __future__ import annotations

import signal
import sys
from types import FrameType
from typing import Any

EXIT_CODES = {signal.SIGINT: 130, signal.SIGTERM: 143, signal.SIGHUP: 129}  # 128 + the signal's number
STOP_SIGNALS = tuple(EXIT_CODES)


class Stopped(KeyboardInterrupt):
    """Raised by a stop signal; ``signum`` says which (SIGINT, SIGTERM or SIGHUP)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum

    @property
    def exit_code(self) -> int:
        return EXIT_CODES.get(signal.Signals(self.signum), 128 + self.signum)


def signal_of(err: BaseException) -> int:
    """The signal behind an interruption: ``Stopped.signum``, else SIGINT (a plain ``KeyboardInterrupt``)."""
    return err.signum if isinstance(err, Stopped) else int(signal.SIGINT)


_received: list[int] = []  # the stop signals received, in order


def received() -> int | None:
    """The first stop signal this process received, or None. An exception that follows one is the stop's doing
    (a signal inside a compiler or a C callback can surface as another error): treat it as the stop."""
    return _received[0] if _received else None


def interruption(err: BaseException) -> int | None:
    """The stop signal ``err`` stands for: a ``KeyboardInterrupt``'s, or any error's after a stop signal."""
    if isinstance(err, KeyboardInterrupt):
        return signal_of(err)
    return received()


class _Writing:
    """The ``with writing():`` block: counts nesting, raises a signal that arrived inside at the end."""

    depth = 0
    pending: int | None = None

    def __enter__(self) -> None:
        _Writing.depth += 1

    def __exit__(self, *exc: Any) -> None:
        _Writing.depth -= 1
        if _Writing.depth == 0 and _Writing.pending is not None:
            signum, _Writing.pending = _Writing.pending, None
            if exc[0] is None:
                raise Stopped(signum)


_WRITING = _Writing()


def writing() -> _Writing:
    """A block no stop signal interrupts (it is raised as :class:`Stopped` when the block ends)."""
    return _WRITING


_COMPILERS = ("/numba/", "/llvmlite/")  # code a raised exception breaks (numba's JIT compiler, its callbacks)
RETRY_S = 0.1
_retry: list[int] = []  # the signal this process sent itself again (see _handler)


def _in_compiler(frame: FrameType | None) -> bool:
    while frame is not None:
        if any(part in frame.f_code.co_filename for part in _COMPILERS):
            return True
        frame = frame.f_back
    return False


def _again(signum: int) -> None:
    """Deliver ``signum`` to this process again in a moment (a stop that landed in a compiler)."""
    import os
    import threading

    def send() -> None:
        _retry.append(signum)
        os.kill(os.getpid(), signum)

    timer = threading.Timer(RETRY_S, send)
    timer.daemon = True
    timer.start()


def _handler(signum: int, frame: FrameType | None) -> None:
    retried = retrying(signum)
    if retried:
        _retry.pop()
    else:
        _received.append(signum)
    first = retried or len(_received) == 1
    if first and _Writing.depth > 0:
        _Writing.pending = signum  # raised when the write is done
        return
    if first and _in_compiler(frame):  # a JIT compile (the first run of a filter): stop once it is out
        _again(signum)
        return
    # outside a write; or a second signal while a write is stuck (a full pipe nobody reads): stop at once
    _Writing.pending = None
    raise Stopped(signum)


def _unraisable(hook: Any) -> Any:
    def quiet(unraisable: Any) -> None:  # a Stopped raised inside a C callback: try again, no traceback
        if isinstance(unraisable.exc_value, Stopped):
            _again(unraisable.exc_value.signum)
            return
        hook(unraisable)
    return quiet


def install() -> None:
    """Make SIGINT, SIGTERM and SIGHUP raise :class:`Stopped` (outside :func:`writing` blocks). A signal the
    process was started ignoring (``nohup``) stays ignored."""
    sys.unraisablehook = _unraisable(sys.unraisablehook)
    for signum in STOP_SIGNALS:
        try:
            if signal.getsignal(signum) is signal.SIG_IGN:
                continue
            signal.signal(signum, _handler)
        except (ValueError, OSError):  # not the main thread, or a platform without the signal
            pass


class PoolStops:
    """How the worker processes of a local pool (``uwbcli.parallel``, which imports nothing from io: the CLI
    hands it one of these) meet the stop signals. A worker starts ignoring them (the pool spawns it so), so a
    Ctrl-C to the process group never lands in its interpreter's start-up ("Fatal Python error:
    init_import_site"); from :meth:`start_worker` on, a stop between units is only noted (no traceback from the
    pool's loop), and inside :meth:`unit` it raises :class:`Stopped` as in the CLI (a write finishes first, the
    unit's output is left as it was, no ``.part``). Only the first stop raises: the parent passes a stop on to
    its workers, and a Ctrl-C to the group reaches them as well."""

    def __init__(self, signums: list[int] | None = None) -> None:
        self.signums = [int(s) for s in (STOP_SIGNALS if signums is None else signums)]
        self._noted: list[int] = []
        self._raising: dict[int, Any] = {}

    def handled(self) -> PoolStops:
        """The stops for a pool started here: the signals this process does not ignore (``nohup``: SIGHUP stays
        ignored in the workers too)."""
        return PoolStops([s for s in self.signums if signal.getsignal(s) is not signal.SIG_IGN])

    def start_worker(self) -> None:
        """In a worker, once: the stop handler, kept for :meth:`unit`; between units a stop is only noted."""
        for signum in self.signums:  # from ignored (as spawned) to the default, so install() takes them
            signal.signal(signum, signal.SIG_DFL)
        install()
        self._raising = {s: self._first(signal.getsignal(s)) for s in self.signums}
        self._set(None)

    def _note(self, signum: int, frame: FrameType | None) -> None:
        self._noted.append(signum)

    def _first(self, handler: Any) -> Any:
        def first(signum: int, frame: FrameType | None) -> None:
            if not retrying(signum):  # not the stop delivered again after a JIT compile
                self._noted.append(signum)
                if len(self._noted) > 1:
                    return
            handler(signum, frame)
        return first

    def _set(self, handlers: dict[int, Any] | None) -> None:
        for signum in self.signums:
            signal.signal(signum, self._note if handlers is None else handlers[signum])

    def unit(self) -> Any:
        """A block (one work unit) a stop signal interrupts; one noted before it starts is raised at once."""
        from contextlib import contextmanager

        @contextmanager
        def block() -> Any:
            if self._noted:
                raise Stopped(self._noted[0])
            self._set(self._raising)
            try:
                yield
            finally:
                self._set(None)
        return block()

    @staticmethod
    def stopped(signum: int) -> Stopped:
        """The exception a stop of a worker (or one during the pool's shut-down) is raised as here."""
        return Stopped(signum)


def retrying(signum: int) -> bool:
    """Whether ``signum``, arriving now, is the one this process sent itself again (:func:`_again`)."""
    return bool(_retry) and _retry[-1] == signum
