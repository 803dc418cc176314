"""The time checks of a range log (issue 13 item 7): backward jumps, long gaps, sequence-number wraps."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.conftest import examples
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


def _series(draws: list[tuple[int, float, int, bool]], seed: int) -> tuple[np.ndarray, list[str], np.ndarray]:
    """Times, tags and sequence numbers of a three-tag log, mostly 10 Hz steps, with repeated times, jittered
    steps, jumps back, long gaps (some hiding whole turns of the 8-bit sequence number) and epochs without one."""
    rng = np.random.default_rng(seed)
    tags = [("T0", "T1", "T2")[k] for k in rng.integers(0, 3, len(draws))]
    clocks: dict[str, float] = {}
    seqs: dict[str, int] = {}
    t, seq = [], []
    for tag, (kind, u, skip, has_seq) in zip(tags, draws):
        dt = 0.1 if kind < 8 else 0.0 if kind == 8 else 0.05 + 0.1 * u if kind == 9 \
            else -200.0 * u if kind == 10 else 5.0 + 75.0 * u
        clocks[tag] = clocks.get(tag, 100.0) + dt
        seqs[tag] = (seqs.get(tag, 0) + 1 + (round(dt / 0.1) if kind == 11 else skip if kind == 12 else 0)) % 256
        t.append(round(clocks[tag], 3))
        seq.append(seqs[tag] if has_seq or kind < 6 else -1)
    return np.array(t), tags, np.array(seq, dtype=np.int64)


def _draws(seed: int, n: int, odd: float) -> list[tuple[int, float, int, bool]]:
    """``n`` steps for :func:`_series`, a share ``odd`` of them not the plain 10 Hz step."""
    rng = np.random.default_rng(seed)
    return [(int(rng.integers(8, 13)) if rng.random() < odd else 0, float(rng.random()), int(rng.integers(0, 1000)),
             bool(rng.random() < 0.8)) for _ in range(n)]


@examples(60)
@given(st.integers(0, 2**16), st.integers(0, 400), st.floats(0.0, 0.5), st.lists(st.integers(1, 120), max_size=6),
       st.booleans())
def test_steps_on_a_chunk_counts_as_step_on_each_epoch(seed, n, odd, cuts, with_seq):
    """TimeCheck.steps over chunks (cut anywhere) == step on each epoch in order: counts, largest, first, extra
    reports, warnings text, and the clocks carried on."""
    t, tags, seq = _series(_draws(seed, n, odd), seed)
    one = TimeCheck()
    for k in range(len(t)):
        one.step(tags[k], float(t[k]), int(seq[k]) if with_seq and seq[k] >= 0 else None)
    chunked = TimeCheck()
    start = 0
    for cut in cuts + [len(t)]:
        end = min(len(t), start + cut) if cut != len(t) else len(t)
        chunked.steps(t[start:end], tags[start:end], seq[start:end] if with_seq else None)
        start = end
    assert chunked.as_dict() == one.as_dict()
    assert chunked.warnings() == one.warnings()
    assert (chunked.first_t, chunked.last_t, chunked.span_s) == (one.first_t, one.last_t, one.span_s)
    for tag, clock in one._clocks.items():
        other = chunked._clocks[tag]
        assert (other.last_t, other.last_seq, list(other.steps)) == (clock.last_t, clock.last_seq, list(clock.steps))


def test_steps_finds_the_72_s_wrap_of_a_chunk():
    t = np.array([0.1 * k for k in range(50)] + [4.9 + 72.0])
    seq = np.array([k % 256 for k in range(50)] + [(50 + 719) % 256], dtype=np.int64)
    check = TimeCheck()
    check.steps(t, ["T0"] * len(t), seq)
    assert check.wraps.count == 1 and check.wraps.extra == 512 and check.gaps.count == 1
