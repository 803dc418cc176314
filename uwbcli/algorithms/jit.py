"""``njit``: compile a numeric kernel with numba when it is installed, else keep the plain Python function.

The filters' predict and update steps are written once, as the equations on small float64 arrays
(cv_model.py, ekf.py, ckf.py, linalg.py, smoother.py). With numba (``pip install 'uwbcli[fast]'``) each kernel
is compiled on first use (``cache=True``: the machine code is kept in numba's cache, next to the sources or in
the user cache dir, so later processes skip the compile); without it, or with ``UWB_NO_JIT=1`` in the
environment, the very same functions run as Python on numpy. numba is imported here, when a filter module is
imported (``uwb --help`` imports neither). A compiled kernel keeps its Python function as ``.py_func``.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any, TypeVar

F = TypeVar("F", bound=Callable[..., Any])


def _numba() -> Any:
    if os.environ.get("UWB_NO_JIT", "") not in ("", "0"):
        return None
    try:
        import numba
    except ImportError:
        return None
    return numba


_NUMBA = _numba()
ENABLED: bool = _NUMBA is not None  # whether the kernels below are compiled


def overload(python_fn: Callable[..., Any]) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Register ``typer(*arg types) -> implementation`` as what compiled kernels run for ``python_fn``
    (``numba.extending.overload``); nothing without numba (the Python function runs)."""
    def register(typer: Callable[..., Any]) -> Callable[..., Any]:
        if _NUMBA is not None:
            from numba.extending import overload as numba_overload

            numba_overload(python_fn, jit_options={"cache": True})(typer)  # type: ignore[typeddict-unknown-key]
        return typer

    return register


def njit(fn: F) -> F:
    """``numba.njit(cache=True)(fn)`` when numba is available and not disabled, else ``fn`` itself."""
    if _NUMBA is None:
        return fn
    return _NUMBA.njit(cache=True, error_model="numpy")(fn)
