"""DSRM with the full Q: the fix does not depend on the reference anchor."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from tests.conftest import examples
from uwbcli.algorithms.dsrm import dsrm_solve

from .strategies import layout_and_point


@examples(80)
@given(case=layout_and_point(min_anchors=4), noise=st.lists(st.floats(-0.3, 0.3), min_size=6, max_size=6))
def test_independent_of_reference_anchor(case, noise):
    anchors, point = case
    ranges = (np.linalg.norm(anchors - point, axis=1) + np.array(noise[: len(anchors)]))[None]
    fixes = [dsrm_solve(anchors, ranges, 0.1, reference=c) for c in range(len(anchors))]
    for p, cov, _ok in fixes[1:]:
        np.testing.assert_allclose(p, fixes[0][0], atol=1e-7 * (1 + np.abs(point).max()))
        np.testing.assert_allclose(cov, fixes[0][1], rtol=1e-6, atol=1e-12)


def test_identity_weighting_would_depend_on_reference():
    """Why the full Q matters: ordinary least squares (Q = I) on the same differences moves with c."""
    anchors = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 8.0], [0.0, 8.0]])
    r = np.linalg.norm(anchors - [3.0, 2.0], axis=1) + np.array([0.2, -0.1, 0.15, -0.2])
    sols = []
    for c in range(4):
        o = [i for i in range(4) if i != c]
        G = anchors[c] - anchors[o]
        Z = (r[o] ** 2 - r[c] ** 2 + anchors[c] @ anchors[c] - (anchors[o] ** 2).sum(axis=1)) / 2
        sols.append(np.linalg.lstsq(G, Z, rcond=None)[0])
    assert np.ptp(np.array(sols), axis=0).max() > 1e-3
