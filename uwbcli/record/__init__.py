"""The record stage: a byte source -> a device parser -> an MCAP range log, with counters.

    rec = open_port("/dev/ttyACM0")                  # or open_capture("walk.txt"): format detected
    with open("walk.mcap", "wb") as out:
        recorder = Recorder(rec.source, rec.parser, McapRangeLogWriter(out))
        stats = recorder.run(stop_event)              # until stop_event is set, EOF, --count or --duration
        recorder.finish(rec.metadata)                 # metadata "uwb.record" + MCAP summary
    rec.close()

Modules: :mod:`~uwbcli.record.sources` (where bytes come from: a serial port, a capture stream),
:mod:`~uwbcli.record.inputs` (opening a port or a capture: format, parser, options, board ids),
:mod:`~uwbcli.record.session` (the loop: reading, parsing through ``uwbcli.io.devices``, writing MCAP),
:mod:`~uwbcli.record.stats` (what the status line and the summary count).

Time: from a live source (a serial port), an epoch's ``t`` is the host receive time in Unix seconds (the
time the read that completed its line returned) and the MCAP log time is the same instant in ns. From a
capture (a file, stdin) the parser's time base is used (see each parser: TREK1000 tick since ``--start``,
RTLS time of day on the file's date, DWM1001 ``start + n * period``) and log time = ``t``.

The loop flushes the MCAP about once a second, so a crash loses at most that second and a reader on a
pipe sees epochs live. When a port disappears it reopens it with backoff (0.5 s doubling to 5 s) until
stopped, and records the gap. The library never prints: status goes to an ``on_status`` callback.
"""

from uwbcli.record.inputs import (
                                  BOARD_IDS,
                                  FormatChoice,
                                  PortInfo,
                                  RecordInput,
                                  board_guess,
                                  detect_capture_format,
                                  list_serial_ports,
                                  open_capture,
                                  open_port,
                                  parse_date,
                                  parse_start,
)
from uwbcli.record.session import METADATA_NAME, NOTICE_NAME, Recorder, RecordOptions
from uwbcli.record.sources import ByteSource, SerialSource, SourceLost, StreamSource
from uwbcli.record.stats import RateMeter, RecordStats, Status, StopReason

__all__ = ["BOARD_IDS", "ByteSource", "FormatChoice", "METADATA_NAME", "NOTICE_NAME", "PortInfo",
           "RateMeter", "RecordInput", "RecordOptions", "RecordStats", "Recorder", "SerialSource", "SourceLost",
           "Status", "StopReason", "StreamSource", "board_guess", "detect_capture_format", "list_serial_ports",
           "open_capture", "open_port", "parse_date", "parse_start"]
