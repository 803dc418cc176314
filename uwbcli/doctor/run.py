"""``uwb doctor``: every check on one range log against its site, gathered into one :class:`DoctorReport`."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from uwbcli.doctor.anchors import MISPLACED_CHI2, MISPLACED_M, SiteCheck
from uwbcli.doctor.residuals import OFFSET_M, ChannelResiduals
from uwbcli.localize.swapcheck import SwapResult, cannot_tell
from uwbcli.model.stale import StaleChannel

if TYPE_CHECKING:
    from uwbcli.model import CalibrationTable, Epoch, Site

DROPOUT_SHARE = 0.10  # a channel missing more of its tag's epochs than this
OUTLIER_COUNT = 3  # a channel with at least this many outliers
GAP_SHARE = 0.01  # a tag with more steps over 3x its period than this share of its epochs


@dataclass
class Finding:
    """One thing wrong: the check's name, where (tag, anchor, or both empty), and a sentence."""

    check: str
    message: str
    tag: str = ""
    anchor: str = ""

    def as_dict(self) -> dict[str, Any]:
        return {"check": self.check, "tag": self.tag, "anchor": self.anchor, "message": self.message}


@dataclass
class DoctorReport:
    """The findings (empty: nothing wrong was found) and the statistics behind them."""

    source: str
    epochs: int
    findings: list[Finding] = field(default_factory=list)
    tags: dict[str, dict[str, Any]] = field(default_factory=dict)  # rate, gaps, epochs per tag
    dropouts: dict[tuple[str, str], float] = field(default_factory=dict)  # channel -> share of epochs without
    stale: list[StaleChannel] = field(default_factory=list)
    residuals: list[ChannelResiduals] = field(default_factory=list)
    swap: SwapResult | None = None
    site: SiteCheck | None = None  # the walk fits: a mis-surveyed anchor, a near-symmetric swap (anchors.py)
    common_bias_m: float = 0.0  # subtracted from every range before the residual checks (residuals.py)
    time: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        stale = {(s.tag, s.anchor): s for s in self.stale}
        res = {(r.tag, r.anchor): r for r in self.residuals}
        channels = []
        for (tag, anchor), share in self.dropouts.items():
            row: dict[str, Any] = {"tag": tag, "anchor": anchor, "dropout_share": round(share, 5)}
            if (tag, anchor) in stale:
                row["stale"] = stale[tag, anchor].as_dict()
            if (tag, anchor) in res:
                row["residuals"] = res[tag, anchor].as_dict()
            channels.append(row)
        return {"format": "uwb-doctor/1", "source": self.source, "epochs": self.epochs,
                "ok": not self.findings, "findings": [f.as_dict() for f in self.findings], "tags": self.tags,
                "channels": channels, "common_bias_m": self.common_bias_m,
                "swap_test": self.swap.as_dict() if self.swap else None,
                "site_check": self.site.as_dict() if self.site else None, "time": self.time}


def diagnose(epochs: list[Epoch], site: Site, source: str, calibration: CalibrationTable | None = None,
             info: Any = None, tag_height: float | None = None) -> DoctorReport:
    """Every check of the doctor on ``epochs`` (file order) against ``site`` (see docs/doctor.md)."""
    import numpy as np

    from uwbcli.doctor.anchors import check_site
    from uwbcli.doctor.residuals import channel_residuals
    from uwbcli.io.rangelog import RangeLogInfo
    from uwbcli.io.site import geometry_warnings
    from uwbcli.io.summary import summarise
    from uwbcli.localize.ranges import prepare_ranges
    from uwbcli.localize.sitefit import common_bias, fix_residuals
    from uwbcli.localize.swapcheck import swap_test
    from uwbcli.model import RangeTable
    from uwbcli.model.stale import stale_runs

    summary = summarise(epochs, info or RangeLogInfo(source))
    report = DoctorReport(source, len(epochs), time=summary["time"])
    for line in summary["time_warnings"]:
        report.findings.append(Finding("time", line))
    table = RangeTable.from_epochs(epochs)
    site.check_anchors(table.anchors, source)
    # anchors at one place or on one line: no fix, so no residual check can speak (io/site.py, as localize warns)
    report.findings.extend(Finding("geometry", note) for note in geometry_warnings(site))
    tag_arr = np.array(table.tags, dtype=object)
    for tag, t in summary["tags"].items():
        report.tags[tag] = {k: t[k] for k in ("epochs", "rate_hz", "gaps", "gap_threshold_s", "longest_gap_s")}
        if t["gaps"] > GAP_SHARE * t["epochs"]:
            report.findings.append(Finding("gaps", f"{t['gaps']} steps longer than 3x the median period "
                                           f"({t['gap_threshold_s']:.3f} s; longest {t['longest_gap_s']:.3f} s) "
                                           f"in {t['epochs']} epochs", tag))
        rows = tag_arr == tag
        for j, anchor in enumerate(table.anchors):
            share = float(np.isnan(table.ranges[rows, j]).mean())
            report.dropouts[tag, anchor] = share
            if share > DROPOUT_SHARE:
                report.findings.append(Finding("dropouts", f"no range in {100 * share:.1f} % of the tag's epochs",
                                               tag, anchor))
    report.stale = stale_runs(table.t, table.tags, table.anchors, table.ranges)
    for s in report.stale:
        if s.runs:
            report.findings.append(Finding(
                "stale", f"{s.runs} run(s) of >= {s.min_run} bit-identical ranges ({s.stale_ranges} repeats, longest "
                f"{s.longest}, first at t={s.first_t:.3f}): a logger repeating the last range?", s.tag, s.anchor))
    prepared = prepare_ranges(table, site, calibration, tag_height, source, stale=False)  # reported above
    # replayed blocks (model/replay.py, the screen localize runs), each named once: not again in the notes
    report.findings.extend(Finding("replay", s.describe(finding=True), s.tag) for s in prepared.replay_spans or [])
    report.findings.extend(Finding("units", note) for note in prepared.input_notes())  # ranges in mm (model/scale.py)
    ranged = [j for j, a in enumerate(prepared.anchor_ids) if np.isfinite(prepared.ranges[:, j]).any()]
    ids = [prepared.anchor_ids[j] for j in ranged]
    xy, ranges = prepared.anchors_xy[ranged], prepared.ranges[:, ranged]
    if len(ids) >= 3:
        report.swap = swap_test(ids, xy, ranges, prepared.calibrated)
        slant = prepared.slant[:, ranged] if prepared.slant is not None else ranges
        dz = prepared.anchor_dz[ranged] if prepared.anchor_dz is not None else None
        fresh, fresh_slant = ranges.copy(), slant.copy()  # the walk fits leave the stale repeats out
        for s in report.stale:
            if s.held and s.anchor in ids:
                fresh[s.held, ids.index(s.anchor)] = fresh_slant[s.held, ids.index(s.anchor)] = np.nan
        report.site = check_site(ids, xy, prepared.tags, fresh, fresh_slant, dz, calibration is not None)
        bias = common_bias(xy, ranges)
        report.residuals = channel_residuals(table.tags, ids, ranges, fix_residuals(xy, ranges, bias))
        report.common_bias_m = bias if report.residuals else 0.0  # no fix, no residual: nothing was subtracted
    _residual_findings(report)
    return report


def _residual_findings(report: DoctorReport) -> None:
    swap, site = report.swap, report.site
    if site is not None and site.swap_ambiguous and site.swap_pair is not None:
        first, second = site.swap_pair
        head = cannot_tell(first, second, calibrated=True)  # the walk fit's ambiguity: a calibrated log's
        report.findings.append(Finding("swap_or_bias", f"{head} (the walk fits better with "
                                       "their positions exchanged at the calibration's channel errors, chi2 "
                                       f"{site.swap_chi2:.1f} lower, but not with the channels' errors fitted: chi2 "
                                       f"{site.swap_bias_chi2 or 0.0:.1f})", anchor=f"{first},{second}"))
        return
    if site is not None and site.swapped and site.swap_pair is not None:
        first, second = site.swap_pair
        alike = "".join(f" (or {a} and {b}: the same site turned, no range tells them apart)"
                        for a, b in site.swap_alike)
        report.findings.append(Finding("swapped", f"{first} and {second} look swapped{alike}: the walk fits better "
                                       f"with their positions exchanged (chi2 {site.swap_chi2:.1f} lower)",
                                       anchor=f"{first},{second}"))
        return  # every other residual check is void while the site is wrong
    if swap is not None and swap.flagged:  # swapped, or (ambiguous) as good as channel biases (swapcheck)
        report.findings.append(Finding("swap_or_bias" if swap.ambiguous else "swapped", swap.finding(),
                                       anchor=f"{swap.first},{swap.second}"))
        return
    if site is not None and site.disagrees:
        named = site.misplaced
        rest = [a for a in site.ranked() if a is not named]
        if named is not None:
            report.findings.append(Finding(
                "misplaced", f"{named.anchor} looks mis-surveyed: the walk puts it {named.offset_m:.2f} m from its "
                f"surveyed position (dx {named.dx_m:+.2f}, dy {named.dy_m:+.2f} m, sigma {named.sigma_m:.2f} m; "
                f"chi2 {named.chi2:.1f}" + (f", next {rest[0].anchor} {rest[0].chi2:.1f})" if rest else ")"),
                anchor=named.anchor))
        else:
            best, *_ = [a for a in site.ranked() if a.chi2 >= MISPLACED_CHI2 and a.offset_m > MISPLACED_M]
            report.findings.append(Finding(
                "misplaced", f"the site disagrees with the ranges: one anchor's position fitted to the walk lowers "
                f"chi2 by {best.chi2:.1f} ({best.anchor}, {best.offset_m:.2f} m off; "
                + ", ".join(f"{a.anchor} {a.chi2:.1f}" for a in rest[:3] if a is not best) + "), but the walk "
                "cannot tell which anchor is off" + ("" if site.calibrated else " (give --calibration)")))
    for r in report.residuals:
        if abs(r.offset_m) > OFFSET_M:
            report.findings.append(Finding(
                "offset", f"residuals' median {r.offset_m:+.3f} m: the anchor's surveyed position (or the channel's "
                "bias: calibrate) disagrees with the other anchors", r.tag, r.anchor))
        if r.outliers >= OUTLIER_COUNT:
            report.findings.append(Finding("outliers", f"{r.outliers} outlier range(s) ({100 * r.outlier_share:.2f} %"
                                           " of the channel's)", r.tag, r.anchor))
        if r.nlos_like:
            report.findings.append(Finding(
                "nlos", f"NLOS-like excess: {r.excess_high} residuals above the median + max(3 sigma, 0.3 m) "
                f"({100 * r.excess_high / r.residuals:.1f} %) against {r.excess_low} below", r.tag, r.anchor))
