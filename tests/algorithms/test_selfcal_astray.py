"""selfcal's faulted-spell test (algorithms/selfcal/astray.py ``fitting_ranges``) on a known track."""

from __future__ import annotations

import numpy as np

from uwbcli.algorithms.selfcal.astray import fitting_ranges
from uwbcli.algorithms.selfcal.passes import Walk

ANCHORS = np.array([[-3.4, 3.0], [3.6, 3.0], [3.6, -3.0], [-3.5, -3.0]])


def _walk(n: int = 600, seed: int = 0) -> tuple[Walk, np.ndarray]:
    """A 60 s loop in the LIAS room seen by 4 anchors (ranges: distance + 0.2 m + 5 cm noise); its track."""
    t = np.arange(n) * 0.1
    a = 2 * np.pi * t / 20.0
    xy = np.column_stack([2.5 * np.cos(a), 2.0 * np.sin(a)])
    dz = np.full((n, len(ANCHORS)), 1.5)
    d = np.sqrt(np.sum((xy[:, None, :] - ANCHORS[None]) ** 2, axis=2) + dz ** 2)
    r = d + 0.2 + np.random.default_rng(seed).normal(0.0, 0.05, d.shape)
    used = np.ones(len(ANCHORS), dtype=bool)
    walk = Walk(t, r, ANCHORS, dz, ["A0", "A1", "A2", "A3"], np.full(len(ANCHORS), n), used, None)
    return walk, xy


def _probe(walk: Walk, anchor: int) -> Walk:
    ranges = walk.ranges.copy()
    ranges[:, anchor] = np.nan
    return Walk(walk.t, ranges, walk.anchors_xy, walk.dz, walk.ids, walk.counts, walk.used, None)


def test_a_fault_over_most_of_the_log_leaves_out_the_faulted_ranges_not_the_good():
    # +0.8 m over 40 of the 60 s, both levels within the first gate (1 m around 0): the fit kept the larger
    # group, the faulted one (its scale term, unbounded, absorbing part of the step), and left out the good
    # ranges. The level nearer 0 is the one kept, the other said
    walk, xy = _walk()
    fault = (walk.t >= 10.0) & (walk.t < 50.0)
    walk.ranges[fault, 1] += 0.8
    got = fitting_ranges(walk, _probe(walk, 1), xy, 1, 0.05, 2.0)
    assert np.array_equal(got.fits, ~fault)
    assert abs(got.other_bias_m - 1.0) < 0.1


def test_untestable_ranges_are_said_apart_from_the_misfits():
    walk, xy = _walk()
    walk.ranges[::7, 0] = np.nan  # A0 missing on every 7th row: A1's range there has 2 others on the probe
    got = fitting_ranges(walk, _probe(walk, 1), xy, 1, 0.05, 2.0)
    untestable = np.zeros(len(walk.t), dtype=bool)
    untestable[::7] = True
    assert np.array_equal(got.testable, ~untestable)
    assert np.array_equal(got.fits, ~untestable)  # every tested range fits: nothing here is a fault
