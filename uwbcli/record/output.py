"""Where ``uwb record`` writes: a file that takes its name only once it holds an epoch.

:func:`open_record_output` writes into a temporary file beside the target; :meth:`RecordOutput.commit` (called
by the recorder at the first epoch kept) renames it onto the target, after which the file is written in place,
so what was flushed survives a crash (as a live recording needs). A recording that ends without an epoch never
commits: its temporary file is removed and whatever was at the target path is left alone. ``-`` is stdout.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from typing import BinaryIO

from uwbcli.errors import UwbError


class RecordOutput:
    """A binary file under a temporary name until :meth:`commit` renames it onto ``path``."""

    def __init__(self, path: str) -> None:
        self.path = path
        directory = os.path.dirname(os.path.abspath(path))
        try:
            fd, self.tmp = tempfile.mkstemp(prefix=".uwb-record-", suffix=".part", dir=directory)
        except OSError as err:
            raise UwbError(f"cannot write here: {err.strerror}", source=path) from None
        self.handle: BinaryIO = os.fdopen(fd, "wb")
        self.committed = False

    # the stream interface the MCAP writer uses
    def write(self, data: bytes) -> int:
        return self.handle.write(data)

    def tell(self) -> int:
        return self.handle.tell()

    def flush(self) -> None:
        self.handle.flush()

    def seekable(self) -> bool:
        return False

    def commit(self) -> None:
        """Give the file its name (once): from now on it replaces what was at ``path``."""
        if self.committed:
            return
        mask = os.umask(0)
        os.umask(mask)
        try:
            os.chmod(self.tmp, 0o666 & ~mask)  # mkstemp makes 0600
            os.replace(self.tmp, self.path)
        except OSError as err:
            raise UwbError(f"cannot write: {err.strerror}", source=self.path) from None
        self.committed = True

    def close(self) -> None:
        self.handle.close()
        if not self.committed:
            try:
                os.unlink(self.tmp)
            except FileNotFoundError:
                pass


@contextmanager
def open_record_output(path: str) -> Iterator[BinaryIO]:
    """The recording's output: stdout for ``-`` (see :func:`~uwbcli.io.streams.open_live_binary_output`), else a
    :class:`RecordOutput` (closed, and removed when it was never committed, at the end of the block)."""
    if path == "-":
        from uwbcli.io.streams import open_live_binary_output

        with open_live_binary_output(path) as out:
            yield out
        return
    if os.path.isdir(path):
        raise UwbError("is a directory; give a file name", source=path)
    record_out = RecordOutput(path)
    try:
        yield record_out  # type: ignore[misc]
    finally:
        record_out.close()
