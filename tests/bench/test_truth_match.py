import numpy as np
import pytest

from uwbcli.bench.truth_match import default_tolerance, distance_to_path, match_path, match_points, match_trajectory
from uwbcli.errors import UwbError
from uwbcli.io.truth import TruthTrajectory
from uwbcli.model import Site


def truth(tracks):
    return TruthTrajectory(source="truth.csv", tracks={k: (np.asarray(t, float), np.asarray(x, float))
                                                        for k, (t, x) in tracks.items()}, dim=2, rows=0)


def test_linear_interpolation_and_exact_samples():
    tr = truth({None: ([0.0, 1.0, 2.0], [[0, 0], [1, 2], [3, 2]])})
    m = match_trajectory(tr, np.array([0.5, 1.0, 1.5, 2.0]), ["T0"] * 4, tolerance_s=1.0)
    assert m.matched.all() and m.count == 4 and m.tolerance_s == 1.0
    np.testing.assert_allclose(m.xy, [[0.5, 1], [1, 2], [2, 2], [3, 2]])
    np.testing.assert_allclose(m.errors(np.array([[0.5, 1], [1, 3], [2, 2], [0, -2]])), [0, 1, 0, 5])


def test_gaps_and_outside_the_truth_are_not_matched():
    tr = truth({None: ([0.0, 0.1, 0.2, 5.0, 5.1], [[0, 0]] * 5)})
    t = np.array([-0.05, 0.05, 0.15, 1.0, 4.95, 5.05, 5.2])
    m = match_trajectory(tr, t, ["T0"] * len(t), tolerance_s=0.5)
    # before the first sample, inside the 4.8 s gap (0.2..5.0), after the last: unmatched
    assert m.matched.tolist() == [False, True, True, False, False, True, False]
    assert np.isnan(m.xy[3]).all()


def test_default_tolerance_is_half_a_second_or_five_steps():
    assert default_tolerance(truth({None: ([0, 0.01, 0.02], [[0, 0]] * 3)})) == 0.5
    assert default_tolerance(truth({None: ([0, 1, 2, 3], [[0, 0]] * 4)})) == pytest.approx(5.0)


def test_per_tag_truth():
    tr = truth({"T0": ([0, 1], [[0, 0], [1, 0]]), "T1": ([0, 1], [[5, 5], [5, 6]])})
    m = match_trajectory(tr, np.array([0.5, 0.5, 0.5]), ["T0", "T1", "T9"])
    assert m.matched.tolist() == [True, True, False]
    np.testing.assert_allclose(m.xy[:2], [[0.5, 0], [5, 5.5]])
    with pytest.raises(UwbError, match="no tag in common"):
        match_trajectory(tr, np.array([0.5]), ["X"])


def test_nothing_matches_is_a_clear_error():
    tr = truth({None: ([100.0, 101.0], [[0, 0], [1, 0]])})
    with pytest.raises(UwbError, match=r"truth.csv: found no truth within 0.5 s of any estimate"):
        match_trajectory(tr, np.array([0.0, 1.0]), ["T0", "T0"], tolerance_s=0.5)


def test_distance_to_polyline():
    path = np.array([[0, 0], [4, 0], [4, 3]], dtype=float)
    pts = np.array([[2, 1], [5, 1.5], [-3, -4], [np.nan, 0], [4, 0]])
    d, near = distance_to_path(pts, path)
    np.testing.assert_allclose(d[[0, 1, 2, 4]], [1, 1, 5, 0])
    assert np.isnan(d[3])
    np.testing.assert_allclose(near[1], [4, 1.5])
    m = match_path(path, 2)
    np.testing.assert_allclose(m.errors(np.array([[2, -2], [np.nan, 1]])), [2, np.nan])


def test_reference_points():
    site = Site(anchors={"A0": (0, 0), "A1": (1, 0), "A2": (0, 1)}, reference_points={"P1": (2.0, 3.0)})
    m = match_points(site, [None, "P1", "P1"])
    assert m.matched.tolist() == [False, True, True]
    np.testing.assert_allclose(m.errors(np.array([[0, 0], [2, 4], [5, 7]])), [1, 5])
    with pytest.raises(UwbError, match="does not survey"):
        match_points(site, ["P9"])
    with pytest.raises(UwbError, match="no epochs labelled"):
        match_points(site, [None])


def test_within_a_millisecond_of_an_end_sample_is_the_same_time():
    """A truth that starts 0.25 ms after the log (the red team's ninth round: 'found no truth within 0.5 s' for a
    log whose epochs all came before it) matches its first sample; 2 ms past the end is no truth."""
    tr = truth({None: ([0.00025, 1.0], [[0, 0], [1, 0]])})
    m = match_trajectory(tr, np.array([1.000001, 1.0005, 0.0, 1.002]), ["T0"] * 4, tolerance_s=0.5)
    assert m.matched.tolist() == [True, True, True, False]
    np.testing.assert_allclose(m.xy[:3], [[1, 0], [1, 0], [0, 0]])
    with pytest.raises(UwbError, match="found no truth"):
        match_trajectory(tr, np.array([-0.002, 1.002]), ["T0"] * 2, tolerance_s=0.5)


@pytest.mark.parametrize("tolerance", [0.0, 1e-4])
def test_a_tolerance_below_a_millisecond_is_the_one_applied(tolerance):
    """The 1 ms same-time rule is min(1 ms, the tolerance): --max-gap 0.0001 on a truth 0.9 ms late reported
    '600 of 600 epochs matched (truth within 0.0001 s)'."""
    tr = truth({None: ([0.0009, 1.0009, 2.0], [[0, 0], [1, 0], [2, 0]])})
    m = match_trajectory(tr, np.array([1.0009 + tolerance / 2, 2.0, 1.0]), ["T0"] * 3, tolerance_s=tolerance)
    assert m.matched.tolist() == [True, True, False] and m.tolerance_s == tolerance
    assert match_trajectory(tr, np.array([1.0]), ["T0"], tolerance_s=1e-3).matched.tolist() == [True]
