"""Where the recorder's bytes come from: a serial port (live) or a capture (a file, stdin).

A source's ``read()`` returns ``b""`` for "no data yet" (after a short wait), ``finished`` turns True at the
end of a finite input, and a lost port raises :class:`SourceLost` (the recorder reopens it with backoff).
"""

from __future__ import annotations

import os
import select
from typing import Any, BinaryIO, Protocol

READ_SIZE = 65536


class SourceLost(Exception):
    """The byte source went away (board unplugged) or could not be opened."""


class ByteSource(Protocol):
    """Where bytes come from. ``read()`` returns ``b""`` for "no data yet" (after a short wait);
    ``finished`` turns True at the end of a finite input; a lost port raises :class:`SourceLost`."""

    name: str
    live: bool
    finished: bool

    def open(self) -> None: ...

    def read(self) -> bytes: ...

    def close(self) -> None: ...


class SerialSource:
    """A serial port by device path or pyserial URL (``loop://``, ``socket://``, ``rfc2217://``), 8N1.

    The logger sends nothing: the board streams on its own.
    """

    live = True
    finished = False

    def __init__(self, url: str, baudrate: int = 115200, timeout: float = 0.1) -> None:
        self.name = url
        self.url = url
        self.baudrate = baudrate
        self.timeout = timeout
        self.port: Any = None

    def open(self) -> None:
        import serial

        try:
            self.port = serial.serial_for_url(self.url, baudrate=self.baudrate, bytesize=8, parity="N",
                                              stopbits=1, timeout=self.timeout)
        except (serial.SerialException, OSError, ValueError) as err:
            self.port = None
            raise SourceLost(str(err)) from None

    def read(self) -> bytes:
        import serial

        if self.port is None:
            raise SourceLost("port is not open")
        try:
            waiting = self.port.in_waiting
            return bytes(self.port.read(min(max(1, waiting), READ_SIZE)))
        except (serial.SerialException, OSError) as err:
            self.close()
            raise SourceLost(str(err) or type(err).__name__) from None

    def close(self) -> None:
        port, self.port = self.port, None
        if port is not None:
            try:
                port.close()
            except Exception:  # closing a vanished port may fail; it is gone either way
                pass


class StreamSource:
    """A capture: a binary file or stdin. A pipe is polled (``timeout``) so the loop stays responsive."""

    live = False

    def __init__(self, stream: BinaryIO, name: str, timeout: float = 0.1) -> None:
        self.stream = stream
        self.name = name
        self.timeout = timeout
        self.finished = False
        self._pushback = bytearray()
        try:
            self._fd: int | None = stream.fileno()
            self._poll = not _is_regular(self._fd)
        except (AttributeError, OSError, ValueError):
            self._fd, self._poll = None, False

    def unread(self, data: bytes) -> None:
        """Give bytes back (read for format detection): the next reads return them first."""
        self._pushback[:0] = data

    def open(self) -> None:
        pass

    def read(self) -> bytes:
        if self._pushback:
            data = bytes(self._pushback)
            self._pushback.clear()
            return data
        if self.finished:
            return b""
        if self._poll and self._fd is not None:
            ready, _, _ = select.select([self._fd], [], [], self.timeout)
            if not ready:
                return b""
            data = os.read(self._fd, READ_SIZE)
        else:
            reader = getattr(self.stream, "read1", None) or self.stream.read
            data = reader(READ_SIZE)
        if not data:
            self.finished = True
        return bytes(data)

    def close(self) -> None:
        pass


def _is_regular(fd: int) -> bool:
    import stat

    try:
        return stat.S_ISREG(os.fstat(fd).st_mode)
    except OSError:
        return False
