"""Issue 14 item 7: cost follows the anchors that ranged, not the site's anchor count (ekf-ec over 300 site
anchors took 35 s for 600 epochs; ckf-c with 150 took 3.9 GB), and the rows stay those of the whole site."""

from __future__ import annotations

import json

import numpy as np
import pytest

from uwbcli.algorithms import METHOD_NAMES
from uwbcli.io.rangelog_write import write_range_log
from uwbcli.io.track import read_track
from uwbcli.localize import ranges as ranges_module
from uwbcli.localize import run as run_module
from uwbcli.localize.batch import localize_table
from uwbcli.localize.run import LocalizeRun
from uwbcli.model import RangeTable, Site
from uwbcli.simulate import Scenario, simulate_walk

ANCHORS = {"A0": (0.0, 0.0), "A1": (10.0, 0.0), "A2": (5.0, 8.0)}
METHODS = [m for m in METHOD_NAMES if m != "selfcal"]


def walk(seconds: float = 60.0):
    return simulate_walk(Scenario(anchors=dict(ANCHORS), tags=["T0"], rate_hz=10.0, duration_s=seconds, seed=3,
                                  loop=(2.0, 1.5, 8.0, 5.5))).epochs


def big_site(extra: int, outside: bool = False) -> Site:
    rng = np.random.default_rng(1)
    anchors = dict(ANCHORS)
    for k in range(extra):  # inside the three anchors' box (or, with outside, some well beyond it)
        lo, hi = (-20.0, 30.0) if outside and k % 5 == 0 else (1.0, 7.0)
        anchors[f"X{k}"] = (float(rng.uniform(lo, hi)), float(rng.uniform(lo, hi) if outside else rng.uniform(1, 7)))
    return Site(anchors=anchors)


def same(a: dict, b: dict, columns) -> bool:
    for c in columns:
        x, y = a[c], b[c]
        if c in ("tag", "status"):
            if list(x) != list(y):
                return False
        elif not np.allclose(np.asarray(x, float), np.asarray(y, float), rtol=0, atol=1e-12, equal_nan=True):
            return False  # to rounding: numpy's matrix products sum in another order over more bias states
    return True


def test_300_site_anchors_3_ranging_build_3_anchor_estimators_and_give_the_3_anchor_rows(monkeypatch):
    """The cost follows the anchors that ranged: the estimators are built over those (and the box), not the 300
    site anchors (counted, not timed: a timing belongs in benchmarks/)."""
    import uwbcli.localize.batch as batch

    chosen: list[int] = []
    subset = batch.subset_anchors

    def counted(*args, **kwargs):
        result = subset(*args, **kwargs)
        chosen.append(len(result[0]) if result is not None else 300)
        return result

    monkeypatch.setattr(batch, "subset_anchors", counted)
    epochs = walk()
    table = RangeTable.from_epochs(epochs)
    small, big = Site(anchors=dict(ANCHORS)), big_site(297)
    for method in METHODS:
        want = localize_table(table, small, method)
        chosen.clear()
        got = localize_table(table, big, method)
        assert chosen and max(chosen) < 10, (method, chosen)
        assert same(want.data, got.data, want.columns), method
        if method == "ekf-ec":  # every site anchor keeps its bias column; the unused ones at their prior
            assert len(got.columns) == len(want.columns) + 297
            unused = np.array([got.data[f"bias_X{k}"] for k in range(297)], dtype=float)
            assert np.array_equal(unused, np.repeat(unused[:1], 297, axis=0), equal_nan=True)


@pytest.mark.parametrize("method", ["ekf-ec", "ils", "ckf-c", "dsrm"])
def test_subset_rows_equal_the_whole_site_rows_even_with_anchors_outside_the_box(monkeypatch, method):
    table = RangeTable.from_epochs(walk(20.0))
    site = big_site(40, outside=True)
    got = localize_table(table, site, method)
    monkeypatch.setattr(ranges_module, "SMALL_SITE", 10**6)  # today's path: estimators over the whole site
    want = localize_table(table, site, method)
    assert got.columns == want.columns and same(want.data, got.data, want.columns)


def test_chunked_live_and_whole_file_agree_on_a_big_site(tmp_path):
    epochs = walk(30.0)
    site = big_site(297)
    for fmt in ("csv", "mcap"):
        log = tmp_path / f"walk.{fmt}"
        write_range_log(epochs, str(log), fmt, list(ANCHORS) if fmt == "csv" else None)
        for method in ("ekf-ec", "ils"):
            whole = localize_table(RangeTable.from_epochs(epochs), site, method)
            run = LocalizeRun(site, method)
            assert run.columns == whole.columns
            rows = list(run.rows(str(log)))
            chunked = {c: [r[c] for r in rows] for c in run.columns}
            assert same(whole.data, chunked, whole.columns), (fmt, method)
            assert len(run._loc.prepare.anchor_ids) < 10  # the estimators' anchors: the ranged ones (+ box)


def test_cli_localize_on_a_big_site(uwb, tmp_path):
    epochs = walk(30.0)
    log = tmp_path / "walk.csv"
    write_range_log(epochs, str(log), "csv", list(ANCHORS))
    big = big_site(297)
    site_path = tmp_path / "site.json"
    site_path.write_text(json.dumps({"anchors": {a: list(v) for a, v in big.anchors.items()}}))
    small_path = tmp_path / "small.json"
    small_path.write_text(json.dumps({"anchors": {a: list(v) for a, v in ANCHORS.items()}}))
    for method in ("ekf-ec", "ckf-c"):
        r = uwb("localize", log, "--site", site_path, "--algo", method, "-o", tmp_path / "big.csv")
        assert r.returncode == 0, r.stderr
        s = uwb("localize", log, "--site", small_path, "--algo", method, "-o", tmp_path / "small.csv")
        assert s.returncode == 0, s.stderr
        a, b = read_track(str(tmp_path / "small.csv")), read_track(str(tmp_path / "big.csv"))
        assert same(a.data, b.data, a.columns)
    assert run_module.SMALL_SITE == ranges_module.SMALL_SITE



def test_mcap_on_stdin_from_a_file_builds_only_the_ranged_anchors(tmp_path, monkeypatch):
    """Issue 14 item 7 remainder: ``uwb localize - --site huge.json < log.mcap`` takes the first pass through
    stdin's own file: the estimators are built over the anchors that ranged, and the rows are those of the
    3-anchor site, through the installed ``uwb`` too."""
    import io
    import os
    import subprocess
    import sys

    from tests.conftest import uwb_executable

    epochs = walk(30.0)
    log = tmp_path / "walk.mcap"
    write_range_log(epochs, str(log), "mcap", None)
    big = big_site(297)
    fd, saved = os.open(log, os.O_RDONLY), os.dup(0)
    try:  # stdin is the file (as with ``< walk.mcap``)
        os.dup2(fd, 0)
        monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BufferedReader(io.FileIO(0, closefd=False))))
        run = LocalizeRun(big, "ekf-ec")
        rows = list(run.rows("-"))
    finally:
        os.dup2(saved, 0)
        os.close(fd)
        os.close(saved)
    assert len(rows) == len(epochs)
    assert len(run._loc.prepare.anchor_ids) < 10  # the estimators' anchors: the ranged ones (+ box)
    site_path = tmp_path / "site.json"
    site_path.write_text(json.dumps({"anchors": {a: list(v) for a, v in big.anchors.items()}}))
    small_path = tmp_path / "small.json"
    small_path.write_text(json.dumps({"anchors": {a: list(v) for a, v in ANCHORS.items()}}))
    for site, out in ((site_path, "big.csv"), (small_path, "small.csv")):
        with open(log, "rb") as stdin:
            r = subprocess.run([uwb_executable(), "localize", "-", "--site", str(site), "--algo", "ekf-ec", "-o",
                                str(tmp_path / out)], stdin=stdin, capture_output=True, timeout=120)
        assert r.returncode == 0, r.stderr
    a, b = read_track(str(tmp_path / "small.csv")), read_track(str(tmp_path / "big.csv"))
    assert len(a) == len(epochs) and same(a.data, b.data, a.columns)
