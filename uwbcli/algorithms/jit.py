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
kernels and their callees live) and of its own file instead (:func:`_sources_stamp`), so an edit invalidates
what it can have changed and nothing is deleted by hand.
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


def _min_epochs() -> int:
    try:
        return max(0, int(os.environ.get("UWB_JIT_MIN_EPOCHS", "")))
    except ValueError:
        return DEFAULT_MIN_EPOCHS


ENABLED: bool = _available()  # whether the kernels below are compiled when a run is long enough
MIN_EPOCHS: int = _min_epochs()  # filter epochs a process runs on the plain path before it compiles

_KERNELS: list[FunctionType] = []  # every @njit function, in definition order
_OVERLOADS: list[tuple[Callable[..., Any], Callable[..., Any]]] = []  # (python function, numba typer)
_COMPILED: dict[FunctionType, Any] = {}  # plain function -> its dispatcher, once compile_kernels ran
_state = {"epochs": 0, "compiled": False}


def compiled() -> bool:
    """Whether the kernels are compiled now (``compile_kernels`` ran)."""
    return bool(_state["compiled"])


def overload(python_fn: Callable[..., Any]) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Register ``typer(*arg types) -> implementation`` as what compiled kernels run for ``python_fn``
    (``numba.extending.overload``, applied by :func:`compile_kernels`); the Python function runs on the plain
    path."""
    def register(typer: Callable[..., Any]) -> Callable[..., Any]:
        if ENABLED:
            _OVERLOADS.append((python_fn, typer))
            if compiled():
                _apply_overload(python_fn, typer)
        return typer

    return register


def njit(fn: F) -> F:
    """Register ``fn`` as a kernel: ``numba.njit(cache=True)(fn)`` once :func:`compile_kernels` has run (at
    once when it already has), else ``fn`` itself."""
    if not ENABLED:
        return fn
    if compiled():
        return _compile(fn)  # type: ignore[arg-type]
    _KERNELS.append(fn)  # type: ignore[arg-type]
    return fn


def note_epochs(n: int) -> bool:
    """Count ``n`` more filter epochs for this process and compile the kernels once the count reaches
    ``MIN_EPOCHS`` (a run that is about to take that many epochs pays for the compiled path); returns whether
    the kernels are compiled. Call it before the epochs run."""
    if not ENABLED or compiled() or _state.get("broken"):
        return compiled()
    _state["epochs"] += n
    if _state["epochs"] >= MIN_EPOCHS:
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
    _state["compiled"] = True
    for name, module in list(sys.modules.items()):
        if name == "uwbcli" or name.startswith("uwbcli."):
            namespace = vars(module)
            for attr, value in list(namespace.items()):
                if type(value) is FunctionType and value in _COMPILED:
                    namespace[attr] = _COMPILED[value]
    return True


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


@functools.cache
def _sources_stamp(path: str) -> bytes:
    """What a kernel's cache entry is keyed on: the sha256 of the sources of every module of this package
    (the kernels and everything they inline) and of the kernel's own file ``path``. Once per file and process
    (each dispatcher's cache asks for it: computed for each, it was half of making the dispatchers)."""
    import hashlib  # here: a run that stays plain loads no hashlib (OpenSSL)

    files = sorted({str(p) for p in Path(__file__).resolve().parent.glob("*.py")} | {str(Path(path).resolve())})
    digest = hashlib.sha256()
    for name in files:
        digest.update(name.encode() + b"\0" + _file_hash(name))
    return digest.digest()


@functools.cache
def _file_hash(path: str) -> bytes:
    import hashlib

    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).digest()


@functools.lru_cache(maxsize=1)
def _kernel_cache_class() -> Any:
    """numba's FunctionCache (cache=True) with every locator's source stamp replaced by :func:`_sources_stamp`."""
    from numba.core import caching

    class Stamped:
        _py_file: str

        def get_source_stamp(self) -> bytes:
            return _sources_stamp(self._py_file)

    locators: list[Any] = [caching.UserProvidedCacheLocator, caching.InTreeCacheLocator, caching.UserWideCacheLocator]

    class Impl(caching.CompileResultCacheImpl):
        _locator_classes: list[Any] = [type(c.__name__, (Stamped, c), {}) for c in locators]

    class KernelCache(caching.FunctionCache):
        _impl_class = Impl

    return KernelCache


def _apply_overload(python_fn: Callable[..., Any], typer: Callable[..., Any]) -> None:
    from numba.extending import overload as numba_overload

    numba_overload(python_fn, jit_options={"cache": True})(typer)  # type: ignore[typeddict-unknown-key]
