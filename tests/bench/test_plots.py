"""The bench figures as matplotlib Figures: built without pyplot, CDF axis where the better methods are, styles
that keep overlapping methods apart, one colour per tag, the real number of timed runs."""

from __future__ import annotations

import pytest

pytest.importorskip("matplotlib")

from tests.conftest import SAMPLES  # noqa: E402
from uwbcli.bench import plots  # noqa: E402
from uwbcli.bench.runner import run_bench  # noqa: E402
from uwbcli.bench.truth_match import TruthSpec  # noqa: E402
from uwbcli.io.rangelog import load_range_table  # noqa: E402
from uwbcli.io.site import read_site  # noqa: E402
from uwbcli.io.truth import read_truth_csv  # noqa: E402

SIM = SAMPLES / "sim"


@pytest.fixture(scope="module")
def result():
    return run_bench(load_range_table(str(SIM / "walk.csv")), read_site(str(SIM / "site.json")),
                     TruthSpec(trajectory=read_truth_csv(str(SIM / "truth.csv"))),
                     ["ils", "ds", "dsrm", "ils-c", "ekf-ec", "ekf-c", "ckf-c"], log="walk.csv", site_name="site",
                     repeat=2)


def test_figures_leave_pyplot_and_the_backend_alone(result):
    import sys

    import matplotlib

    backend = matplotlib.get_backend()
    figs = plots.figures(result)
    assert list(figs) == ["tracks", "biases", "error_cdf", "error_time", "time_per_epoch"]
    assert matplotlib.get_backend() == backend
    if "matplotlib.pyplot" in sys.modules:  # another test may have imported it: no figure of ours is there
        import matplotlib.pyplot as plt

        assert not any(plt.figure(n) in figs.values() for n in plt.get_fignums())
    from matplotlib.figure import Figure

    assert all(isinstance(f, Figure) for f in figs.values())


def test_cdf_axis_ends_near_the_better_half_and_marks_the_rest(result):
    ranked = result.ranked()
    p95 = [m.stats["p95_m"] for m in ranked if m.stats["p95_m"] == m.stats["p95_m"]]  # no ok fix: no p95 (ds)
    better = p95[: (len(p95) + 1) // 2]
    limit = plots.cdf_limit(result)
    assert limit == pytest.approx(1.25 * max(better))
    ax = plots.error_cdf_figure(result).axes[0]
    assert ax.get_xlim()[1] == pytest.approx(limit)
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    for m, label in zip(ranked, labels):
        assert label.startswith(m.name.upper())
        assert ("off-scale" in label) == (m.stats["p95_m"] > limit), label
    assert any("off-scale" in lab for lab in labels) and not all("off-scale" in lab for lab in labels)


def test_overlapping_methods_get_distinct_styles(result):
    lines = plots.error_cdf_figure(result).axes[0].get_lines()
    by_name = {ln.get_label().split()[0]: (ln.get_linestyle(), ln.get_color()) for ln in lines
               if not ln.get_label().startswith("_")}
    assert by_name["EKF-C"] != by_name["CKF-C"]
    assert by_name["EKF-C"][0] != by_name["CKF-C"][0]  # not colour alone: the line style differs too
    assert len(set(by_name.values())) == len(by_name)


def test_error_over_time_has_a_panel_per_method(result):
    fig = plots.error_time_figure(result)
    shown = [m for m in result.ranked() if m.statuses.get("ok", 0)]  # no ok fix, nothing scored: no panel (ds)
    assert len(fig.axes) == len(shown)
    texts = [ax.texts[0].get_text() for ax in fig.axes]
    assert [t.split(":")[0] for t in texts] == [m.name.upper() for m in shown]


def test_run_count_is_the_real_one(result):
    runs = {len(m.times_us) for m in result.methods}
    assert runs == {2}
    assert result.timed_runs() == "2"
    title = plots.timing_figure(result).axes[0].get_title()
    assert "median of 2 runs" in title
    result.methods[0].times_us = result.methods[0].times_us[:1]  # the time budget stopped one method early
    try:
        assert result.timed_runs() == "1-2"
    finally:
        result.methods[0].times_us = result.methods[1].times_us[:]


def test_one_colour_per_tag():
    """Each tag's truth is drawn in its estimates' colour (not every truth in black)."""
    from uwbcli.bench.montecarlo import bench_simulation
    from uwbcli.simulate import Scenario

    res = bench_simulation(Scenario(tags=["T0", "T1"], seed=3, duration_s=10.0, rate_hz=5.0), 3, ["ils-c"],
                           log="two tags")
    ax = plots.tracks_figure(res).axes[0]
    colours = {ln.get_label(): ln.get_color() for ln in ax.get_lines()}
    assert colours["truth T0"] == colours["estimate T0"] != colours["truth T1"] == colours["estimate T1"]
