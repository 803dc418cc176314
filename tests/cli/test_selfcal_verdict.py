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


def test_selfcal_takes_the_runs_integrity_limits(uwb, tmp_path):
    """selfcal tested its rows and bounded its channels with the default limits whatever the run's were: the
    shipped walk gave 600 of 600 `ok` with --integrity-alpha 0.5 and with --max-bias 0.1 (its biases 0.25-0.59 m),
    and a calibrated run kept the uncalibrated floor (0.25 m) where every other method tests at 0.11 m."""
    from tests.conftest import SAMPLES
    from uwbcli.io.calibration_file import read_calibration
    from uwbcli.io.site import read_site
    from uwbcli.localize import Localizer

    sim = SAMPLES / "sim"

    def suspect(*options: str) -> int:
        r = uwb("localize", str(sim / "walk.csv"), "--site", str(sim / "site.json"), "--algo", "selfcal",
                "-o", str(tmp_path / "track.csv"), *options)
        assert r.returncode == 0, r.stderr
        with open(tmp_path / "track.csv") as f:
            return sum(row["status"] == "suspect" for row in csv.DictReader(f))

    assert suspect() == 0
    assert suspect("--integrity-alpha", "0.5") > 100  # 191: a test at alpha 0.5 fails half the consistent rows
    assert suspect("--max-bias", "0.1") == 600  # every channel beyond its bound: held at 0, every row suspect
    site, table = read_site(str(sim / "site.json")), read_calibration(str(sim / "errors.json"))
    est = Localizer(site, "selfcal", None, table).estimator("T0")
    assert est.options.integrity.calibrated_sigma_m == 0.05  # the table's tag: the calibrated test, as ils-c's
