"""Opening inputs and outputs: a path or ``-``, pipes included, MCAP told from text by its magic bytes."""

from __future__ import annotations

import io
import os
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from typing import IO, BinaryIO

from uwbcli.errors import UwbError

MCAP_MAGIC = b"\x89MCAP0\r\n"


def display_name(path: str) -> str:
    """How a source is named in messages: ``<stdin>`` for ``-``."""
    return "<stdin>" if path == "-" else path


@contextmanager
def open_binary_input(path: str) -> Iterator[io.BufferedReader]:
    """A buffered binary reader for a path or ``-`` (stdin, possibly a non-seekable pipe)."""
    if path == "-":
        stream = sys.stdin.buffer
        if not isinstance(stream, io.BufferedReader):  # PYTHONUNBUFFERED gives a raw FileIO
            stream = io.BufferedReader(stream)
        yield stream
        return
    try:
        handle = open(path, "rb")
    except FileNotFoundError:
        raise UwbError("no such file", source=path) from None
    except IsADirectoryError:
        raise UwbError("is a directory, not a file", source=path) from None
    except PermissionError:
        raise UwbError("permission denied", source=path) from None
    with handle:
        yield handle


def is_mcap(stream: io.BufferedReader) -> bool:
    """Peek (without consuming) whether the stream starts with the MCAP magic."""
    head = stream.peek(len(MCAP_MAGIC))[: len(MCAP_MAGIC)]
    while len(head) < len(MCAP_MAGIC):  # a pipe may deliver the magic in pieces
        more = stream.peek(len(MCAP_MAGIC))
        if len(more) <= len(head):
            break
        head = more[: len(MCAP_MAGIC)]
    return head == MCAP_MAGIC


class TellingWriter(io.RawIOBase):
    """Wraps a binary stream (a pipe, stdout) and answers ``tell()`` by counting bytes written.

    ``mcap.writer.Writer`` calls ``tell()``, which fails with "Illegal seek" on a pipe.
    """

    def __init__(self, stream: BinaryIO) -> None:
        super().__init__()
        self._stream = stream
        self._count = 0

    def writable(self) -> bool:
        return True

    def write(self, data: bytes) -> int:  # type: ignore[override]
        n = self._stream.write(data)
        n = len(data) if n is None else n
        self._count += n
        # write through: a BufferedWriter above us (mcap wraps raw streams in one) flushes into this
        # method but never calls our flush(), so what it hands down must reach the pipe now
        self._stream.flush()
        return n

    def tell(self) -> int:
        return self._count

    def flush(self) -> None:
        self._stream.flush()


@contextmanager
def _stdout_binary() -> Iterator[BinaryIO]:
    out = TellingWriter(sys.stdout.buffer)
    try:
        yield out  # type: ignore[misc]
    finally:
        out.flush()


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextmanager
def open_binary_output(path: str) -> Iterator[BinaryIO]:
    """A binary writer for a path (written atomically: temp file then rename) or ``-`` (stdout).

    On an exception inside the block a file output is left out (nothing half-written replaces a good file).
    For outputs that must survive a crash mid-write (``uwb record``), use :func:`open_live_binary_output`.
    """
    if path == "-":
        with _stdout_binary() as out:
            yield out
        return
    if os.path.isdir(path):
        raise UwbError("is a directory; give a file name", source=path)
    directory = os.path.dirname(os.path.abspath(path))
    try:
        fd, tmp = tempfile.mkstemp(prefix=".uwb-", suffix=".part", dir=directory)
    except OSError as err:
        raise UwbError(f"cannot write here: {err.strerror}", source=path) from None
    try:
        with os.fdopen(fd, "wb") as handle:
            yield handle
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the file the usual permissions
        try:
            os.replace(tmp, path)
        except OSError as err:
            raise UwbError(f"cannot write: {err.strerror}", source=path) from None
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


@contextmanager
def open_live_binary_output(path: str) -> Iterator[BinaryIO]:
    """A binary writer that writes in place (no rename), so what was flushed survives a crash."""
    if path == "-":
        with _stdout_binary() as out:
            yield out
        return
    try:
        handle = open(path, "wb")
    except OSError as err:
        raise UwbError(f"cannot write: {err.strerror}", source=path) from None
    with handle:
        yield handle


@contextmanager
def open_text_output(path: str) -> Iterator[IO[str]]:
    """A text writer (UTF-8, LF) for a path (atomic) or ``-`` (stdout)."""
    if path == "-":
        yield sys.stdout
        sys.stdout.flush()
        return
    with open_binary_output(path) as raw:
        text = io.TextIOWrapper(raw, encoding="utf-8", newline="\n")
        yield text
        text.flush()
        text.detach()


def text_lines(stream: io.BufferedReader) -> Iterator[str]:
    """Decode a binary stream line by line (UTF-8, bad bytes replaced), without the line ending."""
    for raw in stream:
        yield raw.decode("utf-8", errors="replace").rstrip("\r\n")
