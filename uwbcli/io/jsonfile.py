"""Reading and writing the JSON documents (site, calibration table, reports): one place for the rules.

Reading rejects duplicate keys (JSON allows them; a surveyed site with two "A0" entries is a mistake),
integers of more than :data:`MAX_INT_DIGITS` digits, nesting deeper than :data:`MAX_DEPTH` and a document over
:data:`MAX_JSON_BYTES` (``--site /dev/zero`` took 24 GB before it was killed), and names the
line of a syntax error (``NaN``, ``Infinity`` and numbers that overflow to infinity are left to each field's
check: every number field must be finite).
Writing is indented, ends with a newline and is atomic (or goes to ``-``).
"""

from __future__ import annotations

import json
import math
from typing import Any

from uwbcli.errors import UwbError
from uwbcli.io.provenance import with_metadata
from uwbcli.io.streams import display_name, open_binary_input, open_text_output

MAX_INT_DIGITS = 18  # a count or a coordinate never needs more; Python's int() refuses 4300+ digits anyway
MAX_DEPTH = 64  # nesting levels: a site or calibration file has 4 or 5
MAX_JSON_BYTES = 64 << 20  # a site of 10^5 reference points is 5 MB, a 64 x 64 channel table 2 MB


class _Rejected(ValueError):
    pass


def _parse_int(text: str) -> int:
    if len(text.lstrip("-")) > MAX_INT_DIGITS:
        raise _Rejected(f"integer {text[:20]}... has {len(text)} digits (at most {MAX_INT_DIGITS})")
    return int(text)


def _depth_exceeds(text: str, limit: int) -> int | None:
    """The line where the brackets nest deeper than ``limit`` (outside strings), or None."""
    depth = 0
    in_string = escaped = False
    line = 1
    for ch in text:
        if in_string:
            if escaped:
                escaped = False
            elif ch == "\\":
                escaped = True
            elif ch == '"':
                in_string = False
        elif ch == '"':
            in_string = True
        elif ch in "[{":
            depth += 1
            if depth > limit:
                return line
        elif ch in "]}":
            depth -= 1
        if ch == "\n":
            line += 1
    return None


def _reject_duplicate_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    seen: dict[str, Any] = {}
    for key, value in pairs:
        if key in seen:
            raise ValueError(f"duplicate key {key!r}")
        seen[key] = value
    return seen


def read_json(path: str) -> tuple[Any, str]:
    """The decoded document of a path or ``-``, and the source name to put in messages."""
    source = display_name(path)
    with open_binary_input(path) as stream:
        data = stream.read(MAX_JSON_BYTES + 1)  # bounded: a device or an endless pipe is not read to exhaustion
    if len(data) > MAX_JSON_BYTES:
        raise UwbError(f"larger than {MAX_JSON_BYTES >> 20} MiB: not a site, calibration table or report",
                       source=source)
    body = data.removeprefix(b"\xef\xbb\xbf")  # a BOM (Notepad) is no error; offsets below are the body's
    try:
        text = body.decode("utf-8")
    except UnicodeDecodeError as err:  # JSON is UTF-8 (RFC 8259): a replaced byte would change an anchor's id
        line = body[:err.start].count(b"\n") + 1
        raise UwbError(f"not UTF-8 text (byte 0x{body[err.start]:02x}): save the file as UTF-8", source=source,
                       line=line) from None
    return parse_json_text(text, source), source


def parse_json_text(text: str, source: str) -> Any:
    """A JSON document under this module's rules (see the module docstring); one UwbError otherwise."""
    if text.count("[") + text.count("{") > MAX_DEPTH:
        deep = _depth_exceeds(text, MAX_DEPTH)
        if deep is not None:
            raise UwbError(f"not valid JSON: nested deeper than {MAX_DEPTH} levels", source=source, line=deep)
    try:
        return json.loads(text, object_pairs_hook=_reject_duplicate_keys, parse_int=_parse_int)
    except json.JSONDecodeError as err:
        raise UwbError(f"not valid JSON: {err.msg}", source=source, line=err.lineno) from None
    except RecursionError:
        raise UwbError(f"not valid JSON: nested deeper than {MAX_DEPTH} levels", source=source) from None
    except ValueError as err:  # a duplicate key, a huge integer
        raise UwbError(str(err), source=source) from None


def _finite_or_null(doc: Any) -> Any:
    """``doc`` with every NaN or infinite float replaced by None (JSON has no NaN: ``null``, "not determined")."""
    if isinstance(doc, float):
        return doc if math.isfinite(doc) else None
    if isinstance(doc, dict):
        return {k: _finite_or_null(v) for k, v in doc.items()}
    if isinstance(doc, (list, tuple)):
        return [_finite_or_null(v) for v in doc]
    return doc


def write_json(doc: Any, path: str, *, site: bool = False) -> None:
    """Write ``doc`` with the ``"metadata"`` record of :mod:`uwbcli.io.provenance` added (an object only). A
    number that is not finite is written ``null`` (valid JSON for every reader; docs/formats.md). ``site``: the
    document is a site file, which may replace one (:func:`~uwbcli.io.recording_guard.refuse_replacing_log`)."""
    doc = with_metadata(doc)
    try:
        text = json.dumps(doc, indent=2, allow_nan=False)
    except ValueError:  # a NaN somewhere (rare): the slower walk over the document
        text = json.dumps(_finite_or_null(doc), indent=2, allow_nan=False)
    with open_text_output(path, site=site) as out:
        out.write(text + "\n")
