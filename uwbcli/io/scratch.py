"""Private scratch directories (a ROS bag read from stdin copied where rosbags can open it) removed on every exit.

A ``with scratch_dir():`` block removes its directory when the block ends. A reader whose block is inside a
generator may never get there: the run stops early (``| head``, a stop signal) with the generator suspended,
and ``uwb``'s entry point leaves by ``os._exit`` (no shutdown, no finalizer). So every directory open here is
also listed, and :func:`remove_all` (called by the entry point as it exits, whatever the exit) removes those
still there.
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

_OPEN: set[str] = set()  # the scratch directories not yet removed


@contextmanager
def scratch_dir(prefix: str) -> Iterator[Path]:
    """A new private directory (``$TMPDIR/<prefix>XXXX``), removed with everything in it when the block ends or,
    if the process exits first, by :func:`remove_all`."""
    path = tempfile.mkdtemp(prefix=prefix)
    _OPEN.add(path)
    try:
        yield Path(path)
    finally:
        _remove(path)


def _remove(path: str) -> None:
    shutil.rmtree(path, ignore_errors=True)
    _OPEN.discard(path)


def remove_all() -> None:
    """Remove every scratch directory still open (the process is exiting)."""
    for path in list(_OPEN):
        _remove(path)
