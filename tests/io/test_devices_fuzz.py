"""No byte sequence makes a device parser raise (hypothesis), however the stream is split."""

from __future__ import annotations

from pathlib import Path

from hypothesis import HealthCheck, given
from hypothesis import strategies as st

from tests.conftest import examples
from uwbcli.io.devices import PARSERS, detect_format, format_report, make_parser
from uwbcli.io.devices.records import AnchorRanges, DeviceLine, TagRanges

SAMPLES = Path(__file__).resolve().parents[2] / "samples" / "captures"
SEEDS = b"".join(p.read_bytes()[:3000] for p in sorted(SAMPLES.glob("*.txt")))
FRAGMENTS = [b"mc ", b"mr ", b"ma ", b"07 ", b"ffffffff ", b"000004b0 ", b"2cef ", b"15 ", b"t0:0", b"a3:0",
             b"\r\n", b"\n", b"\r", b"T:", b"090531088:", b"RR:", b"0:", b"DIST,", b"AN0,", b"POS,", b"1.5,",
             b"dwm> ", b"\x00", b"\xff", b"nan,", b"-", b":", b","]

FUZZ = examples(150, suppress_health_check=[HealthCheck.too_slow])

streams = st.one_of(
    st.binary(max_size=600),
    st.lists(st.sampled_from(FRAGMENTS) | st.binary(max_size=8), max_size=80).map(b"".join),
    st.tuples(st.integers(0, len(SEEDS)), st.integers(0, 800), st.binary(max_size=20)).map(
        lambda t: SEEDS[t[0]: t[0] + t[1]] + t[2]),
)


def _check(fmt: str, data: bytes, cuts: list[int]) -> None:
    p = make_parser(fmt)
    records = []
    prev = 0
    for cut in sorted(c % (len(data) + 1) for c in cuts) + [len(data)]:
        records += list(p.feed(data[prev:cut]))
        prev = cut
    records += list(p.finish())
    records += list(p.reopen())
    for r in records:
        assert isinstance(r, (TagRanges, AnchorRanges, DeviceLine))
        if isinstance(r, (TagRanges, AnchorRanges)):
            assert all(v >= 0 for v in r.ranges.values())
    assert p.counters["parser_errors"] == 0  # no exception even caught internally


@FUZZ
@given(data=streams, cuts=st.lists(st.integers(0, 10_000), max_size=6))
def test_trek1000_never_raises(data, cuts):
    _check("trek1000", data, cuts)


@FUZZ
@given(data=streams, cuts=st.lists(st.integers(0, 10_000), max_size=6))
def test_rtls_never_raises(data, cuts):
    _check("rtls", data, cuts)


@FUZZ
@given(data=streams, cuts=st.lists(st.integers(0, 10_000), max_size=6))
def test_dwm1001_never_raises(data, cuts):
    _check("dwm1001", data, cuts)


@FUZZ
@given(data=streams)
def test_detect_never_raises(data):
    assert detect_format(data) in (None, *PARSERS)


@FUZZ
@given(ranges=st.lists(st.one_of(st.none(), st.integers(0, 0xFFFFFFFF)), min_size=4, max_size=4),
       nranges=st.integers(0, 0xFFFF), seq=st.integers(0, 255), tick=st.integers(0, 0xFFFFFFFF),
       role=st.sampled_from("ta"), tag=st.integers(0, 99), anchor=st.integers(0, 9))
def test_format_then_parse_round_trips(ranges, nranges, seq, tick, role, tag, anchor):
    line = format_report("mc", ranges, nranges=nranges, seq=seq, tick=tick, role=role, tag=tag, anchor=anchor)
    p = make_parser("trek1000")
    p.starts_at_line_start()
    (r,) = [x for x in p.feed(line) if isinstance(x, TagRanges)]
    expect = {f"A{k}": v / 1000 for k, v in enumerate(ranges) if v is not None and v < 0x80000000}
    assert r.ranges == expect and r.tag == f"T{tag}" and r.device["seq"] == seq and r.device["tick_ms"] == tick
