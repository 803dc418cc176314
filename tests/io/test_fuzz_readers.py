"""Issue 14's fuzz harness, the readers it lacked: the MCAP range log (flipped, inserted, cut bytes of a real
recording), the calibration JSON, the truth CSV and structured site JSON. Whatever the bytes, a reader yields
epochs or raises one ``UwbError`` line: never another exception. ``HYPOTHESIS_PROFILE=fuzz`` runs the long
version (docs/reliability.md has its figures)."""

from __future__ import annotations

import json

import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.conftest import SAMPLES, examples
from uwbcli.errors import UwbError
from uwbcli.io.calibration_file import read_calibration
from uwbcli.io.rangelog import RangeLogInfo, read_range_log
from uwbcli.io.site import read_site
from uwbcli.io.truth import read_truth_csv

WALK_MCAP = (SAMPLES / "sim" / "walk.mcap").read_bytes()
CALIBRATION = (SAMPLES / "sim" / "errors.json").read_text()
TRUTH = (SAMPLES / "sim" / "truth.csv").read_text()[:4000]


def one_line(err: UwbError) -> None:
    text = str(err)
    assert text and "\n" not in text and "\r" not in text, text


def damaged(data: bytes, edits: list[tuple[int, int, int]], cut: int | None) -> bytes:
    """``data`` with each (kind, offset, value) edit: 0 flips a byte, 1 inserts one, 2 deletes one; then cut."""
    out = bytearray(data)
    for kind, offset, value in edits:
        at = offset % max(len(out), 1)
        if kind == 0 and out:
            out[at] ^= value or 1
        elif kind == 1:
            out.insert(at, value)
        elif out:
            del out[at]
    return bytes(out[:cut] if cut is not None else out)


edits = st.lists(st.tuples(st.integers(0, 2), st.integers(0, 10**7), st.integers(0, 255)), max_size=8)


@given(edits=edits, cut=st.one_of(st.none(), st.integers(0, len(WALK_MCAP))))
@examples(40)
def test_mcap_range_log_reader_raises_only_one_line_errors(tmp_path_factory, edits, cut):
    path = tmp_path_factory.mktemp("m") / "walk.mcap"
    path.write_bytes(damaged(WALK_MCAP, edits, cut))
    info = RangeLogInfo(str(path))
    try:
        n = sum(1 for _ in read_range_log(str(path), info))
    except UwbError as err:
        one_line(err)
        return
    assert n <= 600 + 8  # never more epochs than were recorded (an inserted byte can at most split one)
    for line in info.damage_warnings():
        assert "\n" not in line


TEXT_READERS = {"cal.json": (read_calibration, CALIBRATION), "truth.csv": (read_truth_csv, TRUTH)}


@pytest.mark.parametrize("name", list(TEXT_READERS))
@given(edits=edits, cut=st.one_of(st.none(), st.integers(0, 4000)))
@examples(80)
def test_calibration_and_truth_readers_raise_only_one_line_errors(tmp_path_factory, name, edits, cut):
    reader, text = TEXT_READERS[name]
    path = tmp_path_factory.mktemp("c") / name
    path.write_bytes(damaged(text.encode(), edits, cut))
    try:
        reader(str(path))
    except UwbError as err:
        one_line(err)


json_values = st.recursive(st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
                           lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner,
                                                                                        max_size=4), max_leaves=12)


@given(anchors=st.dictionaries(st.text(max_size=6), json_values, max_size=5), extra=json_values)
@examples(150)
def test_structured_site_json_raises_only_one_line_errors(tmp_path_factory, anchors, extra):
    path = tmp_path_factory.mktemp("s") / "site.json"
    path.write_text(json.dumps({"anchors": anchors, "reference_points": extra, "tag_height": extra}))
    try:
        read_site(str(path))
    except UwbError as err:
        one_line(err)
