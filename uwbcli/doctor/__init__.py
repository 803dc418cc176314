"""``uwb doctor``: what is wrong with a range log before anyone trusts it (docs/doctor.md).

    report = diagnose(epochs, site, "walk.mcap")   # DoctorReport: findings + the statistics behind them
    report.findings                                # [] when nothing was found

Checks: time (backward jumps, long gaps, sequence wraps: ``io/timecheck.py``), short gaps per tag, dropouts per
channel, stale repeated ranges (``stale.py``), and against the site (``residuals.py``): anchors that look
swapped, channels whose residuals are offset (mis-surveyed anchor or uncalibrated bias), outliers, NLOS-like
positive excess; and from fits of the whole walk (``walkfit.py``, ``anchors.py``): a mis-surveyed anchor named,
near-symmetric swaps.
"""

from uwbcli.doctor.residuals import ChannelResiduals
from uwbcli.doctor.run import DoctorReport, Finding, diagnose
from uwbcli.localize.swapcheck import SwapResult
from uwbcli.model.stale import StaleChannel, stale_runs

__all__ = ["ChannelResiduals", "DoctorReport", "Finding", "StaleChannel", "SwapResult", "diagnose", "stale_runs"]
