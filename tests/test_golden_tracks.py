"""Every track as it was before the architecture move (issue 12): statuses equal, numbers within 1e-9.

The cases and the capture are in tests/golden/; re-capture only for a change that is meant to move tracks,
and say so in its commit.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.golden.cases import CASES, run_case

GOLDEN = Path(__file__).with_name("golden") / "tracks.npz"


@pytest.fixture(scope="module")
def golden() -> dict[str, dict[str, np.ndarray]]:
    by_case: dict[str, dict[str, np.ndarray]] = {}
    with np.load(GOLDEN) as npz:
        for key in npz.files:
            case, column = key.split("|")
            by_case.setdefault(case, {})[column] = npz[key]
    return by_case


@pytest.mark.parametrize("case", [pytest.param(c, marks=pytest.mark.slow) if c == "lias-selfcal" else c
                                  for c in sorted(CASES)])
def test_track_unchanged(case: str, golden: dict[str, dict[str, np.ndarray]]) -> None:
    expected = golden[case]
    track = run_case(CASES[case])
    columns = set(track) - {"t", "tag"}
    assert columns == set(expected), f"{case}: columns {sorted(columns)} != {sorted(expected)}"
    for column in sorted(columns):
        want = expected[column]
        if column == "status":
            assert list(track[column]) == list(want), f"{case}: statuses differ"
            continue
        got = np.array([np.nan if v is None else v for v in track[column]], dtype=float)
        assert got.shape == want.shape, f"{case}: {column} has {got.size} rows, not {want.size}"
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9, equal_nan=True, err_msg=f"{case}: {column}")
