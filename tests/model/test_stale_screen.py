"""The causal stale screen localize uses (model/stale.StaleScreen): repeats beyond chance dropped, the same ranges
whatever the chunks, noise alone untouched."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from tests.conftest import examples
from uwbcli.model.stale import MIN_RUN, StaleScreen


def _walk(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.round(4.0 + np.linspace(0.0, 3.0, n)[:, None] + rng.normal(0.0, 0.1, (n, 3)), 3)


def test_a_stale_run_is_dropped_from_its_min_run_th_value_on_and_noise_is_kept() -> None:
    r = _walk(600, 1)
    assert np.array_equal(StaleScreen().screen(["T0"] * 600, r), r, equal_nan=True)
    r[200:240, 1] = r[199, 1]  # 41 identical values: the fresh one and 40 repeats
    screen = StaleScreen()
    out = screen.screen(["T0"] * 600, r)
    k = int(np.flatnonzero(np.isnan(out[:, 1]))[0]) - 199 + 1  # the run's place of its first dropped value
    assert MIN_RUN <= k <= 6  # a 0.1 m walk: a few identical values are already more than chance explains
    assert screen.dropped == 41 - (k - 1) and np.isnan(out[199 + k - 1:240, 1]).all()
    assert np.array_equal(out[:, [0, 2]], r[:, [0, 2]]) and np.isfinite(out[240:]).all()


@given(st.lists(st.integers(1, 200), min_size=1, max_size=8), st.integers(0, 3))
@examples(20)
def test_any_split_into_chunks_drops_the_same_ranges(cuts, seed) -> None:
    n = 500
    r = _walk(n, seed)
    r[100:130, 0] = r[99, 0]
    r[300:310, 2] = r[299, 2]
    r[np.random.default_rng(seed).random((n, 3)) < 0.1] = np.nan  # dropouts between the repeats
    tags = ["T0", "T1"] * (n // 2)
    whole = StaleScreen().screen(tags, r)
    screen, parts, a = StaleScreen(), [], 0
    for b in np.cumsum(cuts).tolist() + [n]:
        b = min(b, n)
        parts.append(screen.screen(tags[a:b], r[a:b]))
        a = b
    assert np.array_equal(np.concatenate(parts), whole, equal_nan=True)
    assert screen.dropped == int(np.count_nonzero(np.isnan(whole) & np.isfinite(r)))
