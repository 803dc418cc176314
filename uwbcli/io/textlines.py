"""The text view of every CSV input: its lines as UTF-8, each bounded in length (:func:`csv_text`)."""

from __future__ import annotations

import io
from collections.abc import Iterator
from contextlib import contextmanager
from typing import BinaryIO

from uwbcli.errors import UwbError

MAX_LINE_BYTES = 64 << 20  # any line of a CSV: a header of 10^6 anchor columns is 7 MB, a data row of them 9 MB


def _line_breaks(data: bytes, after_cr: bool) -> int:
    """The line breaks in ``data`` as the text layer (``newline=""``) and ``csv`` see them: LF, CRLF and a lone CR
    each one; ``after_cr``: the bytes before ended with a CR (so a leading LF ends that CRLF, not a new line)."""
    breaks = data.count(b"\n")
    if b"\r" in data:  # a memchr; counted only in a file with CRs
        breaks += data.count(b"\r") - data.count(b"\r\n")
    return breaks - (after_cr and data[:1] == b"\n")


class _LineBound(io.BufferedIOBase):
    """A reader of ``stream`` that follows how long the line being read has gone on without a break (LF or CR: two
    ``rfind`` of each 8 KiB the text layer asks for) and raises :class:`UwbError` naming it once that is over
    :data:`MAX_LINE_BYTES` bytes. ``read1``: what the stream has now (a live pipe's rows go on one by one, nothing
    waits for a full buffer). The line's number: a file is read again up to the line to count its breaks (only
    then); a pipe's breaks are counted as they pass (``bytes.count``: 5 instructions a byte, 11 % of reading a
    1 h log in chunks, paid only where the bytes cannot be read twice)."""

    closed = False  # a class attribute, not IOBase's property: the text layer asks at every line; the view is never
    # closed, only detached from
    __slots__ = ("_stream", "_source", "_start", "_read", "_breaks", "_run", "_cr")  # no instance dict: the text
    # layer's look-up of ``closed`` at every line finds it at once (with a dict, a miss there first: 4 % of a chunk
    # read)

    def __init__(self, stream: BinaryIO, source: str) -> None:
        super().__init__()
        self._stream, self._source = stream, source
        self._start = stream.tell() if stream.seekable() else None  # where a file's text begins
        self._read = 0  # bytes handed on
        self._breaks = 0  # line breaks in them (:func:`_line_breaks`), counted for a stream not to be read again
        self._cr = False  # they ended with a CR
        self._run = 0  # bytes handed on of the line being read (after the last break)

    def readable(self) -> bool:
        return True

    def read1(self, size: int = -1) -> bytes:
        return self._bound(self._stream.read1(size) if hasattr(self._stream, "read1") else self._stream.read(size))

    def read(self, size: int | None = -1) -> bytes:
        return self._bound(self._stream.read(-1 if size is None else size))

    def _bound(self, data: bytes) -> bytes:
        last = max(data.rfind(b"\n"), data.rfind(b"\r"))
        self._run = self._run + len(data) if last < 0 else len(data) - last - 1
        self._read += len(data)
        if self._start is None and data:
            self._breaks += _line_breaks(data, self._cr)
            self._cr = data[-1:] == b"\r"
        if self._run > MAX_LINE_BYTES:
            line = self._line()
            raise UwbError(f"a line longer than {MAX_LINE_BYTES >> 20} MiB (no line break): not a CSV row",
                           source=self._source, line=line)
        return data

    def _line(self) -> int:
        """The number of the line being read (1 for the first)."""
        if self._start is None:
            return self._breaks + 1
        self._stream.seek(self._start)
        left, breaks, cr = self._read - self._run, 0, False  # the bytes before the line
        while left > 0:
            block = self._stream.read(min(left, 1 << 20))
            if not block:
                break
            breaks += _line_breaks(block, cr)
            cr = block[-1:] == b"\r"
            left -= len(block)
        return breaks + 1


@contextmanager
def csv_text(stream: BinaryIO, source: str) -> Iterator[Iterator[str]]:
    """The lines of a binary stream as UTF-8 text (bad bytes replaced, line ends kept for ``csv``), the stream
    left open; a line of over :data:`MAX_LINE_BYTES` bytes, the first or any later one (``/dev/zero``, a file
    without a line break, a header and then an endless line) is one :class:`UwbError` naming it, not a read to
    the end of memory. The one text view of every CSV input."""
    text = io.TextIOWrapper(_LineBound(stream, source), encoding="utf-8", errors="replace",  # type: ignore[type-var]
                            newline="")
    try:
        yield text
    finally:
        text.detach()
