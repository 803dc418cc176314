"""Build the kernels Python calls into one extension module ahead of time, so that a run loads machine code in
milliseconds without importing numba.

``python -m uwbcli.algorithms.aot`` (also run by :func:`uwbcli.algorithms.jit.build_kernels` in a child
process, the first time a run reaches ``jit.MIN_EPOCHS`` epochs) compiles every kernel named in
``exports.EXPORTS`` with the signature given there, from the same Python functions as the JIT path, with
numba's ahead-of-time compiler (``numba.pycc``: numba's AOT, pending deprecation, to be replaced by the AOT of
numba's successor; the JIT path stays the fallback) for this CPU (``target_cpu = "host"``), and prints the
module's path. It is a cache: named after a hash of the sources of this package, numba's and numpy's
versions, the Python ABI and the CPU (``exports.kernels_name``), kept in ``exports.kernels_dir()``, built in a
private temporary directory there and renamed into place (two builds at once both leave a whole module; a
half-built file is never imported), never in the source tree. A build here clears the note of a failed one
(``jit.build_kernels``) and removes the modules of other sources that no run has loaded for
``exports.STALE_DAYS`` days (a run that loads a module marks it used: ``exports.note_loaded``).

Each exported kernel is compiled as the JIT compiles it (``error_model="numpy"``, its kernel callees and
``jit.overload`` implementations inlined, jit.py): the exported symbol itself is a one-line trampoline,
``entry(args) = kernel(*args)``, that takes the arguments as one tuple and calls the kernel compiled by
numba's JIT pipeline (pycc's own flags, Python's error model, apply to the trampoline only); the tracks are
the JIT's bit for bit (tests/algorithms/test_aot.py).
"""

from __future__ import annotations

import importlib
import os
import shutil
import sys
import tempfile
import warnings
from pathlib import Path
from typing import Any

from uwbcli.algorithms import exports, jit

KERNEL_MODULES = ("uwbcli.algorithms.ekf", "uwbcli.algorithms.ckf", "uwbcli.algorithms.smoother",
                  "uwbcli.algorithms.tracking", "uwbcli.algorithms.history",
                  "uwbcli.algorithms.banded")  # where the exported kernels live


def numba_type(spec: exports.Spec, written_only: bool = False) -> Any:
    """The numba type of an argument or return ``spec`` (exports.EXPORTS); read-only arrays where the kernel only
    reads (unless ``written_only``: a returned array is the caller's to write)."""
    from numba.core import types

    if isinstance(spec, exports.Named):
        module, name = spec.cls.split(":")
        return types.NamedTuple([numba_type(f) for f in spec.fields], getattr(importlib.import_module(module), name))
    if isinstance(spec, tuple):
        return types.Tuple([numba_type(f) for f in spec])
    if spec == "-":
        return types.none
    scalar = {"f": types.float64, "i": types.int64, "b": types.boolean}
    if len(spec) == 1:
        return scalar[spec]
    return types.Array(scalar[spec[0].lower()], int(spec[1]), "C", readonly=spec[0].islower() and not written_only)


def _trampoline(kernel: Any) -> Any:
    def entry(args: Any) -> Any:  # numba types it from the export's signature
        return kernel(*args)

    return entry


def build(directory: Path | None = None) -> Path:
    """Build the module for the current sources into ``directory`` (default ``exports.kernels_dir()``); returns
    its path. Needs numba and a C compiler."""
    for name in KERNEL_MODULES:
        importlib.import_module(name)
    with warnings.catch_warnings():
        from numba.core.errors import NumbaPendingDeprecationWarning

        warnings.simplefilter("ignore", NumbaPendingDeprecationWarning)
        from numba.pycc import CC
    import numba

    kernels = {fn.__name__: fn for fn in jit._KERNELS}
    missing = sorted(set(exports.EXPORTS) - set(kernels))
    if missing:
        raise RuntimeError(f"exports.EXPORTS names no registered kernel: {', '.join(missing)}")
    if not jit.compile_kernels():  # the JIT dispatchers of every kernel and overload, bound: what the exports call
        raise RuntimeError("numba cannot compile the kernels here")
    target = Path(directory) if directory is not None else exports.kernels_dir()
    target.mkdir(parents=True, exist_ok=True)
    cc = CC(exports.kernels_name(), source_module=__name__)
    cc.target_cpu = "host"
    for name, (returns, args) in exports.EXPORTS.items():
        # the kernel as Python calls it under the JIT: its own function (not inlined), error_model="numpy"
        kernel = numba.njit(error_model="numpy")(kernels[name])
        signature = numba_type(returns, written_only=True)(numba_type(tuple(args)))
        cc.export(name, signature)(_trampoline(kernel))
    build_dir = Path(tempfile.mkdtemp(prefix=".build-", dir=target))
    try:
        cc.output_dir = str(build_dir)
        cc.compile()
        final = target / cc.output_file
        os.replace(build_dir / cc.output_file, final)  # atomic: a reader sees no module or a whole one
    finally:
        shutil.rmtree(build_dir, ignore_errors=True)
    return final


def main(argv: list[str] | None = None) -> int:
    """``python -m uwbcli.algorithms.aot [--force]``: build the module unless it exists; print its path."""
    args = sys.argv[1:] if argv is None else argv
    if args not in ([], ["--force"]):
        print("usage: python -m uwbcli.algorithms.aot [--force]", file=sys.stderr)
        return 2
    path = exports.kernels_path()
    if not jit.ENABLED:
        print("uwb: error: building the compiled kernels needs the 'fast' extra: pip install 'uwbcli[fast]' "
              "(and UWB_NO_JIT unset)", file=sys.stderr)
        return 1
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        lock = open(path.parent / ".build.lock", "a")  # noqa: SIM115  # held for the build below
    except OSError as e:
        print(f"uwb: error: cannot build the compiled kernels: {path.parent}: {e.strerror} (set UWB_KERNELS_DIR "
              "to a writable directory)", file=sys.stderr)
        return 1
    with lock:
        _wait_for_other_builds(lock)  # --jobs N or Dask workers: one builds, the others then find its module
        if args or not path.is_file():
            # numba's own cache here would hand the trampolines machine code where they need LLVM IR: a fresh one
            os.environ["NUMBA_CACHE_DIR"] = tempfile.mkdtemp(prefix="uwb-aot-numba-")
            try:
                path = build(path.parent)
            except Exception as e:  # noqa: BLE001  # numba's and the C toolchain's errors are many: one line
                why = " ".join(line.strip() for line in str(e).splitlines() if line.strip())  # the whole message
                why = why if len(why) <= 300 else why[:297] + "..."
                print(f"uwb: error: cannot build the compiled kernels: {type(e).__name__}: {why}", file=sys.stderr)
                return 1
            finally:
                shutil.rmtree(os.environ["NUMBA_CACHE_DIR"], ignore_errors=True)
            exports.failed_note_path().unlink(missing_ok=True)  # jit.build_kernels' note
            exports.remove_stale(path)  # the modules of older sources that no run has loaded for a month
    print(path)
    return 0


def _wait_for_other_builds(lock: Any) -> None:
    """Hold an exclusive lock on the kernels dir's ``.build.lock`` (released when the file closes); where the
    platform has no ``fcntl``, concurrent builds stay possible and harmless (each renames a whole module)."""
    try:
        import fcntl
    except ImportError:
        return
    fcntl.flock(lock.fileno(), fcntl.LOCK_EX)


if __name__ == "__main__":
    sys.exit(main())
