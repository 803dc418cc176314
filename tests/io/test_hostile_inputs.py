"""Issue 14 items 5 and 11: hostile files are one error line, never a traceback; ids have a character set;
numbers are finite decimals without underscores."""

from __future__ import annotations

import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.conftest import examples
from uwbcli.errors import UwbError
from uwbcli.io.calibration_file import parse_calibration
from uwbcli.io.jsonfile import read_json
from uwbcli.io.rangelog import iter_csv_epochs
from uwbcli.io.site import read_site
from uwbcli.io.truth import read_truth_csv
from uwbcli.model import ID_PATTERN, check_id, id_problem
from uwbcli.model.numbers import parse_finite

SITE = {"anchors": {"A0": [0, 0], "A1": [9, 0], "A2": [4, 7]}}


def csv_epochs(text: str) -> list:
    return list(iter_csv_epochs(text.splitlines(keepends=True), "log.csv"))


def one_line(err: UwbError) -> str:
    text = str(err)
    assert "\n" not in text and "\r" not in text
    return text


def test_a_field_over_the_csv_limit_is_one_error_line(tmp_path):
    big = "x" * 200_000
    with pytest.raises(UwbError, match="longer than 131072 characters") as err:
        csv_epochs(f't,tag,A0,raw\n1.0,T0,1.0,"{big}"\n')
    assert err.value.line == 2 and one_line(err.value)
    truth = tmp_path / "truth.csv"
    truth.write_text(f"t,x,y\n1.0,\"{big}\",2\n")
    with pytest.raises(UwbError, match="longer than"):
        read_truth_csv(str(truth))
    with pytest.raises(UwbError, match="not a number"):
        csv_epochs("t,tag,A0\n1.0,T0,1\x00\n")


@pytest.mark.parametrize("text", ["1_000", "nan", "inf", "-inf", "1e999", "0x10", "1 2", "1" * 100])
def test_numbers_are_finite_decimals_without_underscores(text):
    with pytest.raises(ValueError):
        parse_finite(text)
    with pytest.raises(UwbError) as err:
        csv_epochs(f"t,tag,A0\n1.0,T0,{text}\n")
    one_line(err.value)


@pytest.mark.parametrize("tag", ["T0\nuwb: error: forged", "../../x", "a/b", "a b", "x" * 33, "", "..", "é"])
def test_tag_ids_outside_the_character_set_are_rejected(tag):
    assert id_problem(tag, "tag") is not None
    quoted = '"' + tag.replace('"', '""') + '"'
    with pytest.raises(UwbError) as err:
        csv_epochs(f"t,tag,A0\n1.0,{quoted},1.5\n")
    assert "forged" not in str(err.value).split("tag")[0]
    one_line(err.value)


def test_anchor_ids_are_checked_in_site_and_csv_header(tmp_path):
    for bad in ("raw", "A/0", "A\n0"):
        doc = {"anchors": {bad: [0, 0], "A1": [9, 0], "A2": [4, 7]}}
        path = tmp_path / "site.json"
        path.write_text(json.dumps(doc))
        with pytest.raises(UwbError) as err:
            read_site(str(path))
        one_line(err.value)
    with pytest.raises(UwbError, match="anchor"):
        csv_epochs("t,tag,A/0\n1.0,T0,1.5\n")
    assert check_id("T0.left-2_b", "tag") == "T0.left-2_b"


@given(st.text(max_size=40))
@settings(max_examples=300, deadline=None)
def test_id_check_is_exactly_the_documented_set(text):
    ok = id_problem(text, "tag") is None
    assert ok == (bool(ID_PATTERN.fullmatch(text)) and text not in (".", ".."))
    if ok:
        assert "/" not in text and "\n" not in text and len(text) <= 32


@given(st.text(max_size=30))
@settings(max_examples=300, deadline=None)
def test_parse_finite_never_accepts_what_float_would_not_round_trip(text):
    try:
        value = parse_finite(text)
    except ValueError:
        return
    assert "_" not in text and value == value and abs(value) != float("inf")


@pytest.mark.parametrize("payload,match", [
    ('{"anchors": {"A0": [1' + "0" * 5000 + ', 0], "A1": [9, 0], "A2": [4, 7]}}', "digits"),
    ('{"anchors": {"A0": [1e400, 0], "A1": [9, 0], "A2": [4, 7]}}', "not a finite number"),
    ('{"anchors": {"A0": [NaN, 0], "A1": [9, 0], "A2": [4, 7]}}', "not a finite number"),
    ('{"anchors": {"A0": [1e300, 0], "A1": [9, 0], "A2": [4, 7]}}', "out of range"),
    ("[" * 100_000 + "]" * 100_000, "nested deeper"),
    ('{"anchors": ' + "[" * 200 + "]" * 200 + "}", "nested deeper"),
])
def test_hostile_json_is_one_error_line(tmp_path, payload, match):
    path = tmp_path / "site.json"
    path.write_text(payload)
    with pytest.raises(UwbError, match=match) as err:
        read_site(str(path))
    one_line(err.value)


def test_calibration_ids_and_numbers(tmp_path):
    doc = {"format": "uwb-calibration/1", "channels": [
        {"tag": "T0/../x", "anchor": "A0", "scale_factor_error": 0.0, "bias_m": 0.1}]}
    with pytest.raises(UwbError, match="tag id"):
        parse_calibration(doc, "cal.json")
    path = tmp_path / "cal.json"
    path.write_text('{"format": "uwb-calibration/1", "channels": [{"tag": "T0", "anchor": "A0", '
                    '"scale_factor_error": 0.0, "bias_m": 1e300, "samples": 1' + "0" * 30 + '}]}')
    with pytest.raises(UwbError):
        parse_calibration(read_json(str(path))[0], "cal.json")


def test_ranges_and_times_beyond_any_uwb_log_are_rejected():
    with pytest.raises(UwbError, match="out of range"):
        csv_epochs("t,tag,A0\n1.0,T0,1e300\n")
    with pytest.raises(UwbError, match="out of range"):
        csv_epochs("t,tag,A0\n2e10,T0,1.0\n")


def test_collinear_and_coincident_anchors_are_warned_by_name():
    from uwbcli.io.site import geometry_warnings
    from uwbcli.model import Site

    line = geometry_warnings(Site(anchors={"A0": (0.0, 0.0), "A1": (5.0, 0.01), "A2": (10.0, 0.0)}))
    assert len(line) == 1 and "A0, A1, A2 are collinear" in line[0]
    same = geometry_warnings(Site(anchors={"A0": (0.0, 0.0), "A1": (0.0, 0.0), "A2": (4.0, 7.0)}))
    assert any("A0, A1 are at the same place" in w for w in same)
    assert geometry_warnings(Site(anchors={"A0": (0.0, 0.0), "A1": (9.0, 0.0), "A2": (4.0, 7.0)})) == []


@given(st.lists(st.sampled_from(list('t,ag\nA01_."e+-x\x00 \r') + ["nan", "1e400", "T0", "raw"]),
                max_size=80).map("".join))
@examples(400)
def test_csv_reader_raises_only_one_line_errors(text):
    try:
        csv_epochs("t,tag,A0,A1\n" + text)
    except UwbError as err:
        one_line(err)


@given(st.text(max_size=120))
@examples(300)
def test_json_reader_raises_only_one_line_errors(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("j") / "site.json"
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    try:
        read_site(str(path))
    except UwbError as err:
        one_line(err)
