"""Site checks every stage shares: tag height resolution and unknown anchors, with today's messages."""

from __future__ import annotations

import pytest

from uwbcli.errors import UwbError
from uwbcli.localize import RangePreparer
from uwbcli.model import Site

SITE_2D = Site({"A0": (0.0, 0.0), "A1": (5.0, 0.0), "A2": (0.0, 4.0)})
SITE_3D = Site({"A0": (0.0, 0.0, 2.0), "A1": (5.0, 0.0, 2.0), "A2": (0.0, 4.0, 2.5)}, tag_height=0.9)


def test_tag_height_given_wins_then_the_sites():
    assert SITE_3D.resolve_tag_height(1.2) == 1.2
    assert SITE_3D.resolve_tag_height() == 0.9
    assert SITE_2D.resolve_tag_height() is None


@pytest.mark.parametrize("site, given", [(Site(dict(SITE_3D.anchors)), None), (SITE_2D, 1.0)])
def test_tag_height_errors_read_as_localizes(site, given):
    with pytest.raises(UwbError) as ours:
        site.resolve_tag_height(given)
    with pytest.raises(UwbError) as localize:
        RangePreparer(site, None, given)
    assert str(ours.value) == str(localize.value)


def test_tag_height_error_names_the_source():
    with pytest.raises(UwbError, match=r"^walk.csv: the site's anchors have z but no tag height"):
        Site(dict(SITE_3D.anchors)).resolve_tag_height(source="walk.csv")


def test_unknown_anchor_reads_as_localizes():
    SITE_2D.check_anchor("A1")
    with pytest.raises(UwbError) as ours:
        SITE_2D.check_anchor("B9")
    with pytest.raises(UwbError) as localize:
        RangePreparer(SITE_2D).column("B9")
    assert str(ours.value) == str(localize.value) == (
        "a range to anchor 'B9', which the site does not have (site anchors: A0, A1, A2)")


def test_unknown_anchors_of_a_log_are_named_in_order():
    SITE_2D.check_anchors(["A2", "A0"])
    with pytest.raises(UwbError) as err:
        SITE_2D.check_anchors(["A0", "X2", "X1"], source="walk.mcap")
    assert str(err.value) == ("walk.mcap: the log has ranges to anchor(s) X2, X1 that the site does not define "
                              "(site anchors: A0, A1, A2)")


def test_prepare_ranges_names_every_unknown_anchor_of_the_log():
    import numpy as np

    from uwbcli.localize import prepare_ranges
    from uwbcli.model import RangeTable

    table = RangeTable(np.array([0.0, 0.1]), ["T0", "T0"], ["A0", "X2", "X1", "X3"],
                       np.array([[1.0, 2.0, np.nan, np.nan], [1.0, np.nan, 3.0, np.nan]]), [None, None])
    with pytest.raises(UwbError) as err:
        prepare_ranges(table, SITE_2D, source="walk.mcap")
    assert str(err.value) == ("walk.mcap: the log has ranges to anchor(s) X2, X1 that the site does not define "
                              "(site anchors: A0, A1, A2)")  # X3 has no range: not named


def test_range_preparer_names_its_source():
    with pytest.raises(UwbError, match=r"^walk.csv: a range to anchor 'B9'"):
        RangePreparer(SITE_2D, source="walk.csv").column("B9")
