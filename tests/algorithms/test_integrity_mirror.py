"""A fix on three ranges beyond the line of two of their anchors has a mirror image, on the third anchor's side,
that the same ranges with one positive (NLOS) fault on the third explain as well (raim.mirror_ambiguous):
such a fix is `suspect`. The paper's 3-anchor room with A1 blocked (3-6 m excess for 20 s) had ok fixes 6-7 m
off (ils 7.3, ils-c 6.1, dsrm 6.3, ds 6.4 m)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.conftest import SAMPLES, run_uwb
from uwbcli.algorithms import REGISTRY, Tuning
from uwbcli.algorithms.raim import mirror_ambiguous

METHODS = ("ils", "ils-c", "ds", "dsrm")
PAPER = np.array([[0.0, 0.0], [10.0, 0.0], [5.0, 8.0]])  # the paper's three anchors


def _bench(tmp, log: str, site: str, truth: str) -> dict[str, dict]:
    out = tmp / "bench.json"
    done = run_uwb("bench", log, "--site", site, "--truth", truth, "--algo", ",".join(METHODS), "--repeat", "1",
                   "-q", "--json", out)
    assert done.returncode == 0, done.stderr.decode()
    return {m["name"]: m for m in json.loads(out.read_text())["methods"]}


@pytest.fixture(scope="module")
def blocked_a1(tmp_path_factory):
    """`uwb simulate --seed 2 --blocked A1:20:40 --blocked-excess 3 6` (3 anchors, uncalibrated)."""
    d = tmp_path_factory.mktemp("blk")
    done = run_uwb("simulate", "-d", d / "sim", "-f", "--seed", "2", "--blocked", "A1:20:40", "--blocked-excess",
                   "3", "6")
    assert done.returncode == 0, done.stderr.decode()
    s = d / "sim"
    return _bench(d, s / "walk.csv", s / "site.json", s / "truth.csv")


@pytest.mark.parametrize("name", METHODS)
def test_a_blocked_anchor_of_three_leaves_no_ok_fix_metres_off(blocked_a1, name: str) -> None:
    m = blocked_a1[name]
    assert (m["max_ok_error_m"] or 0.0) < 1.5
    if name == "ils-c":  # the test did not just give up: ILS-C keeps most fixes (357 of 600; ds none)
        assert m["ok_fixes"] > 300


def test_the_inside_of_the_triangle_keeps_its_fixes(tmp_path) -> None:
    """Clean 3-anchor walk (`uwb simulate --seed 1`): an ILS-C fix inside the anchors' triangle has no mirror a
    positive fault explains, and stays ok (it is the cost side: 600 -> 529 ok, all lost beyond the sides)."""
    done = run_uwb("simulate", "-d", tmp_path / "sim", "-f", "--seed", "1")
    assert done.returncode == 0, done.stderr.decode()
    s = tmp_path / "sim"
    track = tmp_path / "ilsc.csv"
    done = run_uwb("localize", s / "walk.csv", "--site", s / "site.json", "--algo", "ils-c", "-o", track)
    assert done.returncode == 0, done.stderr.decode()
    rows = [line.split(",") for line in track.read_text().splitlines()]
    col = {c: i for i, c in enumerate(rows[0])}
    xy = np.array([[float(r[col["x"]]), float(r[col["y"]])] for r in rows[1:]])
    ok = np.array([r[col["status"]] == "ok" for r in rows[1:]])
    inside = ~mirror_ambiguous(PAPER, xy, np.ones((len(xy), 3), dtype=bool), Tuning())
    assert ok[inside].all()
    assert 0.8 < ok.mean() < 0.95  # the walk's corners lie beyond the sides A0-A2 and A1-A2: those go


def test_the_real_four_anchor_capture_keeps_its_fixes(tmp_path) -> None:
    """The TREK1000 capture (4 anchors, real): ils and dsrm stay ok where four ranges are in (198 of 199)."""
    mcap = tmp_path / "t0.mcap"
    done = run_uwb("record", "--input", SAMPLES / "captures" / "trek1000_tag_t0.txt", "-o", mcap)
    assert done.returncode == 0, done.stderr.decode()
    m = _bench(tmp_path, mcap, SAMPLES / "captures" / "site.json", SAMPLES / "captures" / "truth_t0.csv")
    for name in ("ils", "dsrm"):
        assert m[name]["ok_fixes"] >= 198


@pytest.mark.parametrize("name", METHODS)
def test_one_nlos_range_makes_the_mirror_fix_suspect(name: str) -> None:
    """The tag at (5, 1.5) inside the triangle, A2's range 4.2 m long (NLOS): the ranges fit a position below the
    line A0-A1 (y near -1.5) exactly as well, with no residual to tell; that fix is suspect. Without the fault
    the same tag's fix is ok."""
    truth = np.array([5.0, 1.5])
    clean = np.hypot(*(truth - PAPER).T)
    faulted = clean + np.array([0.0, 0.0, 4.2])
    est = REGISTRY[name](PAPER, Tuning())
    row = est.step(0.0, faulted)
    assert row["y"] < -0.5 and row["status"] == "suspect"
    row = REGISTRY[name](PAPER, Tuning()).step(0.0, clean)
    assert np.hypot(row["x"] - truth[0], row["y"] - truth[1]) < 0.05 and row["status"] == "ok"


def test_mirror_ambiguous_is_half_the_ambiguity_distance_beyond_a_side() -> None:
    """The ambiguity distance is max(0.5 m, 4 test sigmas) = 1 m by default: a fix more than 0.5 m beyond a side
    (its mirror more than 1 m away) is ambiguous; inside or just beyond, not. Only three used ranges count."""
    anchors = np.vstack([PAPER, [[5.0, -8.0]]])
    p = np.array([[5.0, 2.0], [5.0, -0.4], [5.0, -0.6], [11.0, 2.0], [-1.0, 4.0], [5.0, 2.0]])
    used = np.array([[True, True, True, False]] * 5 + [[True, True, False, True]])
    got = mirror_ambiguous(anchors, p, used, Tuning())
    # the last: (5, 2) with A0, A1 and (5, -8) lies 2 m beyond A0-A1, on the far side from (5, -8)
    assert got.tolist() == [False, False, True, True, True, True]


def test_four_ranges_beyond_a_side_of_their_hull_are_ambiguous_too() -> None:
    """Four corner anchors: beyond the side A0-A1 by more than 0.5 m the mirror fits with A2 and A3 both long
    (two NLOS ranges at once: two spare ranges cannot see that); inside the hull, or five ranges, no test."""
    corners = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 8.0], [0.0, 8.0], [5.0, -6.0]])
    p = np.array([[5.0, -1.0], [5.0, -0.4], [5.0, 1.0], [11.0, 4.0], [5.0, -1.0]])
    used = np.array([[True] * 4 + [False]] * 4 + [[True] * 5])
    assert mirror_ambiguous(corners, p, used, Tuning()).tolist() == [True, False, False, True, False]
    truth = np.array([3.0, 1.5])  # two NLOS ranges (A2, A3 +3 m): ILS settles on the mirror below A0-A1
    ranges = np.hypot(*(truth - corners[:4]).T) + np.array([0.0, 0.0, 3.0, 3.0])
    row = REGISTRY["ils"](corners[:4], Tuning()).step(0.0, ranges)
    assert row["y"] < -0.5 and row["status"] == "suspect"
