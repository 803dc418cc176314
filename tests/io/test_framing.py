"""Device bytes to lines (io/devices/framing.py): LF, CR LF and a lone CR end a line whatever the reads split,
and an overlong line is one bad line (the red team's ninth round: a CR-only capture lost one report per 4 KiB,
189 of 199 epochs; a 1 MB line counted as ~244 bad lines)."""

from __future__ import annotations

import re

from hypothesis import given
from hypothesis import strategies as st

from tests.conftest import SAMPLES, examples
from uwbcli.io.devices.framing import LineFramer

CAPTURE = SAMPLES / "captures" / "trek1000_tag_t0.txt"


def frame(data: bytes, cuts: list[int], max_line: int = 4096) -> tuple[list[bytes], LineFramer]:
    framer = LineFramer(max_line)
    lines: list[bytes] = []
    at = 0
    for cut in sorted(cuts) + [len(data)]:
        lines += framer.feed(data[at:cut])
        at = max(at, cut)
    tail = framer.flush()
    return lines + ([tail] if tail is not None else []), framer


@given(st.lists(st.sampled_from([b"ab", b"c d", b"", b"\r", b"\n", b"\r\n", b"x" * 7]), max_size=30),
       st.lists(st.integers(0, 200), max_size=8))
@examples(100)
def test_any_reads_give_the_lines_of_the_whole(pieces, cuts):
    data = b"".join(pieces)
    lines, _ = frame(data, cuts)
    expected = re.split(rb"\r\n|\r|\n", data)
    if expected and expected[-1] == b"":
        expected.pop()  # the bytes ended on a line end: no tail
    assert lines == expected


def test_a_cr_lf_split_between_reads_is_one_line_end():
    assert frame(b"a\r\nb\r\n", [2])[0] == [b"a", b"b"]
    assert frame(b"a\r\rb", [2])[0] == [b"a", b"", b"b"]


def test_an_overlong_line_is_one_bad_line():
    data = b"x" * 1_000_000 + b"\nok\n"
    lines, framer = frame(data, list(range(0, len(data), 4096)), max_line=4096)
    assert lines == [b"x" * 4096, b"ok"]
    assert framer.overlong == 1


def test_a_cr_only_capture_records_every_epoch(uwb, tmp_path):
    """The shipped TREK1000 capture with its line ends made CR: the same epochs as the original."""
    crlf = CAPTURE.read_bytes()
    cr = tmp_path / "cr.txt"
    cr.write_bytes(crlf.replace(b"\r\n", b"\r"))
    assert b"\n" not in cr.read_bytes()
    runs = [uwb("record", "--input", src, "-o", tmp_path / f"{name}.mcap") for name, src in (("crlf", CAPTURE),
                                                                                          ("cr", cr))]
    assert all(r.returncode == 0 for r in runs), runs[1].stderr.decode()
    counts = [re.search(rb"(\d+) epochs", r.stderr).group(1) for r in runs]
    assert counts[0] == counts[1] and int(counts[0]) > 100
    logs = [uwb("convert", tmp_path / f"{name}.mcap", "-o", "-").stdout for name in ("crlf", "cr")]
    assert logs[0] == logs[1] and logs[0].count(b"\n") > 100
