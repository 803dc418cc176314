"""What a recording reads: a serial port or a capture, its line format and parser, and what the
``uwb.record`` metadata says about it. Expected failures are :class:`~uwbcli.errors.UwbError`."""

from __future__ import annotations

import datetime as dt
from contextlib import ExitStack
from dataclasses import dataclass, field
from typing import Any, Literal

from uwbcli.errors import UwbError
from uwbcli.io.devices import DeviceFormat, LineParser
from uwbcli.record.sources import ByteSource, SerialSource, SourceLost, StreamSource

# --format: a device format, or auto (detected from a capture's content; trek1000 for a port)
FormatChoice = Literal["auto", DeviceFormat]

DETECT_BYTES = 64 * 1024
LINE_SETTINGS = "8N1"

# USB ids of the boards (lsusb / serial.tools.list_ports): (vid, pid or None for any) -> what it may be
BOARD_IDS: dict[tuple[int, int | None], str] = {
    (0x0483, 0x5740): "EVK1000? (STM32 Virtual ComPort, TREK1000 firmware)",
    (0x1366, 0x0105): "DWM1001-DEV? (SEGGER J-Link OB virtual COM port)",
    (0x1366, None): "DWM1001-DEV? (a SEGGER J-Link)",
}


def board_guess(vid: int | None, pid: int | None) -> str:
    """What a USB VID:PID looks like ('' if not a known board)."""
    if vid is None:
        return ""
    return BOARD_IDS.get((vid, pid)) or BOARD_IDS.get((vid, None)) or ""


@dataclass
class PortInfo:
    """One serial port as ``--list-ports`` shows it."""

    device: str
    ids: str  # "vid:pid" in hex, or "-"
    guess: str  # what board it may be, "" if none known
    description: str


def list_serial_ports() -> list[PortInfo]:
    """The serial ports of this machine, sorted by device, each with a guess of the board behind it."""
    from serial.tools import list_ports as lp

    rows = []
    for p in sorted(lp.comports(), key=lambda p: p.device):
        ids = f"{p.vid:04x}:{p.pid:04x}" if p.vid is not None and p.pid is not None else "-"
        rows.append(PortInfo(p.device, ids, board_guess(p.vid, p.pid), p.description or "-"))
    return rows


MAX_YEAR = 2199  # a time origin: MCAP log times are nanoseconds in 64 bits (to 2554), with room for ticks
MAX_START_S = 7.25e9  # about 2199-09


def parse_start(text: str | None) -> float:
    """``--start``: Unix seconds or an ISO 8601 time (UTC when it names no zone); 0 when not given."""
    if text is None:
        return 0.0
    from uwbcli.model.numbers import iso_seconds, parse_finite

    try:
        value = parse_finite(text)
    except ValueError:
        try:
            value = iso_seconds(text)
        except ValueError:
            raise UwbError(f"--start {text[:40]!r}: expected Unix seconds or an ISO 8601 time") from None
    if not 0.0 <= value <= MAX_START_S:
        raise UwbError(f"--start {text[:40]!r}: out of range (0 to {MAX_START_S:.0f} Unix seconds, "
                       f"1970 to {MAX_YEAR})")
    return value


def parse_date(text: str | None) -> dt.date | None:
    """``--date``: YYYY-MM-DD, None when not given."""
    if text is None:
        return None
    try:
        date = dt.date.fromisoformat(text)
    except ValueError:
        raise UwbError(f"--date {text[:40]!r}: expected YYYY-MM-DD") from None
    if not 1970 <= date.year <= MAX_YEAR:
        raise UwbError(f"--date {text!r}: out of range (1970 to {MAX_YEAR})")
    return date


def detect_capture_format(source: StreamSource, explicit: FormatChoice) -> DeviceFormat:
    """The capture's format: ``explicit`` unless ``auto``, else from the first lines (read, then given
    back to the source)."""
    from uwbcli.io.devices import detect_format, recognise

    if explicit != "auto":
        return explicit
    buf = bytearray()
    while len(buf) < DETECT_BYTES and not source.finished:
        buf += source.read()
        if b"\n" in buf and detect_format(bytes(buf)):
            break
    source.unread(bytes(buf))
    fmt = detect_format(bytes(buf))
    if fmt is None:
        if not buf:
            raise UwbError("empty input", source=source.name)
        what = recognise(bytes(buf))
        raise UwbError("no TREK1000, DecaRangeRTLS or DWM1001 lines found at the start"
                       + (f": {what}" if what else "; pass --format"), source=source.name)
    return fmt


@dataclass
class RecordInput:
    """An opened source with its parser; ``metadata`` goes into ``uwb.record``; ``close()`` closes both."""

    source: ByteSource
    parser: LineParser
    format: DeviceFormat
    describe: str  # for the start line: the format (and the line settings of a port)
    metadata: dict[str, Any] = field(default_factory=dict)
    _resources: ExitStack = field(default_factory=ExitStack, repr=False)

    def close(self) -> None:
        self.source.close()
        self._resources.close()


def open_port(port: str, baud: int = 115200, fmt: FormatChoice = "auto") -> RecordInput:
    """A serial port (device path or pyserial URL) opened at ``baud`` 8N1; ``auto`` means trek1000."""
    from uwbcli.io.devices import make_parser

    source = SerialSource(port, baudrate=baud)
    try:
        source.open()
    except SourceLost as err:
        hint = " (add yourself to the dialout group: see docs/hardware.md)" if "ermission" in str(err) else ""
        raise UwbError(f"cannot open the port: {err}{hint}", source=port) from None
    device_fmt: DeviceFormat = "trek1000" if fmt == "auto" else fmt
    return RecordInput(source, make_parser(device_fmt), device_fmt, f"{device_fmt}, {baud} {LINE_SETTINGS}",
                       {"port": port, "baud": baud, "line": LINE_SETTINGS})


def open_capture(path: str, fmt: FormatChoice = "auto", start: str | None = None, date: str | None = None,
                 period: float = 0.1, table: dict[str, Any] | None = None) -> RecordInput:
    """A capture file (or ``-``, stdin): its format (detected unless given), the RTLS date (``date``, else
    the file name's), the time origin ``start`` (Unix seconds or ISO 8601), the DWM1001 ``period`` and the
    table reader's options ``table`` (``columns``, ``delimiter``, ``time_format``, ``units``)."""
    from uwbcli.io.devices import date_from_filename, make_parser
    from uwbcli.io.streams import display_name, open_binary_input

    resources = ExitStack()
    try:
        stream = resources.enter_context(open_binary_input(path))
        source = StreamSource(stream, display_name(path))
        device_fmt = detect_capture_format(source, fmt)
        day = parse_date(date) or (date_from_filename(path) if path != "-" else None)
        t0 = parse_start(start)
    except BaseException:
        resources.close()
        raise
    try:
        parser = make_parser(device_fmt, start=t0, date=day, period=period, **(table or {}))
    except BaseException:
        resources.close()
        raise
    return RecordInput(source, parser, device_fmt, device_fmt,
                       {"input": source.name, "start": t0, "date": str(day) if day else ""}, resources)
