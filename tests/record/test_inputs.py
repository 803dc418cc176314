"""Opening what a recording reads: board ids, --start / --date, format detection, a capture's parser."""

from __future__ import annotations

import datetime as dt
from typing import get_args

import pytest

from tests.conftest import SAMPLES
from uwbcli.errors import UwbError
from uwbcli.io.devices import FORMAT_NAMES, PARSERS, DeviceFormat
from uwbcli.record import FormatChoice, board_guess, open_capture, open_port, parse_date, parse_start

CAPTURES = SAMPLES / "captures"


def test_board_guess_table():
    assert board_guess(0x0483, 0x5740).startswith("EVK1000")
    assert board_guess(0x1366, 0x0105).startswith("DWM1001-DEV")
    assert board_guess(0x1366, 0x1015).startswith("DWM1001-DEV?")
    assert board_guess(0x0403, 0x6001) == "" and board_guess(None, None) == ""


def test_format_literals_match_the_parsers():
    assert FORMAT_NAMES == get_args(DeviceFormat) and set(FORMAT_NAMES) == set(PARSERS)
    assert get_args(FormatChoice) == ("auto", *FORMAT_NAMES)


def test_start_and_date():
    assert parse_start(None) == 0.0 and parse_start("12.5") == 12.5
    assert parse_start("2024-01-02T03:04:05Z") == parse_start("2024-01-02T03:04:05") == 1704164645.0
    assert parse_date("2020-02-02") == dt.date(2020, 2, 2) and parse_date(None) is None
    with pytest.raises(UwbError, match=r"^--start 'x': expected Unix seconds or an ISO 8601 time$"):
        parse_start("x")
    with pytest.raises(UwbError, match=r"^--date 'x': expected YYYY-MM-DD$"):
        parse_date("x")


@pytest.mark.parametrize("name, fmt", [("trek1000_tag_t0.txt", "trek1000"), ("20170412_101500RTLS_log.txt", "rtls"),
                                       ("dwm1001_lec.txt", "dwm1001")])
def test_capture_format_is_detected_and_given_back(name, fmt):
    rec = open_capture(str(CAPTURES / name))
    try:
        assert rec.format == fmt and rec.parser.name == fmt and rec.describe == fmt
        assert rec.metadata["input"] == str(CAPTURES / name)
        data = rec.source.read()
        assert data == (CAPTURES / name).read_bytes()[: len(data)]  # the detection's bytes come back first
    finally:
        rec.close()
    assert open_capture(str(CAPTURES / "20170412_101500RTLS_log.txt")).metadata["date"] == "2017-04-12"


def test_capture_errors(tmp_path):
    empty = tmp_path / "empty.txt"
    empty.write_bytes(b"")
    with pytest.raises(UwbError, match=r"empty input$"):
        open_capture(str(empty))
    junk = tmp_path / "junk.txt"
    junk.write_bytes(b"hello\nworld\n")
    with pytest.raises(UwbError, match=r"no TREK1000, DecaRangeRTLS or DWM1001 lines found at the start"):
        open_capture(str(junk))
    rec = open_capture(str(junk), "dwm1001", start="100", period=0.25)
    assert rec.format == "dwm1001" and rec.metadata["start"] == 100.0
    rec.close()


def test_port_that_cannot_open_is_one_error():
    with pytest.raises(UwbError, match=r"^/dev/does-not-exist: cannot open the port"):
        open_port("/dev/does-not-exist")
    rec = open_port("loop://", 9600)
    assert rec.format == "trek1000" and rec.describe == "trek1000, 9600 8N1" and rec.source.live
    assert rec.metadata == {"port": "loop://", "baud": 9600, "line": "8N1"}
    rec.close()
