"""What the ahead-of-time kernel module exports, and where it is kept (jit.py binds it, aot.py builds it).

``EXPORTS`` gives each kernel that Python calls with its signature; :func:`fits` tells whether a call's
arguments are what the native code takes. :func:`kernels_name` is the module's name, a hash of what its machine
code depends on: the sources of this package (their contents; :func:`sources_stamp`, what numba's JIT cache is
keyed on, also hashes their paths), numba's and numpy's versions, the Python ABI and the CPU. Nothing here
imports numba.
"""

from __future__ import annotations

import functools
import importlib.util
import os
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

# What a kernel that Python calls is exported with, one spec per argument: "f" float64, "i" int64, "b" bool;
# an array is its dtype letter and ndim ("f2": float64, 2-D), always C-contiguous, the letter in upper case when
# the kernel writes into it ("F2"); a tuple of specs is a tuple, a Named one a namedtuple class (module:class).
# A return of "-" is None. A call whose arguments do not fit (another dtype, layout, a read-only output) runs the
# plain function, as the JIT would compile another version for it.


class Named(NamedTuple):
    cls: str  # "module:class" of the namedtuple
    fields: tuple[Any, ...]


Spec = Any  # str | tuple[Spec, ...] | Named
MODEL = ("f1", "f1", "f1", "i1", "f", "f", "f", "f", "F2", "f1")  # epochs.Model (the gate's statistics: written)
LIMITS = ("f",) * 9  # epochs.Limits
ROWS = ("I1", "I1", "F1", "F2", "F3", "F2", "F3")  # epochs.Rows
SCRATCH = Named("uwbcli.algorithms.epochs:Scratch",  # epochs.Scratch, its fields in order
                tuple("F1 F2 F1 F2 F1 F1 F2 F2 F2 I1 F2 F2 F2 F2 F2 F2 F1 F2 F2 F2 F2 F2 F2 F2 F2 F2".split()))
TRACK = ("i", ("f1", "f2", "i", "i", "F1", "F2", "F1", MODEL, LIMITS, ROWS, SCRATCH))
EXPORTS: dict[str, tuple[Spec, tuple[Spec, ...]]] = {  # kernel name: (return, arguments)
    "ekf_track": TRACK,
    "ckf_track": TRACK,
    "rts_pass": ("-", ("f1", "b1", "f3", "f2", "f3", "f2", "f3", "F2", "F2", "F3")),
    "smoothed_ok": ("-", ("b1", "f2", "f2", "f2", "f1", "f1", "f1", "i1", "f", "f", "f2", "f1", LIMITS, SCRATCH, "B1")),
    "epoch_time": (("f", "f"), ("f", "F1", "f")),
    "plausible_state": ("b", ("f1", "f", "f", "f", "f", "f")),
    "cv_transition": ("F2", ("f", "i")),
    "cv_process_noise": ("F2", ("f", "f", "i", "f")),
    "band_cholesky": ("i", ("F2",)),  # selfcal's banded Cholesky and triangular solves (banded.py), in place
    "band_solve": ("i", ("f2", "F2", "b")),
}


def kernels_dir() -> Path:
    """Where the ahead-of-time modules are kept: ``UWB_KERNELS_DIR``, else ``uwbcli`` in ``NUMBA_CACHE_DIR``, else
    ``uwbcli/kernels`` in the user cache dir (``XDG_CACHE_HOME``, ~/.cache)."""
    if os.environ.get("UWB_KERNELS_DIR"):
        return Path(os.environ["UWB_KERNELS_DIR"])
    if os.environ.get("NUMBA_CACHE_DIR"):
        return Path(os.environ["NUMBA_CACHE_DIR"]) / "uwbcli"
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "uwbcli" / "kernels"


@functools.cache
def kernels_name() -> str:
    """The ahead-of-time module's name: a hash of what its machine code depends on (the sources of this package,
    numba's and numpy's versions, the Python ABI, the CPU it is built for)."""
    from importlib.machinery import EXTENSION_SUFFIXES

    digest = _sha256()
    for source in sorted(Path(__file__).resolve().parent.glob("*.py")):  # contents, not paths: a clone elsewhere
        digest.update(source.name.encode() + b"\0" + file_hash(str(source)))  # of the same sources shares it
    machine = os.uname().machine if hasattr(os, "uname") else os.environ.get("PROCESSOR_ARCHITECTURE", "")
    for part in (_numba_version(), np.__version__, EXTENSION_SUFFIXES[0], machine, _cpu_flags()):
        digest.update(b"\0" + part.encode())
    return "uwb_kernels_" + str(digest.hexdigest()[:20])


def kernels_path() -> Path:
    """The file of the ahead-of-time module for the current sources (it may not exist)."""
    from importlib.machinery import EXTENSION_SUFFIXES

    return kernels_dir() / (kernels_name() + EXTENSION_SUFFIXES[0])


STALE_DAYS = 30  # a module no run has loaded for this long is removed when another one is built


def note_loaded(path: Path) -> None:
    """Mark the module at ``path`` as used now (its mtime, at most once a day), so :func:`remove_stale` keeps it;
    a cache that cannot be written keeps its modules as they are."""
    import time

    try:
        if time.time() - path.stat().st_mtime > 86400:
            os.utime(path)
    except OSError:
        pass


def remove_stale(keep: Path) -> list[Path]:
    """Remove, beside the module ``keep`` (just built), the modules of other sources or versions and their
    failed-build notes that no run has loaded for ``STALE_DAYS`` days (:func:`note_loaded`): each is about
    1.2 MB, and every edit or upgrade of the package names a new one; and the build directories of builds killed
    half-way, a day on. Returns what it removed; a file it cannot remove stays."""
    import re
    import shutil
    import time

    own = re.compile(r"uwb_kernels_[0-9a-f]{20}(\.failed|\..+\.(so|pyd)|\.(so|pyd))")
    now = time.time()
    removed = []
    for path in keep.parent.iterdir():
        try:
            if own.fullmatch(path.name) and not path.name.startswith(keep.name.split(".")[0]):
                if path.is_file() and path.stat().st_mtime < now - STALE_DAYS * 86400:
                    path.unlink()
                    removed.append(path)
            elif path.name.startswith(".build-") and path.is_dir() and path.stat().st_mtime < now - 86400:
                shutil.rmtree(path)  # what a build killed half-way left (aot.build's private directory)
                removed.append(path)
        except OSError:
            pass
    return removed


def failed_note_path() -> Path:
    """The note beside the module that its build failed (``jit.build_kernels`` writes it, a build clears it)."""
    return kernels_dir() / (kernels_name() + ".failed")


def whole_module(path: Path) -> bool:
    """Whether the file at ``path`` holds all that its ELF headers say it holds (the program's segments and the
    section table): a truncated shared library crashes the process that loads it (SIGBUS), so one that is not
    whole is never loaded. Not an ELF file: True (the loader tells)."""
    import struct

    with open(path, "rb") as f:
        head = f.read(64)
        size = os.fstat(f.fileno()).st_size
        if head[:4] != b"\x7fELF" or len(head) < 52:
            return head[:4] != b"\x7fELF"
        wide, order = head[4] == 2, "<" if head[5] == 1 else ">"
        if wide:
            phoff, shoff = struct.unpack_from(order + "QQ", head, 32)
            phentsize, phnum, shentsize, shnum = struct.unpack_from(order + "HHHH", head, 54)
        else:
            phoff, shoff = struct.unpack_from(order + "II", head, 28)
            phentsize, phnum, shentsize, shnum = struct.unpack_from(order + "HHHH", head, 42)
        if phoff + phentsize * phnum > size or shoff + shentsize * shnum > size:
            return False
        f.seek(phoff)
        table = f.read(phentsize * phnum)
    for k in range(phnum):
        entry = table[k * phentsize:(k + 1) * phentsize]
        if wide:
            kind, _, offset, _, _, filesz = struct.unpack_from(order + "IIQQQQ", entry)
        else:
            kind, offset, _, _, filesz = struct.unpack_from(order + "IIIII", entry)
        if kind == 1 and offset + filesz > size:  # PT_LOAD: mapped from the file
            return False
    return True


_DTYPES = {"f": np.dtype(np.float64), "i": np.dtype(np.int64), "b": np.dtype(np.bool_)}
_SCALARS: dict[str, Any] = {"f": float, "i": int, "b": bool}


@functools.cache
def sources_stamp(path: str) -> bytes:
    """What a kernel's cache entry is keyed on: the sha256 of the sources of every module of this package
    (the kernels and everything they inline) and of the kernel's own file ``path``. Once per file and process
    (each dispatcher's cache asks for it: computed for each, it was half of making the dispatchers)."""
    files = sorted({str(p) for p in Path(__file__).resolve().parent.glob("*.py")} | {str(Path(path).resolve())})
    digest = _sha256()
    for name in files:
        digest.update(name.encode() + b"\0" + file_hash(name))
    return digest.digest()


@functools.cache
def file_hash(path: str) -> bytes:
    with open(path, "rb") as f:
        return bytes(_sha256(f.read()).digest())


def fits(value: Any, spec: Spec) -> bool:
    """Whether ``value`` is what ``spec`` (see EXPORTS) describes, so the native code may take it."""
    if type(spec) is str:
        if len(spec) == 1:
            return isinstance(value, _SCALARS[spec]) and (spec == "b" or type(value) is not bool)
        return (type(value) is np.ndarray and value.ndim == int(spec[1]) and value.dtype == _DTYPES[spec[0].lower()]
                and value.flags.c_contiguous and (spec[0].islower() or value.flags.writeable))
    fields = spec.fields if isinstance(spec, Named) else spec
    return (isinstance(value, tuple) and len(value) == len(fields)
            and all(fits(v, f) for v, f in zip(value, fields)))


def _sha256(data: bytes = b"") -> Any:
    try:
        from _sha256 import sha256  # the builtin one: hashlib would load OpenSSL (4 ms)
    except ImportError:
        from hashlib import sha256
    return sha256(data)


def _numba_version() -> str:
    """numba's version, from its installed metadata's name (importing numba or importlib.metadata is slow)."""
    spec = importlib.util.find_spec("numba")
    origin = Path(spec.origin) if spec is not None and spec.origin else None
    if origin is None:
        return "-"
    for dist in origin.parent.parent.glob("numba-*.dist-info"):
        return dist.name
    return str(origin.stat().st_mtime_ns)


def _cpu_flags() -> str:
    """What the CPU can run (the module is built for this one: ``target_cpu = "host"``)."""
    try:
        with open("/proc/cpuinfo") as f:
            lines = f.read().splitlines()
    except OSError:
        lines = []
    for key in ("flags", "Features", "model name", "cpu model"):
        for line in lines:
            if line.startswith(key):
                return line.strip()
    import platform

    return platform.processor()
