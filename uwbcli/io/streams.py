"""Opening inputs and outputs: a path or ``-``, pipes included, MCAP told from text by its magic bytes."""

from __future__ import annotations

import errno
import io
import os
import stat
import sys
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager, suppress
from typing import IO, BinaryIO

from uwbcli.errors import CLOSED_STDOUT, UwbError, UwbUsageError
from uwbcli.io.diskfull import copy_into, out_of_space, out_of_space_error, write_error
from uwbcli.io.output_target import (  # noqa: F401  (the rule's names, imported from here by callers)
    BINARY_TO_TERMINAL,
    OutputTarget,
    TargetKind,
    output_target,
    refuse_binary_to_terminal,
)
from uwbcli.io.recording_guard import MCAP_MAGIC, refuse_replacing_log
from uwbcli.io.stops import interruption, writing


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


def is_stream(path: str, std_fd: int) -> bool:
    """Whether ``path`` (``-``: the standard stream ``std_fd``) is not a file but a pipe, FIFO, terminal,
    socket or device, where data arrives (or is awaited) as it happens: then rows go out one by one, flushed.
    A regular file, a directory (a ROS 2 bag folder: read again as a file is) and a path that does not exist
    yet (an output to create) are files."""
    try:
        mode = os.fstat(std_fd).st_mode if path == "-" else os.stat(path).st_mode
    except OSError:
        return path == "-"
    return not (stat.S_ISREG(mode) or stat.S_ISDIR(mode))


def stop_keeps_partial(log_path: str, output: str) -> bool:
    """Whether a stop after some rows commits them at ``output``: yes for a live log (its end is a stop) or a path
    with no earlier file, or one written in place (``-``, ``/dev/stdout``, ``/dev/fd/N``, a FIFO: what
    :func:`output_target` writes where it is, the rows are there already); no when the log is a file (it can
    simply be read again) and ``output`` holds an earlier file, which is then left as it was rather than
    replaced by part of a new one."""
    return is_stream(log_path, 0) or not output_target(output).exists


def reread_path(path: str) -> str | None:
    """Whether ``path`` (``-``: stdin) can be read twice: a path to read it a first time without consuming it (a
    regular file or a directory such as a ROS 2 bag: itself; stdin that is a regular file, ``< log.mcap``:
    Linux ``/proc/self/fd/0``, a new open file description, so stdin stays where it was). None for a pipe, a
    FIFO, ``<(...)``, a terminal or device (a first pass would eat what the real one is to read), a path that
    does not exist, or stdin without /proc."""
    reread = path if path != "-" else "/proc/self/fd/0"
    try:
        mode = os.stat(path).st_mode if path != "-" else os.fstat(0).st_mode
    except OSError:
        return None
    usable = stat.S_ISREG(mode) or (stat.S_ISDIR(mode) and path != "-")
    return reread if usable and os.path.exists(reread) else None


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

    ``mcap.writer.Writer`` calls ``tell()``, which fails with "Illegal seek" on a pipe."""

    def __init__(self, stream: BinaryIO, *, owns: bool = False) -> None:
        super().__init__()
        self._stream = stream
        self._count = 0
        self._owns = owns  # close the stream too (a special file this writer opened)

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
        if not self._stream.closed:
            self._stream.flush()

    def close(self) -> None:
        if not self.closed:
            try:
                self.flush()
            finally:
                super().close()
                if self._owns:
                    self._stream.close()


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def file_identity(path: str) -> tuple[int, int] | str:
    """What makes two paths one file: its (device, inode) (hard links, symlinks, ``./x`` and ``x`` alike), or
    its real path when nothing is there (yet). The one test of "the same file" for inputs named twice and for
    two outputs at one place."""
    try:
        st = os.stat(path)
    except OSError:
        return os.path.realpath(path)
    return st.st_dev, st.st_ino


def _same(a: os.stat_result, b: os.stat_result) -> bool:
    return os.path.samestat(a, b) and stat.S_ISREG(a.st_mode)


def refuse_stdin_twice(inputs: Iterable[str | None]) -> None:
    """Standard input (``-``) named for two inputs (``uwb localize - --site -``) is a usage error, before any is
    read: the second would find it empty (and say so about the wrong file)."""
    if sum(1 for path in inputs if path == "-") > 1:
        raise UwbUsageError("stdin (-) can be read only once: it is given for two inputs")


def _output_identity(path: str) -> tuple[int, int] | str:
    """Where an output goes, for :func:`refuse_shared_output`: ``-`` is what stdout is open on (so ``-`` and
    ``/dev/stdout`` or ``/dev/fd/1`` are one place), a path :func:`file_identity`; a character device is nowhere:
    the null device drops each output, a terminal shows each (``--json /dev/stderr`` with the table on stdout, both
    on one terminal, loses nothing); a pipe or a file is one place (its reader gets both documents run together,
    or the second replaces the first)."""
    try:
        st = os.fstat(1) if path == "-" else os.stat(path)
    except OSError:
        return "-" if path == "-" else file_identity(path)
    if stat.S_ISCHR(st.st_mode):
        return f"device:{path}"
    return st.st_dev, st.st_ino


def refuse_shared_output(outputs: dict[str, str | None]) -> None:
    """Two outputs of one command (option -> path) at one place: both ``-`` or ``-`` and ``/dev/stdout`` (two
    documents on one stream), or one file (by path, or device and inode; the second would replace the first). A
    usage error, before any work."""
    seen: list[tuple[str, str]] = []
    for option, path in outputs.items():
        if path is None:
            continue
        for other, earlier in seen:
            if path == earlier == "-" or _output_identity(path) == _output_identity(earlier):
                where = "stdout" if "-" in (path, earlier) else f"the file {path}"
                raise UwbUsageError(f"{other} and {option} both write to {where}: give them different places")
        seen.append((option, path))


def refuse_input_as_output(output: str | None, inputs: Iterable[str | None], what: str = "output", *,
                           range_log: bool = False, site: bool = False) -> None:
    """An output that is one of the inputs (the same file, by device and inode: links, ``./x`` and ``x`` alike)
    is refused before anything is read or written: one line naming both; so is a recording, and unless the
    output is itself a range log (``range_log``: convert, simulate, record) any range log
    (:func:`~uwbcli.io.recording_guard.refuse_replacing_log`, without --force), stdin given for two inputs
    (:func:`refuse_stdin_twice`), and an output that cannot be written (:func:`output_target`: its folder
    missing, a folder there, read-only)."""
    inputs = list(inputs)
    refuse_stdin_twice(inputs)
    if output is None:
        return
    if output != "-":  # a missing folder, a folder or a read-only file at the path: refused now, not after the work
        output_target(output)
    try:
        out_stat = os.fstat(1) if output == "-" else os.stat(output)
    except OSError:
        return  # nothing there yet (or not reachable): it cannot be an input
    for path in filter(None, inputs):  # None: an input not given ("": no file either)
        try:
            in_stat = os.fstat(0) if path == "-" else os.stat(path)
        except OSError:
            continue
        if _same(in_stat, out_stat):
            out_name = "<stdout>" if output == "-" else output
            raise UwbError(f"{what} {out_name} is the input {display_name(path)} (the same file): writing it "
                           "would destroy the input; write elsewhere")
    if output != "-":  # before any work; OutputFile checks again as it opens the output
        refuse_replacing_log(output, range_log=range_log, site=site)


def _new_part_file(directory: str) -> tuple[int, str]:
    """A new empty file ``.uwb-<pid>-<n>.part`` in ``directory``, private (0600), opened for writing, and its
    absolute path: what ``tempfile.mkstemp`` gives, without importing tempfile (with the random, shutil, bz2 and
    lzma modules it loads, about 12 M instructions: 2 % of a short `uwb localize`). O_EXCL and O_NOFOLLOW: an
    existing name (a killed run's leftover, a link) is never opened, the next number is tried."""
    flags = os.O_RDWR | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_BINARY", 0)
    for n in range(10000):  # tempfile's TMP_MAX
        path = os.path.abspath(os.path.join(directory, f".uwb-{os.getpid()}-{n}.part"))
        try:
            return os.open(path, flags, 0o600), path
        except FileExistsError:
            continue
    raise FileExistsError(errno.EEXIST, "no unused temporary name", directory)


class OutputFile:
    """A binary output opened by the rule of :func:`output_target`: bytes go to :attr:`handle`; :meth:`commit`
    makes them the file at the path (rename, or copy into a hard-linked file; nothing to do in place), after
    which writing goes on in place; :meth:`close` without a commit leaves the path as it was. A recording at the
    path, or a range log unless ``range_log`` (the output is one), a site file unless ``site``, is refused first
    (:func:`~uwbcli.io.recording_guard.refuse_replacing_log`)."""

    def __init__(self, path: str, target: OutputTarget | None = None, *, binary: bool = True,
                 range_log: bool = False, site: bool = False) -> None:
        self.path = path
        self.where = target if target is not None else output_target(path)
        self.tmp: str | None = None
        self.committed = False
        where = self.where
        if binary:
            refuse_binary_to_terminal(where)
        if where.kind == "stdout":
            self.handle: BinaryIO = TellingWriter(sys.stdout.buffer)  # type: ignore[assignment]
            self.committed = True
            return
        if where.kind == "in_place":
            try:
                if where.fd is not None:
                    if where.fd == 1 and getattr(sys.stdout, "closed_by_caller", False):  # cli.main: `>&-`
                        raise UwbError(CLOSED_STDOUT)
                    sys.stdout.flush()
                    self.handle = TellingWriter(os.fdopen(os.dup(where.fd), "wb"), owns=True)  # type: ignore[assignment]
                else:
                    self.handle = TellingWriter(open(where.target, "wb"), owns=True)  # type: ignore[assignment]
            except OSError as err:
                raise UwbError(f"cannot write: {err.strerror}", source=path) from None
            self.committed = True
            return
        refuse_replacing_log(path, where.target, range_log=range_log, site=site)  # a regular file there, or none
        try:
            fd, self.tmp = _new_part_file(os.path.dirname(where.target))
        except OSError as err:
            raise UwbError(f"cannot write here: {err.strerror}", source=path) from None
        self.handle = os.fdopen(fd, "wb")

    def commit(self) -> None:
        """Give the bytes so far the path's name (once); a signal waits until this is done."""
        if self.committed:
            return
        with writing():
            self.handle.flush()
            assert self.tmp is not None
            where = self.where
            try:
                if where.kind == "linked":  # same inode: every hard link sees the new content, mode kept
                    copy_into(self.tmp, where.target)  # its space reserved first: a full disk leaves it as it was
                    self.handle.close()
                    self.handle = open(where.target, "ab")  # further writes go in place
                    os.unlink(self.tmp)
                else:
                    os.chmod(self.tmp, where.mode if where.mode is not None else 0o666 & ~_umask())
                    if where.owner is not None and os.geteuid() == 0:
                        try:
                            os.chown(self.tmp, *where.owner)
                        except OSError:
                            pass
                    os.replace(self.tmp, where.target)
            except OSError as err:  # a full disk: a linked file's space was reserved first, its content kept
                raise write_error(err, self.path) from None
            self.tmp = None
            self.committed = True

    def close(self) -> None:
        """Close; an uncommitted temporary file is removed (the path keeps what it had)."""
        with writing():
            try:
                if self.where.kind == "stdout":
                    self.handle.flush()
                else:
                    self.handle.close()
            except OSError as err:  # a committed output's error stands (out of space: one line), an uncommitted one
                if self.tmp is None:  # is discarded
                    raise (out_of_space_error(err, self.path, kept=False) if out_of_space(err) else err) from None
            finally:
                if self.tmp is not None:
                    with suppress(FileNotFoundError):
                        os.unlink(self.tmp)
                    self.tmp = None


KeepPartial = bool | Callable[[], bool]


@contextmanager
def open_binary_output(path: str, *, keep_partial: KeepPartial = False, binary: bool = True,
                       range_log: bool = False, site: bool = False) -> Iterator[BinaryIO]:
    """A binary writer for a path or ``-`` (stdout), by the rule of :func:`output_target`: a file is written
    whole (temporary file, then rename or copy), a special file in place.

    On an exception inside the block the path is left as it was (nothing half-written replaces a good file);
    with ``keep_partial`` an interruption (Ctrl-C, SIGTERM, SIGHUP: :func:`~uwbcli.io.stops.interruption`) commits what
    was written, for the writers of rows (a track) whose caller has closed its format first; a callable
    ``keep_partial`` is asked then (whether a row was written): false, and the path is left as it was (a stop
    before the first row never replaces an old file with an empty one). For outputs that
    must survive a crash mid-write (``uwb record``), see :class:`OutputFile`'s ``commit`` at the first record.
    Binary output to a terminal is refused (:func:`refuse_binary_to_terminal`) unless ``binary`` is false (text);
    ``range_log``: the output is a range log, ``site`` a site file (see :class:`OutputFile`).
    """
    out = OutputFile(path, binary=binary, range_log=range_log, site=site)
    try:
        yield out.handle
        out.commit()
    except BaseException as err:
        if interruption(err) is not None and (keep_partial() if callable(keep_partial) else keep_partial):
            out.commit()
        if out_of_space(err):
            raise out_of_space_error(err, path, kept=not out.committed) from None  # type: ignore[arg-type]
        raise
    finally:
        out.close()


@contextmanager
def open_live_binary_output(path: str) -> Iterator[BinaryIO]:
    """A binary writer that writes in place from the start (a special file or stdout; a file is committed at
    once), so what was flushed survives a crash."""
    out = OutputFile(path)
    try:
        out.commit()
        yield out.handle
    finally:
        out.close()


@contextmanager
def open_text_output(path: str, *, keep_partial: KeepPartial = False, range_log: bool = False,
                     site: bool = False) -> Iterator[IO[str]]:
    """A text writer (UTF-8, LF) for a path (see :func:`open_binary_output`) or ``-`` (stdout)."""
    if path == "-":
        yield sys.stdout
        sys.stdout.flush()
        return
    with open_binary_output(path, keep_partial=keep_partial, binary=False, range_log=range_log, site=site) as raw:
        text = io.TextIOWrapper(raw, encoding="utf-8", newline="\n")
        try:
            yield text
        finally:
            with writing():
                text.flush()
                text.detach()

