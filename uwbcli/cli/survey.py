"""`uwb survey`: anchor positions from anchor-anchor ranges (ma reports) and walks -> a site file."""

from __future__ import annotations

from typing import Any

import click

from uwbcli.cli.common import HEIGHT, SIGMA, finite, log, output_option, warn
from uwbcli.cli.parsing import Command
from uwbcli.cli.tables import table_option


@click.command("survey", cls=Command)
@click.argument("logs", nargs=-1, required=True, metavar="LOG...")
@output_option(help_text="The site file to write (- for stdout).")
@click.option("--fix", "fixes", multiple=True, metavar="ID=X,Y[,Z]",
              help="Hold an anchor at known coordinates (repeatable); >= 3 fixed anchors align the frame to them.")
@click.option("--height", "heights", multiple=True, metavar="ID=Z", help="An anchor's height in metres (repeatable).")
@click.option("--anchor-height", type=HEIGHT, default=None, metavar="Z",
              help="Height of every anchor not given otherwise (m): a 3D site.")
@click.option("--tag-height", type=HEIGHT, default=None, metavar="Z", help="The tag's height in the walks (3D site).")
@click.option("--site", "site_path", default=None, metavar="SITE.json",
              help="Reference points (and tag height) for reference-point sessions among the logs.")
@click.option("--pair-sigma", type=SIGMA, default=0.1, show_default=True, metavar="M",
              help="Anchor-anchor noise 1-sigma where a pair has too few ranges to measure it.")
@click.option("--pair-bias", type=finite(-1e3, 1e3), default=None, metavar="M",
              help="Bias of the anchor-anchor ranges [default: estimated when the pairs allow, else 0].")
@click.option("--range-sigma", type=SIGMA, default=0.1, show_default=True, metavar="M",
              help="Tag-anchor ranging noise 1-sigma (the walk's range rows).")
@click.option("--scale-prior", type=finite(0.0, 1.0, lo_open=True), default=0.05, show_default=True, metavar="S",
              help="1-sigma prior of each channel's scale-factor error (walks).")
@click.option("--no-walk", is_flag=True, help="Use the anchor-anchor ranges only (ignore the logs' tag ranges).")
@click.option("-q", "--quiet", is_flag=True, help="No progress bar on a terminal.")
@table_option("on stderr")
def command(logs: tuple[str, ...], output: str, fixes: tuple[str, ...], heights: tuple[str, ...],
            anchor_height: float | None, tag_height: float | None, site_path: str | None, pair_sigma: float,
            pair_bias: float | None, range_sigma: float, scale_prior: float, no_walk: bool,
            quiet: bool, table_style: str) -> None:
    """Estimate anchor positions and write a site file.

    From anchor-anchor ranges (TREK1000 `ma` reports, kept by `uwb record`): robust MDS + least squares;
    from walks (and reference-point sessions with --site): anchors, tracks and each channel's scale and
    bias (Eq. 2) in one sparse problem. The frame is DecaRangeRTLS's (first anchor at the origin, second on
    +x, third at +y) unless anchors are fixed. A table (1-sigma ellipses, verdict) goes to stderr.

    \b
    Examples:
      uwb survey anchors.mcap -o site.json
      uwb survey walk.mcap --fix A0=0,0 --fix A1=10,0 --fix A2=10,8 -o site.json
    """
    from uwbcli.algorithms.base import Tuning
    from uwbcli.errors import UwbError
    from uwbcli.io.site import read_site, write_site
    from uwbcli.io.streams import refuse_input_as_output
    from uwbcli.survey import SurveyOptions, parse_assignment, read_inputs, survey

    refuse_input_as_output(output, [*logs, site_path], site=True)  # a site file's writer: it may replace one

    try:  # a malformed option value is a usage error (exit 2)
        fixed = _once([parse_assignment(f, "--fix", (2, 3)) for f in fixes], "--fix")
        zs = {a: v[0] for a, v in _once([parse_assignment(h, "--height", (1,)) for h in heights], "--height").items()}
    except UwbError as err:
        raise click.BadParameter(err.message, param_hint=err.field) from None
    site = read_site(site_path) if site_path else None
    inputs = read_inputs(logs, fixed, site.anchor_ids if site else ())
    opts = SurveyOptions(fixed=fixed, heights=zs, anchor_height=anchor_height, tag_height=tag_height,
                         pair_sigma_m=pair_sigma, pair_bias_m=pair_bias,
                         tuning=Tuning(range_sigma_m=range_sigma), scale_prior_sigma=scale_prior, site=site,
                         use_walk=not no_walk)
    from uwbcli.cli.progress import solve_bar

    with solve_bar("uwb survey", quiet) as bar:
        result = survey(inputs, opts, progress=bar.update)
    write_site(result.site, output)
    aa = result.record.get("anchor_ranges", {})
    walk = result.record.get("walk", {})
    log(f"uwb survey: {len(result.rows)} anchors; {aa.get('ranges', 0)} anchor-anchor ranges in "
        f"{len(aa.get('pairs', {}))} pairs; walk: {walk.get('epochs', 0)} epochs -> {output}")
    log(f"  frame: {result.record['frame']}; heights: {result.record['heights']}")
    from uwbcli.cli.tables import TextTable, print_table

    rows = [[r["anchor"], f"{r['x'] + 0.0:.3f}", f"{r['y'] + 0.0:.3f}", "-" if r["z"] is None else f"{r['z']:.3f}",
             r["status"]] + (["-", "-", "-"] if r["status"] == "fixed" else
                             [f"{r['sigma_major_m']:.4f}", f"{r['sigma_minor_m']:.4f}", f"{r['angle_deg']:.1f}"])
            for r in result.rows]
    print_table(TextTable(["anchor", "x", "y", "z", "status", "1-sigma major", "minor", "angle"], rows, left={4}),
                table_style, err=True)
    log(f"  verdict: {result.verdict}")
    for w in result.warnings:
        warn(w)


def _once(pairs: list[tuple[str, Any]], option: str) -> dict[str, Any]:
    """``ID=...`` values as a dict; an anchor given twice is an error (the later one silently won before)."""
    from uwbcli.errors import UwbError

    out: dict[str, Any] = {}
    for anchor, value in pairs:
        if anchor in out:
            raise UwbError(f"{anchor} given twice", field=option)
        out[anchor] = value
    return out
