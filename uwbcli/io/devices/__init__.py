"""Device line formats: pure, table-driven parsers that take bytes chunks and yield records.

    parser = make_parser("trek1000")
    for chunk in chunks:                  # any split; b"" = no data yet
        for record in parser.feed(chunk):  # TagRanges | AnchorRanges | DeviceLine
            ...
    records = list(parser.finish())       # the partial tail and any pending epoch
    parser.counters                       # lines, reports, drops, resets, rejects ...

No parser raises on any byte sequence. Formats: ``trek1000`` (EVK1000 serial stream or a text capture of
it), ``rtls`` (DecaRangeRTLS PC-app log files), ``dwm1001`` (DWM1001 shell ``lec`` output).
"""

from __future__ import annotations

import re
from collections import Counter
from typing import Any, get_args

from uwbcli.io.devices.base import LineParser, SeqTracker
from uwbcli.io.devices.dwm1001 import Dwm1001Parser
from uwbcli.io.devices.framing import LineFramer
from uwbcli.io.devices.records import AnchorRanges, DeviceFormat, DeviceLine, Record, ReportKind, TagRanges
from uwbcli.io.devices.rtls_log import RtlsLogParser, date_from_filename
from uwbcli.io.devices.trek1000 import Trek1000Parser, format_report

PARSERS: dict[DeviceFormat, type[LineParser]] = {
    "trek1000": Trek1000Parser,
    "rtls": RtlsLogParser,
    "dwm1001": Dwm1001Parser,
}
FORMAT_NAMES: tuple[DeviceFormat, ...] = get_args(DeviceFormat)

# One signature per format: a line that only that format prints
_SIGNATURES: dict[DeviceFormat, re.Pattern[bytes]] = {
    "trek1000": re.compile(rb"m[cra] [0-9A-Fa-f]{2} [0-9A-Fa-f]{8} [0-9A-Fa-f]{8}"),
    "rtls": re.compile(rb"(?m)^T:\d{9}:(RR|RA|LE|AP|DecaRangeRTLS):"),
    "dwm1001": re.compile(rb"DIST,\d+,AN\d|dwm> |POS,-?\d+\.\d+,"),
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
}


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
    "Record", "ReportKind", "RtlsLogParser", "SeqTracker", "TagRanges", "Trek1000Parser", "date_from_filename",
    "detect_format", "format_report", "make_parser", "zero_epoch_hint", "FORMAT_LABELS",
]
