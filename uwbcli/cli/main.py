"""The ``uwb`` command: a click group whose subcommands are imported only when run (``uwb --help`` stays fast).

Exit codes: 0 success (also when the reader of stdout went away: ``uwb ... | head``), 1 an expected failure
(one line on stderr, no traceback), 2 a usage error, 3 a ``--fail-above`` gate tripped (``uwb bench``),
130 / 143 / 129 stopped by SIGINT / SIGTERM / SIGHUP (``uwb record`` stops cleanly on them and exits 0).
"""

from __future__ import annotations

import atexit
import gc
import importlib
import io
import os
import signal
import sys
import threading
from typing import Any

# The cycle collector's first generation runs every this many new containers (Python's default: 700). Imports
# make containers by the ten thousand; at 700 a short run spent 3-4 % of its time collecting nothing
# (docs/performance.md, "Start-up"); cycles are still collected, 100,000 containers later at most. Set here,
# before click's import (8 M instructions of collections at 700: 5 % of `uwb --help`), not in main().
GC_YOUNG_THRESHOLD = 100_000
gc.set_threshold(GC_YOUNG_THRESHOLD, *gc.get_threshold()[1:])

import click  # noqa: E402

from uwbcli import __version__  # noqa: E402
from uwbcli.errors import CLOSED_STDOUT, UwbError, one_line, reader_left  # noqa: E402

_HELP_AS_ERROR = getattr(click.exceptions, "NoArgsIsHelpError", ())  # click >= 8.2: `uwb` alone, its help a usage
# error's message

# name -> (module under uwbcli.cli, one-line description). Order is the pipeline's.
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "record": ("record", "Record a board over a serial port (or a capture file) to an MCAP range log."),
    "calibrate": ("calibrate", "Fit each channel's scale-factor error and bias at surveyed points (Eq. 3-4)."),
    "localize": ("localize", "Estimate positions from a range log with one of the methods (CSV or MCAP)."),
    "bench": ("bench", "Run every method on a log: accuracy against truth, time per epoch, plots."),
    "simulate": ("simulate", "Write a simulated site, range log and truth (the paper's scenario by default)."),
    "survey": ("survey", "Estimate anchor positions from anchor-anchor ranges and walks -> a site file."),
    "plan": ("plan", "Map the position Cramer-Rao bound over a room for a site's anchors; what-if, suggestions."),
    "convert": ("convert", "Convert a range log between CSV and MCAP, losslessly."),
    "doctor": ("doctor", "Check a range log against its site: stale ranges, gaps, swapped anchors, outliers, NLOS."),
    "info": ("info", "Summarise a range log: tags, anchors, epochs, rate, gaps, device counters."),
    "methods": ("methods", "List the localization methods with their tuning and defaults."),
}

EPILOG = """\b
A whole pipeline:
  uwb simulate --out-dir demo
  uwb localize demo/walk.mcap --site demo/site.json --algo ckf-c -o track.csv
  uwb bench demo/walk.mcap --site demo/site.json --truth demo/truth.csv
\b
Live, behind a board:
  uwb record --port /dev/ttyACM0 -o - | uwb localize - --site site.json --algo ekf-c

Data goes to stdout, progress and logs to stderr; '-' means stdin or stdout.
Exit codes: 0 ok, 1 bad input or failure, 2 usage error, 3 a --fail-above gate tripped,
130/143/129 stopped by SIGINT/SIGTERM/SIGHUP (what was written so far is kept; `uwb record` stops
cleanly on them: 0).
"""


class _BrokenPipe(Exception):
    """stdout's reader went away (EPIPE), carried past click (which would exit 1 on it)."""


class _Interrupted(Exception):
    """A stop signal, carried past click (which would turn it into ``Abort`` and print a blank line)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum



def _recorded(command: click.Command) -> click.Command:
    """The command, remembering its parsed options for the ``uwb`` metadata of the files it writes
    (:mod:`uwbcli.io.provenance`) and its ``--force`` (:mod:`uwbcli.io.recording_guard`)."""
    callback = command.callback
    if callback is None or getattr(command, "_uwb_recorded", False):
        return command

    def run(*args: object, **options: object) -> object:
        from uwbcli.io.provenance import set_run
        from uwbcli.io.recording_guard import set_force

        set_run(command.name or "", options)
        set_force(bool(options["force"]) if "force" in options else None)  # may it replace a recording
        return callback(*args, **options)

    command.callback = run
    command._uwb_recorded = True  # type: ignore[attr-defined]
    return command


def help_width() -> int:
    """The width click's help formatter picks when none is given (``max(min(columns, 80) - 2, 50)``, the columns
    from ``COLUMNS`` or the terminal, else 80), found without its ``shutil.get_terminal_size``: importing shutil
    (bz2 and lzma with it) was 7 M instructions, 4 % of `uwb --help`."""
    if click.formatting.FORCED_WIDTH is not None:
        return click.formatting.FORCED_WIDTH
    try:
        columns = int(os.environ.get("COLUMNS", ""))
    except ValueError:
        columns = 0
    if columns <= 0:
        try:
            columns = os.get_terminal_size(sys.__stdout__.fileno()).columns  # type: ignore[union-attr]
        except (AttributeError, ValueError, OSError):
            columns = 0
    return max(min(columns or 80, 80) - 2, 50)


class LazyGroup(click.Group):
    """Lists subcommands from :data:`SUBCOMMANDS` and imports a subcommand's module only to run it."""

    def make_context(self, info_name: str | None, args: list[str], parent: click.Context | None = None,
                     **extra: Any) -> click.Context:
        extra.setdefault("terminal_width", help_width())  # the subcommands' contexts inherit it
        return super().make_context(info_name, args, parent, **extra)

    def list_commands(self, ctx: click.Context) -> list[str]:
        return list(SUBCOMMANDS)

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        entry = SUBCOMMANDS.get(cmd_name)
        if entry is None:
            return None
        module = importlib.import_module(f"uwbcli.cli.{entry[0]}")
        return _recorded(module.command)

    def invoke(self, ctx: click.Context) -> object:
        from uwbcli.io.stops import interruption

        try:
            return super().invoke(ctx)
        except KeyboardInterrupt as err:  # Ctrl-C, or SIGTERM / SIGHUP raised as Stopped
            raise _Interrupted(interruption(err) or signal.SIGINT) from None
        except OSError as err:
            if reader_left(err):
                raise _BrokenPipe() from None
            from uwbcli.io.diskfull import out_of_space, out_of_space_error  # a full disk (stdout, in place): one line

            if out_of_space(err):
                raise out_of_space_error(err, err.filename, kept=False) from None
            if interruption(err) is not None:
                raise _Interrupted(interruption(err) or signal.SIGINT) from None
            raise
        except Exception as err:  # a stop signal inside a compiler or C callback surfaces as another error
            if isinstance(err, (UwbError, click.ClickException, click.exceptions.Exit)) or interruption(err) is None:
                raise
            raise _Interrupted(interruption(err) or signal.SIGINT) from None

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        rows = [(name, help_text) for name, (_, help_text) in SUBCOMMANDS.items()]
        with formatter.section("Commands"):
            formatter.write_dl(rows)


@click.group(cls=LazyGroup, epilog=EPILOG, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, "-V", "--version", prog_name="uwb", message="%(prog)s %(version)s")
def cli() -> None:
    """uwb: IR-UWB indoor localization from two-way-ranging logs (EVK1000/TREK1000, DWM1001).

    Record ranges, calibrate each tag-anchor channel, localize with the methods compared by Cho et al.
    (2017) and better ones, and benchmark them against truth.
    """


# BLAS / OpenMP pools numpy and scipy size when they load: one thread by default (the linear algebra here is
# small or sparse: threads only spin, and parallel uwb processes fight over the cores); the user's own setting
# of any of these, or UWB_THREADS=N, wins (docs/performance.md, "Threads")
THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS",
                    "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS")


def one_blas_thread(environ: dict[str, str] | os._Environ[str] = os.environ) -> None:
    """Set :data:`THREAD_VARIABLES` to ``UWB_THREADS`` (default 1) unless the environment sets one of them
    already (then the user's choice stands, whole); before numpy loads (``uwb``'s entry point does it first)."""
    if any(environ.get(name) for name in THREAD_VARIABLES):
        return
    threads = environ.get("UWB_THREADS", "").strip()
    value = threads if threads.isdigit() and int(threads) > 0 else "1"
    for name in THREAD_VARIABLES:
        environ[name] = value


def main(argv: list[str] | None = None) -> None:
    """Entry point: one line and exit 1 for expected failures; quiet exit 0 on a broken pipe; 128 + N on a stop
    signal N (SIGINT, SIGTERM, SIGHUP raise where it is safe: :mod:`uwbcli.io.stops`)."""
    from uwbcli.io.stops import EXIT_CODES, install, signal_of

    one_blas_thread()
    _reopen_closed_std_streams()
    install()
    try:
        rc = cli.main(args=argv, prog_name="uwb", standalone_mode=False)
    except UwbError as err:
        click.echo(f"uwb: error: {err}", err=True)
        _exit(err.exit_code)
    except click.exceptions.Exit as exc:
        _exit(exc.exit_code)
    except click.ClickException as exc:
        if not isinstance(exc, _HELP_AS_ERROR):  # the help text of a bare `uwb` keeps its lines
            message = one_line(_choices_inline(exc.format_message()))  # an option's value in it: one line, no escape
            exc.format_message = lambda: message  # type: ignore[method-assign]
        exc.show()
        _exit(exc.exit_code)
    except _Interrupted as exc:
        _exit(_interrupted(exc.signum, EXIT_CODES))
    except (click.exceptions.Abort, KeyboardInterrupt) as exc:  # during option parsing
        cause = exc.__cause__ if isinstance(exc, click.exceptions.Abort) else exc
        _exit(_interrupted(signal_of(cause) if cause is not None else signal.SIGINT, EXIT_CODES))
    except (_BrokenPipe, BrokenPipeError):
        _quiet_broken_pipe()
    _exit(rc if isinstance(rc, int) else 0)


def _choices_inline(message: str) -> str:
    """click lists a missing choice option's values one a line ("Choose from:\\n\\tils,\\n\\tds"), which
    :func:`one_line` would show as literal ``\\n\\t``: the list on the line instead ("Choose from: ils, ds")."""
    at = message.find("Choose from:\n\t")
    return message if at < 0 else message[:at] + message[at:].replace("\n\t", " ")


def _reopen_closed_std_streams() -> None:
    """A standard stream the caller closed (``>&-``, ``2>&-``, ``<&-``) is the null device: Python leaves it None,
    and every command was a traceback (even ``localize -o FILE``, which writes nothing to stdout). Writing data to
    a closed stdout is an error (:class:`_ClosedStdout`: the data would be lost, as ``cat FILE >&-`` says too);
    the descriptor still holds the null device, so no file opened later takes it."""
    for fd, name, mode in ((0, "stdin", "r"), (1, "stdout", "w"), (2, "stderr", "w")):
        if getattr(sys, name) is None:
            try:
                null = os.open(os.devnull, os.O_RDWR)  # the lowest free descriptor: ``fd`` itself, if below
                if null != fd:
                    os.dup2(null, fd)
                    os.close(null)
                stream = open(fd, mode, closefd=False) if fd != 1 else _closed_stdout()  # noqa: SIM115
                setattr(sys, name, stream)
            except OSError:
                pass


class _ClosedStdout(io.RawIOBase):
    """The standard output the caller closed: the first byte written to it is :class:`UwbError` (exit 1)."""

    def writable(self) -> bool:
        return True

    def write(self, data: Any) -> int:
        raise UwbError(CLOSED_STDOUT)


def _closed_stdout() -> Any:
    stream: Any = io.TextIOWrapper(_ClosedStdout(), encoding="utf-8", write_through=True)
    stream.closed_by_caller = True  # io.streams: /dev/stdout is no way round it
    return stream


def _interrupted(signum: int, codes: dict) -> int:
    name = signal.Signals(signum).name
    try:
        click.echo(f"uwb: interrupted ({name})", err=True)
    except OSError:
        pass
    return int(codes.get(signal.Signals(signum), 128 + signum))


def _exit(code: int) -> None:
    """Exit with ``code``. With a thread still running (the reader of a live stdin, blocked in a read that holds
    stdin's lock) the interpreter's shutdown would abort (``_enter_buffered_busy``): flush and leave at once.
    So too when nothing is left to run at exit (:func:`_nothing_at_exit`, after :func:`_run_numba_exit_functions`):
    the interpreter's shutdown (freeing every module, a last garbage collection) took 7-10 % of a short run, for
    nothing."""
    scratch = sys.modules.get("uwbcli.io.scratch")  # loaded only by a run that made a scratch directory
    if scratch is not None:
        scratch.remove_all()  # a reader stopped early (``| head``, a signal) never reached its own removal
    at_once = threading.active_count() > 1
    if not at_once and _ends_here():
        _run_numba_exit_functions()
        at_once = _nothing_at_exit()
    if at_once:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):
                if stream is sys.stdout:
                    _stdout_to_devnull()
        os._exit(code)
    sys.exit(code)


def _ends_here() -> bool:
    """True when ``uwb`` is this process (the console script or ``python -m``, not a caller in its own Python),
    outside development mode (its ResourceWarnings come at shutdown), and CPython's atexit and threading hooks
    are what this code knows (a pool's join registered with threading's own atexit keeps the shutdown)."""
    entry = sys.modules.get("__main__")
    if getattr(entry, "main", None) is not main or sys.flags.dev_mode:
        return False
    return getattr(atexit, "_ncallbacks", None) is not None and not getattr(threading, "_threading_atexits", True)


def _run_numba_exit_functions() -> None:
    """With numba loaded (the JIT's compiled filters), no tracer or profiler on, run the atexit functions now, as
    the shutdown runs them first (numba registers five: llvmlite's and numba's shutdown flags, logging's flush, a
    finalizer, colorama's reset), so that the rest of the shutdown, which with numba and LLVM loaded cost 0.3-0.4 s
    of CPU, can be skipped (if :func:`_nothing_at_exit` then says nothing else is registered)."""
    run = getattr(atexit, "_run_exitfuncs", None)  # what the shutdown calls to run (and clear) them
    if run is not None and "numba" in sys.modules and sys.gettrace() is None and sys.getprofile() is None:
        run()


def _nothing_at_exit() -> bool:
    """True when no exit handler is registered (an atexit function, a ``weakref.finalize``, a coverage or
    profiler hook): ending the process without the interpreter's shutdown then leaves nothing undone (every
    output is closed by now). Call it only where :func:`_ends_here`."""
    return atexit._ncallbacks() == 0  # CPython's count of atexit functions


def _stdout_to_devnull() -> None:
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


def _quiet_broken_pipe() -> None:
    """Downstream closed (``uwb ... | head``): stop quietly, as Unix tools do (exit 0)."""
    _stdout_to_devnull()
    _exit(0)


if __name__ == "__main__":
    main()
