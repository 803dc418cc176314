"""`uwb simulate`: write a simulated site, range log and truth (the paper's scenario by default)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, get_args

import click

from uwbcli.cli.common import log
from uwbcli.simulate import Layout, LogFormats, SimMode

if TYPE_CHECKING:
    from uwbcli.simulate import Scenario


def _floats(text: str | None, name: str) -> list[float] | None:
    if text is None:
        return None
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise click.BadParameter(f"expected comma-separated numbers, got {text!r}", param_hint=name) from None


@click.command("simulate")
@click.option("--out-dir", "-d", default="sim", show_default=True, metavar="DIR",
              help="Folder for site.json, the log, truth.csv, path.csv and errors.json.")
@click.option("--mode", type=click.Choice(get_args(SimMode)), default="walk", show_default=True,
              help="walk: the paper's walking test; calibration: reference-point sessions (section 4.1).")
@click.option("--log-format", type=click.Choice(get_args(LogFormats)), default="both", show_default=True)
@click.option("-o", "--output", default=None, metavar="LOG",
              help="Write only the range log here (- for stdout; format from --log-format, csv or mcap).")
@click.option("--anchors", "anchor_count", type=click.IntRange(3, 64), default=3, show_default=True)
@click.option("--layout", type=click.Choice(get_args(Layout)), default="paper", show_default=True)
@click.option("--room", nargs=2, type=float, default=(10.0, 8.0), show_default=True, metavar="W H",
              help="Room size in metres (anchor layout and loop).")
@click.option("--anchor-height", type=float, default=None, help="Give anchors z (m): a 3D site.")
@click.option("--tag-height", type=float, default=None, help="Tag height (m) with 3D anchors (default 1.0).")
@click.option("--tags", "tag_count", type=click.IntRange(1, 8), default=1, show_default=True)
@click.option("--rate", type=click.FloatRange(min=0.1), default=10.0, show_default=True, help="Epochs per second per tag.")
@click.option("--duration", type=click.FloatRange(min=0.1), default=60.0, show_default=True, help="Seconds (walk).")
@click.option("--speed", type=click.FloatRange(min=0.0), default=1.0, show_default=True, help="Walking speed, m/s.")
@click.option("--noise", default=None, metavar="S[,S...]", help="Ranging noise std per anchor (m); default Table 1.")
@click.option("--scale-factor-error", "sf_text", default=None, metavar="E[,E...]",
              help="Scale-factor error per anchor (tag T0); default Table 1 (0.00744,0.00829,0.05141).")
@click.option("--bias", "bias_text", default=None, metavar="B[,B...]",
              help="Bias per anchor in metres (tag T0); default Table 1 (0.25933,0.39504,0.57882).")
@click.option("--no-errors", is_flag=True, help="No scale-factor error or bias (noise only).")
@click.option("--nlos-rate", type=click.FloatRange(0, 1, max_open=True), default=0.0, show_default=True,
              help="Share of ranges with a positive NLOS excess.")
@click.option("--nlos-mean", type=click.FloatRange(min=0), default=0.8, show_default=True, help="Mean NLOS excess (m).")
@click.option("--dropout", type=click.FloatRange(0, 1, max_open=True), default=0.0, show_default=True,
              help="Share of single ranges missing.")
@click.option("--epoch-loss", type=click.FloatRange(0, 1, max_open=True), default=0.0, show_default=True,
              help="Share of whole reports lost.")
@click.option("--jitter", type=click.FloatRange(min=0), default=0.002, show_default=True, help="Timestamp jitter std (s).")
@click.option("--points", type=click.IntRange(2, 200), default=10, show_default=True, help="Reference points (calibration).")
@click.option("--epochs-per-point", type=click.IntRange(1), default=70, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--anchor-ranges", "aa_noise", type=click.FloatRange(min=0), default=None, metavar="SIGMA",
              help="Also write anchor_ranges.mcap: ma-style anchor-anchor reports (every pair) with noise SIGMA (m).")
@click.option("--anchor-ranges-bias", "aa_bias", type=float, default=0.05, show_default=True, metavar="M",
              help="Common bias of the anchor-anchor reports (m).")
@click.option("--anchor-ranges-rate", "aa_rate", type=click.FloatRange(min=0.1), default=10.0, show_default=True,
              metavar="HZ", help="Anchor-anchor reports per second (over --duration).")
@click.option("--start", "start_s", type=float, default=None, metavar="T",
              help="Time of the first epoch, Unix seconds [default: 1765584000, 2025-12-13 00:00 UTC]; e.g. to "
                   "put a calibration session before a walk.")
def command(out_dir: str, mode: SimMode, log_format: LogFormats, output: str | None, anchor_count: int, layout: Layout,
            room: tuple[float, float], anchor_height: float | None, tag_height: float | None, tag_count: int,
            rate: float, duration: float, speed: float, noise: str | None, sf_text: str | None,
            bias_text: str | None, no_errors: bool, nlos_rate: float, nlos_mean: float, dropout: float,
            epoch_loss: float, jitter: float, points: int, epochs_per_point: int, seed: int,
            start_s: float | None, aa_noise: float | None, aa_bias: float, aa_rate: float) -> None:
    """Write a simulated scenario with known truth.

    Ranges follow the paper's Eq. (2), (1 + dSF) r + B + noise, with Table 1's per-channel errors by
    default. Files written to DIR: site.json, walk.mcap / walk.csv (or calibration.*), truth.csv,
    path.csv (the walking loop as a reference path) and errors.json (the injected errors, in the
    calibration-table format, so `uwb localize --calibration DIR/errors.json` is the ideal calibration).

    \b
    Examples:
      uwb simulate -d demo
      uwb simulate -d cal --mode calibration --points 10 --epochs-per-point 70
      uwb simulate --anchors 4 --layout corners --nlos-rate 0.03 --seed 7 -o - --log-format csv
    """
    from uwbcli.simulate import Scenario, layout_anchors, simulate_calibration, simulate_walk

    anchors = layout_anchors(anchor_count, layout, room, anchor_height)
    if anchor_height is not None and tag_height is None:
        tag_height = 1.0
    if anchor_height is None and tag_height is not None:
        raise click.UsageError("--tag-height needs --anchor-height (a 3D site)")
    tags = [f"T{k}" for k in range(tag_count)]
    w, h = room
    scn = Scenario(anchors=anchors, tags=tags, rate_hz=rate, duration_s=duration, speed_mps=speed,
                   loop=(0.2 * w, 0.19 * h, 0.8 * w, 0.69 * h), nlos_rate=nlos_rate, nlos_mean_m=nlos_mean,
                   dropout_rate=dropout, epoch_loss_rate=epoch_loss, time_jitter_s=jitter,
                   tag_height=tag_height, seed=seed)
    if start_s is not None:
        if not math.isfinite(start_s):
            raise click.BadParameter(f"{start_s} is not a time", param_hint="--start")
        scn.t0 = start_s
    noise_list, sf_list, bias_list = (_floats(noise, "--noise"), _floats(sf_text, "--scale-factor-error"),
                                      _floats(bias_text, "--bias"))
    for values, name in ((noise_list, "--noise"), (sf_list, "--scale-factor-error"), (bias_list, "--bias")):
        if values is not None and len(values) not in (1, anchor_count):
            raise click.BadParameter(f"give 1 or {anchor_count} values, got {len(values)}", param_hint=name)
    if noise_list or sf_list or bias_list or no_errors:
        scn.override_errors(noise_list, sf_list, bias_list, no_errors)

    sim = simulate_walk(scn) if mode == "walk" else simulate_calibration(scn, points, epochs_per_point)
    if output is not None:
        sim.write_log(output, "csv" if log_format == "csv" else "mcap")
        log(f"uwb simulate: {len(sim.epochs)} epochs ({mode}, seed {seed}) -> {output}")
        return
    written = sim.write_files(out_dir, mode, log_format)
    if aa_noise is not None:
        written.append(_write_anchor_ranges(out_dir, scn, duration, aa_rate, aa_noise, aa_bias))
    log(f"uwb simulate: {len(sim.epochs)} epochs ({mode}) -> {out_dir}/: {', '.join(written)}")


def _write_anchor_ranges(out_dir: str, scn: "Scenario", duration: float, rate: float, noise: float,
                         bias: float) -> str:
    """anchor_ranges.mcap beside the walk: what `uwb survey` reads (the same time base as the walk)."""
    import os

    from uwbcli.io.anchor_ranges import write_anchor_ranges
    from uwbcli.survey.simulated import AnchorRangeErrors, simulate_anchor_ranges

    reports = simulate_anchor_ranges(scn.anchors, duration, rate, scn.t0, AnchorRangeErrors(noise, bias), scn.seed)
    write_anchor_ranges(reports, os.path.join(out_dir, "anchor_ranges.mcap"))
    return "anchor_ranges.mcap"
