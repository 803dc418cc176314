"""model/scale.py's check the other way round: ranges too short for the anchors' distances (a site in mm or cm, or
ranges in km). A tag anywhere in the area the anchors surround (or up to half its radius beyond), with noisy
ranges, an NLOS bias, missing ranges and one anchor's ranges near zero, is never flagged; the same ranges against
the site scaled by 100 or 1000 always are, with the unit."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from tests.conftest import examples
from uwbcli.model.scale import position_unit_warning, range_unit_warning, short_range_warning
from uwbcli.model.site import Site


def _case(seed: int, anchors: int, spread: float, far: float):
    """Anchors around an area ``spread`` wide (as installed: on its edge, jittered), tags in it or up to ``far``
    times its radius beyond."""
    rng = np.random.default_rng(seed)
    angle = (np.arange(anchors) + rng.uniform(-0.3, 0.3, anchors)) * 2 * np.pi / anchors
    radius = spread / 2 * rng.uniform(0.8, 1.2, anchors)
    xyz = np.column_stack([radius * np.cos(angle), radius * np.sin(angle)])
    site = Site({f"A{i}": tuple(map(float, p)) for i, p in enumerate(xyz)})
    at, off = rng.uniform(0, 2 * np.pi, 50), spread / 2 * (1 + far) * np.sqrt(rng.uniform(0, 1, 50))
    tags = np.column_stack([off * np.cos(at), off * np.sin(at)])
    r = np.linalg.norm(tags[:, None, :] - xyz[None, :, :], axis=2)
    r += rng.normal(0.0, 0.1, size=r.shape) + rng.exponential(0.2, size=r.shape)  # noise and NLOS
    r[rng.random(r.shape) < 0.2] = np.nan  # ranges missing
    r[:, 0][rng.random(len(r)) < 0.3] = 0.07  # one anchor's near-zero ranges
    return site, np.clip(r, 0.0, None)


def _scaled(site: Site, factor: float) -> Site:
    return Site({a: tuple(c * factor for c in p) for a, p in site.anchors.items()})


@given(st.integers(0, 2**32 - 1), st.integers(3, 12), st.floats(3.0, 300.0), st.floats(0.0, 0.5))
@examples(60)
def test_real_ranges_pass_and_a_site_in_another_unit_is_told(seed, anchors, spread, far) -> None:
    site, r = _case(seed, anchors, spread, far)
    assert short_range_warning(site, r) is None
    assert all(range_unit_warning(site, r[i:i + 1]) is None for i in range(5))  # one epoch, as localize checks
    for factor, unit in ((100, "is the site in cm?"), (1000, "is the site in mm, or the ranges in km?")):
        note = short_range_warning(_scaled(site, factor), r, "walk.csv")
        assert note is not None and note.startswith("walk.csv: the ranges are too short for the site: ")
        assert unit in note


def test_columns_are_named_and_a_single_anchor_is_not_judged() -> None:
    site = Site({"A0": (0.0, 0.0), "A1": (10_000.0, 0.0), "A2": (5000.0, 8000.0)})  # mm
    r = np.array([[3.0, 7.0, 6.0]])
    assert "in mm" in short_range_warning(site, r, anchors=["A0", "A1", "A2"])
    assert short_range_warning(site, r[:, :1], anchors=["A0"]) is None  # no pair
    assert short_range_warning(site, np.array([[0.07, 6.0, np.nan]])) is None  # one pair (a near-zero glitch?)
    assert short_range_warning(site, r[:, :2], anchors=["A0", "B9"]) is None  # an anchor the site lacks: left out
    assert short_range_warning(site, r[:, :2]) is None  # two columns for a three-anchor site: not guessed


@given(st.integers(0, 2**32 - 1), st.integers(3, 12), st.floats(3.0, 300.0), st.floats(0.0, 0.5))
@examples(40)
def test_truth_positions_in_another_unit_are_told(seed, anchors, spread, far) -> None:
    """Tags inside a site or up to half its radius beyond pass; the same positions in cm or mm (the site in
    metres) are named with their unit."""
    site, _ = _case(seed, anchors, spread, far)
    rng = np.random.default_rng(seed)
    at, off = rng.uniform(0, 2 * np.pi, 50), spread / 2 * (1 + far) * np.sqrt(rng.uniform(0, 1, 50))
    xy = np.column_stack([off * np.cos(at), off * np.sin(at)])
    assert position_unit_warning(site, xy) is None
    for factor, unit in ((100, "are they in cm?"), (1000, "are they in mm?")):
        scaled = xy * factor + spread * factor / 4  # a tag is never at the centre: the median is judged
        note = position_unit_warning(site, scaled, "truth.csv")
        assert note is not None and note.startswith("truth.csv: the truth positions lie ") and unit in note
