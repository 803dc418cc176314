"""``njit``: compile a numeric kernel with numba when it is installed and a run is long enough to pay for it,
else keep the plain Python function.

The filters' predict and update steps are written once, as the equations on small float64 arrays
(cv_model.py, ekf.py, ckf.py, linalg.py, smoother.py). ``@njit`` registers a kernel and returns the plain
function: the very same code runs as Python on numpy, and importing a filter imports neither numba nor scipy.
:func:`compile_kernels` (called by :func:`note_epochs` once a process has run ``MIN_EPOCHS`` filter epochs,
``UWB_JIT_MIN_EPOCHS`` to change it) imports numba, compiles every registered kernel (``cache=True``: the
machine code is kept in numba's cache, next to the sources or in the user cache dir, so later processes load
it) and rebinds each kernel's name in every ``uwbcli`` module to its compiled version, so Python callers and
compiled kernels alike call compiled code from then on. Loading numba and the cached kernels costs about
0.6-0.8 s of CPU (benchmarks/kernels.py --only load: numba, LLVM and scipy.linalg, which numba's BLAS check
imports, are 90 % of it; the two kernels a filter run calls, 5-10 %), more than a log shorter than one chunk
of 4096 epochs takes on the plain path (150-300 us an epoch), so such a run stays plain.
Kernels are compiled with ``inline="always"``: a kernel's kernel callees are inlined into it in numba's IR,
so the loops Python calls (``ekf_track``, ``ckf_track``, ``rts_pass``) are one function each (2-3 us an
epoch became about 2 us; a first compile takes longer, once: the cache keeps it).
numba keys a cached kernel on its own source file only, so a kernel that inlines one from another module
(ekf_track: epochs.py, cv_model.py, linalg.py) would load stale machine code after that module changed: here
every kernel's cache entry is keyed on a hash of the sources of every module in this package (where the
kernels and their callees live) and of its own file instead (``exports.sources_stamp``), so an edit
invalidates what it can have changed and nothing is deleted by hand.
The kernels Python calls (``exports.EXPORTS``, with their signatures) are also built, from the same functions
with the same options, into one extension module ahead of time (aot.py: numba's AOT compiler, once, about a
minute of CPU, into the user cache dir, ``exports.kernels_dir``; named after a hash of the same sources, numba's
and numpy's versions, the Python ABI and the CPU, ``exports.kernels_name``). Where it exists, a run binds it
from ``AOT_MIN_EPOCHS`` epochs on (``UWB_AOT_MIN_EPOCHS``; :func:`load_kernels`): loading it takes a few ms
and imports no numba, so all but the shortest runs run compiled code, the JIT's bit for bit. A run that
reaches ``MIN_EPOCHS`` without it builds it first (:func:`build_kernels`; ``python -m uwbcli.algorithms.aot``
builds it ahead); if that fails (no C compiler, numba's AOT gone) it says so in one line on stderr and
compiles with the JIT as before. ``UWB_NO_AOT=1``: the JIT only, as before.
Without numba, or with ``UWB_NO_JIT=1``, everything stays plain. A compiled kernel keeps its Python function as
``.py_func``; both paths give the same tracks to 1e-9 (tests/algorithms/test_jit.py).
"""

from __future__ import annotations

import functools
import importlib.util
import os
import sys
from collections.abc import Callable
from pathlib import Path
from types import FunctionType
from typing import Any, TypeVar

from uwbcli.algorithms.exports import (
    EXPORTS,
    failed_note_path,
    fits,
    kernels_name,
    kernels_path,
    note_loaded,
    sources_stamp,
    whole_module,
)

F = TypeVar("F", bound=Callable[..., Any])


def _available() -> bool:
    if os.environ.get("UWB_NO_JIT", "") not in ("", "0"):
        return False
    try:
        return importlib.util.find_spec("numba") is not None
    except (ImportError, ValueError):
        return False


# The default threshold, measured (benchmarks/kernels.py --only breakeven, whole `uwb localize` runs, CPU, on
# the loaded 2-core VM): a compiled run costs numba's fixed load over a plain one (0.8-0.9 s, almost all of it
# numba, LLVM and scipy.linalg, since `uwb` skips the shutdown after the exit functions; 0.4 s more before)
# and saves 200-350 us an epoch, so compiling pays from about 2,800 (ckf-c) and 3,900 (ekf-c) epochs (3,800-8,900
# over the five filters before the quick exit). A file is localized in chunks of 4096 epochs (localize.run.CHUNK,
# tracking.RUN_BLOCK) and a run compiles before the chunk that reaches the count, so a count above one chunk
# would run every long log's first chunk plain (0.6-1.5 s more): one chunk it is. A shorter log stays plain.
DEFAULT_MIN_EPOCHS = 4096


def _min_epochs(variable: str = "UWB_JIT_MIN_EPOCHS", default: int = DEFAULT_MIN_EPOCHS) -> int:
    try:
        return max(0, int(os.environ.get(variable, "")))
    except ValueError:
        return default


ENABLED: bool = _available()  # whether the kernels below are compiled when a run is long enough
MIN_EPOCHS: int = _min_epochs()  # filter epochs a process runs on the plain path before it compiles

_KERNELS: list[FunctionType] = []  # every @njit function, in definition order
_OVERLOADS: list[tuple[Callable[..., Any], Callable[..., Any]]] = []  # (python function, numba typer)
_COMPILED: dict[FunctionType, Any] = {}  # plain function -> its dispatcher, once compile_kernels ran
_state: dict[str, Any] = {"epochs": 0, "compiled": False}


def compiled() -> bool:
    """Whether the kernels are compiled now (``compile_kernels`` ran, or the ahead-of-time module is bound)."""
    return bool(_state["compiled"])


def mode() -> str:
    """How the kernels run now: "plain", "jit" (numba's JIT) or "aot" (the ahead-of-time module)."""
    return str(_state.get("mode", "plain"))


def overload(python_fn: Callable[..., Any]) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Register ``typer(*arg types) -> implementation`` as what compiled kernels run for ``python_fn``
    (``numba.extending.overload``, applied by :func:`compile_kernels`); the Python function runs on the plain
    path."""
    def register(typer: Callable[..., Any]) -> Callable[..., Any]:
        if ENABLED:
            _OVERLOADS.append((python_fn, typer))
            if mode() == "jit":
                _apply_overload(python_fn, typer)
        return typer

    return register


def njit(fn: F) -> F:
    """Register ``fn`` as a kernel: ``numba.njit(cache=True)(fn)`` once :func:`compile_kernels` has run (at
    once when it already has), else ``fn`` itself."""
    if not ENABLED:
        return fn
    if compiled():
        return _compile(fn) if mode() == "jit" else _aot_entry(fn)  # type: ignore[arg-type]
    _KERNELS.append(fn)  # type: ignore[arg-type]
    return fn


def plain(kernel: F) -> F:
    """A kernel's Python function (itself on the plain path; a compiled kernel's ``py_func``): what runs a kernel
    that takes a function argument with a Python function, which compiled code cannot take
    (``tracking.TrackingFilter`` with a Python measurement model)."""
    return getattr(kernel, "py_func", kernel)


def note_epochs(n: int) -> bool:
    """Count ``n`` more filter epochs for this process: from ``AOT_MIN_EPOCHS`` on, bind the ahead-of-time
    module when it is built (:func:`load_kernels`); at ``MIN_EPOCHS`` (a run that is about to take that many
    epochs pays for a compile) build it (aot.py), or, when that fails, compile the kernels with numba's JIT
    (:func:`compile_kernels`). Returns whether the kernels are compiled. Call it before the epochs run."""
    if not ENABLED or compiled() or _state.get("broken"):
        return compiled()
    _state["epochs"] += n
    if AOT and _state["epochs"] >= AOT_MIN_EPOCHS and "aot_tried" not in _state:
        _state["aot_tried"] = True
        load_kernels()
    if not compiled() and _state["epochs"] >= MIN_EPOCHS:
        if not (AOT and build_kernels() and load_kernels()):
            compile_kernels()
    return compiled()


def compile_kernels() -> bool:
    """Import numba, compile every registered kernel and bind the compiled versions in every ``uwbcli``
    module (no-op without numba or with UWB_NO_JIT=1); returns whether the kernels are compiled."""
    if not ENABLED or compiled() or _state.get("broken"):
        return compiled()
    try:
        import numba  # noqa: F401
    except ImportError:  # found but not importable (a broken install): stay plain, as without numba
        _state["broken"] = True
        return False
    for python_fn, typer in _OVERLOADS:
        _apply_overload(python_fn, typer)
    for fn in _KERNELS:
        _compile(fn)
    _state["compiled"], _state["mode"] = True, "jit"
    _rebind()
    return True


def compile_now() -> bool:
    """Compile the kernels now, whatever the run's length (``uwb bench`` times them so): the ahead-of-time
    module when it is built, else numba's JIT; returns whether they are compiled."""
    return load_kernels() or compile_kernels()


def _rebind() -> None:
    """Every name of a registered kernel in every ``uwbcli`` module to its compiled version (``_COMPILED``)."""
    for name, module in list(sys.modules.items()):
        if name == "uwbcli" or name.startswith("uwbcli."):
            namespace = vars(module)
            for attr, value in list(namespace.items()):
                if type(value) is FunctionType and value in _COMPILED:
                    namespace[attr] = _COMPILED[value]


def _compile(fn: FunctionType) -> Any:
    import numba

    if fn not in _COMPILED:
        # inline="always": a kernel's callees are inlined into it in numba's IR, not called: on 4-8 states the
        # calls (every array of the Scratch passed through each) cost as much as the arithmetic
        dispatcher = numba.njit(error_model="numpy", inline="always")(fn)
        try:
            dispatcher._cache = _kernel_cache_class()(fn)  # type: ignore[attr-defined]  # cache=True, restamped
        except (AttributeError, RuntimeError, OSError, TypeError):  # other numba internals, no source file
            dispatcher.enable_caching()
        _COMPILED[fn] = dispatcher
    return _COMPILED[fn]


@functools.lru_cache(maxsize=1)
def _kernel_cache_class() -> Any:
    """numba's FunctionCache (cache=True) with every locator's source stamp replaced by ``exports.sources_stamp``."""
    from numba.core import caching

    class Stamped:
        _py_file: str

        def get_source_stamp(self) -> bytes:
            return sources_stamp(self._py_file)

    locators: list[Any] = [caching.UserProvidedCacheLocator, caching.InTreeCacheLocator, caching.UserWideCacheLocator]

    class Impl(caching.CompileResultCacheImpl):
        _locator_classes: list[Any] = [type(c.__name__, (Stamped, c), {}) for c in locators]

    class KernelCache(caching.FunctionCache):
        _impl_class = Impl

    return KernelCache


def _apply_overload(python_fn: Callable[..., Any], typer: Callable[..., Any]) -> None:
    from numba.extending import overload as numba_overload

    numba_overload(python_fn, jit_options={"cache": True})(typer)  # type: ignore[typeddict-unknown-key]


# The default AOT_MIN_EPOCHS (UWB_AOT_MIN_EPOCHS), measured: binding the module costs 3-5 ms of CPU (hashing the
# sources for its name 2-3 ms, loading and binding it 1 ms: benchmarks/kernels.py --only load), a plain epoch
# 115-155 us more than a compiled one, so it pays from 30-50 epochs (kernels.py --only breakeven: whole runs of
# 60 and 600 epochs, within the noise at 60, 40-60 ms less at 600).
DEFAULT_AOT_MIN_EPOCHS = 64
AOT_MIN_EPOCHS: int = _min_epochs("UWB_AOT_MIN_EPOCHS", DEFAULT_AOT_MIN_EPOCHS)
AOT: bool = os.environ.get("UWB_NO_AOT", "") in ("", "0")  # whether runs use (and build) the AOT module


def load_kernels() -> bool:
    """Bind the ahead-of-time module's kernels in every ``uwbcli`` module when it exists for the current sources
    (no numba is imported); returns whether the kernels are compiled. A module that cannot be loaded is
    reported in one line on stderr and the kernels stay as they were."""
    if not (ENABLED and AOT) or compiled():
        return compiled()
    path = kernels_path()
    if not path.is_file():
        return False
    try:
        if not whole_module(path):
            raise ImportError("a truncated file")
        spec = importlib.util.spec_from_file_location(kernels_name(), path)
        if spec is None or spec.loader is None:
            raise ImportError("not an extension module")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        natives = {name: getattr(module, name) for name in EXPORTS}
    except (ImportError, OSError, AttributeError) as e:
        if not _state.get("damaged"):  # once a process: the build below replaces it
            print(f"uwb: warning: cannot load the compiled kernels {path} ({e}); not using them", file=sys.stderr)
        _state["damaged"] = True
        return False
    note_loaded(path)
    _state["natives"], _state["compiled"], _state["mode"] = natives, True, "aot"
    for fn in _KERNELS:
        entry = _aot_entry(fn)
        if entry is not fn:
            _COMPILED[fn] = entry
    _rebind()
    return True


def build_kernels() -> bool:
    """Build the ahead-of-time module for the current sources (``python -m uwbcli.algorithms.aot`` in a child
    process: numba's compiler, about a minute of CPU, once); returns whether it exists now. A failure is
    reported in one line on stderr and noted beside the module (``NAME.failed``): later runs of the same
    sources go to the JIT without trying again (``python -m uwbcli.algorithms.aot`` does). A module that would
    not load (:func:`load_kernels`) is built again in its place."""
    if not (ENABLED and AOT):
        return False
    path = kernels_path()
    failed_note = failed_note_path()
    damaged = bool(_state.get("damaged"))
    if (path.is_file() and not damaged) or failed_note.is_file():
        return path.is_file() and not damaged
    try:  # a directory that cannot hold the module (nor the note) would cost every long run a child process
        path.parent.mkdir(parents=True, exist_ok=True)
        writable = os.access(path.parent, os.W_OK)
    except OSError:
        writable = False
    if not writable:
        print(f"uwb: warning: cannot build the compiled kernels ({path.parent} is not a writable directory: set "
              "UWB_KERNELS_DIR, or UWB_NO_AOT=1); using numba's JIT", file=sys.stderr)
        return False
    import subprocess

    # the child runs in the directory that holds this uwbcli: `-m` puts the working directory first on sys.path,
    # so from inside another checkout it would build that one's sources, under another name
    package = str(Path(__file__).resolve().parents[2])
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [package, os.environ.get("PYTHONPATH")])))
    command = [sys.executable, "-m", "uwbcli.algorithms.aot"] + (["--force"] if damaged else [])
    try:
        done = subprocess.run(command, env=env, cwd=package, stdin=subprocess.DEVNULL, capture_output=True, text=True)
        code, why = done.returncode, (done.stderr.strip().splitlines() or [f"exit status {done.returncode}"])[-1]
    except OSError as e:
        code, why = 1, str(e)
    if code == 0 and not path.is_file():
        code, why = 1, f"the build wrote no {path.name}"
    if code == 0:
        _state["damaged"] = False
        return True
    why = why.removeprefix("uwb: error: ").removeprefix("cannot build the compiled kernels: ")
    print(f"uwb: warning: cannot build the compiled kernels ({why}); using numba's JIT (to try again: python -m "
          "uwbcli.algorithms.aot)", file=sys.stderr)
    if code > 0:  # not a signal: an interrupted build is tried again
        try:
            failed_note.write_text(why + "\n")
        except OSError:
            pass
    return False


def _aot_entry(fn: FunctionType) -> Any:
    """The ahead-of-time version of kernel ``fn`` (``fn`` itself when it is not exported): the native function,
    called on the arguments as one tuple when they fit its spec, else ``fn``.

    A filter passes the same Model, Limits and Scratch tuples to every call (``ekf_track``: checking them, the
    26 arrays of the Scratch most of all, was about 27 us of each call, what a live run pays per epoch): the
    tuples that fitted are remembered, each held (so its id names it alone while remembered), and the same
    object again is not checked again: a tuple's items cannot be replaced, and no ``uwbcli`` code retypes,
    reshapes or write-protects a filter's arrays in place. At most ``keep`` a position (a live run's tags each
    have their own filter; more: all are forgotten and checked again). The Rows are new each block (``_track``)
    and never come again: checked each call, never held (they can be a whole log's rows)."""
    from uwbcli.algorithms.exports import ROWS

    natives = _state.get("natives") or {}
    if fn.__name__ not in natives:
        return fn
    native, args_spec = natives[fn.__name__], EXPORTS[fn.__name__][1]
    defaults = fn.__defaults__ or ()
    first_default = len(args_spec) - len(defaults)
    keep = 16
    fitted: list[dict[int, Any] | None] = [{} if type(spec) is not str and spec is not ROWS else None
                                           for spec in args_spec]  # position: {id: the tuple that fitted}
    specs = list(zip(args_spec, fitted))

    def fit(args: tuple[Any, ...]) -> bool:
        if len(args) != len(specs):
            return False
        for value, (spec, known) in zip(args, specs):
            if known is None:
                if not fits(value, spec):
                    return False
            elif known.get(id(value)) is not value:
                if not fits(value, spec):
                    return False
                if len(known) >= keep:
                    known.clear()
                known[id(value)] = value
        return True

    @functools.wraps(fn)
    def entry(*args: Any) -> Any:
        if len(args) < len(args_spec) and len(args) >= first_default:
            args += defaults[len(args) - first_default:]
        if fit(args):
            return native(args)
        _state["misfits"] = _state.get("misfits", 0) + 1
        return fn(*args)

    entry.py_func = fn  # type: ignore[attr-defined]  # as a numba dispatcher has it
    return entry
