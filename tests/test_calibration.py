"""The calibration numerics: Eq. (3)-(4) fits, Eq. (5) compensation, the common bias, the robust fit."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.conftest import examples
from uwbcli.calibrate import calibrate_at_points, fit_calibration, fit_channel, labelled_epochs, reference_distances
from uwbcli.errors import UwbError
from uwbcli.model import CalibrationApplier, CalibrationTable, ChannelCalibration, Epoch, RangeTable, Site
from uwbcli.simulate import PAPER_CHANNEL_ERRORS, Scenario, simulate_calibration, simulate_walk


def calibration_table(seed: int = 0, **scenario) -> tuple[RangeTable, object]:
    sim = simulate_calibration(Scenario(seed=seed, **scenario))
    return RangeTable.from_epochs(sim.epochs), sim


# ------------------------------------------------------------------------------------ the paper's session


def test_paper_session_recovers_table1_errors():
    """10 points x 70 epochs with Table 1's errors (seed 0): dSF within 0.005, B within 0.03 m, after mean ~ 0."""
    table, sim = calibration_table(seed=0)
    cal = fit_calibration(table, sim.site)
    assert [(c.tag, c.anchor) for c in cal.channels] == [("T0", "A0"), ("T0", "A1"), ("T0", "A2")]
    for ch, (sf, bias, noise) in zip(cal.channels, PAPER_CHANNEL_ERRORS):
        assert abs(ch.scale_factor_error - sf) < 0.005, ch
        assert abs(ch.bias_m - bias) < 0.03, ch
        assert abs(ch.after.mean_m) < 0.01
        assert ch.samples == 700 and ch.points == 10
        # after calibration the std is the noise (the before std also holds the scale-factor spread)
        assert ch.after.std_m == pytest.approx(noise, rel=0.1)
        assert ch.after.std_m <= ch.before.std_m
        assert ch.before.mean_m > 0.2  # positive biases, as the paper found
        # the standard error is what the noise implies: sigma / (sqrt(n) std(r_true))
        r = reference_distances(table, sim.site)[:, table.anchors.index(ch.anchor)]
        expected = noise / (math.sqrt(ch.samples) * np.nanstd(r))
        assert ch.extra["scale_factor_error_std"] == pytest.approx(expected, rel=0.15)
        assert ch.extra["bias_std_m"] > 0


def test_standard_errors_match_the_scatter_over_sessions():
    """Over 40 seeded sessions the fitted parameters scatter as their standard errors say (and unbiased).

    This is also why the 0.005 / 0.03 m targets are about 2 standard errors with the paper's session
    (sd(dSF) ~ 0.0017-0.0024, sd(B) ~ 0.011-0.015 m): a few percent of seeds miss them (docs/calibration.md).
    """
    errs, ses = [], []
    for seed in range(40):
        table, sim = calibration_table(seed=seed)
        cal = fit_calibration(table, sim.site)
        for ch in cal.channels:
            inj = sim.errors[(ch.tag, ch.anchor)]
            errs.append((ch.scale_factor_error - inj.scale_factor_error, ch.bias_m - inj.bias_m))
            ses.append((ch.extra["scale_factor_error_std"], ch.extra["bias_std_m"]))
    errs, ses = np.array(errs), np.array(ses)
    z = errs / ses
    assert abs(z.mean(axis=0)).max() < 0.4  # unbiased (120 draws: sd of the mean ~ 0.09)
    assert np.all(np.abs(z.std(axis=0) - 1.0) < 0.2)


def test_longer_sessions_meet_the_targets_with_margin():
    """300 epochs a point: sd(dSF) ~ 0.001, so 0.005 is ~5 standard errors, on every seed tried."""
    for seed in range(5):
        sim = simulate_calibration(Scenario(seed=seed), epochs_per_point=300)
        table = RangeTable.from_epochs(sim.epochs)
        cal = fit_calibration(table, sim.site)
        for ch in cal.channels:
            inj = sim.errors[(ch.tag, ch.anchor)]
            assert abs(ch.scale_factor_error - inj.scale_factor_error) < 0.005
            assert abs(ch.bias_m - inj.bias_m) < 0.03
            assert abs(ch.after.mean_m) < 1e-9


def test_common_bias_is_the_least_squares_single_bias():
    table, sim = calibration_table(seed=3, tags=["T0", "T1"])
    cal = fit_calibration(table, sim.site)
    assert len(cal.channels) == 6
    true = reference_distances(table, sim.site)
    err = table.ranges - true
    assert cal.common_bias_m == pytest.approx(np.nanmean(err), abs=1e-12)
    tags = np.array(table.tags)
    for tag in ("T0", "T1"):
        assert cal.extra["common_bias_by_tag_m"][tag] == pytest.approx(np.nanmean(err[tags == tag]), abs=1e-12)
    assert cal.extra["method"] == "least-squares"


def test_3d_site_uses_3d_distances():
    anchors = {"A0": (0.0, 0.0, 2.5), "A1": (10.0, 0.0, 2.2), "A2": (5.0, 8.0, 2.5), "A3": (0.0, 8.0, 2.2)}
    table, sim = calibration_table(seed=1, anchors=anchors, tag_height=1.0, noise_std_m=0.0)
    assert len(next(iter(sim.site.reference_points.values()))) == 3
    cal = fit_calibration(table, sim.site)
    for ch in cal.channels:
        inj = sim.errors[(ch.tag, ch.anchor)]
        # noise-free but millimetre-rounded: the fit is within the rounding
        assert ch.scale_factor_error == pytest.approx(inj.scale_factor_error, abs=2e-4)
        assert ch.bias_m == pytest.approx(inj.bias_m, abs=2e-3)


# ----------------------------------------------------------------------------------------- the robust fit


def test_huber_resists_nlos_outliers():
    """10 % of ranges with an exponential NLOS excess (mean 0.8 m): least squares is pulled up, Huber much less."""
    ls_err, hub_err = [], []
    for seed in range(6):
        table, sim = calibration_table(seed=seed, nlos_rate=0.1)
        ls = fit_calibration(table, sim.site)
        hub = fit_calibration(table, sim.site, robust=True)
        assert hub.extra["method"] == "huber" and hub.extra["huber_k"] == 1.345
        for a, b in zip(ls.channels, hub.channels):
            inj = sim.errors[(a.tag, a.anchor)]
            ls_err.append(a.bias_m - inj.bias_m)
            hub_err.append(b.bias_m - inj.bias_m)
            assert b.extra["downweighted"] > 0
    ls_err, hub_err = np.array(ls_err), np.array(hub_err)
    assert np.mean(ls_err) > 0.05  # the mean NLOS excess (0.08 m) leaks into the LS bias
    assert np.sqrt(np.mean(hub_err ** 2)) < 0.4 * np.sqrt(np.mean(ls_err ** 2))


def test_huber_equals_least_squares_without_outliers_noise_free():
    r = np.repeat([1.0, 2.5, 4.0, 6.5], 20)
    meas = 1.01 * r + 0.3
    a = fit_channel(r, meas)
    b = fit_channel(r, meas, robust=True)
    assert b.scale_factor_error == pytest.approx(a.scale_factor_error, abs=1e-12)
    assert b.bias_m == pytest.approx(a.bias_m, abs=1e-12)


# ------------------------------------------------------------------------------- property: exact recovery


@examples(200)
@given(
    dsf=st.floats(-0.05, 0.05),
    bias=st.floats(0.0, 1.0),
    distances=st.lists(st.floats(0.3, 30.0), min_size=2, max_size=12, unique=True).filter(
        lambda d: max(d) - min(d) > 0.01),
    repeats=st.integers(1, 5),
    robust=st.booleans(),
)
def test_noise_free_fit_recovers_parameters(dsf, bias, distances, repeats, robust):
    r = np.repeat(np.array(distances), repeats)
    meas = (1.0 + dsf) * r + bias  # Eq. (2) without noise
    fit = fit_channel(r, meas, robust=robust)
    assert fit.scale_factor_error == pytest.approx(dsf, abs=1e-9)
    assert fit.bias_m == pytest.approx(bias, abs=1e-9)
    ch = ChannelCalibration("T0", "A0", fit.scale_factor_error, fit.bias_m)
    np.testing.assert_allclose(ch.compensate(meas), r, rtol=0, atol=1e-9)


@examples(200)
@given(dsf=st.floats(-0.05, 0.05), bias=st.floats(0.0, 1.0), r=st.floats(0.0, 100.0))
def test_eq5_inverts_eq2(dsf, bias, r):
    ch = ChannelCalibration("T0", "A0", dsf, bias)
    assert ch.compensate((1.0 + dsf) * r + bias) == pytest.approx(r, rel=1e-12, abs=1e-12)


def test_fit_channel_singular():
    with pytest.raises(UwbError, match="distinct true distances"):
        fit_channel([2.0, 2.0, 2.0], [2.3, 2.31, 2.29])


# ------------------------------------------------------------------------------------------ input errors


def small_site() -> Site:
    return Site(anchors={"A0": (0.0, 0.0), "A1": (5.0, 0.0), "A2": (0.0, 5.0)},
                reference_points={"P1": (1.0, 1.0), "P2": (3.0, 2.0), "P3": (4.0, 4.0)})


def labelled(points: list[str | None], anchors=("A0", "A1", "A2")) -> RangeTable:
    return RangeTable.from_epochs(Epoch(t=float(i), tag="T0", ranges={a: 3.0 + 0.01 * i for a in anchors}, point=p)
                                  for i, p in enumerate(points))


def test_no_labelled_epochs():
    with pytest.raises(UwbError, match="no epoch carries a reference-point label"):
        fit_calibration(labelled([None, None]), small_site())


def test_unknown_label_named():
    with pytest.raises(UwbError, match="'P9'"):
        fit_calibration(labelled(["P1", "P9"]), small_site())


def test_unknown_anchor_named():
    with pytest.raises(UwbError, match="A7"):
        fit_calibration(labelled(["P1", "P2"], anchors=("A0", "A1", "A7")), small_site())


def test_singular_channel_named():
    with pytest.raises(UwbError, match="channel T0-A0: .* 1 distinct true distance"):
        fit_calibration(labelled(["P1", "P1", "P1"]), small_site())


def test_equidistant_points_are_singular_for_that_channel():
    site = Site(anchors={"A0": (0.0, 0.0), "A1": (5.0, 0.0), "A2": (0.0, 5.0)},
                reference_points={"P1": (3.0, 0.0), "P2": (0.0, 3.0)})  # both 3 m from A0
    # issue 13: only A0's bias is identifiable: it is fitted alone (dSF = 0) and said, instead of an error
    # (the ranges: true distance + 0.1 m, so that the other channels' fits are plausible)
    table = RangeTable.from_epochs(
        Epoch(t=float(i), tag="T0", point=p, ranges={a: float(np.hypot(*np.subtract(site.reference_points[p],
                                                                                 site.anchors[a]))) + 0.1
                                                     for a in site.anchors})
        for i, p in enumerate(["P1", "P2", "P1", "P2"]))
    warnings: list[str] = []
    cal = fit_calibration(table, site, warnings=warnings)
    a0 = cal.lookup("T0", "A0")
    assert a0.scale_factor_error == 0.0 and a0.bias_m == pytest.approx(0.1) and a0.extra["fit"] == "bias-only"
    assert len(warnings) == 1 and "channel T0-A0" in warnings[0] and "bias alone" in warnings[0]


def test_min_points():
    with pytest.raises(UwbError, match="--min-points 3"):
        fit_calibration(labelled(["P1", "P2", "P1"]), small_site(), min_points=3)


# ---------------------------------------------------------------------------------------------- applying


def test_applier_eq5_and_missing_channels():
    table = CalibrationTable([ChannelCalibration("T0", "A0", 0.01, 0.2), ChannelCalibration("T0", "A2", -0.02, 0.5)])
    app = CalibrationApplier(table, ["A0", "A1", "A2"])
    rows = np.array([[3.23, 4.0, np.nan], [1.21, np.nan, 2.46]])
    out = app.apply("T0", rows)
    np.testing.assert_allclose(out[0, :2], [3.0, 4.0])
    np.testing.assert_allclose(out[1], [1.0, np.nan, (2.46 - 0.5) / 0.98])
    assert np.isnan(out[0, 2])
    app.apply("T0", rows)  # cached: missing recorded once
    assert app.missing == [("T0", "A1")]
    app.apply("T9", rows)
    assert app.missing == [("T0", "A1"), ("T9", "A0"), ("T9", "A1"), ("T9", "A2")]


def _model_free_rmse(sim, cal: CalibrationTable | None) -> dict[str, float]:
    """RMSE of each model-free method on a walk, with or without the calibration applied (Eq. 5).

    Through ``uwbcli.localize.localize_table`` (what `uwb localize --calibration` runs) when it exists, else
    the estimators of ``uwbcli.algorithms.REGISTRY`` on ranges compensated by :class:`CalibrationApplier`.
    """
    table = RangeTable.from_epochs(sim.epochs)
    try:
        from uwbcli.localize import localize_table
    except ImportError:
        localize_table = None
    out = {}
    for name in ("ils", "ds", "dsrm", "ils-c"):
        if localize_table is not None:
            track = localize_table(table, sim.site, name, calibration=cal)
            assert track.missing_channels == []
            x, y = np.asarray(track.data["x"]), np.asarray(track.data["y"])
        else:
            algorithms = pytest.importorskip("uwbcli.algorithms")
            registry = getattr(algorithms, "REGISTRY", None)
            if not registry or name not in registry:
                pytest.skip(f"neither uwbcli.localize nor method {name!r} in uwbcli.algorithms.REGISTRY exists")
            ranges = table.ranges if cal is None else CalibrationApplier(cal, table.anchors).apply("T0", table.ranges)
            res = registry[name](sim.site.anchor_xy(table.anchors)).run(table.t, ranges)
            x, y = res["x"], res["y"]
        err = np.hypot(x - sim.truth_xyz[:, 0], y - sim.truth_xyz[:, 1])
        out[name] = float(np.sqrt(np.nanmean(err ** 2)))
    return out


def test_calibration_lowers_model_free_rmse_on_the_walk():
    table, sim_cal = calibration_table(seed=0)
    cal = fit_calibration(table, sim_cal.site)
    walk = simulate_walk(Scenario(seed=0))
    before = _model_free_rmse(walk, None)
    after = _model_free_rmse(walk, cal)
    for name in before:
        assert after[name] < before[name], (name, before[name], after[name])


def test_applier_clips_negative_and_applies_tables():
    table = CalibrationTable([ChannelCalibration("T0", "A0", 0.0, 0.3)])
    app = CalibrationApplier(table, ["A0"])
    assert app.apply("T0", np.array([0.1]))[0] == 0.0
    rt = RangeTable.from_epochs([Epoch(0.0, "T0", {"A0": 2.3}), Epoch(0.1, "T1", {"A0": 2.3})])
    out = CalibrationApplier(table, rt.anchors).apply_table(rt)
    np.testing.assert_allclose(out.ranges[:, 0], [2.0, 2.3])
    assert rt.ranges[0, 0] == 2.3  # the input is untouched


# ------------------------------------------------------------------------------------------ the stage


def _epochs(points, anchors=("A0", "A1", "A2"), tag="T0"):
    # plausible ranges (true distance + 0.2 m, a few mm apart): issue 13's calibrate refuses absurd fits
    site = small_site()

    def true(p, a):
        if p not in site.reference_points:
            return 3.0
        return float(np.hypot(*np.subtract(site.reference_points[p], site.anchors[a])))

    return [Epoch(t=float(i), tag=tag, ranges={a: true(p, a) + 0.2 + 0.001 * i for a in anchors}, point=p)
            for i, p in enumerate(points)]


def test_stage_counts_unlabelled_and_names_absent_channels():
    res = calibrate_at_points([("a.csv", _epochs([None, "P1", "P2", "P3"], anchors=("A0", "A1")))], small_site(),
                              "site.json")
    assert res.unlabelled == 1
    assert res.absent_channels == ["T0-A2"]
    assert [(c.tag, c.anchor) for c in res.table.channels] == [("T0", "A0"), ("T0", "A1")]


def test_stage_names_an_unknown_label_with_its_epoch_and_the_site():
    with pytest.raises(UwbError, match=r"point 'P9' \(tag T0, t=1.0\) is not a reference point of site.json") as err:
        labelled_epochs(_epochs(["P1", "P9"]), small_site(), "site.json", "b.csv")
    assert err.value.source == "b.csv"
