"""``uwb doctor``: what is wrong with a range log before anyone trusts it (docs/doctor.md)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import click

from uwbcli.cli.common import finite, log, site_option, warn_calibration_site
from uwbcli.cli.parsing import Command

if TYPE_CHECKING:
    from uwbcli.doctor import DoctorReport

EXIT_FOUND = 3  # --strict and something was found (the exit code of a tripped gate, as bench --fail-above)


def _percent(value: float) -> str:
    return f"{100 * value:.1f}%"


def report_lines(report: DoctorReport) -> list[str]:
    """The report as text: the findings, then a line per tag and a table row per channel."""
    found = len(report.findings)
    lines = [f"{report.source}: {report.epochs} epochs, "
             + (f"{found} finding(s)" if found else "nothing found")]
    for f in report.findings:
        where = "-".join(x for x in (f.tag, f.anchor) if x) or "log"
        lines.append(f"  {f.check:<9} {where:<8} {f.message}")
    for tag, t in report.tags.items():
        lines.append(f"tag {tag}: {t['epochs']} epochs, {t['rate_hz']:.2f} Hz, {t['gaps']} step(s) over "
                     f"{t['gap_threshold_s']:.3f} s (longest {t['longest_gap_s']:.3f} s)")
    stale = {(s.tag, s.anchor): s for s in report.stale}
    res = {(r.tag, r.anchor): r for r in report.residuals}
    header = ["channel", "dropout", "stale", "offset_m", "sigma_m", "outliers", "excess+/-"]
    rows = [header]
    for (tag, anchor), share in report.dropouts.items():
        s, r = stale.get((tag, anchor)), res.get((tag, anchor))
        rows.append([f"{tag}-{anchor}", _percent(share),
                     "-" if s is None or not s.min_run else f"{s.stale_ranges}",
                     "-" if r is None else f"{r.offset_m:+.3f}", "-" if r is None else f"{r.sigma_m:.3f}",
                     "-" if r is None else str(r.outliers),
                     "-" if r is None else f"{r.excess_high}/{r.excess_low}"])
    widths = [max(len(row[i]) for row in rows) for i in range(len(header))]
    lines += ["  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(row, widths)))
              for row in rows]
    if report.swap is not None:
        sw = report.swap
        lines.append(f"swap test: best exchange {sw.first}<->{sw.second}: median |residual| {sw.site_m:.3f} m -> "
                     f"{sw.swapped_m:.3f} m" + ("" if sw.fitted_ratio is None else f", {sw.site_fit_m:.3f} m -> "
                                               f"{sw.swapped_fit_m:.3f} m with a bias fitted per anchor")
                     + (" (swapped)" if sw.swapped else " (cannot tell from channel biases)"
                                                   if sw.ambiguous else " (the site fits better)"))
        if sw.symmetric:
            pairs = ", ".join(f"{a}<->{b}" for a, b in sw.symmetric)
            lines.append(f"swap test: {pairs} untestable (the layout is symmetric under the exchange)")
    lines += _site_lines(report)
    if report.common_bias_m:
        lines.append(f"common bias {report.common_bias_m:+.3f} m subtracted before the residual checks")
    return lines


def _site_lines(report: DoctorReport) -> list[str]:
    """The walk fits' lines (doctor/anchors.py): each anchor's fitted offset, the best exchange."""
    site = report.site
    if site is None:
        return []
    if not site.testable:
        return [f"site fit: untestable: {site.note}"]
    ranked = site.ranked()
    lines = ["site fit, one anchor free at a time (chi2 = the fit's gain): "
             + ", ".join(f"{a.anchor} {a.offset_m:.2f} m chi2 {a.chi2:.1f}" for a in ranked[:3])
             + (" ..." if len(ranked) > 3 else "")]
    if site.swap_pair is not None:
        first, second = site.swap_pair
        alike = "".join(f" (= {a}<->{b})" for a, b in site.swap_alike)
        lines.append(f"site fit swap test: best exchange {first}<->{second}{alike}: chi2 {site.swap_chi2:+.1f}"
                     + (" (swapped)" if site.swapped else " (cannot tell from channel biases)"
                        if site.swap_ambiguous else " (the site fits better)"))
    return lines


@click.command("doctor", cls=Command)
@click.argument("log_path", metavar="LOG")
@site_option()
@click.option("--calibration", "calibration_path", metavar="CAL.json",
              help="Calibration table applied before the residual checks (Eq. 5).")
@click.option("--tag-height", type=finite(-1e3, 1e3), default=None, metavar="M",
              help="Tag height (m) on a 3D site whose file has none.")
@click.option("--json", "json_path", metavar="FILE", help="Also write the report as JSON (- for stdout: the text "
              "report then goes to stderr).")
@click.option("--strict", is_flag=True, help=f"Exit {EXIT_FOUND} when anything is found (0 otherwise).")
def command(log_path: str, site_path: str, calibration_path: str | None, tag_height: float | None,
            json_path: str | None, strict: bool) -> None:
    """Check a range log against its site before trusting it: time jumps and gaps, sequence wraps, dropouts,
    stale repeated ranges, anchors that look swapped or mis-surveyed, outliers, NLOS-like excess, rate per tag.

    \b
      uwb doctor walk.mcap --site site.json
      uwb doctor walk.csv --site site.json --json report.json --strict   # exit 3 if anything is found

    The report is the data: it goes to stdout (to stderr when --json is -). See docs/doctor.md for each
    check and its threshold.
    """
    from uwbcli.doctor import diagnose
    from uwbcli.io.calibration_file import read_calibration
    from uwbcli.io.jsonfile import write_json
    from uwbcli.io.rangelog import RangeLogInfo, read_range_log, require_epochs
    from uwbcli.io.site import read_site_for_ranges
    from uwbcli.io.streams import refuse_input_as_output

    refuse_input_as_output("-", [log_path, site_path, calibration_path])  # the report: stdout >> the log
    if json_path:
        refuse_input_as_output(json_path, [log_path, site_path, calibration_path])
    site = read_site_for_ranges(site_path, tag_height)
    calibration = read_calibration(calibration_path) if calibration_path else None
    warn_calibration_site(calibration, site_path)  # the table read above, not read again
    info = RangeLogInfo(log_path)
    epochs = list(require_epochs(read_range_log(log_path, info), info))
    report = diagnose(epochs, site, info.source, calibration, info, tag_height)
    to_stderr = json_path == "-"
    if json_path and not to_stderr:  # the file first: a reader of the text that stops early (| head) cannot lose it
        write_json(report.as_dict(), json_path)
    for line in report_lines(report):
        click.echo(line, err=to_stderr)
    for line in info.warnings():
        log(f"uwb doctor: {line}")
    if to_stderr:
        write_json(report.as_dict(), "-")
    if strict and report.findings:
        raise SystemExit(EXIT_FOUND)
