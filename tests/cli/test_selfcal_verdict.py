"""selfcal's verdict reaches `uwb localize --algo selfcal` and `uwb bench` (issue 13, item 2)."""

from __future__ import annotations

import csv

import numpy as np

from uwbcli.io.rangelog_write import CsvRangeLogWriter
from uwbcli.io.site import write_site
from uwbcli.model import Epoch
from uwbcli.simulate import Scenario, simulate_walk


def _static_blocked(tmp_path):
    """60 s standing still, anchor A0 behind a wall (+1-2 m on every range)."""
    sim = simulate_walk(Scenario(speed_mps=0.0, duration_s=60.0, seed=0))
    rng = np.random.default_rng(1)
    with open(tmp_path / "static.csv", "w", newline="") as out:
        writer = CsvRangeLogWriter(out, list(sim.site.anchors), with_point=False)
        for e in sim.epochs:
            ranges = dict(e.ranges)
            ranges["A0"] = round(ranges["A0"] + rng.uniform(1.0, 2.0), 3)
            writer.write(Epoch(t=e.t, tag=e.tag, ranges=ranges))
    write_site(sim.site, str(tmp_path / "site.json"))
    with open(tmp_path / "truth.csv", "w", newline="") as out:
        w = csv.writer(out)
        w.writerow(["t", "tag", "x", "y"])
        for t, xy in zip(sim.truth_t, sim.truth_xyz):
            w.writerow([f"{t:.6f}", "T0", f"{xy[0]:.4f}", f"{xy[1]:.4f}"])
    return tmp_path


def test_localize_prints_the_verdict_and_no_row_is_ok(uwb, tmp_path):
    d = _static_blocked(tmp_path)
    r = uwb("localize", str(d / "static.csv"), "--site", str(d / "site.json"), "--algo", "selfcal",
            "-o", str(d / "track.csv"))
    assert r.returncode == 0, r.stderr
    err = r.stderr.decode()
    assert "uwb: warning: selfcal: the tag hardly moved" in err and "held at 0" in err
    assert "suspect" in err
    rows = list(csv.DictReader(open(d / "track.csv")))
    assert rows and all(row["status"] == "suspect" for row in rows)
    assert all(row["bias_A0"] == "" for row in rows)  # not estimated


def test_bench_prints_the_verdict(uwb, tmp_path):
    d = _static_blocked(tmp_path)
    r = uwb("bench", str(d / "static.csv"), "--site", str(d / "site.json"), "--truth", str(d / "truth.csv"),
            "--algo", "selfcal", "--repeat", "1")
    assert r.returncode == 0, r.stderr
    err = r.stderr.decode()
    assert err.count("selfcal: the tag hardly moved") == 1
