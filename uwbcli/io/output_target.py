"""Where an output path's bytes go: the one rule every writer follows (:func:`output_target`), and binary output
refused on a terminal. :mod:`uwbcli.io.streams` opens outputs by it."""

from __future__ import annotations

import os
import re
import stat
from typing import Literal

from uwbcli.errors import UwbError, UwbUsageError
from uwbcli.model.record import FrozenRecord

TargetKind = Literal["stdout", "in_place", "new", "replace", "linked"]
_FD_LINK = r"^/(?:dev/fd|proc/self/fd|proc/thread-self/fd|proc/\d+/fd)/(\d+)$"  # compiled for such a path only
_STD_FDS = {"/dev/stdin": 0, "/dev/stdout": 1, "/dev/stderr": 2}
_WRITE_BITS = stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH  # none set (chmod a-w, 444): read-only, even for root


class OutputTarget(FrozenRecord):
    """Where an output path's bytes go, by the one rule every writer follows (:func:`output_target`).

    ``kind``: ``stdout`` (``-``); ``in_place`` (a character device, FIFO, socket or ``/dev/stdout``-like path:
    written where it is, never renamed over; ``fd`` when it names one of this process's open files); ``new``
    (nothing there yet); ``replace`` (a regular file with one link: a temporary file beside it, given its mode
    and owner, renamed over it when complete); ``linked`` (a regular file with more than one hard link: the
    temporary file is copied into it when complete, so every link sees the new content). ``target`` is the
    path with symlinks followed: a symlink stays a link, its target is written."""

    path: str
    target: str
    kind: TargetKind
    mode: int | None = None  # the permission bits an existing file keeps
    owner: tuple[int, int] | None = None  # its (uid, gid)
    fd: int | None = None  # in_place through /dev/stdout, /dev/fd/N, /proc/self/fd/N

    def __init__(self, path: str, target: str, kind: TargetKind, mode: int | None = None,
                 owner: tuple[int, int] | None = None, fd: int | None = None) -> None:
        self._init(path=path, target=target, kind=kind, mode=mode, owner=owner, fd=fd)

    @property
    def exists(self) -> bool:
        """A regular file is there already (what ``uwb record`` refuses to overwrite without --force)."""
        return self.kind in ("replace", "linked")


def _follow(path: str) -> tuple[str, int | None, bool]:
    """Follow ``path``'s symlinks hop by hop: (final path, the fd it names if any, whether a hop is under /dev
    or /proc, where files are not ours to rename)."""
    current = os.path.abspath(path)
    special = False
    for _ in range(40):
        fd = _STD_FDS.get(current)
        match = re.match(_FD_LINK, current) if current.startswith(("/dev/fd/", "/proc/")) else None
        if match is not None:
            fd = int(match.group(1))
        if fd is not None:
            return current, fd, True
        special = special or current.startswith(("/dev/", "/proc/"))
        if not os.path.islink(current):
            return current, None, special
        current = os.path.normpath(os.path.join(os.path.dirname(current), os.readlink(current)))
    raise UwbError("too many levels of symbolic links", source=path)


def output_target(path: str) -> OutputTarget:
    """Decide how ``path`` is written (see :class:`OutputTarget`); a directory or a read-only file is an error:
    one this user may not write, or one whose mode has no write bit (``chmod a-w``: read-only for root too, who
    may write anything)."""
    if path == "-":
        return OutputTarget(path, path, "stdout", fd=1)
    target, fd, special = _follow(path)
    try:
        st = os.stat(target)
    except FileNotFoundError:
        if not os.path.isdir(os.path.dirname(target)):
            raise UwbError("no such directory", source=path) from None
        return OutputTarget(path, target, "new")
    except OSError as err:
        raise UwbError(f"cannot write: {err.strerror}", source=path) from None
    if stat.S_ISDIR(st.st_mode):
        raise UwbError("is a directory; give a file name", source=path)
    if fd is not None or special or not stat.S_ISREG(st.st_mode):
        return OutputTarget(path, target, "in_place", fd=fd)
    if not st.st_mode & _WRITE_BITS or not os.access(target, os.W_OK):  # the bits: root's access() is always yes
        raise UwbError("permission denied (the file is read-only)", source=path)
    kind: TargetKind = "linked" if st.st_nlink > 1 else "replace"
    return OutputTarget(path, target, kind, mode=stat.S_IMODE(st.st_mode), owner=(st.st_uid, st.st_gid))


BINARY_TO_TERMINAL = "refusing to write binary MCAP to a terminal; use -o FILE or a pipe"


def refuse_binary_to_terminal(target: OutputTarget) -> None:
    """Binary output (MCAP) to a terminal is a usage error (exit 2): stdout or a special file that is a tty."""
    if target.kind == "stdout" or target.fd is not None:
        fd = 1 if target.fd is None else target.fd
        try:
            tty = os.isatty(fd)
        except OSError:
            tty = False
    elif target.kind == "in_place":
        try:  # only a character device can be a terminal (opening a FIFO here would hand its reader an EOF)
            if not stat.S_ISCHR(os.stat(target.target).st_mode):
                return
            fd = os.open(target.target, os.O_WRONLY | os.O_NOCTTY | os.O_NONBLOCK)
        except OSError:
            return  # opening it for real reports why
        try:
            tty = os.isatty(fd)
        finally:
            os.close(fd)
    else:
        return
    if tty:
        raise UwbUsageError(BINARY_TO_TERMINAL)
