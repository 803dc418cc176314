"""Where independent work units run: in this process, in a local process pool (``--jobs N``), or on a Dask
cluster (``--dask ADDRESS``, the optional ``dask`` extra). The one home of that choice.

A work unit is a plain, picklable, module-level function and its arguments (paths, numbers, dataclasses):
the same call gives the same value wherever it runs, so the results (returned in input order, whatever order
the workers finish in) and every file written from them are byte-identical to a sequential run.

A :class:`~uwbcli.errors.UwbError` raised by a unit (a bad file) comes back as the same error, located as it
was (file, line, field): raised, the remaining units cancelled; or, with ``on_error`` (the rule of every
command that takes several logs, docs/many-logs.md: like ``cp`` or ``gzip`` on several files), handed to
``on_error`` in input order while the other units carry on (:func:`run_each` is that rule for the CLI). Any
other exception is a bug and keeps its type.
Local pools start their workers with ``spawn`` (no state inherited from a forked parent, the same on every
platform).
"""

from __future__ import annotations

from collections.abc import Callable, Generator, Sequence
from contextlib import AbstractContextManager, ExitStack
from dataclasses import dataclass
from typing import Any, TypeVar

from uwbcli.errors import UwbError

T = TypeVar("T")
DASK_EXTRA_MESSAGE = "--dask needs the 'dask' extra: pip install 'uwbcli[dask]'"
DASK_CONNECT_TIMEOUT_S = 10.0


@dataclass(frozen=True)
class Workers:
    """How to run work units: ``jobs`` local processes (1: in this process), or the Dask scheduler at
    ``dask`` (``tcp://host:8786``; a ``distributed.Client`` address), which then wins over ``jobs``."""

    jobs: int = 1
    dask: str | None = None

    def __post_init__(self) -> None:
        if self.jobs < 1:
            raise UwbError(f"jobs must be at least 1, got {self.jobs}")
        if self.dask is not None and not self.dask.strip():
            raise UwbError("the Dask scheduler's address is empty (e.g. tcp://host:8786)")

    def path(self, path: str) -> str:
        """``path`` as a work unit must be given it: :func:`absolute` when the units go to a Dask cluster (a
        worker resolves a relative path against its own directory: other files, or none), as given otherwise (a
        local worker shares this directory). :func:`run_each` maps a unit's paths so, and names the input as it
        was given in an error all the same."""
        return absolute(path) if self.dask else path

    def as_given(self, line: str, given: str) -> str:
        """A unit's line (a warning, a summary's log name) that starts with the input as :meth:`path` sent it,
        naming it as it was ``given`` (a Dask run's ``/home/me/logs/a.csv: ...`` is ``logs/a.csv: ...``)."""
        sent = self.path(given)
        return given + line[len(sent):] if sent != given and line.startswith(sent) else line

    def unit(self, unit: tuple[Any, ...], paths: int) -> tuple[Any, ...]:
        """``unit`` as it is sent: its first ``paths`` items (file paths: the input, then any output) by
        :meth:`path`, the rest as they are."""
        return (*map(self.path, unit[:paths]), *unit[paths:]) if self.dask and paths else unit

    @property
    def where(self) -> str:
        """How the units run, for a log line, before their number is known (see :meth:`running`)."""
        if self.dask:
            return f"on the Dask cluster at {self.dask}"
        return "sequentially" if self.jobs == 1 else f"in {self.jobs} local processes"

    def running(self, units: int) -> str:
        """How ``units`` work units run, for a log line: what :func:`run_units` does, not what was asked
        (``--jobs 1024`` on one log runs it in this process; on 3 logs, in a pool of 3)."""
        if self.dask:
            return self.where
        pool = pool_size(self.jobs, units)
        asked = f" (--jobs {self.jobs}, {units} unit{'s' if units != 1 else ''})" if self.jobs > max(pool, 1) else ""
        return ("sequentially" if pool <= 1 else f"in {pool} local processes") + asked


def absolute(path: str) -> str:
    """``path`` as another process in another directory finds it again: absolute; ``-`` (stdin, stdout) stays
    ``-``."""
    import os

    return path if path == "-" else os.path.abspath(path)


def pool_size(jobs: int, units: int) -> int:
    """The local processes ``units`` units get with ``jobs`` asked: one per unit at most; 1 (this process,
    no pool) for one unit or ``jobs`` = 1."""
    return 1 if jobs == 1 or units <= 1 else min(jobs, units)


SEQUENTIAL = Workers()


Context = tuple[Callable[[Any], AbstractContextManager[Any]], Any]  # (enter, value): ``with enter(value):``


def _guarded(fn: Callable[..., T], args: tuple[Any, ...], contexts: Sequence[Context] = ()) -> tuple[str, Any]:
    """Run one unit inside ``contexts``; an expected failure travels back as plain fields (an exception's own
    pickling would drop its location)."""
    try:
        with ExitStack() as stack:
            for enter, value in contexts:
                stack.enter_context(enter(value))
            return "ok", fn(*args)
    except UwbError as err:
        return "error", (err.message, err.source, err.line, err.field)


@dataclass(frozen=True)
class _Unit:
    """``fn`` inside ``contexts``, one picklable callable of a unit's arguments (a Dask task's arguments hold no
    callables, which Dask would take for tasks of their own)."""

    fn: Callable[..., Any]
    contexts: tuple[Context, ...] = ()

    def __call__(self, args: tuple[Any, ...]) -> tuple[str, Any]:
        if _POOL_WORKER is None:
            return _guarded(self.fn, args, self.contexts)
        import signal
        from contextlib import nullcontext

        stop_event, stops = _POOL_WORKER
        if stop_event.is_set():  # the parent was stopped (or failed): a unit not yet begun does not run
            return "stopped", int(signal.SIGINT)
        try:
            with stops.unit() if stops is not None else nullcontext():
                return _guarded(self.fn, args, self.contexts)
        except KeyboardInterrupt as err:  # a stop signal in this worker: told back as plain fields
            return "stopped", int(getattr(err, "signum", signal.SIGINT))


STOPS: Any = None  # how pool workers meet stop signals: a uwbcli.io.stops.PoolStops, set by the CLI
_POOL_WORKER: tuple[Any, Any] | None = None  # in a local pool's worker process: (the stop event, its PoolStops)


def _pool_worker_start(stop: Any, stops: Any) -> None:
    """A local pool worker's initializer: its stop handling (:class:`uwbcli.io.stops.PoolStops`)."""
    global _POOL_WORKER
    if stops is not None:
        stops.start_worker()
    _POOL_WORKER = (stop, stops)


def _stopped(signum: int) -> BaseException:
    return STOPS.stopped(signum) if STOPS is not None else KeyboardInterrupt()


def _unwrap(outcome: tuple[str, Any]) -> Any:
    kind, value = outcome
    if kind == "stopped":  # a worker was stopped (the process group's Ctrl-C, a SIGTERM): this run stops too
        raise _stopped(value)
    if kind == "error":
        message, source, line, field = value
        raise UwbError(message, source=source, line=line, field=field)
    return value


def run_units(fn: Callable[..., T], units: Sequence[tuple[Any, ...]], workers: Workers = SEQUENTIAL,
              on_done: Callable[[int, T], None] | None = None, contexts: Sequence[Context] = (),
              on_error: Callable[[int, UwbError], None] | None = None) -> list[T]:
    """``[fn(*u) for u in units]``, run as ``workers`` says; ``on_done(i, result)`` is called in input order
    as soon as unit ``i`` and every unit before it are done (progress lines come out in a fixed order).

    ``contexts``: ``(enter, value)`` pairs (picklable) that every unit runs inside, ``with enter(value):``:
    the process-wide settings a command put in effect here (e.g. how to read a kind of file), which a worker
    process would not otherwise have.

    ``on_error``: a unit's :class:`~uwbcli.errors.UwbError` goes to ``on_error(i, error)`` (in input order,
    with the ``on_done`` calls) and every other unit still runs; the results then hold only the units that
    succeeded, in input order. Without it, the first error is raised and the other units are cancelled."""
    results: list[T] = []
    outcomes = _outcomes(fn, list(units), workers, tuple(contexts))
    try:
        for i, outcome in enumerate(outcomes):
            try:
                value = _unwrap(outcome)
            except UwbError as err:
                if on_error is None:
                    raise
                on_error(i, err)
                continue
            results.append(value)
            if on_done is not None:
                on_done(i, value)
    except KeyboardInterrupt as err:  # a stop that landed here, between two units: the pool is stopped too
        try:
            outcomes.throw(err)
        except KeyboardInterrupt:
            pass
        raise
    finally:  # any other exit: the pool shut down now (not at exit, or never: orphan workers)
        outcomes.close()
    return results


class Failures:
    """The inputs whose units failed in a :func:`run_each`, in input order (each already written as its own
    ``uwb: error:`` line)."""

    def __init__(self) -> None:
        self.inputs: list[str] = []

    def __bool__(self) -> bool:
        return bool(self.inputs)

    def __len__(self) -> int:
        return len(self.inputs)

    def note(self, total: int) -> str:
        """For a command's closing line: ``""``, or ``"; 1 of 3 failed (b.csv)"``."""
        if not self.inputs:
            return ""
        return f"; {len(self.inputs)} of {total} failed ({', '.join(self.inputs)})"


def run_each(fn: Callable[..., T], units: Sequence[tuple[Any, ...]], inputs: Sequence[str],
             workers: Workers = SEQUENTIAL, on_done: Callable[[int, T], None] | None = None,
             contexts: Sequence[Context] = (), report: Callable[[UwbError], None] | None = None,
             paths: int = 0) -> tuple[list[tuple[int, T]], Failures]:
    """The rule of every command that takes several inputs (docs/many-logs.md), as ``cp``, ``gzip`` or ``xz``
    on several files: every unit runs (unit ``i`` is input ``inputs[i]``); a failed one is one error line
    naming its input (``report(error)``: the CLI writes ``uwb: error: ...``), in input order with the
    ``on_done`` calls, and leaves no output of its own (each unit writes its output atomically). Returns the
    ``(i, result)`` of the units that succeeded and the :class:`Failures`; the command exits 1 at the end when
    there are any (:func:`uwbcli.cli.common.exit_if_failed`). The first ``paths`` items of each unit are file
    paths as the user gave them (the input, then any output), sent as :meth:`Workers.unit` maps them."""
    failures = Failures()
    indices: list[int] = []

    def done(i: int, value: T) -> None:
        indices.append(i)
        if on_done is not None:
            on_done(i, value)

    def failed(i: int, err: UwbError) -> None:
        if err.source is None or err.source == workers.path(inputs[i]):  # the input named as it was given
            err = UwbError(err.message, source=inputs[i], line=err.line, field=err.field)
        elif _another_file(err.source, inputs[i]):  # another file (the truth every log shares): both named
            err = UwbError(str(err), source=inputs[i])
        failures.inputs.append(inputs[i])
        if report is not None:
            report(err)

    results = run_units(fn, [workers.unit(u, paths) for u in units], workers, done, contexts, on_error=failed)
    return list(zip(indices, results)), failures


def _another_file(source: str, given: str) -> bool:
    """Whether an error's ``source`` is a file other than the input ``given`` (the truth every log shares, a
    calibration) that failed it; not another name of the input (a bag's reader names it absolute, ``<stdin>``)."""
    import os

    try:
        return os.path.isfile(source) and not (os.path.exists(given) and os.path.samefile(source, given))
    except (OSError, ValueError):
        return False


def _outcomes(fn: Callable[..., Any], units: list[tuple[Any, ...]], workers: Workers,
              contexts: tuple[Context, ...]) -> Generator[tuple[str, Any], None, None]:
    if not units:
        return
    if workers.dask:
        yield from _dask(fn, units, workers.dask, contexts)
    elif pool_size(workers.jobs, len(units)) == 1:
        for args in units:
            yield _Unit(fn, contexts)(args)
    else:
        yield from _pool(fn, units, pool_size(workers.jobs, len(units)), contexts)


def _pool(fn: Callable[..., Any], units: list[tuple[Any, ...]], jobs: int,
          contexts: tuple[Context, ...]) -> Generator[tuple[str, Any], None, None]:
    import multiprocessing
    import signal
    import threading
    from concurrent.futures import ProcessPoolExecutor

    # the workers (all spawned by the first submits) start ignoring the stop signals (an ignored signal is kept
    # across exec; a signal mask is not): none lands in their start-up; ignored here for those milliseconds too
    main = threading.current_thread() is threading.main_thread()  # signal handlers are set there only
    stops = STOPS.handled() if STOPS is not None and main else None
    handled = stops.signums if stops is not None else []
    context = multiprocessing.get_context("spawn")
    stop = context.Event()  # set on a stop or an error here: a unit not yet begun in a worker does not run
    saved = {s: signal.signal(s, signal.SIG_IGN) for s in handled}
    try:
        pool = ProcessPoolExecutor(max_workers=jobs, mp_context=context, initializer=_pool_worker_start,
                                   initargs=(stop, stops))
        unit = _Unit(fn, contexts)
        futures = [pool.submit(unit, args) for args in units]
    finally:
        for s, handler in saved.items():
            signal.signal(s, handler)
    stopping = False
    try:
        for future in futures:
            yield future.result()
    except KeyboardInterrupt as err:  # a stop (here, or thrown in by run_units): the running units stop too
        stopping = True
        stop.set()
        _signal_workers(pool, int(getattr(err, "signum", signal.SIGINT)))
        raise
    except BaseException:  # an error (or the caller's): no unit not yet begun runs, the running ones finish
        stop.set()
        raise
    finally:
        _shut_down(pool, handled, stopping)


def _shut_down(pool: Any, signums: Sequence[int], stopping: bool) -> None:
    """``pool.shutdown``, waiting for the running units: never cut short by a stop signal, which would leave the
    workers behind, orphans waiting for work. A stop meanwhile (not ``stopping`` already) is passed on to the
    workers and raised here when they are done; the same stop again (``timeout`` sends it to the process and to
    its group) waits on; one a second or more after the first (a second Ctrl-C) kills the workers."""
    import signal
    import time

    since = time.monotonic()
    noted: list[int] = []

    def on_stop(signum: int, frame: Any) -> None:
        if not stopping and not noted:
            _signal_workers(pool, signum)
        elif time.monotonic() - since >= 1.0:
            _signal_workers(pool, signal.SIGKILL)
        noted.append(signum)

    saved = {s: signal.signal(s, on_stop) for s in signums}
    try:
        pool.shutdown(wait=True, cancel_futures=True)
    finally:
        for s, handler in saved.items():
            signal.signal(s, handler)
    if noted and not stopping:
        raise _stopped(noted[0])


def _signal_workers(pool: Any, signum: int) -> None:
    """Send ``signum`` to ``pool``'s worker processes (a stop sent to this process alone reaches them too)."""
    import os

    for process in list((getattr(pool, "_processes", None) or {}).values()):
        try:
            os.kill(process.pid, signum)
        except (OSError, TypeError, AttributeError):  # gone already
            pass


def _dask(fn: Callable[..., Any], units: list[tuple[Any, ...]], address: str,
          contexts: tuple[Context, ...]) -> Generator[tuple[str, Any], None, None]:
    client = dask_client(address)
    try:
        futures = client.map(_Unit(fn, contexts), units, pure=False)
        try:
            for future in futures:
                yield future.result()
        finally:
            client.cancel(futures)
    finally:
        client.close()


def dask_client(address: str) -> Any:
    """A ``distributed.Client`` on the scheduler at ``address`` (one clear error without the extra or without
    a scheduler there)."""
    try:
        from distributed import Client
    except ImportError:
        raise UwbError(DASK_EXTRA_MESSAGE) from None
    try:
        return Client(address, timeout=DASK_CONNECT_TIMEOUT_S, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as err:
        raise UwbError(f"cannot reach a Dask scheduler at {address!r}: {err}") from None

