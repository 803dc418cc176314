"""A full disk while an output is written: one error line naming the output (never a traceback), and an existing
output is left as it was, a hard-linked one included (its space is reserved before its content is touched).

``ENOSPC`` (no space), ``EDQUOT`` (quota) and ``EFBIG`` (file too large) only ever come from writing, so they are
told apart from a reader's errors by their number (:func:`out_of_space`).
"""

from __future__ import annotations

import errno
import os

from uwbcli.errors import UwbError

OUT_OF_SPACE = frozenset(getattr(errno, name) for name in ("ENOSPC", "EDQUOT", "EFBIG") if hasattr(errno, name))


def out_of_space(err: BaseException) -> bool:
    """Whether ``err`` is a write that found no room (disk full, quota, file size limit)."""
    return isinstance(err, OSError) and err.errno in OUT_OF_SPACE


def out_of_space_error(err: OSError, path: str | None, kept: bool = True) -> UwbError:
    """The one line for :func:`out_of_space` ``err`` while writing ``path`` (``-``: stdout; None: not known);
    ``kept``: the output was not committed yet, so what was at the path is left as it was."""
    if path in ("-", None) or not kept:
        return UwbError(f"cannot write: {err.strerror}", source="<stdout>" if path == "-" else path)
    return UwbError(f"cannot write: {err.strerror} (the output is not written; what was at the path is kept)",
                    source=path)


def write_error(err: OSError, path: str, kept: bool = True) -> UwbError:
    """The one line for an error writing ``path``: :func:`out_of_space_error`'s (only a full disk's says what was
    kept)."""
    return out_of_space_error(err, path, kept and out_of_space(err))


def copy_into(source: str, target: str) -> None:
    """Copy the file ``source`` into the existing file ``target`` (the same inode: every hard link sees the new
    content, its mode is kept). The new size is reserved in ``target`` first (``posix_fallocate``, which leaves
    its bytes as they are), so a full disk raises before anything of ``target`` is overwritten; the new bytes
    are then written over the old ones and the file is cut to their length."""
    import shutil  # (bz2, lzma with it: only this rare case needs it)

    with open(source, "rb") as src, open(target, "r+b") as dst:
        fd = dst.fileno()
        old_size = os.fstat(fd).st_size
        size = os.fstat(src.fileno()).st_size
        allocate = getattr(os, "posix_fallocate", None)
        if allocate is not None and size > 0:
            try:
                allocate(fd, 0, size)
            except OSError as err:
                os.ftruncate(fd, old_size)  # a failed reservation may have grown the file: its old bytes are intact
                if err.errno not in (errno.EOPNOTSUPP, errno.EINVAL, errno.ENOSYS):
                    raise  # (a file system that cannot reserve space is written as before)
        shutil.copyfileobj(src, dst, 1 << 20)
        dst.truncate()
        dst.flush()
        os.fsync(fd)
