"""`uwb calibrate` checks each channel's identifiability (issue 13, item 6) and uses each point's own z."""

from __future__ import annotations

import numpy as np
import pytest

from uwbcli.calibrate import fit_calibration
from uwbcli.errors import UwbError
from uwbcli.io.calibration_file import read_calibration
from uwbcli.io.rangelog_write import CsvRangeLogWriter
from uwbcli.io.site import write_site
from uwbcli.model import Epoch, RangeTable, Site
from uwbcli.simulate import PAPER_ANCHORS, PAPER_CHANNEL_ERRORS

ERR = dict(zip(PAPER_ANCHORS, PAPER_CHANNEL_ERRORS))


def _session(points: dict[str, tuple[float, ...]], anchors=PAPER_ANCHORS, excess=None, seed=0, per_point=70):
    """Epochs on each point with Table 1's channel errors; ``excess``: {(point, anchor): metres} added (a
    multipath / NLOS offset at one spot)."""
    rng = np.random.default_rng(seed)
    epochs = []
    t = 0.0
    for p, xyz in points.items():
        for _ in range(per_point):
            ranges = {}
            for a, axyz in anchors.items():
                true = float(np.linalg.norm(np.array(xyz) - np.array(axyz)))
                dsf, b, s = ERR.get(a, (0.01, 0.2, 0.05))
                ranges[a] = round((1 + dsf) * true + b + rng.normal(0, s) + (excess or {}).get((p, a), 0.0), 3)
            epochs.append(Epoch(t=t, tag="T0", ranges=ranges, point=p))
            t += 0.1
    return epochs


def _files(tmp_path, site: Site, epochs):
    write_site(site, str(tmp_path / "site.json"))
    with open(tmp_path / "cal.csv", "w", newline="") as out:
        w = CsvRangeLogWriter(out, list(site.anchors), with_point=True)
        for e in epochs:
            w.write(e)
    return tmp_path / "cal.csv", tmp_path / "site.json"


def test_points_a_few_cm_apart_fall_back_to_the_bias(uwb, tmp_path):
    # before: dSF -16.3 / B 92 m-like values, exit 0, no warning, and bench --calibration rejected the table
    points = {"P01": (4.0, 3.0), "P02": (4.03, 3.02)}
    site = Site(anchors=dict(PAPER_ANCHORS), reference_points=points)
    log, site_path = _files(tmp_path, site, _session(points, excess={("P02", "A0"): 0.3}))
    r = uwb("calibrate", log, "--site", site_path, "-o", tmp_path / "cal.json")
    assert r.returncode == 0, r.stderr
    err = r.stderr.decode()
    for a in PAPER_ANCHORS:
        assert f"channel T0-{a}: its true distances span only" in err
    assert "fitted the bias alone (dSF = 0)" in err
    table = read_calibration(str(tmp_path / "cal.json"))
    for c in table.channels:
        assert c.scale_factor_error == 0.0 and c.extra["fit"] == "bias-only"
        assert abs(c.bias_m - ERR[c.anchor][1] - ERR[c.anchor][0] * 5.0) < 0.3  # B at the distance of the points
    # and bench takes the table
    b = uwb("bench", log, "--site", site_path, "--calibration", tmp_path / "cal.json", "--algo", "ils",
            "--repeat", "1")
    assert b.returncode == 0, b.stderr


def test_implausible_fit_is_refused_naming_the_channel(uwb, tmp_path):
    # before: dSF -0.27, B +1.17 m on one channel, exit 0, no warning. Two points 1.5 m apart; at one of them
    # A1's ranges carry 0.4 m of multipath
    points = {"P01": (3.0, 3.0), "P02": (4.5, 3.0)}
    site = Site(anchors=dict(PAPER_ANCHORS), reference_points=points)
    log, site_path = _files(tmp_path, site, _session(points, excess={("P01", "A1"): 0.45}))
    r = uwb("calibrate", log, "--site", site_path, "-o", tmp_path / "cal.json")
    assert r.returncode == 1
    lines = r.stderr.decode().strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("uwb: error: ") and "channel T0-A1" in lines[0]
    assert "beyond the plausible" in lines[0]
    assert not (tmp_path / "cal.json").exists()


def test_one_distance_from_several_points_is_bias_only():
    # two points on a circle around A0: one distance to A0, two to the others
    points = {"P01": (3.0, 4.0), "P02": (4.0, 3.0)}
    site = Site(anchors={"A0": (0.0, 0.0), "A1": (10.0, 0.0), "A2": (5.0, 8.0)}, reference_points=points)
    warnings: list[str] = []
    cal = fit_calibration(RangeTable.from_epochs(_session(points, anchors=site.anchors)), site, warnings=warnings)
    a0 = cal.lookup("T0", "A0")
    assert a0.scale_factor_error == 0.0 and a0.extra["fit"] == "bias-only"
    assert any("T0-A0" in w and "bias alone" in w for w in warnings)


def test_large_standard_errors_are_warned():
    points = {"P01": (3.0, 3.0), "P02": (3.7, 3.4), "P03": (4.2, 2.6)}
    site = Site(anchors=dict(PAPER_ANCHORS), reference_points=points)
    warnings: list[str] = []
    fit_calibration(RangeTable.from_epochs(_session(points, per_point=5, excess={("P02", "A2"): 0.1})), site,
                    warnings=warnings)
    assert any("weakly identified" in w for w in warnings)


def test_each_point_uses_its_own_z():
    # 3D site, points at 0.5 m and 1.5 m (one session set): true distances from each point's (x, y, z)
    anchors = {"A0": (0.0, 0.0, 2.5), "A1": (10.0, 0.0, 2.5), "A2": (5.0, 8.0, 2.5)}
    points = {"P01": (2.0, 2.0, 0.5), "P02": (8.0, 2.0, 1.5), "P03": (5.0, 6.0, 0.5), "P04": (4.0, 3.0, 1.5)}
    site = Site(anchors=anchors, reference_points=points, tag_height=1.0)
    cal = fit_calibration(RangeTable.from_epochs(_session(points, anchors=anchors, per_point=300)), site)
    for c in cal.channels:
        dsf, b, _ = ERR[c.anchor]
        assert abs(c.scale_factor_error - dsf) < 0.01 and abs(c.bias_m - b) < 0.05


def test_a_point_without_z_on_a_3d_site_stands_at_the_tag_height():
    anchors = {"A0": (0.0, 0.0, 2.5), "A1": (10.0, 0.0, 2.5), "A2": (5.0, 8.0, 2.5)}
    points3 = {"P01": (2.0, 2.0, 1.0), "P02": (8.0, 2.0, 1.0), "P03": (5.0, 6.0, 1.0)}
    epochs = _session(points3, anchors=anchors)
    with_z = fit_calibration(RangeTable.from_epochs(epochs), Site(anchors, points3, tag_height=1.0))
    no_z = {p: xyz[:2] for p, xyz in points3.items()}
    without = fit_calibration(RangeTable.from_epochs(epochs), Site(anchors, no_z, tag_height=1.0))
    for a, b in zip(with_z.channels, without.channels):
        assert a.scale_factor_error == pytest.approx(b.scale_factor_error)
        assert a.bias_m == pytest.approx(b.bias_m)
    with pytest.raises(UwbError, match="tag height"):
        fit_calibration(RangeTable.from_epochs(epochs), Site(anchors, no_z))
