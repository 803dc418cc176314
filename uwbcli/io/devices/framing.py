"""Bytes to lines, as a logger must: buffer until a line end, whatever the reads split, never raise.

A read may return any piece of the stream (half a line, two lines and a bit, nothing at all). The framer
keeps the partial tail until its line end arrives: LF, CR LF, or a lone CR (a device or terminal set to CR
line ends: before, such a capture was cut every 4 KiB and lost one report per cut); a CR LF split between two
reads is one line end. A line that grows past ``max_line`` bytes without a line end is cut: its first
``max_line`` bytes handed on once (counted as ``overlong``), the rest dropped up to its line end, so garbage
cannot grow the buffer without bound and a 1 MB line is one bad line, not 244.
"""

from __future__ import annotations

import re
from collections.abc import Iterator

MAX_LINE = 4096
_LINE_END = re.compile(rb"[\r\n]")
_CR, _LF = 13, 10


def decode_line(raw: bytes) -> str:
    """A device line as text, verbatim: CR/LF stripped, bytes that are not UTF-8 kept as ``\\xNN``."""
    return raw.rstrip(b"\r\n").decode("utf-8", errors="backslashreplace")


class LineFramer:
    """Split a byte stream on LF, CR LF or CR; ``feed`` returns complete lines (without CR/LF), ``flush`` the
    tail."""

    def __init__(self, max_line: int = MAX_LINE) -> None:
        self.max_line = max_line
        self._buf = bytearray()
        self.overlong = 0
        self._after_cr = False  # the last chunk ended in CR: an LF first in the next is the same line end
        self._dropping = False  # the rest of an overlong line, dropped up to its line end

    @property
    def pending(self) -> int:
        """Bytes held for a line whose end has not arrived yet."""
        return len(self._buf)

    def feed(self, chunk: bytes) -> Iterator[bytes]:
        """The complete lines that ``chunk`` finishes (an empty chunk finishes none)."""
        if not chunk:
            return
        if self._after_cr and chunk[0] == _LF:
            chunk = chunk[1:]
        self._after_cr = False
        buf = self._buf
        buf += chunk
        start = 0
        while True:
            match = _LINE_END.search(buf, start)
            if match is None:
                break
            end = match.start()
            if self._dropping:
                self._dropping = False
            else:
                yield bytes(buf[start:end])
            start = end + 1
            if buf[end] == _CR:
                if start == len(buf):
                    self._after_cr = True
                elif buf[start] == _LF:
                    start += 1
        del buf[:start]
        if len(buf) > self.max_line:
            if not self._dropping:
                self.overlong += 1
                yield bytes(buf[: self.max_line])
                self._dropping = True
            buf.clear()

    def flush(self) -> bytes | None:
        """The partial line still held (None if none); the buffer is emptied."""
        dropping, self._dropping, self._after_cr = self._dropping, False, False
        if not self._buf or dropping:
            self._buf.clear()
            return None
        tail = bytes(self._buf)
        self._buf.clear()
        return tail
