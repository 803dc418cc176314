"""`uwb plan` on anchors nearly in a line (the red team's plan10 finding): four anchors along one 12 m wall were
rated mean CRLB 0.142 m over a 12 x 8 m room with no word of the mirror image every position has across the wall
(the bound is local). Now a warning names the anchors and the remedy, the JSON says ``mirror_ambiguous`` and
--suggest prefers a layout off the line. The test is selfcal's (``geometry.nearly_in_a_line``)."""

from __future__ import annotations

import json
from pathlib import Path

from tests.conftest import SAMPLES, run_uwb

CORNERS = SAMPLES / "captures" / "site.json"  # 4 anchors at the corners of 6 x 5 m


def site(tmp_path: Path, anchors: dict[str, list[float]], **extra: object) -> Path:
    path = tmp_path / "site.json"
    path.write_text(json.dumps({"anchors": anchors, **extra}))
    return path


def plan(*args: object) -> tuple[dict, str]:
    p = run_uwb("plan", *args, "--json", "-")
    err = p.stderr.decode()
    assert p.returncode == 0 and "Traceback" not in err, err
    text = p.stdout.decode()
    return json.loads(text[text.index("{"):]), err


def warnings(err: str) -> list[str]:
    return [line for line in err.splitlines() if line.startswith("uwb: warning: ")]


def test_one_wall_is_warned_and_flagged(tmp_path: Path) -> None:
    wall = site(tmp_path, {"A0": [0, 0], "A1": [4, 0.1], "A2": [8, -0.1], "A3": [12, 0]})
    doc, err = plan("--site", wall, "--room", "12", "8", "--cell", "0.5")
    (line,) = warnings(err)
    assert "anchors A0, A1, A2, A3 lie nearly in a line (all within 0.09 m of it over 12.0 m)" in line
    assert "every position has a mirror image across it that fits every range" in line
    assert "move one anchor off the line: A1 by at least 0.99 m" in line
    assert doc["summary"]["mirror_ambiguous"] is True
    assert doc["near_line"] == {"spread_m": doc["near_line"]["spread_m"], "extent_m": 12.0, "move_anchor": "A1",
                                "move_off_m": 0.99}
    moved = site(tmp_path, {"A0": [0, 0], "A1": [4, 0.1 - 0.99], "A2": [8, -0.1], "A3": [12, 0]})
    doc, err = plan("--site", moved, "--room", "12", "8", "--cell", "0.5")  # the remedy is enough
    assert doc["summary"]["mirror_ambiguous"] is False and doc["near_line"] is None and not warnings(err)


def test_a_3d_wall_is_flagged_by_its_plan_view(tmp_path: Path) -> None:
    """Anchors at different heights along one wall: the vertical plane through them mirrors every position."""
    wall = site(tmp_path, {"A0": [0, 0, 2.4], "A1": [4, 0, 0.5], "A2": [8, 0, 2.4], "A3": [12, 0, 1.0]},
                tag_height=1.0)
    doc, err = plan("--site", wall, "--room", "12", "8", "--cell", "0.5")
    assert doc["summary"]["mirror_ambiguous"] is True and len(warnings(err)) == 1


def test_a_room_with_anchors_round_it_is_not(tmp_path: Path) -> None:
    for path in (CORNERS, SAMPLES / "lias" / "site.json"):  # LIAS: 3D, all 8 anchors at 1.04 m (tag height known)
        doc, err = plan("--site", path)
        assert doc["summary"]["mirror_ambiguous"] is False and doc["near_line"] is None, path
        assert not warnings(err), err


def test_a_what_if_that_leaves_a_line_is_flagged(tmp_path: Path) -> None:
    five = site(tmp_path, {"A0": [0, 0], "A1": [5, 0], "A2": [10, 0], "A3": [10, 8], "A4": [0, 8]})
    doc, err = plan("--site", five, "--cell", "0.5")
    assert doc["summary"]["mirror_ambiguous"] is False and not warnings(err)
    doc, err = plan("--site", five, "--room", "10", "8", "--cell", "0.5", "--remove", "A3", "--remove", "A4")
    (line,) = warnings(err)
    assert "anchors A0, A1, A2 (after --remove/--add) lie nearly in a line" in line
    assert doc["summary"]["mirror_ambiguous"] is True and doc["near_line"]["move_anchor"] == "A1"
    doc, err = plan("--site", CORNERS, "--remove", "A2", "--remove", "A3", "--room", "6", "5")  # two anchors
    (line,) = warnings(err)
    assert "add an anchor off the line" in line and doc["near_line"]["move_anchor"] is None


def test_suggest_takes_a_line_off_it(tmp_path: Path) -> None:
    wall = site(tmp_path, {"A0": [0, 0], "A1": [4, 0], "A2": [8, 0], "A3": [12, 0]})
    doc, err = plan("--site", wall, "--room", "12", "8", "--cell", "0.5", "--suggest", "1")
    assert doc["summary"]["mirror_ambiguous"] is True
    assert doc["suggestions"][0]["mirror_ambiguous"] is False
    assert "suggestion 1 (N1 at " in warnings(err)[0]
    # (-12, 4) keeps the 5 anchors within 5 % of their extent of one line and lowers the mean bound more
    # (0.1158 m) than (6, 1.2) off it (0.1199 m): the greedy used to pick it
    cand = tmp_path / "cand.csv"
    cand.write_text("x,y\n-12,4\n6,1.2\n")
    doc, err = plan("--site", wall, "--room", "12", "8", "--candidates", cand, "--suggest", "1")
    (pick,) = doc["suggestions"]
    assert pick["position"] == [6.0, 1.2] and pick["mirror_ambiguous"] is False
    line = tmp_path / "line.csv"
    line.write_text("x,y\n2,0\n6,0.2\n")
    doc, err = plan("--site", wall, "--room", "12", "8", "--cell", "0.5", "--candidates", line)
    assert [p["mirror_ambiguous"] for p in doc["suggestions"]] == [True, True]
    assert "with the 2 suggested anchor(s) the anchors still lie nearly in a line" in warnings(err)[-1]
