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
