"""Nothing the user recorded is replaced by accident: an output whose path holds a ``uwb record`` MCAP or any
range log (for a writer of range logs: any but an MCAP uwb convert or simulate wrote, a re-run), or a site file
(but for ``uwb survey``, which writes sites), is refused.

A recording holds what no other file does (the device's raw lines, the host's receive times): a track or a
converted log written over it loses them for good; a range log (CSV or MCAP) under a track, a report, a map or a
calibration is lost the same way. :class:`~uwbcli.io.streams.OutputFile`, the one place every file output
passes, calls :func:`refuse_replacing_log` before it writes anything (and so does
:func:`~uwbcli.io.streams.refuse_input_as_output`, which the commands call on their outputs before any work);
the refusal is one line naming the file and what made it, unless the command was given ``--force``
(:func:`set_force`, which the CLI sets for every command from its parsed options; a worker process gets it
through :func:`forcing`).

A recording is recognised cheaply and only positively: an MCAP whose first metadata record (uwb writes its
``uwb`` record first, right after the header: :mod:`uwbcli.io.provenance`) says stage ``record``; only the
first :data:`HEAD_BYTES` bytes are read. A range log likewise (:func:`_range_log_kind`). Anything else (another
MCAP, a track, a raw capture, a file that cannot be read or does not parse) is replaced as before. Special
files (a FIFO, ``/dev/stdout``) are never read, nor a FIFO waited on.
"""

from __future__ import annotations

import json
import os
import re
import stat
import struct
import time
from collections.abc import Iterator
from contextlib import contextmanager

from uwbcli.errors import UwbError
from uwbcli.io.provenance import METADATA_NAME

MCAP_MAGIC = b"\x89MCAP0\r\n"  # every MCAP file's first 8 bytes (io.streams tells MCAP from text by them)
HEAD_BYTES = 4096  # the header and the uwb metadata record up to its stage (within the first ~100 bytes)
_HEADER, _METADATA = 0x01, 0x0C  # MCAP record opcodes
RECORDING_STAGE = "record"

_force: bool | None = None  # the running command's --force; None: it has no such option
_switch = "--force"  # what the refusal tells the user to give (the Python API's is ``force=True``)


def set_force(force: bool | None) -> None:
    """Whether the running command may replace a recording: its ``--force`` (``None``: the command has none)."""
    global _force
    _force = force


def force_setting() -> bool | None:
    """What :func:`set_force` put in effect, to carry to a worker process (:func:`forcing`)."""
    return _force


@contextmanager
def forcing(force: bool | None, switch: str = "--force") -> Iterator[None]:
    """``force`` in effect while a work unit runs (a worker process does not inherit it); ``switch``: what a
    refusal names as the way to replace a recording."""
    global _switch
    saved = _force, _switch
    set_force(force)
    _switch = switch
    try:
        yield
    finally:
        set_force(saved[0])
        _switch = saved[1]


def _string(data: bytes, at: int) -> tuple[str, int]:
    (size,) = struct.unpack_from("<I", data, at)
    end = at + 4 + size
    if end > len(data):
        raise ValueError("past the bytes read")
    return data[at + 4:end].decode("utf-8"), end


def recording_stage(head: bytes) -> str | None:
    """The stage a uwb MCAP's first ``uwb`` metadata record names, from the file's first bytes (``None``: not
    an MCAP, no such record among the first records, or bytes that do not parse; a record cut by the end of
    ``head`` is read as far as it goes: the stage is its second key)."""
    if not head.startswith(MCAP_MAGIC):
        return None
    at = len(MCAP_MAGIC)
    try:
        while at + 9 <= len(head):
            opcode, length = struct.unpack_from("<BQ", head, at)
            body, at = at + 9, at + 9 + length
            if opcode == _HEADER:
                continue
            if opcode != _METADATA:
                return None  # uwb writes its record right after the header
            name, pos = _string(head, body)
            if name != METADATA_NAME:
                continue
            end = min(at, len(head))
            pos += 4  # the map's byte length: read the pairs as far as the bytes go
            while pos < end:
                key, pos = _string(head, pos)
                value, pos = _string(head, pos)
                if key == "stage":
                    return value
            return None
    except (ValueError, struct.error, UnicodeDecodeError):
        return None
    return None


def _head(path: str, size: int = HEAD_BYTES) -> bytes | None:
    """A regular file's first ``size`` bytes; None when missing, unreadable or not a regular file (a
    device is never opened, and a FIFO swapped in after the check is never waited on)."""
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0) | getattr(os, "O_BINARY", 0)
    try:
        if not stat.S_ISREG(os.stat(path).st_mode):
            return None
        fd = os.open(path, flags)  # non-blocking: a FIFO swapped in after the stat reads as nothing
        try:
            return os.read(fd, size)
        finally:
            os.close(fd)
    except OSError:
        return None


RANGE_LOG_STAGES = ("record", "convert", "simulate")  # the uwb commands whose MCAP output is a range log
# what a range-log writer (convert, simulate, record) may replace without --force: an MCAP that uwb convert or
# simulate wrote (a re-run). A CSV range log's origin cannot be read from its header (it may be a dataset's
# original ranges, another tool's log), nor can a ROS bag be made again: those need --force like a recording.
_RERUN_KINDS = ("a range log (uwb convert)", "a range log (uwb simulate)")
_TRACK_COLUMNS = ("x", "y", "status")  # a CSV track's header has these after t,tag; a range log's, anchor ids


def _mcap_ranges(path: str) -> bool:
    """Whether an MCAP without a uwb record (another tool's, a ROS bag's, an older uwb's) lists a range topic
    in its summary: uwb's ``/uwb/ranges`` or a ROS range type the bag reader reads by default."""
    from uwbcli.io.mcap_read import summary_names
    from uwbcli.io.schemas import ROS_RANGE_TYPES, TOPIC_RANGES

    names = summary_names(path)
    if names is None:
        return False
    topics, schemas = names
    known = {t.replace("/msg/", "/") for t in ROS_RANGE_TYPES}  # ROS 1 names them without /msg/
    return TOPIC_RANGES in topics or any(s.replace("/msg/", "/") in known for s in schemas)


def _range_log_kind(head: bytes, path: str) -> str | None:
    """What range log ``path`` holds, positively recognised from its first bytes ``head``: ``"a CSV range log"`` (a
    header ``t,tag[,point],<anchor ids>``, not a track's ``t,tag,x,y,...,status``) or ``"a range log (uwb
    convert)"`` (an MCAP whose uwb record names a stage that writes range logs), ``"a range log (MCAP)"`` (an
    MCAP with no uwb record whose summary lists ``/uwb/ranges`` or a ROS range type: a ROS bag, an older uwb's
    log); None for anything else (a track, another file, a missing or unreadable one)."""
    if head.startswith(MCAP_MAGIC):
        stage = recording_stage(head)
        if stage is None and _mcap_ranges(path):
            return "a range log (MCAP)"
        return f"a range log (uwb {stage})" if stage in RANGE_LOG_STAGES else None
    first = head.split(b"\n", 1)[0].decode("utf-8", errors="replace").lstrip("\ufeff")
    cells = [c.strip() for c in first.rstrip("\r").split(",")]
    if cells[:2] != ["t", "tag"] or len(cells) < 3 or any(c in cells for c in _TRACK_COLUMNS):
        return None
    return "a CSV range log"


_SITE_HEAD = re.compile(rb"\A(?:\xef\xbb\xbf)?\s*\{\s*\"anchors\"\s*:\s*\{")  # a site file's usual start
SITE_STAGES = ("survey", "simulate")  # the uwb stages whose JSON output is a site file
SITE_BYTES = 1 << 20  # a site file is read whole up to this size (a few anchors and points: a few KB)


def _is_site(head: bytes, path: str) -> bool:
    """Whether ``path`` (first bytes ``head``) holds a site file: a JSON object (a BOM or not) whose ``"anchors"``
    is an object, in any key order (docs/formats.md), naming no other ``"format"`` (a calibration table, a bench
    report) and written by no uwb stage but one that writes sites (its ``"metadata"`` record: ``uwb plan --json``'s
    report lists the anchors too, and a re-run replaces it). A file that does not parse is judged by its start
    alone (``{"anchors": {``: a site with a typo is still the user's survey)."""
    if not head.lstrip(b"\xef\xbb\xbf \t\r\n").startswith(b"{"):
        return False
    whole = _head(path, SITE_BYTES + 1)
    try:
        if whole is None or len(whole) > SITE_BYTES:
            raise ValueError("not read whole")
        doc = json.loads(whole.decode("utf-8-sig"))
    except ValueError:  # not read whole, not UTF-8, not JSON
        return bool(_SITE_HEAD.match(head))
    if not isinstance(doc, dict) or not isinstance(doc.get("anchors"), dict) or "format" in doc:
        return False
    meta = doc.get("metadata")
    stage = meta.get("stage") if isinstance(meta, dict) else None
    return stage is None or stage in SITE_STAGES


def refuse_replacing_log(path: str, target: str | None = None, *, range_log: bool = False,
                         site: bool = False) -> None:
    """Refuse, unless the command was given ``--force``, to write over what ``target`` (the regular file
    ``path`` leads to) holds when that is a recording (named with its modification time) or any range log: a
    CSV or MCAP that reads as one (:func:`_range_log_kind`); one line naming the file. A
    writer of range logs (``range_log`` true: ``convert``, ``simulate``, ``record``) replaces only an MCAP that
    uwb convert or simulate wrote (a re-run), not a CSV range log, a ROS bag or another tool's MCAP. A site file
    (:func:`_is_site`: the surveyed anchors every stage reads) is refused too, but
    to a writer of sites (``site`` true: ``uwb survey``, whose job that is). One read of
    the first :data:`HEAD_BYTES` bytes (an MCAP with no uwb record: its summary too); a missing, unreadable or
    special file is never refused."""
    if _force or path == "-":
        return
    where = target or path
    head = _head(where)
    if not head:
        return
    how = f"use {_switch} to replace it, or write elsewhere" if _force is False else "write elsewhere"
    if recording_stage(head) == RECORDING_STAGE:
        try:
            when = time.strftime("%Y-%m-%d %H:%M", time.localtime(os.stat(where).st_mtime))
        except OSError:
            when = "time unknown"
        raise UwbError(f"{path} is a recording (uwb record, {when}); it is not replaced ({how})")
    kind = _range_log_kind(head, where)
    if range_log and kind in _RERUN_KINDS:
        kind = None  # a range-log writer's re-run replaces what uwb convert / simulate wrote
    if kind is None and not site and _is_site(head, where):
        kind = "a site file"
    if kind is not None:
        raise UwbError(f"{path} is {kind}; it is not replaced ({how})")
