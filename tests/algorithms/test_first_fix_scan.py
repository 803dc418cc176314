"""A waiting filter's first fix tried in batched blocks (first_fix.first_fix_scan) is the first epoch whose own
first_fix succeeds, with the same start, and a filter run starts there."""

from __future__ import annotations

import numpy as np
import pytest

from uwbcli.algorithms import REGISTRY, Tuning
from uwbcli.algorithms.first_fix import FIRST_BLOCK, StartScan, first_fix_scan
from uwbcli.simulate import Scenario, layout_anchors

from .conftest import make_case


@pytest.fixture(scope="module")
def uncalibrated():
    """30 s of an uncalibrated 4-anchor walk: ILS fixes fail their integrity test for several epochs at a time."""
    return make_case(Scenario(anchors=layout_anchors(4, "corners"), duration_s=30.0, seed=7))


@pytest.mark.parametrize("name", ["ekf", "ckf", "ekf-c", "ckf-c"])
def test_the_scan_finds_the_epoch_first_fix_would(uncalibrated, name):
    ranges = np.array(uncalibrated.ranges, dtype=float)
    ranges[3, 1:] = np.nan  # too few ranges: no attempt
    ranges[12:30, 2:] = np.nan  # none for longer than the first block: the scan goes on in a larger one
    est = REGISTRY[name](uncalibrated.anchors, Tuning())
    one_by_one = [est.first_fix(r) for r in ranges]
    found = [k for k, s in enumerate(one_by_one) if s is not None]
    assert len(found) > 2
    for k0 in [0, 3, found[0], found[0] + 1, found[1] + 1, 12]:
        k, start = first_fix_scan(ranges, k0, est)
        want = next(j for j in found if j >= k0)
        assert k == want, (k0, k, want)
        assert start is not None and one_by_one[want] is not None
        np.testing.assert_array_equal(start[0], one_by_one[want][0])  # bit for bit: the start is first_fix's
        np.testing.assert_array_equal(start[1], one_by_one[want][1])
    assert 12 + FIRST_BLOCK <= next(j for j in found if j >= 12)


def test_one_scan_asked_again_and_again_answers_as_a_fresh_scan(uncalibrated):
    """A filter refusing fix after fix asks its StartScan from each refused epoch + 1 on: every answer (read from
    the kept block or a new one) is a fresh first_fix_scan's, bit for bit, in one batched solve per block."""
    ranges = np.array(uncalibrated.ranges, dtype=float)[:48]
    ranges[12:30, 2:] = np.nan
    est = REGISTRY["ekf-c"](uncalibrated.anchors, Tuning())
    scan, k, answers = StartScan(ranges, est), 0, 0
    while k < len(ranges):
        got, fresh = scan.next_start(k), first_fix_scan(ranges, k, est)
        assert got[0] == fresh[0], (k, got[0], fresh[0])
        if got[1] is None:
            assert fresh[1] is None
            break
        assert fresh[1] is not None
        np.testing.assert_array_equal(got[1][0], fresh[1][0])
        np.testing.assert_array_equal(got[1][1], fresh[1][1])
        k, answers = got[0] + 1, answers + 1
    assert answers > FIRST_BLOCK


def test_no_fix_anywhere_is_the_end_and_none(uncalibrated):
    ranges = np.array(uncalibrated.ranges, dtype=float)[:40]
    ranges[:, 2:] = np.nan  # two ranges: never a fix
    est = REGISTRY["ekf"](uncalibrated.anchors, Tuning())
    assert first_fix_scan(ranges, 0, est) == (40, None)
    out = est.run(uncalibrated.t[:40], ranges)
    assert set(out["status"]) == {"waiting_for_fix"}


@pytest.mark.parametrize("name", ["ekf", "ckf-c"])
def test_a_pending_restart_solves_the_scans_fix_once(uncalibrated, name):
    """A gap, then an epoch with two ranges (no fix: the restart is pending), then the scan finds the next
    start: the filter restarts there from the scan's start, not from a second robust ILS of that epoch."""
    t = np.array(uncalibrated.t, dtype=float)[:80].copy()
    ranges = np.array(uncalibrated.ranges, dtype=float)[:80]
    t[40:] += 10.0  # a gap longer than MAX_GAP_S
    ranges[40:43, 2:] = np.nan  # two ranges: the restart waits for epoch 43 (or later)
    calls: list[int] = []

    class Counting(REGISTRY[name]):  # type: ignore[misc,valid-type]
        def first_fix(self, r):
            calls.append(1)
            return super().first_fix(r)

    plain = REGISTRY[name](uncalibrated.anchors, Tuning()).run(t, ranges)
    out = Counting(uncalibrated.anchors, Tuning()).run(t, ranges)
    assert list(out["status"]).count("reinitialised") == 1 and "reinitialised" in out["status"][43:]
    assert len(calls) == 1  # the failed attempt at epoch 40; before: 2 (the scan's epoch solved again)
    for key in ("x", "y", "status"):
        np.testing.assert_array_equal(np.asarray(out[key]), np.asarray(plain[key]))
