"""DecaRangeRTLS PC-app log files: RR lines grouped into epochs by tag + seq, time of day on the file's date."""

from __future__ import annotations

import calendar
import datetime as dt
from pathlib import Path

import pytest

from uwbcli.io.devices import DeviceLine, RtlsLogParser, TagRanges, date_from_filename, detect_format

SAMPLE = Path(__file__).resolve().parents[2] / "samples" / "captures" / "20170412_101500RTLS_log.txt"


def run(data: bytes, **kw) -> tuple[list, RtlsLogParser]:
    p = RtlsLogParser(**kw)
    return [*p.feed(data), *p.finish()], p


def test_example_rr_lines_form_one_epoch():
    data = (b"T:090531087:DecaRangeRTLS:LogFile:\x01\x02\xff\xfe:Conf:Tag0:1:Chan2\r\n"
            b"T:090531088:RR:0:0:760:760:229:3301\r\n"
            b"T:090531088:RR:0:1:4550:4550:229:3301\r\n")
    records, p = run(data, date=dt.date(2017, 4, 12))
    header, ranges, raw = records
    assert isinstance(header, DeviceLine) and header.reason == "rtls_DecaRangeRTLS" and not header.bad
    assert isinstance(ranges, TagRanges) and ranges.kind == "ranges" and ranges.tag == "T0"
    assert ranges.ranges == {"A0": 0.76, "A1": 4.55}
    assert ranges.device["seq"] == 229 and ranges.device["nranges"] == 3301
    assert ranges.raw.splitlines() == ["T:090531088:RR:0:0:760:760:229:3301", "T:090531088:RR:0:1:4550:4550:229:3301"]
    midnight = calendar.timegm(dt.date(2017, 4, 12).timetuple())
    assert ranges.time == pytest.approx(midnight + 9 * 3600 + 5 * 60 + 31.088)
    assert raw.kind == "raw_ranges"


def test_corrected_and_raw_ranges_and_interleaved_tags():
    data = (b"T:100000000:RR:0:0:1100:1000:5:10\r\nT:100000000:RR:1:0:2100:2000:9:11\r\n"
            b"T:100000000:RR:0:1:1200:1100:5:10\r\nT:100000100:RR:0:0:1110:1010:6:14\r\n")
    records, p = run(data)
    got = [(r.tag, r.kind, r.ranges) for r in records if isinstance(r, TagRanges)]
    assert ("T0", "ranges", {"A0": 1.0, "A1": 1.1}) in got and ("T0", "raw_ranges", {"A0": 1.1, "A1": 1.2}) in got
    assert ("T1", "ranges", {"A0": 2.0}) in got
    assert p.counters["epochs"] == 3


def test_midnight_rollover_and_date_sources():
    data = b"T:235959900:RR:0:0:1000:1000:1:1\r\nT:000000000:RR:0:0:1000:1000:2:2\r\n"
    records, p = run(data, date=dt.date(2020, 1, 31))
    t = [r.time for r in records if isinstance(r, TagRanges) and r.kind == "ranges"]
    assert t[1] - t[0] == pytest.approx(0.1) and p.counters["day_rollovers"] == 1
    assert date_from_filename("/x/20170412_101500RTLS_log.txt") == dt.date(2017, 4, 12)
    assert date_from_filename("capture.txt") is None
    records, _ = run(b"T:000001000:RR:0:0:1000:1000:1:1\r\n")  # no date: 1970-01-01
    assert records[0].time == pytest.approx(1.0)


def test_bad_lines_are_counted():
    data = (b"T:090531087:DecaRangeRTLS:LogFile\r\nT:990000000:RR:0:0:1:1:1:1\r\nT:100000000:RR:0:0:x:1:1:1\r\n"
            b"T:100000000:ZZ:1\r\n"
            b"random text\r\nT:100000000:RR:0:0:-5:-5:1:1\r\n")
    records, p = run(data)
    assert p.counters["malformed"] == 2 and p.counters["unknown_lines"] == 2
    assert p.counters["invalid_ranges"] == 1
    epoch = [r for r in records if isinstance(r, TagRanges) and r.kind == "ranges"][0]
    assert epoch.ranges == {} and epoch.device["invalid_ranges"] == {"A0": -5}


def test_sample_log():
    data = SAMPLE.read_bytes()
    assert detect_format(data) == "rtls"
    records, p = run(data, date=date_from_filename(SAMPLE.name))
    epochs = [r for r in records if isinstance(r, TagRanges) and r.kind == "ranges"]
    assert len(epochs) == 200 and all(len(e.ranges) == 4 for e in epochs)
    assert p.counters["bad_lines"] == 0 and p.counters["AP"] == 4
    assert dt.datetime.fromtimestamp(epochs[0].time, dt.timezone.utc).strftime("%Y-%m-%d %H:%M") == "2017-04-12 10:15"


def test_many_distinct_pending_tags_is_linear():
    """Issue 14 item 9: 16,000 distinct tags took 113 s (every line scanned every pending epoch). Counted, not
    timed: the pending epochs a line looks at, over the whole log, grow linearly with the lines."""
    from collections import OrderedDict

    class Counted(OrderedDict):
        looked = 0

        def items(self):
            for item in super().items():
                Counted.looked += 1
                yield item

    n = 20_000
    data = b"".join(b"T:100000000:RR:%d:0:1100:1000:5:10\r\n" % i for i in range(n))
    p = RtlsLogParser()
    p._pending = Counted()
    records = [*p.feed(data), *p.finish()]
    assert p.counters["epochs"] == n and len(records) == 2 * n
    assert Counted.looked <= 2 * n  # one look a line (its own window), not one per pending epoch (n^2 / 2)


def test_old_epochs_of_other_tags_still_flush_in_order():
    data = b"".join(b"T:1000%02d000:RR:%d:0:1100:1000:%d:10\r\n" % (s, tag, s) for s in range(3) for tag in range(3))
    records, p = run(data)
    ranges = [r for r in records if isinstance(r, TagRanges) and r.kind == "ranges"]
    assert [(r.tag, r.device["seq"]) for r in ranges] == [(f"T{t}", s) for s in range(3) for t in range(3)]
