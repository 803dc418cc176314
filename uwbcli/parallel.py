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

from collections.abc import Callable, Iterator, Sequence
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
        return _guarded(self.fn, args, self.contexts)


def _unwrap(outcome: tuple[str, Any]) -> Any:
    kind, value = outcome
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
    for i, outcome in enumerate(_outcomes(fn, list(units), workers, tuple(contexts))):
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
             contexts: Sequence[Context] = (), report: Callable[[UwbError], None] | None = None
             ) -> tuple[list[tuple[int, T]], Failures]:
    """The rule of every command that takes several inputs (docs/many-logs.md), as ``cp``, ``gzip`` or ``xz``
    on several files: every unit runs (unit ``i`` is input ``inputs[i]``); a failed one is one error line
    naming its input (``report(error)``: the CLI writes ``uwb: error: ...``), in input order with the
    ``on_done`` calls, and leaves no output of its own (each unit writes its output atomically). Returns the
    ``(i, result)`` of the units that succeeded and the :class:`Failures`; the command exits 1 at the end when
    there are any (:func:`uwbcli.cli.common.exit_if_failed`)."""
    failures = Failures()
    indices: list[int] = []

    def done(i: int, value: T) -> None:
        indices.append(i)
        if on_done is not None:
            on_done(i, value)

    def failed(i: int, err: UwbError) -> None:
        if err.source is None:  # the line names the input whatever the error knew
            err = UwbError(err.message, source=inputs[i], line=err.line, field=err.field)
        failures.inputs.append(inputs[i])
        if report is not None:
            report(err)

    results = run_units(fn, units, workers, done, contexts, on_error=failed)
    return list(zip(indices, results)), failures


def _outcomes(fn: Callable[..., Any], units: list[tuple[Any, ...]], workers: Workers,
              contexts: tuple[Context, ...]) -> Iterator[tuple[str, Any]]:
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
          contexts: tuple[Context, ...]) -> Iterator[tuple[str, Any]]:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    pool = ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn"))
    try:
        unit = _Unit(fn, contexts)
        futures = [pool.submit(unit, args) for args in units]
        for future in futures:
            yield future.result()
    finally:  # an error or Ctrl-C: the units not started are dropped, the running ones finish
        pool.shutdown(wait=True, cancel_futures=True)


def _dask(fn: Callable[..., Any], units: list[tuple[Any, ...]], address: str,
          contexts: tuple[Context, ...]) -> Iterator[tuple[str, Any]]:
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

