"""TREK1000 parser: the firmware's printf layouts, the example lines of devices.md, and the field pitfalls."""

from __future__ import annotations

from pathlib import Path

import pytest

from uwbcli.io.devices import AnchorRanges, DeviceLine, TagRanges, Trek1000Parser, detect_format, format_report
from uwbcli.io.devices.trek1000 import LAYOUTS

SAMPLES = Path(__file__).resolve().parents[2] / "samples" / "captures"

MC = b"mc 07 000004b0 000008e5 00000854 00000000 2cef 15 00af89a4 t0:0\r\n"
MR = b"mr 07 000003d4 00000827 0000078c 00000000 2cef 15 40514051 t0:0\r\n"
MA = b"ma 0e 00000000 000006d9 0000069c 0000026b 6cbd 51 00a0641e a0:0\r\n"


def parse(data: bytes, parser: Trek1000Parser | None = None, first_ok: bool = True) -> list:
    p = parser or Trek1000Parser()
    if first_ok:
        p.starts_at_line_start()  # these inputs do not start mid-line
    return [*p.feed(data), *p.finish()]


def reports(records: list) -> list:
    return [r for r in records if not isinstance(r, DeviceLine)]


def test_example_lines_of_devices_md():
    assert len(MC) == len(MR) == len(MA) == 65  # 65 bytes with CRLF, as the firmware prints them
    mc, mr = reports(parse(MC + MR))
    assert isinstance(mc, TagRanges) and mc.kind == "ranges" and mc.tag == "T0"
    assert mc.ranges == {"A0": 1.2, "A1": 2.277, "A2": 2.132}  # mask 07: A3 absent
    assert mc.device == {"format": "trek1000", "mid": "mc", "mask": 7, "nranges": 0x2CEF, "seq": 0x15,
                         "tick_ms": 0x00AF89A4, "role": "tag", "board": "T0", "tag_id": 0, "anchor_id": 0}
    assert mc.raw == MC.decode().strip()
    assert mr.kind == "raw_ranges" and mr.ranges == {"A0": 0.98, "A1": 2.087, "A2": 1.932}
    assert mr.device["tx_antenna_delay"] == mr.device["rx_antenna_delay"] == 0x4051
    (ma,) = reports(parse(MA))
    assert isinstance(ma, AnchorRanges)
    assert ma.ranges == {"A0-A1": 1.753, "A0-A2": 1.692, "A1-A2": 0.619}
    assert ma.device["role"] == "anchor" and ma.device["board"] == "A0" and ma.device["tick_ms"] == 0x00A0641E


def test_format_report_is_the_printf_layout():
    assert format_report("mc", [1200, 2277, 2132, None], nranges=0x2CEF, seq=0x15, tick=0xAF89A4) == MC
    assert format_report("mr", [980, 2087, 1932, None], nranges=0x2CEF, seq=0x15) == MR
    assert format_report("ma", [None, 1753, 1692, 619], nranges=0x6CBD, seq=0x51, tick=0xA0641E) == MA
    assert set(LAYOUTS) == {"mc", "mr", "ma"}


def test_anchor_board_reports_every_tag():
    """A board acting as anchor A0 prints `aT:0`: the ranges are tag T's, the reporter is A0."""
    lines = b"".join(format_report("mc", [1000 + t, 2000, 3000, 4000], nranges=t, seq=t, tick=100 * t,
                                   role="a", tag=t, anchor=0) for t in range(8))
    got = reports(parse(lines))
    assert [r.tag for r in got] == [f"T{t}" for t in range(8)]
    assert {r.device["board"] for r in got} == {"A0"} and {r.device["role"] for r in got} == {"anchor"}
    # a tag board's own id is its T
    (own,) = reports(parse(format_report("mc", [1, 2, 3, 4], nranges=1, seq=1, role="t", tag=5, anchor=2)))
    assert own.tag == "T5" and own.device["board"] == "T5" and own.device["anchor_id"] == 2


def test_split_anywhere_gives_the_same_records():
    stream = MC + MR + b"T0001a2b3 0001a2c0 time 00af2ee0 00af2ef4\r\n" + MC.replace(b"15", b"16", 1)
    whole = parse(stream)
    for cut in range(1, len(stream)):
        p = Trek1000Parser()
        p.starts_at_line_start()
        pieces = [*p.feed(stream[:cut]), *p.feed(b""), *p.feed(stream[cut:]), *p.finish()]
        assert pieces == whole, cut
    byte_by_byte = Trek1000Parser()
    byte_by_byte.starts_at_line_start()
    got = [r for i in range(len(stream)) for r in byte_by_byte.feed(stream[i:i + 1])]
    assert got == whole


def test_first_line_truncated_garbage_and_stray_lines_are_counted_not_fatal():
    p = Trek1000Parser()
    data = MC[30:] + b"\x00\xff\x13" + MC + b"hello board\r\n" + b"T0001a2b3 0001a2c0 time 00af2ee0 00af2ef4\r\n"
    records = [*p.feed(data), *p.finish()]
    assert [r.reason for r in records if isinstance(r, DeviceLine)] == ["truncated", "garbage", "unknown", "stray"]
    assert len(reports(records)) == 1
    c = p.counters
    assert c["truncated"] == 1 and c["unknown_lines"] == 1 and c["stray_lines"] == 1 and c["garbage_bytes"] == 3
    assert c["bad_lines"] == 2 and c["mc"] == 1


def test_malformed_and_partial_tail():
    p = Trek1000Parser()
    p.starts_at_line_start()
    records = [*p.feed(MC[:40] + b"\r\n" + MC + MC[:20]), *p.finish()]
    reasons = [r.reason for r in records if isinstance(r, DeviceLine)]
    assert reasons == ["malformed", "truncated"]
    assert p.counters["malformed"] == 1 and p.counters["truncated"] == 1 and p.counters["bad_lines"] == 2


def test_mask_and_invalid_ranges():
    line = format_report("mc", [1000, 0xFFFFFFFF, 3000, 0xFFFFFF9C], nranges=1, seq=1, mask=0x0F)
    (r,) = reports(parse(line))
    assert r.ranges == {"A0": 1.0, "A2": 3.0}
    assert r.device["invalid_ranges"] == {"A1": "ffffffff", "A3": "ffffff9c"}
    masked = format_report("mc", [1000, 2000, 3000, 4000], nranges=1, seq=1, mask=0x05)
    assert reports(parse(masked))[0].ranges == {"A0": 1.0, "A2": 3.0}


def test_clone_variants_eight_ranges_two_digit_ids_trailing_fields():
    eight = (b"mc ff " + b" ".join(b"%08x" % (1000 * (k + 1)) for k in range(8))
             + b" 0010 02 00000100 a12:3 \n")
    (r,) = reports(parse(eight))
    assert r.tag == "T12" and len(r.ranges) == 8 and r.ranges["A7"] == 8.0
    extra = MC.rstrip(b"\r\n") + b" 1f40\r\n"
    (r,) = reports(parse(extra))
    assert r.device["extra"] == "1f40"


def test_merged_lines_are_split():
    (a, b) = reports(parse(MC.rstrip(b"\r\n") + MR))
    assert (a.kind, b.kind) == ("ranges", "raw_ranges")


def test_seq_gaps_wrap_and_duplicates():
    p = Trek1000Parser()
    p.starts_at_line_start()
    seqs = [0xFD, 0xFE, 0xFF, 0x00, 0x03, 0x03, 0x04]
    data = b"".join(format_report("mc", [1, 2, 3, 4], nranges=i + 10, seq=s, tick=1000 + 100 * i)
                    for i, s in enumerate(seqs))
    got = reports([*p.feed(data)])
    assert p.counters["seq_gaps"] == 1 and p.counters["dropped"] == 2 and p.counters["duplicates"] == 1
    assert got[4].device["missed_before"] == 2
    # per tag: T1 interleaved does not count as a gap of T0
    p2 = Trek1000Parser()
    data2 = b"".join(format_report("mc", [1, 2, 3, 4], nranges=i, seq=i // 2, tick=100 * i, role="a",
                                   tag=i % 2) for i in range(10))
    list(p2.feed(data2))
    assert p2.counters["dropped"] == 0


def test_board_reset_is_counted_and_time_keeps_going():
    p = Trek1000Parser(start=100.0)
    p.starts_at_line_start()
    before = b"".join(format_report("mc", [1, 2, 3, 4], nranges=0x2000 + i, seq=0x40 + i, tick=50_000 + 100 * i)
                      for i in range(5))
    after = b"".join(format_report("mc", [1, 2, 3, 4], nranges=i, seq=i, tick=300 + 100 * i) for i in range(5))
    records = list(p.feed(before + after))
    notices = [r for r in records if isinstance(r, DeviceLine)]
    assert p.counters["resets"] == 1 and [n.reason for n in notices] == ["reset"]
    assert p.counters["dropped"] == 0  # the restart of RSEQ is not a gap
    times = [r.time for r in reports(records)]
    assert times[:5] == pytest.approx([100.0, 100.1, 100.2, 100.3, 100.4])
    assert all(b > a for a, b in zip(times, times[1:]))  # continues after the reset
    # an NRANGES wrap (ffff -> 0000) is not a reset
    p3 = Trek1000Parser()
    list(p3.feed(b"".join(format_report("mc", [1, 2, 3, 4], nranges=n, seq=i, tick=100 * i)
                          for i, n in enumerate([0xFFFE, 0xFFFF, 0x0000, 0x0001]))))
    assert p3.counters["resets"] == 0


def test_tick_time_base_and_mr_takes_mc_time():
    p = Trek1000Parser(start=1_700_000_000.0)
    stream = b"".join(format_report("mc", [1, 2, 3, 4], nranges=i, seq=i, tick=5000 + 100 * i)
                      + format_report("mr", [1, 2, 3, 4], nranges=i, seq=i) for i in range(3))
    got = reports(list(p.feed(stream)))
    assert [r.time for r in got] == pytest.approx([1_700_000_000.0] * 2 + [1_700_000_000.1] * 2
                                                  + [1_700_000_000.2] * 2)


def test_sample_captures():
    p = Trek1000Parser()
    data = (SAMPLES / "trek1000_tag_t0.txt").read_bytes()
    assert detect_format(data) == "trek1000"
    records = [*p.feed(data), *p.finish()]
    epochs = [r for r in records if isinstance(r, TagRanges) and r.kind == "ranges"]
    assert len(epochs) == 199 and p.counters["dropped"] == 1 and p.counters["truncated"] == 1
    assert p.counters["invalid_ranges"] == 1 and p.counters["stray_lines"] == 1
    a = Trek1000Parser()
    records = [*a.feed((SAMPLES / "trek1000_anchor_a0.txt").read_bytes()), *a.finish()]
    assert {r.tag for r in records if isinstance(r, TagRanges)} == {"T0", "T1"}
    assert sum(isinstance(r, AnchorRanges) for r in records) == 6
    assert a.counters["resets"] == 1 and a.counters["dropped"] == 0


def _ticks_stream(ticks: list[int]) -> bytes:
    return b"".join(format_report("mc", [1, 2, 3, 4], nranges=0x100 + i, seq=i % 256, tick=tk)
                    for i, tk in enumerate(ticks))


def test_one_corrupt_top_digit_does_not_shift_the_capture():
    """Issue 14 item 8: one tick with top digit c was a 32-bit wrap: every later epoch moved +4,294,967 s."""
    ticks = [0x00010000 + 100 * i for i in range(10)]
    ticks[4] = 0xC0000000 | ticks[4]
    p = Trek1000Parser(start=1000.0)
    p.starts_at_line_start()
    records = list(p.feed(_ticks_stream(ticks)))
    times = [r.time for r in reports(records)]
    assert max(times) < 1000.0 + 2.0
    assert times[5:] == pytest.approx([1000.0 + 0.1 * i for i in range(5, 10)])
    assert p.counters["tick_jumps"] == 1 and p.counters["resets"] == 0
    warnings = [r for r in records if isinstance(r, DeviceLine)]
    assert [w.reason for w in warnings] == ["tick_jump"] and "implausible tick jump" in warnings[0].text


def test_a_real_wrap_and_a_confirmed_jump_are_taken():
    wrap = [0xFFFFFF00 + 100 * i for i in range(3)]  # ff..00, ff..64, ff..c8, then past 2^32
    wrap += [(0xFFFFFF00 + 100 * i) & 0xFFFFFFFF for i in range(3, 6)]
    p = Trek1000Parser()
    p.starts_at_line_start()
    times = [r.time for r in reports(list(p.feed(_ticks_stream(wrap))))]
    assert times == pytest.approx([0.1 * i for i in range(6)])
    assert p.counters["tick_jumps"] == 0
    # a real gap of 2 hours: the first report after it keeps the previous time, the next confirms it
    gap = [1000, 1100, 7_201_100, 7_201_200, 7_201_300]
    q = Trek1000Parser()
    q.starts_at_line_start()
    times = [r.time for r in reports(list(q.feed(_ticks_stream(gap))))]
    assert times == pytest.approx([0.0, 0.1, 0.1, 7200.2, 7200.3])
    assert q.counters["tick_jumps"] == 1
    # a near-top corrupt tick followed by small ones is not a wrap either
    r = Trek1000Parser()
    r.starts_at_line_start()
    times = [x.time for x in reports(list(r.feed(_ticks_stream([5000, 5100, 0xFFFFF000, 5300, 5400]))))]
    assert max(times) < 1.0 and r.counters["tick_jumps"] == 1
