"""Standard input read twice: a reader of stdin that keeps a copy of what it reads, up to a size bound.

``uwb info -`` learns that its input is a track MCAP (a ``/uwb/track`` topic, no ranges) only after reading it as a
range log; the track's rows then come from the copy (:func:`uwbcli.io.summary.summarise_file`). The copy is a
temporary file (removed afterwards), kept only up to :data:`STDIN_COPY_MAX` bytes: past it the copy stops (the read
goes on) and :meth:`StdinCopy.reread` gives None; a range log's first epoch stops it (no track then: the copy of a
range log is its first chunk).
"""

from __future__ import annotations

import io
import sys
import tempfile
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from typing import IO, Any, cast

STDIN_COPY_MAX = 1 << 30  # bytes of stdin kept for a second read (1 GiB; a 10-minute 10 Hz track is ~2 MB)


class _Tee(io.RawIOBase):
    """A raw reader of ``source`` that writes what it reads to ``copy`` while the copy is within ``limit``."""

    def __init__(self, source: IO[bytes], copy: IO[bytes], limit: int) -> None:
        super().__init__()
        self.source, self.copy, self.limit = source, copy, limit
        self.size = 0
        self.overflow = False  # past the limit: the copy stopped
        self.stopped = False  # not needed any more (a range log's first epoch): the copy stopped
        self.error: str | None = None  # the copy failed (a full disk): stopped

    def readable(self) -> bool:
        return True

    def readinto(self, buffer: Any) -> int:
        data = self.source.read1(len(buffer)) if hasattr(self.source, "read1") else self.source.read(len(buffer))
        n = len(data)
        buffer[:n] = data
        if n and not (self.overflow or self.stopped or self.error):
            if self.size + n > self.limit:
                self.overflow = True
                return n
            try:
                self.copy.write(data)
            except OSError as err:
                self.error = err.strerror or str(err)
            self.size += n
        return n


class StdinCopy:
    """The stream to read stdin from (:attr:`stream`), and the copy of what was read (:meth:`reread`); stdin that is
    a regular file (``< track.mcap``) is not copied: read again from its path (``again``)."""

    def __init__(self, tee: _Tee, limit: int, again: str | None = None, stack: ExitStack | None = None) -> None:
        self._tee, self.limit, self._again, self._stack = tee, limit, again, stack
        self.stream = cast(io.BufferedReader, io.BufferedReader(tee))  # typeshed: a raw stream of its protocol
        tee.stopped = again is not None

    def stop(self) -> None:
        """No second read will be asked for: the copy stops here (a range log's epochs cost no copy)."""
        self._tee.stopped = True

    @property
    def kept(self) -> int:
        """The bytes of stdin copied so far."""
        return self._tee.size

    def why_not(self) -> str:
        """Why :meth:`reread` gave None, in a few words."""
        if self._tee.error:
            return f"its copy could not be written ({self._tee.error})"
        return f"it is over the {self.limit / (1 << 20):g} MiB kept of stdin"

    def reread(self) -> io.BufferedReader | None:
        """The whole of stdin again (the rest read through first), or None if it was not all kept (over the bound,
        a copy that could not be written, or :meth:`stop`)."""
        if self._again is not None and self._stack is not None:  # a regular file: opened again, from its start
            return self._stack.enter_context(open(self._again, "rb"))
        while self.stream.read(1 << 20):
            pass
        tee = self._tee
        if tee.overflow or tee.stopped or tee.error:
            return None
        copy = self._tee.copy
        copy.flush()
        copy.seek(0)
        return cast(io.BufferedReader, io.BufferedReader(_Reader(copy)))


class _Reader(io.RawIOBase):
    """A raw view of an open binary file (so that the caller's BufferedReader does not close the copy)."""

    def __init__(self, f: IO[bytes]) -> None:
        super().__init__()
        self.f = f

    def readable(self) -> bool:
        return True

    def readinto(self, buffer: Any) -> int:
        data = self.f.read(len(buffer))
        buffer[:len(data)] = data
        return len(data)


@contextmanager
def stdin_copy(limit: int = STDIN_COPY_MAX) -> Iterator[StdinCopy]:
    """stdin, copied to a temporary file (removed at the end of the block) as it is read, up to ``limit`` bytes;
    stdin redirected from a regular file is not copied (:func:`uwbcli.io.streams.reread_path`)."""
    from uwbcli.io.streams import reread_path

    stdin = sys.stdin.buffer
    try:
        again = reread_path("-") if stdin.fileno() == 0 else None
    except (OSError, ValueError):  # not a file descriptor (a test's stream)
        again = None
    with tempfile.TemporaryFile(prefix="uwb-stdin-") as copy, ExitStack() as stack:  # a private scratch copy
        yield StdinCopy(_Tee(stdin, copy, limit), limit, again, stack)
