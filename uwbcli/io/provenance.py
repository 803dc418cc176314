"""What made a file: the ``uwb`` metadata record of every MCAP and the ``"metadata"`` key of every JSON uwb writes.

The record holds the uwb version, the stage, the stage's options as parsed (the method, its tuning) and, for
the small JSON inputs that decide the numbers (site, calibration, truth), their file name and SHA-256. It says
what decides a file's numbers, never where or how the work ran: not the command line (its paths and order
differ between runs of the same work), nor the options that only place the work or its outputs or choose how
an output is encoded (its format, an MCAP's chunks and topics: ``EXECUTION_OPTIONS``), so ``--jobs N`` and
``--dask`` write the same bytes as a sequential run, and ``-o t.mcap`` the same as ``--format mcap -o t.mcap``. The
CLI sets it once per command (:func:`set_run`, before the command runs); a library caller that sets nothing
still gets the version. Readers never require it: a file without it is as valid as before.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from uwbcli import __version__

METADATA_NAME = "uwb"  # the MCAP metadata record's name (JSON documents: the key "metadata")
HASHED_OPTIONS = {"site_path": "site", "calibration_path": "calibration", "truth_path": "truth",
                  "channel_truth_path": "channel_truth", "path_path": "reference_path"}
EXECUTION_OPTIONS = {"log_paths", "logs", "input_paths", "more_inputs", "output", "out_dir", "jobs", "dask_address",
                     "quiet", "table_style", "force", "json_path", "markdown_path", "plot_dir", "mcap_path",
                     "live_address",
                     "mcap_compression", "foxglove", "fmt"}  # how an output is encoded (format, chunks, topics)
MAX_HASHED_BYTES = 64 * 1024 * 1024  # inputs larger than this are named, not hashed

_run: dict[str, Any] = {}


def _json_safe(value: Any) -> Any:
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return str(value)


def file_reference(path: str) -> dict[str, Any]:
    """``{"file": path, "sha256": ...}`` (no hash for ``-``, a special file, or one too big to read twice)."""
    from hashlib import sha256  # only a file's reference needs it (OpenSSL's load: not on every run)

    ref: dict[str, Any] = {"file": path}
    try:
        if path != "-" and os.path.isfile(path) and os.path.getsize(path) <= MAX_HASHED_BYTES:
            with open(path, "rb") as f:
                ref["sha256"] = sha256(f.read()).hexdigest()
    except OSError:
        pass
    return ref


def set_run(stage: str, options: dict[str, Any]) -> None:
    """Remember the command being run (its options as parsed) for every file it writes."""
    _run.clear()
    _run["stage"] = stage
    _run["options"] = _json_safe({k: v for k, v in options.items() if k not in EXECUTION_OPTIONS})
    for option, name in HASHED_OPTIONS.items():
        if options.get(option):
            _run[name] = _Unhashed(str(options[option]))


class _Unhashed(str):
    """An input file whose reference (:func:`file_reference`) is taken when a record is first needed: a run
    that writes no metadata (a CSV track) neither reads its inputs twice nor loads hashlib."""


def _record() -> dict[str, Any]:
    for name, value in _run.items():
        if isinstance(value, _Unhashed):
            _run[name] = file_reference(str(value))
    return _run


def current_run() -> dict[str, Any]:
    """The record :func:`set_run` put in effect (a copy), to carry to a worker process (:func:`running`)."""
    return dict(_record())


@contextmanager
def running(record: dict[str, Any]) -> Iterator[None]:
    """``record`` in effect while a work unit runs (in a worker process, which does not inherit it)."""
    saved = dict(_run)
    _run.clear()
    _run.update(record)
    try:
        yield
    finally:
        _run.clear()
        _run.update(saved)


def run_metadata(**extra: Any) -> dict[str, Any]:
    """The record: version, stage, options, input files (as set), and ``extra`` (e.g. the method)."""
    return {"uwb_version": __version__, **_record(), **{k: _json_safe(v) for k, v in extra.items() if v is not None}}


def with_metadata(doc: Any, **extra: Any) -> Any:
    """A JSON document with the record under ``"metadata"`` (added, never renaming a key; not a dict: as is)."""
    if not isinstance(doc, dict):
        return doc
    return {**doc, "metadata": run_metadata(**extra)}
