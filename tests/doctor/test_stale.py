"""Stale repeated ranges: runs of bit-identical values longer than the channel's noise explains."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from tests.conftest import examples
from uwbcli.model.stale import MIN_RUN, min_stale_run, stale_channel, stale_runs


def _noisy(n: int, sigma: float, seed: int, walk: bool = False) -> np.ndarray:
    rng = np.random.default_rng(seed)
    base = 4.0 + (np.linspace(0.0, 3.0, n) if walk else 0.0)
    return np.round(base + rng.normal(0.0, sigma, n), 3)


def test_a_run_of_forty_repeats_is_found_and_noise_alone_is_not() -> None:
    r = _noisy(600, 0.1, 1, walk=True)
    t = np.arange(600) * 0.1
    assert stale_channel("T0", "A1", t, r).runs == 0
    r[200:240] = r[199]
    found = stale_channel("T0", "A1", t, r)
    assert (found.runs, found.longest, found.stale_ranges) == (1, 41, 40)
    assert found.first_t == t[199]


def test_the_shortest_stale_run_grows_with_the_chance_of_a_zero_step() -> None:
    # a still tag with 3 mm noise repeats a value by chance far more often than a walking one with 0.1 m
    still, _ = min_stale_run(_noisy(600, 0.003, 2))
    walking, _ = min_stale_run(_noisy(600, 0.1, 2, walk=True))
    longer, _ = min_stale_run(_noisy(6000, 0.1, 2, walk=True))  # more values: more chance runs to rule out
    assert walking == MIN_RUN
    assert still > walking and longer > walking


def test_a_channel_whose_steps_are_mostly_zero_cannot_be_judged() -> None:
    coarse = np.round(_noisy(500, 0.01, 3), 1)  # 0.1 m resolution on a 1 cm noise
    assert min_stale_run(coarse)[0] == 0
    assert stale_channel("T0", "A0", np.arange(500.0), coarse).runs == 0


def test_channels_are_judged_per_tag_and_anchor() -> None:
    n = 400
    r = np.column_stack([_noisy(n, 0.1, 4, True), _noisy(n, 0.1, 5, True)])
    tags = ["T0", "T1"] * (n // 2)
    r[np.arange(100, 160, 2), 1] = r[98, 1]  # T0's epochs are the even rows: a stale run on T0-A1 only
    found = {(c.tag, c.anchor): c.runs for c in stale_runs(np.arange(n) * 0.05, tags, ["A0", "A1"], r)}
    assert found == {("T0", "A0"): 0, ("T0", "A1"): 1, ("T1", "A0"): 0, ("T1", "A1"): 0}


@examples(40)
@given(st.integers(0, 10_000), st.floats(0.02, 0.3), st.integers(0, 400), st.integers(0, 40))
def test_property_an_inserted_run_at_least_the_threshold_is_always_found(seed: int, sigma: float, at: int,
                                                                         extra: int) -> None:
    r = _noisy(500, sigma, seed, walk=True)
    k, _ = min_stale_run(r)
    assert k >= MIN_RUN
    length = k + extra
    end = min(at + length, len(r))
    r[at:end] = r[at]
    found = stale_channel("T0", "A0", np.arange(len(r)) * 0.1, r)
    if end - at >= found.min_run:
        assert found.runs >= 1 and found.longest >= end - at
