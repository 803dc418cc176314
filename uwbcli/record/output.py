"""Where ``uwb record`` writes: a file that takes its name only once it holds an epoch.

The output follows the rule every writer follows (:func:`~uwbcli.io.output_target.output_target`): a symlink is
followed to its target (the link stays a link); a character device, FIFO or ``/dev/stdout`` is written in place
from the start; a file is written under a temporary name beside its target until :meth:`RecordOutput.commit`
(called by the recorder at the first epoch kept) gives it the name (rename, keeping an existing file's mode; a
hard-linked file gets the bytes copied into it), after which the file is written in place, so what was
flushed survives a crash (as a live recording needs). A recording that ends without an epoch never commits:
its temporary file is removed and whatever was at the target path is left alone. ``-`` is stdout.

An existing recording is never replaced unless asked (:func:`check_record_output`, ``--force``).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from typing import BinaryIO

from uwbcli.errors import UwbError
from uwbcli.io.recording_guard import refuse_replacing_log
from uwbcli.io.streams import (
    OutputFile,
    OutputTarget,
    output_target,
    refuse_binary_to_terminal,
    refuse_input_as_output,
)


class RecordOutput:
    """The stream interface the MCAP writer uses, over an :class:`~uwbcli.io.streams.OutputFile`."""

    def __init__(self, path: str, target: OutputTarget | None = None) -> None:
        self.path = path
        self._out = OutputFile(path, target, range_log=True)

    @property
    def committed(self) -> bool:
        return self._out.committed

    @property
    def in_file(self) -> bool:
        """Whether the recording goes to a file (not stdout, a pipe or a device, which keep none of it)."""
        return self._out.where.kind not in ("stdout", "in_place")

    def write(self, data: bytes) -> int:
        return self._out.handle.write(data)

    def tell(self) -> int:
        return self._out.handle.tell()

    def flush(self) -> None:
        self._out.handle.flush()

    def seekable(self) -> bool:
        return False

    def commit(self) -> None:
        """Give the file its name (once): from now on it replaces what was at ``path``."""
        self._out.commit()

    def close(self) -> None:
        self._out.close()


def check_record_output(path: str, inputs: Iterable[str | None], force: bool) -> OutputTarget:
    """Before anything is opened: the output is not an input (the capture itself), and an existing file is
    replaced only with ``force`` (a recording is named as one: :mod:`uwbcli.io.recording_guard`). Returns where
    the recording goes."""
    refuse_input_as_output(path, inputs, range_log=True)
    target = output_target(path)
    refuse_binary_to_terminal(target)
    if target.exists and not force:
        refuse_replacing_log(path, target.target, range_log=True)
        raise UwbError("exists (a previous recording?): pass --force to overwrite it, or choose another -o",
                       source=path)
    return target


@contextmanager
def open_record_output(path: str, target: OutputTarget | None = None) -> Iterator[BinaryIO]:
    """The recording's output, a :class:`RecordOutput` (closed, and its temporary file removed when it was never
    committed, at the end of the block). Stdout and special files are committed from the start."""
    from uwbcli.io.diskfull import out_of_space

    record_out = RecordOutput(path, target)
    try:
        yield record_out  # type: ignore[misc]
    except OSError as err:
        if not out_of_space(err):
            raise
        kept = ("nothing was written" if not record_out.committed else "nothing more can be written there"
                if not record_out.in_file else
                "what was recorded so far is kept (cut short: `uwb info` and `convert` read its complete chunks)")
        try:
            record_out.close()
        except (OSError, UwbError):  # the same full disk again, as the close's own line: this one says more
            pass
        raise UwbError(f"cannot write: {err.strerror}: the recording stopped; {kept}",
                       source="<stdout>" if path == "-" else path) from None
    finally:
        record_out.close()
