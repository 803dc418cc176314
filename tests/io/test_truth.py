import numpy as np
import pytest

from uwbcli.errors import UwbError
from uwbcli.io.truth import read_path_csv, read_truth_csv, write_path_csv, write_truth_csv


def test_roundtrip_trajectory_with_tags(tmp_path):
    t = np.array([0.0, 0.1, 0.2, 0.0, 0.1])
    xyz = np.array([[0, 0, 1], [1, 0, 1], [2, 0, 1], [5, 5, 1], [6, 5, 1]], dtype=float)
    f = tmp_path / "truth.csv"
    write_truth_csv(str(f), t, xyz, ["T0", "T0", "T0", "T1", "T1"])
    truth = read_truth_csv(str(f))
    assert truth.has_tags and truth.dim == 3 and truth.rows == 5 and not truth.notes
    np.testing.assert_allclose(truth.tracks["T0"][1][:, 0], [0, 1, 2])
    np.testing.assert_allclose(truth.tracks["T1"][0], [0.0, 0.1])


def test_untagged_2d(tmp_path):
    f = tmp_path / "t.csv"
    f.write_text("t,x,y\n1,0,0\n2,1,1\n")
    truth = read_truth_csv(str(f))
    assert not truth.has_tags and truth.dim == 2 and list(truth.tracks) == [None]


def test_unsorted_rows_are_sorted_with_a_note(tmp_path):
    f = tmp_path / "t.csv"
    f.write_text("t,x,y\n2,2,0\n1,1,0\n3,3,0\n")
    truth = read_truth_csv(str(f))
    np.testing.assert_allclose(truth.tracks[None][0], [1, 2, 3])
    np.testing.assert_allclose(truth.tracks[None][1][:, 0], [1, 2, 3])
    assert "out of time order" in truth.notes[0]


def test_duplicate_times_that_agree_are_averaged_with_a_note(tmp_path):
    f = tmp_path / "t.csv"
    f.write_text("t,tag,x,y\n1,T0,0,0\n1,T0,0.002,0.008\n2,T0,5,5\n")
    truth = read_truth_csv(str(f))
    t, xy = truth.tracks["T0"]
    np.testing.assert_allclose(t, [1, 2])
    np.testing.assert_allclose(xy[0], [0.001, 0.004])
    assert "averaged" in truth.notes[0] and "within 1 cm" in truth.notes[0]


@pytest.mark.parametrize("text, where", [
    ("t,tag,x,y\n1,T0,0,0\n1,T0,2,4\n2,T0,5,5\n", ":3: tag T0: t=1.0 appears twice with positions 4 m apart "
                                                   "(line 2 and here"),
    ("t,x,y\n2,0,0\n1,0,0\n3,1,1\n1,0,0.011\n", ":5: t=1.0 appears twice with positions 0.011 m apart (line 3"),
    ("t,x,y,z\n1,0,0,0\n1,0,0,0.005\n1,0,0,-0.006\n", ":4: t=1.0 appears twice with positions 0.011 m apart "
                                                      "(line 3"),
])
def test_duplicate_times_that_disagree_are_an_error_naming_the_line(tmp_path, text, where):
    f = tmp_path / "t.csv"
    f.write_text(text)
    with pytest.raises(UwbError) as err:
        read_truth_csv(str(f))
    assert where in str(err.value)


@pytest.mark.parametrize("text, message", [
    ("", "empty file"),
    ("t,x\n1,2\n", "header must be"),
    ("x,y\n1,2\n2,3\n", "reference path"),
    ("t,x,y\n", "no samples"),
    ("t,x,y\n1,2,3\n1,2\n", ":3: has 2 fields"),
    ("t,x,y\n1,2,abc\n", ":2: y: 'abc' is not a number"),
    ("t,tag,x,y\n1,,2,3\n", ":2: tag: empty tag"),
    ("t,x,y\nnan,1,2\n", "not a finite number"),
])
def test_trajectory_errors_name_file_and_line(tmp_path, text, message):
    f = tmp_path / "bad.csv"
    f.write_text(text)
    with pytest.raises(UwbError) as err:
        read_truth_csv(str(f))
    assert message in str(err.value) and str(f) in str(err.value)


def test_path_roundtrip_and_errors(tmp_path):
    f = tmp_path / "path.csv"
    write_path_csv(str(f), np.array([[0, 0], [1, 0], [1, 1.5]]))
    np.testing.assert_allclose(read_path_csv(str(f)), [[0, 0], [1, 0], [1, 1.5]])
    f.write_text("x,y\n1,2\n")
    with pytest.raises(UwbError, match="at least 2 distinct vertices"):
        read_path_csv(str(f))
    f.write_text("t,x,y\n1,2,3\n")
    with pytest.raises(UwbError, match="pass it with --truth"):
        read_path_csv(str(f))
    f.write_text("x,y\n1,2\n3,x\n")
    with pytest.raises(UwbError, match=r"path.csv:3: y: 'x' is not a number"):
        read_path_csv(str(f))
    with pytest.raises(UwbError, match="no such file"):
        read_path_csv(str(tmp_path / "missing.csv"))


def test_a_truth_coordinate_beyond_the_site_limit_is_one_error(tmp_path):
    """A truth row at 1e300 m gave numpy overflow warnings, RMSE inf and a 300-digit mean, exit 0 (review C):
    truth coordinates are held to the site's limit, as path vertices and plan candidates are."""
    path = tmp_path / "truth.csv"
    path.write_text("t,x,y\n0,1,2\n0.1,1e300,2\n")
    with pytest.raises(UwbError, match=r"truth.csv:3: x: coordinate 1e\+300 is out of range"):
        read_truth_csv(str(path))
