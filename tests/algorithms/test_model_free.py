"""Properties every model-free method has: exact ranges -> the exact point; too few ranges -> a NaN row."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given

from tests.conftest import examples
from uwbcli.algorithms import REGISTRY, Tuning
from uwbcli.algorithms.integrity import IntegrityLimits

from .strategies import layout_and_point

MODEL_FREE = ["ils", "ds", "dsrm", "ils-c"]


@pytest.mark.parametrize("name", MODEL_FREE)
@examples(60)
@given(case=layout_and_point())
def test_noise_free_ranges_give_the_point(name, case):
    anchors, point = case
    ranges = np.linalg.norm(anchors - point, axis=1)
    row = REGISTRY[name](anchors).step(0.0, ranges)
    # DS flags a fix whose two roots lie close together (the Red Sea zone); it is still the right root. A
    # layout whose geometry cannot vouch for the point (protection level above the limit) makes it suspect
    loose = REGISTRY[name](anchors, Tuning(integrity=IntegrityLimits(protection_limit_m=1e9))).step(0.0, ranges)
    assert loose["status"] == "ok" or (name == "ds" and loose["status"] == "red_sea_zone")
    assert row["status"] in (loose["status"], "suspect")
    assert (row["x"], row["y"]) == (loose["x"], loose["y"])
    assert np.hypot(row["x"] - point[0], row["y"] - point[1]) < 1e-6
    if "bias" in row:
        assert abs(row["bias"]) < 1e-6


@pytest.mark.parametrize("name", MODEL_FREE)
def test_unsolvable_epochs_get_a_row(name):
    anchors = np.array([[0.0, 0.0], [10.0, 0.0], [5.0, 8.0], [0.0, 8.0]])
    ranges = np.array([[5.0, 6.0, np.nan, np.nan], [np.nan] * 4, [5.0, 7.0, 5.5, np.nan]])
    out = REGISTRY[name](anchors).run(np.arange(3.0), ranges)
    assert out["status"][:2] == ["too_few_ranges", "too_few_ranges"]
    assert np.isnan(out["x"][:2]).all() and np.isfinite(out["x"][2])


@pytest.mark.parametrize("name", MODEL_FREE)
def test_collinear_anchors_are_singular(name):
    anchors = np.array([[0.0, 0.0], [5.0, 0.0], [10.0, 0.0]])
    out = REGISTRY[name](anchors).step(0.0, np.array([3.0, 4.0, 8.0]))
    assert out["status"] in ("singular_geometry", "no_convergence") and np.isnan(out["x"])


@pytest.mark.parametrize("name", MODEL_FREE)
def test_step_equals_run(paper, name):
    est = REGISTRY[name](paper.anchors)
    batch = REGISTRY[name](paper.anchors).run(paper.t[:50], paper.ranges[:50])
    for i in range(50):
        row = est.step(float(paper.t[i]), paper.ranges[i])
        assert row["x"] == pytest.approx(batch["x"][i], abs=1e-9)
        assert row["status"] == batch["status"][i]


def test_sigmas_from_geometry(paper_calibrated):
    """sx, sy = sqrt(diag((H^T H)^-1)) sigma: the ILS errors are about that size."""
    c = paper_calibrated
    out = REGISTRY["ils"](c.anchors, None).run(c.t, c.ranges)
    z = (out["x"] - c.truth[:, 0]) / out["sx"]
    assert 0.7 < np.std(z) < 1.5
