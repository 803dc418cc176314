"""A fix that excluded a range as too short and lies beyond the line of two used anchors, the others across
(raim.short_exclusion_mirror): its mirror explains the epoch with positive (NLOS) faults where the fix needs a
negative one, so it is not `ok`. The 5-anchor circle with 30 % dropouts and 20 % NLOS had ILS and DS `ok`
fixes 3.7 m off that way."""

from __future__ import annotations

import numpy as np
import pytest

from uwbcli.algorithms import Tuning
from uwbcli.algorithms.raim import short_exclusion_mirror
from uwbcli.localize import prepare_ranges, run_method
from uwbcli.model import RangeTable
from uwbcli.simulate import Scenario, layout_anchors, simulate_walk

CIRCLE = layout_anchors(5, "circle")  # A0 (9, 4), A1 (6.24, 7.80), A2 (1.76, 6.35), A3 (1.76, 1.65), A4 (6.24, 0.20)
LOOP = (2.0, 1.52, 8.0, 5.52)  # `uwb simulate`'s loop in its 10 x 8 m room


def _walk(**faults) -> tuple[np.ndarray, dict[str, tuple[np.ndarray, np.ndarray]]]:
    sim = simulate_walk(Scenario(anchors=CIRCLE, loop=LOOP, **faults))
    prep = prepare_ranges(RangeTable.from_epochs(sim.epochs, sim.site.anchor_ids), sim.site)
    out = {}
    for name in ("ils", "ds", "dsrm"):
        track = run_method(prep, name, Tuning())
        ok = np.array([s == "ok" for s in track.data["status"]])
        out[name] = ok, np.hypot(track.data["x"] - sim.truth_xyz[:, 0], track.data["y"] - sim.truth_xyz[:, 1])
    return prep.ranges, out


@pytest.fixture(scope="module")
def heavy_nlos():
    """`uwb simulate --anchors 5 --layout circle --seed 64 --dropout 0.3 --nlos-rate 0.2 --nlos-mean 2`."""
    return _walk(seed=64, dropout_rate=0.3, nlos_rate=0.2, nlos_mean_m=2.0)


@pytest.mark.parametrize(("name", "epoch"), [("ils", 121), ("ds", 228)])
def test_a_short_exclusion_with_a_mirror_is_not_ok(heavy_nlos, name: str, epoch: int) -> None:
    """Before: ILS ok 3.69 m off at epoch 121 (A4's range excluded 3.2 m short, A0 and A3 +2.1 and +3.1 m
    NLOS kept), DS 3.65 m at epoch 228 (A1 excluded 2.9 m short, A0 +4.0 m kept)."""
    ranges, tracks = heavy_nlos
    ok, e = tracks[name]
    assert np.isfinite(ranges[epoch]).sum() == 5 and e[epoch] > 3.0
    assert not ok[epoch]
    assert np.nanmax(e[ok]) < 3.0


def test_the_clean_five_anchor_walk_keeps_its_ok_fixes() -> None:
    """`uwb simulate --anchors 5 --layout circle --seed 1` (uncalibrated): the rule took 1 of ILS's 573 ok fixes,
    10 of DS's 503 and none of DSRM's 546."""
    _, tracks = _walk(seed=1)
    for name, share in (("ils", 0.95), ("ds", 0.80), ("dsrm", 0.90)):
        ok, e = tracks[name]
        assert ok.mean() >= share, name
        assert np.nanmax(e[ok]) < 1.5, name


def _epoch(a4_range: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A fix 1 m beyond the line A1-A2 (A0, A3 across), the four used ranges exact there, A4's range given."""
    anchors = np.array(list(CIRCLE.values()))
    a1, a2 = anchors[1], anchors[2]
    t = (a2 - a1) / np.linalg.norm(a2 - a1)
    normal = np.array([t[1], -t[0]])  # away from the circle's centre
    if np.dot(normal, np.array([5.0, 4.0]) - a1) > 0:
        normal = -normal
    p = (a1 + a2) / 2 + 1.0 * normal
    ranges = np.hypot(*(p - anchors).T)
    ranges[4] = a4_range
    used = np.array([True, True, True, True, False])
    return anchors, ranges[None], p[None], used[None]


def test_the_rule_wants_a_short_range_that_fits_the_mirror() -> None:
    anchors, ranges, p, used = _epoch(0.0)
    mirror = p[0] - 2.0 * (p[0] - (anchors[1] + anchors[2]) / 2)  # the reflection across A1-A2 (the midpoint)
    at_mirror = float(np.hypot(*(mirror - anchors[4])))
    at_fix = float(np.hypot(*(p[0] - anchors[4])))
    tuning = Tuning()
    for a4, expected in ((at_mirror, True),  # short at the fix, exact at the mirror: ambiguous
                         (at_mirror + 0.5, True),  # ... or long there (an NLOS excess)
                         (0.02, False),  # a near-zero range: short at the mirror too
                         (at_fix + 2.0, False)):  # excluded as too long: the fix's own fault is an NLOS one
        ranges[0, 4] = a4
        assert short_exclusion_mirror(anchors, ranges, p, used, tuning)[0] == expected, a4
    assert at_mirror < at_fix
