"""Bytes to lines, as a logger must: buffer until LF, whatever the reads split, never raise.

A read may return any piece of the stream (half a line, two lines and a bit, nothing at all). The framer
keeps the partial tail until its LF arrives; a line that grows past ``max_line`` bytes without an LF is cut
and handed on (counted as ``overlong``) so garbage cannot grow the buffer without bound.
"""

from __future__ import annotations

from collections.abc import Iterator

MAX_LINE = 4096


def decode_line(raw: bytes) -> str:
    """A device line as text, verbatim: CR/LF stripped, bytes that are not UTF-8 kept as ``\\xNN``."""
    return raw.rstrip(b"\r\n").decode("utf-8", errors="backslashreplace")


class LineFramer:
    """Split a byte stream on LF; ``feed`` returns complete lines (without CR/LF), ``flush`` the tail."""

    def __init__(self, max_line: int = MAX_LINE) -> None:
        self.max_line = max_line
        self._buf = bytearray()
        self.overlong = 0

    @property
    def pending(self) -> int:
        """Bytes held for a line whose LF has not arrived yet."""
        return len(self._buf)

    def feed(self, chunk: bytes) -> Iterator[bytes]:
        """The complete lines that ``chunk`` finishes (an empty chunk finishes none)."""
        if not chunk:
            return
        self._buf += chunk
        start = 0
        buf = self._buf
        while True:
            end = buf.find(b"\n", start)
            if end < 0:
                break
            yield bytes(buf[start:end]).rstrip(b"\r")
            start = end + 1
        del buf[:start]
        while len(buf) > self.max_line:
            self.overlong += 1
            yield bytes(buf[: self.max_line])
            del buf[: self.max_line]

    def flush(self) -> bytes | None:
        """The partial line still held (None if none); the buffer is emptied."""
        if not self._buf:
            return None
        tail = bytes(self._buf).rstrip(b"\r")
        self._buf.clear()
        return tail
