"""The one error type for expected failures (bad file, unknown anchor, too few ranges).

The CLI turns a :class:`UwbError` into one line on stderr and exit code 1. Anything else is a bug and
keeps its traceback.
"""

from __future__ import annotations

import errno

_CONTROL = ({c: f"\\x{c:02x}" for c in (*range(32), *range(127, 160))} | {9: "\\t", 10: "\\n", 13: "\\r"}
            | {c: f"\\u{c:04x}" for c in (0x2028, 0x2029, *range(0x200b, 0x2010), *range(0x202a, 0x202f),
                                         *range(0x2066, 0x206a), 0xfeff)})
# C0, DEL, C1 (0x9b: a CSI), the line separators, and the invisible format characters (zero widths, the bidi
# overrides that turn a name's text around on screen)


def one_line(text: str) -> str:
    """A message as stderr shows it: control characters escaped (``\\n``, ``\\x1b``), so a name in it (a file's,
    an id read from a file, an option's value) holding a line break or a terminal escape still gives one line and
    no escape reaches the terminal (non-ASCII letters are kept). Applied to a whole message where it is
    formatted (:meth:`UwbError.__str__`, warnings, click's usage errors), not to each name put in one."""
    return text.translate(_CONTROL)


class UwbError(Exception):
    """An expected failure a user can cause, located as precisely as known.

    ``str(err)`` reads ``source:line: field: message`` with the parts that are known, on one line
    (:func:`one_line`: whatever a part holds).
    """

    exit_code = 1  # what the CLI exits with (:class:`UwbUsageError`: 2)

    def __init__(
        self,
        message: str,
        *,
        source: str | None = None,
        line: int | None = None,
        field: str | None = None,
    ) -> None:
        super().__init__(message)
        self.message = message
        self.source = source
        self.line = line
        self.field = field

    def __str__(self) -> str:
        where = ""
        if self.source is not None:
            where = self.source
            if self.line is not None:
                where += f":{self.line}"
            where += ": "
        field = f"{self.field}: " if self.field else ""
        return one_line(f"{where}{field}{self.message}")


class UwbUsageError(UwbError):
    """An expected failure that is a usage error (exit 2), found below the CLI layer (e.g. binary to a terminal)."""

    exit_code = 2


def reader_left(err: BaseException) -> bool:
    """Whether ``err`` says stdout's reader went away (``uwb ... | head``: EPIPE). Not an error: the command stops
    quietly, exit 0, as Unix tools do (cli.main); a writer that turns its OSErrors into one error line lets this
    one through."""
    return isinstance(err, OSError) and err.errno == errno.EPIPE


CLOSED_STDOUT = ("standard output is closed (>&-): what this command writes there would be lost; give -o FILE, or "
                 "leave stdout open")  # data for a stdout the caller closed (cli.main, io.streams)


class UwbWarning(UserWarning):
    """What the CLI prints as ``uwb: warning: ...``, issued by the Python API (:mod:`uwbcli.api`) with
    :func:`warnings.warn`: a notebook shows it, ``warnings.simplefilter("error")`` makes it an error."""
