"""The anchor-anchor range reader checks each value as the tag-range reader does (red team, tenth round, item 4):
before, JSON ``true`` was a 1.0 m range (bool is int: a log with every A0-A4 range ``true`` gave a survey, exit 0,
A4 moved 1.1 m), NaN, negative and string values were dropped with no word, and ``A1-A0`` next to ``A0-A1`` in
one report was a second range of the same pair."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.conftest import run_uwb
from uwbcli.errors import UwbError
from uwbcli.io.anchor_ranges import read_anchor_ranges, report_ranges, write_anchor_ranges
from uwbcli.io.epoch_fields import MAX_RANGE_M

SQUARE = {"A0-A1": 10.0, "A0-A2": 12.8, "A0-A3": 8.0, "A1-A2": 8.0, "A1-A3": 12.8, "A2-A3": 10.0}

BAD = st.one_of(st.booleans(), st.text(max_size=5), st.none(), st.lists(st.floats(), max_size=2),
                st.floats(max_value=-1e-12), st.floats(min_value=MAX_RANGE_M, exclude_min=True),
                st.sampled_from([math.nan, math.inf, -math.inf]))


@settings(max_examples=200, deadline=None, derandomize=True)
@given(value=BAD, key=st.sampled_from(sorted(SQUARE)))
def test_a_bad_value_is_one_error_naming_its_field(value, key):
    with pytest.raises(UwbError) as err:
        report_ranges({**SQUARE, key: value}, "log.mcap: message 1")
    assert err.value.field == f"ranges.{key}" and err.value.source == "log.mcap: message 1"


@settings(max_examples=200, deadline=None, derandomize=True)
@given(value=st.one_of(st.floats(min_value=0.0, max_value=MAX_RANGE_M), st.integers(0, 1000)))
def test_a_good_value_is_read_and_zero_is_the_firmwares_no_range(value):
    got = dict(report_ranges({"A0-A1": value, "A1-A2": 3.5}, "x"))
    assert got[("A1", "A2")] == 3.5
    assert got.get(("A0", "A1")) == (float(value) if value > 0 else None)


def test_a_pair_in_both_orders_in_one_report_is_an_error():
    with pytest.raises(UwbError, match="the pair is also given as 'A0-A1'") as err:
        report_ranges({"A0-A1": 10.0, "A1-A0": 99.0}, "x")
    assert err.value.field == "ranges.A1-A0"
    assert report_ranges({"A1-A0": 10.0}, "x") == [(("A1", "A0"), 10.0)]  # one order: one distance


def test_counts_key_a_pair_once_in_either_order(tmp_path: Path):
    log = tmp_path / "aa.mcap"
    write_anchor_ranges([(1.0, {"A0-A1": 10.0}), (2.0, {"A1-A0": 10.0})], str(log))
    assert read_anchor_ranges([str(log)]).counts() == {"A0-A1": 2}


@pytest.mark.parametrize("value, message", [
    (True, "ranges.A0-A3: True is not a number"),
    ("8.0", "ranges.A0-A3: '8.0' is not a number"),
    (-8.0, "ranges.A0-A3: range -8.0 is negative"),
])
def test_uwb_survey_names_the_bad_range(tmp_path: Path, value, message):
    """Every A0-A3 range bad: before, `true` surveyed (exit 0) with A0-A3 taken as 1 m; the others were dropped."""
    log = tmp_path / "aa.mcap"
    reports = [(1.7e9 + k / 10, {**SQUARE, "A0-A3": value}) for k in range(50)]
    write_anchor_ranges(reports, str(log))  # type: ignore[arg-type]
    p = run_uwb("survey", log, "-o", tmp_path / "site.json")
    err = p.stderr.decode().strip()
    assert p.returncode == 1 and len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert err.startswith(f"uwb: error: {log}: message 1 on /uwb/anchor_ranges (log time 1700000000.") and \
        err.endswith(message)
    assert not (tmp_path / "site.json").exists()


def test_uwb_info_names_a_pair_given_in_both_orders(tmp_path: Path):
    log = tmp_path / "aa.mcap"
    write_anchor_ranges([(1.7e9, SQUARE), (1.7e9 + 0.1, {**SQUARE, "A1-A0": 99.0})], str(log))
    p = run_uwb("info", log)
    assert p.returncode == 1 and b"message 2 on /uwb/anchor_ranges" in p.stderr
    assert p.stderr.strip().endswith(b"ranges.A1-A0: the pair is also given as 'A0-A1': two ranges of one "
                                     b"distance in one report")
