"""A capture file to an MCAP range log in one call: the work unit of ``uwb record --input`` with several
captures (``uwbcli.parallel`` runs it here or in a worker: paths and options in, a summary line out)."""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from uwbcli.errors import UwbError
from uwbcli.record.session import Recorder, RecordOptions

if TYPE_CHECKING:
    from uwbcli.io.streams import OutputTarget
    from uwbcli.record.inputs import RecordInput
    from uwbcli.record.stats import RecordStats, Status


def record_to(rec: RecordInput, output: str, target: OutputTarget, options: RecordOptions,
              stop: threading.Event | None = None, on_status: Callable[[Status], None] | None = None,
              started: Callable[[], None] | None = None, stopping: Callable[[], None] | None = None,
              anchors: dict[str, tuple[float, ...]] | None = None) -> RecordStats:
    """Record ``rec`` (an opened port or capture) to ``output`` until it ends or ``stop`` is set; the file is
    closed with its summary and metadata. ``started`` is called once the output is open, ``stopping`` before
    the source is closed (a live view ends there); ``anchors``: the site's, written to ``/uwb/anchors``."""
    from uwbcli.io.rangelog_write import McapRangeLogWriter
    from uwbcli.record.output import open_record_output

    out_name = "<stdout>" if output == "-" else output
    with open_record_output(output, target) as out:  # a file takes its name at the first epoch
        recorder = Recorder(rec.source, rec.parser, McapRangeLogWriter(out, anchors=anchors,
                                                                         compression=options.compression), options,
                            on_status=on_status, output=out)
        if started is not None:
            started()
        try:
            return recorder.run(stop or threading.Event())
        finally:
            if stopping is not None:
                stopping()
            rec.source.close()
            recorder.finish({**options.metadata(out_name), **rec.metadata})


def record_file(input_path: str, output: str, fmt: Any, start: str | None, date_text: str | None, period: float,
                options: RecordOptions, force: bool, table: dict[str, Any] | None = None) -> str:
    """``input_path`` (a capture) to ``output``; its summary line. No epoch is an error and writes nothing."""
    from uwbcli.record.inputs import open_capture
    from uwbcli.record.output import check_record_output

    target = check_record_output(output, [input_path], force)
    rec = open_capture(input_path, fmt, start, date_text, period, table)
    try:
        stats = record_to(rec, output, target, options)
    finally:
        rec.close()
    if not stats.total_epochs:
        raise UwbError(no_epoch_message(stats, rec.format, output, getattr(rec.parser, "first_problem", "")),
                       source=rec.source.name)
    return f"{stats.summary()} -> {output}"


def no_epoch_message(stats: Any, fmt: str, output: str, problem: str = "") -> str:
    """Why a recording wrote no epoch (and that the output was not written); ``problem``: the parser's first
    bad field (the table reader's), named first."""
    from uwbcli.io.devices import recognise, zero_epoch_hint

    hint = problem or zero_epoch_hint(fmt, stats.counters, bytes(stats.bad_sample))  # type: ignore[arg-type]
    if not problem and stats.counters["bad_lines"] and recognise(bytes(stats.bad_sample)):
        hint = recognise(bytes(stats.bad_sample))
    lines = stats.counters["bad_lines"]
    what = f"no epochs ({lines} bad line(s) as {fmt})" if lines else f"no epochs as {fmt}"
    kept = "" if output == "-" else f"; {output} not written"
    return what + (f": {hint}" if hint else "") + kept
