"""Any logger's table (``--format table``), ROS-driver text lists, and what unknown lines are recognised as."""

from __future__ import annotations

import datetime as dt

import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.conftest import SAMPLES, examples
from uwbcli.errors import UwbError
from uwbcli.io.devices import TableParser, TagRanges, detect_format, make_parser, recognise
from uwbcli.io.devices.ros_text import list_to_line


def _epochs(parser: TableParser, text: str) -> list[TagRanges]:
    records = list(parser.feed(text.encode())) + list(parser.finish())
    return [r for r in records if isinstance(r, TagRanges)]


def test_the_trek1000_lab_logger_in_mm_across_midnight() -> None:
    parser = TableParser(date=dt.date(2024, 5, 2))  # the defaults: HHMMSSmmm, tag, r0..r3 in mm, tab
    got = _epochs(parser, "235959900\t0\t1200\t3400\t5600\t0\r\n000000100\t3\t1210\t3410\t5610\t7000\r\n")
    midnight = dt.datetime(2024, 5, 3, tzinfo=dt.timezone.utc).timestamp()
    assert [g.time for g in got] == pytest.approx([midnight - 0.1, midnight + 0.1])
    assert [g.tag for g in got] == ["T0", "T3"]
    assert got[0].ranges == {"A0": 1.2, "A1": 3.4, "A2": 5.6}  # 0 mm: no range
    assert got[1].ranges["A3"] == 7.0
    assert parser.counters["day_rollovers"] == 1 and parser.counters["invalid_ranges"] == 1


def test_columns_by_header_name_seconds_metres_and_comma() -> None:
    parser = TableParser(columns="time=stamp,tag=id,A1=right,A0=left", delimiter="comma", time_format="s",
                         units="m", start=100.0)
    got = _epochs(parser, "id,stamp,left,right,rssi\nT7,1.5,2.25,,-80\nT7,1.6,2.5,3.0,-81\n")
    assert [(g.time, g.tag, g.ranges) for g in got] == [(101.5, "T7", {"A0": 2.25}),
                                                        (101.6, "T7", {"A0": 2.5, "A1": 3.0})]
    assert parser.counters["header"] == 1


def test_iso_times_ms_and_skipped_columns() -> None:
    iso = _epochs(TableParser("time,-,A0", "space", "iso"), "2024-05-02T10:00:00.5Z  x  1500\n")
    assert iso[0].time == dt.datetime(2024, 5, 2, 10, 0, 0, 500000, tzinfo=dt.timezone.utc).timestamp()
    assert iso[0].tag == "T0" and iso[0].ranges == {"A0": 1.5}
    ms = _epochs(TableParser("time,A0,A1", "semicolon", "ms"), "1500;1000;4294967295\n")
    assert ms[0].time == 1.5 and ms[0].ranges == {"A0": 1.0}  # 0xffffffff mm: a logger's invalid marker


@pytest.mark.parametrize("line, named", [
    ("235959900\t0\tabc\t1\t2\t3", "line 1, field A0: 'abc' is not a finite number"),
    ("256000000\t0\t1\t1\t2\t3", "line 1, field time: '256000000' is not a time of day HHMMSSmmm"),
    ("235959900", "line 1, field tag: missing (the line has 1 columns)"),
    ("235959900\t?!\t1\t1\t1\t1", "line 1, field tag: '?!' is not a tag id"),
])
def test_a_bad_field_is_named_with_its_line(line: str, named: str) -> None:
    parser = TableParser()
    assert _epochs(parser, "000000000\t0\t1\t1\t1\t1\n" + line + "\n") != []
    assert parser.first_problem == named.replace("line 1", "line 2")
    assert parser.counters["malformed"] == 1


@pytest.mark.parametrize("options, message", [
    ({"columns": "tag,A0"}, "no time column"), ({"columns": "time,tag"}, "no anchor range column"),
    ({"columns": "time,A0,A0"}, "A0 given twice"), ({"columns": "time,A 0"}, "expected time, tag"),
    ({"delimiter": "pipe"}, "--delimiter"), ({"time_format": "hms"}, "--time-format"), ({"units": "cm"}, "--units"),
])
def test_bad_options_are_one_error(options: dict, message: str) -> None:
    with pytest.raises(UwbError, match=message):
        make_parser("table", **options)


CELL = st.one_of(st.text(max_size=12), st.from_regex(r"-?\d{1,12}(\.\d{0,4})?", fullmatch=True),
                 st.sampled_from(["", "nan", "inf", "1e999", "-", "0", "4294967295", "1_000"]))


@examples(200)
@given(st.lists(st.lists(CELL, min_size=0, max_size=8), min_size=1, max_size=6),
       st.sampled_from(["tab", "comma", "space", "auto"]), st.sampled_from(["hhmmssmmm", "s", "ms", "iso"]))
def test_property_never_raises_and_every_reject_names_line_and_field(rows: list[list[str]], delimiter: str,
                                                                    time_format: str) -> None:
    sep = {"tab": "\t", "comma": ",", "space": " ", "auto": "\t"}[delimiter]
    text = "\n".join(sep.join(c.replace("\n", " ").replace("\r", " ") for c in row) for row in rows) + "\n"
    parser = TableParser("time,tag,A0,A1", delimiter, time_format)
    records = list(parser.feed(text.encode("utf-8", "replace"))) + list(parser.finish())
    assert parser.counters["parser_errors"] == 0
    for r in records:
        if isinstance(r, TagRanges):
            assert all(0 < v < 1e5 for v in r.ranges.values()) and r.time == r.time
        elif r.reason == "malformed":
            assert r.extra["note"].startswith("line ") and ", field " in r.extra["note"]


def test_ros_driver_lists_are_trek1000_lines() -> None:
    line = ("data: [u'mc', u'0f', u'00000616', u'0000144e', u'0000197c', u'00001098', u'2c04', u'10', u'00af0000', "
            "u't0:0']")
    assert list_to_line(line) == "mc 0f 00000616 0000144e 0000197c 00001098 2c04 10 00af0000 t0:0"
    assert list_to_line("[u'xx', u'1']") is None and list_to_line("no list") is None
    parser = make_parser("ros")
    got = [r for r in parser.feed((line + "\n").encode()) if isinstance(r, TagRanges)]
    assert got[0].tag == "T0" and got[0].ranges["A0"] == 0x616 / 1000


def test_detection_names_the_candidates() -> None:
    captures = SAMPLES / "captures"
    assert detect_format((captures / "ros_driver.txt").read_bytes()[:4096]) == "ros"
    assert detect_format((captures / "trek1000_lab.tsv").read_bytes()[:4096]) == "table"
    ia = b"ia255f t1620 00000428 0000039c 081a 4045 4045 a\nia255f t1620 0000042c 000003a0 081b 4045 4045 a\n"
    assert detect_format(ia) is None
    assert recognise(ia).startswith("looks like EVK1000 ia/ta lines")
    assert "semicolon-separated table of 3 columns" in recognise(b"t;a;b\n1;2;3\n4;5;6\n")
    assert recognise(b"hello\nworld\n") == ""
