"""io/track_ros.py: which rows become poses, the TUM line, the file of each tag."""

from __future__ import annotations

import math

import pytest

from uwbcli.errors import UwbError
from uwbcli.io.track_ros import TumTrackWriter, row_pose, tum_paths
from uwbcli.model import Site


def test_row_pose_keeps_trusted_fixes_only() -> None:
    assert row_pose({"t": 1.0, "x": 1.0, "y": 2.0, "status": "ok"}, 0.9) == (1.0, 2.0, 0.9, 0.0, 0.0, 0.0, 1.0)
    assert row_pose({"t": 1.0, "x": 1.0, "y": 2.0}, 0.0) is not None  # a method without a status column
    assert row_pose({"t": 1.0, "x": 1.0, "y": 2.0, "z": 1.5}, 0.9)[2] == 1.5
    for bad in ({"x": 1.0, "y": 2.0, "status": "gated"}, {"x": 1.0, "y": 2.0, "status": "suspect"},
                {"x": math.nan, "y": 2.0, "status": "ok"}, {"x": None, "y": None, "status": "no fix"}):
        assert row_pose(bad, 0.0) is None
    moving = row_pose({"x": 0.0, "y": 0.0, "vx": 0.0, "vy": 1.0}, 0.0)
    assert moving[5:] == pytest.approx((math.sin(math.pi / 4), math.cos(math.pi / 4)))
    assert row_pose({"x": 0.0, "y": 0.0, "vx": 0.0, "vy": 0.01}, 0.0)[5:] == (0.0, 1.0)  # too slow for a heading


def test_tum_paths() -> None:
    assert tum_paths("out/track.tum", ["T0"]) == {"T0": "out/track.tum"}
    assert tum_paths("out/track.tum", ["T0", "T1"]) == {"T0": "out/track.T0.tum", "T1": "out/track.T1.tum"}
    assert tum_paths("track", ["A", "B"]) == {"A": "track.A", "B": "track.B"}
    with pytest.raises(UwbError, match="has 2 tags"):
        tum_paths("-", ["T0", "T1"])


def test_tum_writer_lines(tmp_path) -> None:
    path = tmp_path / "t.tum"
    writer = TumTrackWriter(str(path), Site(anchors={"A0": (0.0, 0.0)}), None, [])
    for row in ({"t": 1765584000.000691, "tag": "T0", "x": 0.1, "y": 0.2, "status": "ok"},
                {"t": 1765584000.1, "tag": "T0", "x": 5.0, "y": 5.0, "status": "gated"},
                {"t": 1765584000.2, "tag": "T0", "x": 1 / 3, "y": 0.25, "status": "ok"}):
        writer.write(row)
    writer.finish()
    assert path.read_text().splitlines() == ["1765584000.000691 0.1 0.2 0.0 0.0 0.0 0.0 1.0",
                                             f"1765584000.2 {1 / 3!r} 0.25 0.0 0.0 0.0 0.0 1.0"]
