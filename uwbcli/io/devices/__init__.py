"""Device line formats: pure, table-driven parsers that take bytes chunks and yield records.

    parser = make_parser("trek1000")
    for chunk in chunks:                  # any split; b"" = no data yet
        for record in parser.feed(chunk):  # TagRanges | AnchorRanges | DeviceLine
            ...
    records = list(parser.finish())       # the partial tail and any pending epoch
    parser.counters                       # lines, reports, drops, resets, rejects ...

No parser raises on any byte sequence. Formats: ``trek1000`` (EVK1000 serial stream or a text capture of
it), ``rtls`` (DecaRangeRTLS PC-app log files), ``dwm1001`` (DWM1001 shell ``lec`` output), ``ros`` (a ROS
driver's text log of ``[u'mc', ...]`` lists), ``table`` (any logger's delimited table: ``table.py``).
:func:`recognise` names what a sample that no parser takes looks like (EVK1000 ``ia``/``ta`` lines, a table).
"""

from __future__ import annotations

import re
from collections import Counter
from typing import Any, get_args

from uwbcli.io.devices.base import LineParser, SeqTracker
from uwbcli.io.devices.dwm1001 import Dwm1001Parser
from uwbcli.io.devices.framing import LineFramer
from uwbcli.io.devices.records import AnchorRanges, DeviceFormat, DeviceLine, Record, ReportKind, TagRanges
from uwbcli.io.devices.ros_text import RosTextParser
from uwbcli.io.devices.rtls_log import RtlsLogParser, date_from_filename
from uwbcli.io.devices.table import TableParser
from uwbcli.io.devices.trek1000 import Trek1000Parser, format_report

PARSERS: dict[DeviceFormat, type[LineParser]] = {
    "trek1000": Trek1000Parser,
    "rtls": RtlsLogParser,
    "dwm1001": Dwm1001Parser,
    "ros": RosTextParser,
    "table": TableParser,
}
FORMAT_NAMES: tuple[DeviceFormat, ...] = get_args(DeviceFormat)

# One signature per format: a line that only that format prints
_SIGNATURES: dict[DeviceFormat, re.Pattern[bytes]] = {
    "trek1000": re.compile(rb"m[cra] [0-9A-Fa-f]{2} [0-9A-Fa-f]{8} [0-9A-Fa-f]{8}"),
    "rtls": re.compile(rb"(?m)^T:\d{9}:(RR|RA|LE|AP|DecaRangeRTLS):"),
    "dwm1001": re.compile(rb"DIST,\d+,AN\d|dwm> |POS,-?\d+\.\d+,"),
    "ros": re.compile(rb"\[\s*u?'m[cra]',\s*u?'[0-9A-Fa-f]{2}'"),
    # the TREK1000 lab logger's HHMMSSmmm<TAB>tag<TAB>r0..r3 (mm): the table reader's defaults
    "table": re.compile(rb"(?m)^\d{9}\t[A-Za-z0-9]{1,8}(\t-?[0-9]*){2,8}\r?$"),
}
# lines of formats no parser takes (their layout is not documented): what they are, for the error message
_UNSUPPORTED: dict[str, re.Pattern[bytes]] = {
    "EVK1000 ia/ta lines (the older EVK1000 firmware's 'ia<id> t<id> <hex> <hex> ...' reports, e.g. "
    "'ia255f t1620 00000428 0000039c 081a 4045 4045 a'): their layout is not documented, so they are not "
    "parsed; use the TREK1000 firmware (mc lines), or write them as a table and pass --format table":
        re.compile(rb"(?m)^[it]a[0-9a-f]{2,6} [ta][0-9a-f]{2,6} [0-9a-f]{8} [0-9a-f]{8}"),
}


def detect_format(sample: bytes) -> DeviceFormat | None:
    """The format whose signature occurs most in ``sample`` (complete lines only), None if none does."""
    body = sample[: sample.rfind(b"\n") + 1] if b"\n" in sample else sample
    scores = {name: len(p.findall(body)) for name, p in _SIGNATURES.items()}
    best = max(scores, key=lambda k: scores[k])
    return best if scores[best] else None


FORMAT_LABELS: dict[DeviceFormat, str] = {
    "trek1000": "TREK1000 (EVK1000 serial reports)",
    "rtls": "DecaRangeRTLS log",
    "dwm1001": "DWM1001 shell output",
    "ros": "ROS driver text log of TREK1000 [u'mc', ...] lists",
    "table": "table of ranges (HHMMSSmmm, tag, ranges in mm; tab-separated)",
}


def recognise(sample: bytes) -> str:
    """What lines that no format's signature matches look like: a known unsupported format, a delimited table
    (its delimiter and column count: ``--format table`` with its options reads it), or '' if nothing."""
    for what, pattern in _UNSUPPORTED.items():
        if pattern.search(sample):
            return f"looks like {what}"
    lines = [ln for ln in sample.decode("utf-8", "replace").splitlines() if ln.strip() and not ln.startswith("#")]
    for name, sep in (("tab", "\t"), ("comma", ","), ("semicolon", ";")):
        counts = {ln.count(sep) for ln in lines[1:20] or lines[:1]}
        if lines and len(counts) == 1 and min(counts) >= 2:
            return (f"looks like a {name}-separated table of {min(counts) + 1} columns: pass --format table with "
                    "--columns, --delimiter, --time-format and --units (see docs/formats.md)")
    return ""


def zero_epoch_hint(fmt: DeviceFormat, counters: Counter[str] | dict[str, int], sample: bytes = b"") -> str:
    """Why a recording parsed as ``fmt`` gave no range report, from the parser's counters and a sample of the
    lines it could not use (``sample``: their text, newline-separated); '' when nothing more can be said."""
    other = detect_format(sample) if sample else None
    if other is not None and other != fmt:
        return f"the lines look like a {FORMAT_LABELS[other]}: pass --format {other} (or --format auto)"
    if fmt == "dwm1001" and not counters.get("dist", 0) and (counters.get("positions", 0) or b"POS," in sample):
        return ("the tag printed positions only (POS lines: its shell's `lep` mode), no ranges: in the tag's shell "
                "type `lep` again to stop it, then `lec` (DIST lines with the ranges); see docs/hardware.md")
    if fmt == "trek1000" and counters.get("ma", 0) and not counters.get("mc", 0):
        return "only anchor-anchor (ma) reports: no tag is ranging (is a board set to tag mode? see docs/hardware.md)"
    if fmt == "rtls" and counters.get("RA", 0) and not counters.get("RR", 0):
        return "only anchor-anchor (RA) lines: no tag-anchor ranges in the log"
    if counters.get("bad_lines", 0):
        return f"every line was rejected as not {FORMAT_LABELS[fmt]}: check --format (or try --format auto)"
    if not counters.get("lines", 0):
        return "the input holds no complete line"
    return ""


def make_parser(fmt: DeviceFormat, **options: Any) -> LineParser:
    """A parser for ``fmt``; options are the parser's (``start``, ``date``, ``period``, ``tag``), the
    ones it does not take are ignored."""
    import inspect

    cls = PARSERS[fmt]
    accepted = inspect.signature(cls.__init__).parameters
    return cls(**{k: v for k, v in options.items() if k in accepted and v is not None})


__all__ = [
    "AnchorRanges", "DeviceFormat", "DeviceLine", "Dwm1001Parser", "FORMAT_NAMES", "LineFramer", "LineParser",
    "PARSERS",
    "Record", "ReportKind", "RosTextParser", "RtlsLogParser", "TableParser",
    "recognise", "SeqTracker", "TagRanges", "Trek1000Parser", "date_from_filename",
    "detect_format", "format_report", "make_parser", "zero_epoch_hint", "FORMAT_LABELS",
]
