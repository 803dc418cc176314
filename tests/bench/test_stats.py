import math

import numpy as np
import pytest

from uwbcli.bench.stats import ALL_STATS, Stat, error_stats, parse_gate


def test_statistics_by_hand():
    s = error_stats(np.array([1.0, 2.0, 3.0, 4.0, np.nan]))
    assert s[Stat.EPOCHS] == 5
    assert s[Stat.FIX_SHARE] == pytest.approx(0.8)
    assert s[Stat.RMSE] == pytest.approx(math.sqrt((1 + 4 + 9 + 16) / 4))
    assert s[Stat.MEAN] == pytest.approx(2.5)
    assert s[Stat.MEDIAN] == pytest.approx(2.5)
    assert s[Stat.STD] == pytest.approx(math.sqrt(1.25))
    # linear interpolation between order statistics: rank 0.95 * 3 = 2.85 -> 3 + 0.85 * (4 - 3)
    assert s[Stat.P95] == pytest.approx(3.85)
    assert s[Stat.MAX] == 4.0
    assert s[Stat.CEP50] == s[Stat.MEDIAN]
    assert s[Stat.CEP95] == s[Stat.P95]


def test_no_fix_gives_nan_not_an_error():
    s = error_stats(np.array([np.nan, np.nan]))
    assert s[Stat.EPOCHS] == 2 and s[Stat.FIX_SHARE] == 0.0
    assert math.isnan(s[Stat.RMSE])


def test_stat_names_are_stable():
    assert [s.value for s in ALL_STATS] == [
        "epochs", "fix_share", "rmse_m", "mean_m", "median_m", "std_m", "p95_m", "max_m", "cep50_m", "cep95_m",
        "time_per_epoch_us", "crlb_rmse_m", "pcrlb_rmse_m", "crlb_undefined", "ok_fixes", "suspect_fixes",
        "other_fixes", "max_ok_error_m"]


def test_parse_gate():
    assert parse_gate("rmse_m=0.5") == ("rmse_m", 0.5)
    with pytest.raises(ValueError, match="unknown metric"):
        parse_gate("rmse=0.5")
    with pytest.raises(ValueError, match="METRIC=VALUE"):
        parse_gate("rmse_m")
    with pytest.raises(ValueError, match="not a number"):
        parse_gate("p95_m=abc")


def test_sigma_ratios_by_hand():
    from uwbcli.bench.stats import SIGMA_BEYOND3, SIGMA_RATIO_MEDIAN, sigma_ratios, sigma_stats

    e = np.array([[0.0, 0.4], [0.3, 0.0], [0.0, 0.0], [0.1, 0.1], [5.0, 5.0], [0.2, 0.0], [0.1, 0.0]])
    sx = np.array([0.1, 0.1, 0.0, 0.2, 0.1, np.nan, 0.0])
    sy = np.array([0.1, 0.1, 0.0, 0.05, 0.1, 0.1, 0.1])
    ok = np.array([True, True, True, True, False, True, True])
    r = sigma_ratios(e, sx, sy, ok)
    # 0.4 / 0.1; 0.3 / 0.1 (at 3: not beyond); 0 / 0 (no error); max(0.5, 2); not ok; no sigma; 0.1 / 0 (inf)
    assert r[:4] == pytest.approx([4.0, 3.0, 0.0, 2.0]) and np.isnan(r[4:6]).all() and r[6] == math.inf
    s = sigma_stats(r)
    assert s[SIGMA_BEYOND3] == pytest.approx(2 / 5)  # 4 and inf of the five ok fixes with a sigma
    assert s[SIGMA_RATIO_MEDIAN] == pytest.approx(3.0)
    assert all(math.isnan(v) for v in sigma_stats(np.full(3, np.nan)).values())


@pytest.mark.parametrize("rho", [0.0, 0.8, -0.95])
def test_honest_gaussian_sigmas_stay_within_the_promise_and_halved_ones_do_not(rho):
    from uwbcli.bench.stats import HONEST_BEYOND3_SHARE, SIGMA_BEYOND3, SIGMA_RATIO_MEDIAN, sigma_ratios, sigma_stats

    rng = np.random.default_rng(7)
    n = 200_000
    sx, sy = rng.uniform(0.05, 0.5, n), rng.uniform(0.05, 0.5, n)  # every fix its own sigmas
    u, v = rng.standard_normal(n), rng.standard_normal(n)
    e = np.column_stack([sx * u, sy * (rho * u + math.sqrt(1 - rho ** 2) * v)])  # correlated x-y errors
    ok = np.ones(n, dtype=bool)
    s = sigma_stats(sigma_ratios(e, sx, sy, ok))
    # the union bound 2 x 0.27 % holds whatever the correlation (independent: 0.54 % less 7e-6)
    assert s[SIGMA_BEYOND3] <= HONEST_BEYOND3_SHARE + 3 * math.sqrt(HONEST_BEYOND3_SHARE / n)
    assert 0.674 - 0.01 <= s[SIGMA_RATIO_MEDIAN] <= 1.052 + 0.01
    halved = sigma_stats(sigma_ratios(e, sx / 2, sy / 2, ok))
    assert halved[SIGMA_BEYOND3] > 0.05 and halved[SIGMA_RATIO_MEDIAN] == pytest.approx(2 * s[SIGMA_RATIO_MEDIAN])
