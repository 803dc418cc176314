"""The time checks of a range log (issue 13 item 7): backward jumps, long gaps, sequence-number wraps."""

from __future__ import annotations

import pytest

from uwbcli.algorithms.tracking import MAX_GAP_S
from uwbcli.io.timecheck import LONG_GAP_S, TimeCheck


def test_the_long_gap_limit_is_the_filters_restart_limit():
    assert LONG_GAP_S == MAX_GAP_S


def test_a_clean_log_has_no_anomaly():
    check = TimeCheck()
    for k in range(100):
        check.step("T0", 10.0 + 0.1 * k, k % 256)
    assert not check.any() and check.warnings() == [] and check.in_time_order
    assert check.span_s == pytest.approx(9.9)


def test_backward_jumps_are_counted_with_the_largest_and_the_first():
    check = TimeCheck()
    times = [0.0, 0.1, 0.2, 110.0, 110.1, 1.1, 1.2, 1.3, 0.3, 0.4]  # back by 109 s, then by 1 s
    for t in times:
        check.step("T0", t)
    assert check.backward.count == 2
    assert check.backward.largest_s == pytest.approx(109.0)
    assert check.backward.first_t == pytest.approx(110.1)
    assert not check.in_time_order and check.span_s == pytest.approx(110.1)
    assert check.warnings()[0].startswith("2 backward time jump(s) (largest 109.0 s, first at t=110.100)")
    assert check.gaps.count == 1  # 0.2 -> 110.0 is also a long gap


def test_tags_are_checked_each_on_its_own():
    check = TimeCheck()
    for k in range(50):  # two tags interleaved: T1's epochs come between T0's, no jump
        check.step("T0", 0.1 * k)
        check.step("T1", 0.1 * k + 0.05)
    assert not check.any()


def test_a_72_s_gap_whose_sequence_number_wrapped_is_counted():
    check = TimeCheck()
    seq = 0
    for k in range(50):
        check.step("T0", 0.1 * k, seq % 256)
        seq += 1
    # 72 s without a report at 10 Hz: the board sent 719 reports we never saw; RSEQ says only 207 were missed
    seq += 719
    check.step("T0", 4.9 + 72.0, seq % 256)
    assert check.gaps.count == 1 and check.gaps.largest_s == pytest.approx(72.0)
    assert check.wraps.count == 1 and check.wraps.extra == 512
    assert any("sequence-number wrap" in w and "512 more reports" in w for w in check.warnings())


def test_a_short_gap_in_sequence_is_no_wrap():
    check = TimeCheck()
    for k in range(50):
        check.step("T0", 0.1 * k, k)
    check.step("T0", 4.9 + 8.0, 49 + 80)  # 8 s, 79 missed: the sequence says so too
    assert check.gaps.count == 1 and check.wraps.count == 0
