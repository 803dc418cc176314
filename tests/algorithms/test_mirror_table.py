"""raim.mirror_ambiguous from the site's cached table of anchor-pair lines (one matrix op per call) gives the
same answers as its first form, a loop over the used anchors' pairs (kept here as the reference), on random
layouts (collinear anchors included: grid coordinates), fixes and used masks."""

from __future__ import annotations

from itertools import combinations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from uwbcli.algorithms import Tuning
from uwbcli.algorithms.geometry import _EPS, MIN_RANGES
from uwbcli.algorithms.raim import AMBIGUITY_MIN_M, AMBIGUITY_SIGMAS, MIRROR_MAX_RANGES, mirror_ambiguous

from ..conftest import examples


def loop_form(anchors: np.ndarray, p: np.ndarray, used: np.ndarray, tuning: Tuning) -> np.ndarray:
    """The form mirror_ambiguous had before its table: per count of used ranges, per pair of them."""
    limit = 0.5 * max(AMBIGUITY_MIN_M, AMBIGUITY_SIGMAS * tuning.integrity.test_sigma(tuning.range_sigma_m))
    count = used.sum(axis=1)
    xy = np.nan_to_num(p[:, :2])
    out = np.zeros(len(p), dtype=bool)
    for k in range(MIN_RANGES, MIRROR_MAX_RANGES + 1):
        rows = np.flatnonzero(count == k)
        if len(rows) == 0:
            continue
        idx = np.nonzero(used[rows])[1].reshape(-1, k)
        for i, j in combinations(range(k), 2):
            a, t = anchors[idx[:, i]], anchors[idx[:, j]] - anchors[idx[:, i]]
            length = np.maximum(np.hypot(t[:, 0], t[:, 1]), _EPS)
            side_fix = (t[:, 0] * (xy[rows, 1] - a[:, 1]) - t[:, 1] * (xy[rows, 0] - a[:, 0])) / length
            beyond = np.ones(len(rows), dtype=bool)
            for o in (o for o in range(k) if o not in (i, j)):
                c = anchors[idx[:, o]]
                side = t[:, 0] * (c[:, 1] - a[:, 1]) - t[:, 1] * (c[:, 0] - a[:, 0])
                beyond &= side_fix * np.sign(side) < -limit
            out[rows] |= beyond
    return out


@examples(60)
@given(m=st.integers(3, 8), n=st.integers(0, 40), seed=st.integers(0, 2**32 - 1), grid=st.booleans(),
       sigma=st.sampled_from([0.02, 0.1, 0.3]))
def test_the_table_answers_as_the_loop(m: int, n: int, seed: int, grid: bool, sigma: float) -> None:
    rng = np.random.default_rng(seed)
    anchors = rng.integers(0, 4, (m, 2)).astype(float) * 3.0 if grid else rng.uniform(-5, 15, (m, 2))
    p = rng.uniform(-10, 20, (n, 2))
    p[rng.random(n) < 0.1] = np.nan
    used = rng.random((n, m)) < rng.uniform(0.2, 1.0)
    tuning = Tuning(range_sigma_m=sigma)
    got = mirror_ambiguous(anchors, p, used, tuning)
    assert got.dtype == bool and got.shape == (n,)
    np.testing.assert_array_equal(got, loop_form(anchors, p, used, tuning))


def test_many_rows_at_once_answer_as_one_by_one() -> None:
    """More rows than one chunk of the table's (rows, pairs) arrays: the same answers as row by row."""
    rng = np.random.default_rng(3)
    anchors = rng.uniform(0, 10, (40, 2))
    used = np.zeros((200, 40), dtype=bool)
    for row in used:
        row[rng.choice(40, rng.integers(3, 5), replace=False)] = True
    p = rng.uniform(-5, 15, (200, 2))
    got = mirror_ambiguous(anchors, p, used, Tuning())
    assert 0 < got.sum() < len(got)
    np.testing.assert_array_equal(got, loop_form(anchors, p, used, Tuning()))
