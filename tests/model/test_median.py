"""``model.median.median`` gives ``float(np.median(x))``'s bits (sign of zero, inf, NaN, overflow included) and a
short run's start-up does not import numpy.ma (np.median's NaN check would)."""

from __future__ import annotations

import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from tests.conftest import run_uwb, uwb_executable
from uwbcli.model.median import median

ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True, width=64)
ARRAYS = hnp.arrays(np.float64, st.integers(0, 41), elements=ANY_FLOAT)
FEW_VALUES = hnp.arrays(np.float64, st.integers(1, 9), elements=st.sampled_from([-0.0, 0.0, 1e308, -1e308, 2.5]))


def _same(values: np.ndarray) -> None:
    with warnings.catch_warnings():  # np.median of nothing: "Mean of empty slice"; both: overflow (1e308 + 1e308)
        warnings.simplefilter("ignore", RuntimeWarning)
        want = float(np.median(values))
        got = median(values)
    assert isinstance(got, float)
    assert np.array_equal([got], [want], equal_nan=True), (values, got, want)
    if not np.isnan(want):
        assert np.signbit(got) == np.signbit(want), (values, got, want)


@settings(max_examples=400, deadline=None)
@given(ARRAYS)
def test_median_is_numpys(values: np.ndarray) -> None:
    _same(values)


@settings(max_examples=200, deadline=None)
@given(FEW_VALUES)
def test_median_of_zeros_and_overflow_is_numpys(values: np.ndarray) -> None:
    _same(values)


def test_median_of_a_list_and_of_a_2d_array() -> None:
    assert median([3.0, 1.0, 2.0]) == 2.0
    assert median(np.array([[4.0, 1.0], [3.0, 2.0]])) == 2.5  # flattened, as np.median without an axis


def test_short_localize_does_not_import_numpy_ma(tmp_path: Path) -> None:
    """A 10-epoch `uwb localize` (the start-up benchmark's run) loads no numpy.ma: about 10 ms of its time."""
    uwb = uwb_executable()
    assert run_uwb("simulate", "-d", tmp_path, "--duration", "1", "--log-format", "csv").returncode == 0
    run = subprocess.run([sys.executable, "-X", "importtime", uwb, "localize", str(tmp_path / "walk.csv"), "--site",
                          str(tmp_path / "site.json"), "-o", str(tmp_path / "track.csv"), "--algo", "ekf-c"],
                         capture_output=True, text=True, check=True)
    imported = {line.rsplit("|", 1)[-1].strip() for line in run.stderr.splitlines() if line.startswith("import time:")}
    assert "numpy" in imported
    assert "numpy.ma" not in imported
