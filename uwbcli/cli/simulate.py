"""`uwb simulate`: write a simulated site, range log and truth (the paper's scenario by default)."""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING, get_args

import click

from uwbcli.cli.common import (
    FRACTION,
    HEIGHT,
    MAX_RATE_HZ,
    MAX_SECONDS,
    SEED,
    check_simulated_epochs,
    finite,
    force_option,
    integer,
    log,
    mcap_compression_option,
    refuse_unless_mcap,
)
from uwbcli.cli.parsing import Command
from uwbcli.model.numbers import parse_finite
from uwbcli.simulate import SCENARIO_PRESETS, Layout, LogFormats, SimMode

# options that a preset (--scenario other than paper) fixes itself: giving one with it is a usage error
PRESET_FIXES = ("anchor_count", "layout", "room", "anchor_height", "anchor_height_step", "tag_height", "noise",
                "sf_text", "bias_text", "no_errors")


def _fields(values: tuple[str, ...], name: str, spec: str, minimum: int, maximum: int) -> list[list[str]]:
    """``A:B:C`` option values split on ':' (between ``minimum`` and ``maximum`` fields each)."""
    out = []
    for v in values:
        parts = [p.strip() for p in v.split(":")]
        if not minimum <= len(parts) <= maximum or not all(parts):
            raise click.BadParameter(f"expected {spec}, got {v!r}", param_hint=name)
        out.append(parts)
    return out


def _num(text: str, name: str) -> float:
    """A fault option's number: a finite decimal (``inf`` only where it means "to the end": the caller's
    default), no underscores."""
    from uwbcli.model.numbers import parse_finite

    try:
        return parse_finite(text, minimum=-MAX_SECONDS, maximum=MAX_SECONDS)
    except ValueError as err:
        raise click.BadParameter(str(err), param_hint=name) from None


# a fault's name in the scenario's errors (UwbError.field: simulate/scenario.py) -> the option that gave it
_FAULT_OPTIONS = {"near-zero ranges": "--near-zero", "spike burst": "--spike-burst", "stale ranges": "--stale",
                  "blocked anchor": "--blocked", "swapped anchors": "--swap", "misplaced anchor": "--misplace",
                  "gap": "--gap", "time jump": "--time-jump"}


@contextmanager
def _fault_options() -> Iterator[None]:
    """A fault option naming an anchor the site lacks, or with values the scenario refuses (a window that ends
    before it starts, an anchor swapped with itself or twice), is a usage error naming the option (exit 2), not
    the scenario's error (exit 1) naming its fault."""
    from uwbcli.errors import UwbError

    try:
        yield
    except UwbError as err:
        option = _FAULT_OPTIONS.get(err.field or "")
        if option is None:
            raise
        raise click.BadParameter(err.message, param_hint=option) from None


def faults_from_options(near_zero: tuple[str, ...], spike_burst: tuple[str, ...], blocked: tuple[str, ...],
                        blocked_excess: tuple[float, float], blocked_shape: str, gap: tuple[str, ...],
                        time_jump: tuple[str, ...], stale: tuple[str, ...] = (), swap: tuple[str, ...] = (),
                        misplace: tuple[str, ...] = ()) -> dict:
    """The fault options as Scenario fields."""
    from uwbcli.simulate import (
        BlockedAnchor,
        Gap,
        MisplacedAnchor,
        NearZeroRanges,
        SpikeBurst,
        StaleRange,
        SwappedAnchors,
        TimeJump,
    )

    out: dict = {}
    out["near_zero"] = [NearZeroRanges(p[0], _num(p[1], "--near-zero"),
                                       _num(p[2], "--near-zero") if len(p) > 2 else 0.07)
                        for p in _fields(near_zero, "--near-zero", "ANCHOR:SHARE[:VALUE]", 2, 3)]
    out["bursts"] = [SpikeBurst(p[0], _num(p[1], "--spike-burst"), _num(p[2], "--spike-burst"),
                                _num(p[3], "--spike-burst") if len(p) > 3 else 10.0)
                     for p in _fields(spike_burst, "--spike-burst", "ANCHOR:START:DURATION[:METRES]", 3, 4)]
    low, high = blocked_excess
    blocked_fields = _fields(blocked, "--blocked", "ANCHOR[:START:END]", 1, 3)
    if any(len(p) == 2 for p in blocked_fields):
        raise click.BadParameter("expected ANCHOR or ANCHOR:START:END", param_hint="--blocked")
    out["blocked"] = [BlockedAnchor(p[0], _num(p[1], "--blocked") if len(p) > 1 else 0.0,
                                    _num(p[2], "--blocked") if len(p) > 1 else math.inf, low, high,
                                    blocked_shape)  # type: ignore[arg-type]
                      for p in blocked_fields]
    out["gaps"] = [Gap(_num(p[0], "--gap"), _num(p[1], "--gap"))
                   for p in _fields(gap, "--gap", "START:DURATION", 2, 2)]
    out["time_jumps"] = [TimeJump(_num(p[0], "--time-jump"), _num(p[1], "--time-jump"))
                         for p in _fields(time_jump, "--time-jump", "AT:BACK", 2, 2)]
    out["stale"] = [StaleRange(p[0], _num(p[1], "--stale"), _num(p[2], "--stale"))
                    for p in _fields(stale, "--stale", "ANCHOR:START:DURATION", 3, 3)]
    out["swaps"] = [SwappedAnchors(*p) for p in _fields(tuple(v.replace(",", ":") for v in swap), "--swap",
                                                          "ANCHOR,ANCHOR", 2, 2)]
    out["misplaced"] = [MisplacedAnchor(p[0], _num(p[1], "--misplace"), _num(p[2], "--misplace"))
                        for p in _fields(tuple(v.replace(",", ":") for v in misplace), "--misplace", "ANCHOR:DX,DY",
                                         3, 3)]
    return out

if TYPE_CHECKING:
    from uwbcli.io.mcap_write_fast import Compression
    from uwbcli.simulate import Scenario


def _floats(text: str | None, name: str) -> list[float] | None:
    if text is None:
        return None
    try:
        return [parse_finite(v, minimum=-1e6, maximum=1e6) for v in text.split(",") if v.strip()]
    except ValueError:
        raise click.BadParameter(f"expected comma-separated numbers, got {text!r}", param_hint=name) from None


@click.command("simulate", cls=Command)
@click.option("--out-dir", "-d", default="sim", show_default=True, metavar="DIR",
              help="Folder for site.json, the log, truth.csv, path.csv and errors.json (files already there: "
                   "refused without --force).")
@click.option("--mode", type=click.Choice(get_args(SimMode)), default="walk", show_default=True,
              help="walk: the paper's walking test; calibration: reference-point sessions (section 4.1).")
@click.option("--log-format", type=click.Choice(get_args(LogFormats)), default="both", show_default=True)
@click.option("-o", "--output", default=None, metavar="LOG",
              help="Write only the range log here (- for stdout; format from --log-format, csv or mcap).")
@force_option("Replace the files already in DIR (or a recording or range log at -o LOG); refused otherwise.")
@mcap_compression_option
@click.option("--anchors", "anchor_count", type=integer(3, 64), default=3, show_default=True)
@click.option("--layout", type=click.Choice(get_args(Layout)), default="paper", show_default=True)
@click.option("--room", nargs=2, type=finite(0.1, 1e4), default=(10.0, 8.0), show_default=True, metavar="W H",
              help="Room size in metres (anchor layout and loop).")
@click.option("--anchor-height", type=HEIGHT, default=None, help="Give anchors z (m): a 3D site.")
@click.option("--anchor-height-step", type=finite(0.0, 100.0), default=0.3, show_default=True, metavar="D",
              help="With --anchor-height: the odd-numbered anchors D m lower (two levels).")
@click.option("--tag-height", type=HEIGHT, default=None, help="Tag height (m) with 3D anchors (default 1.0).")
@click.option("--tags", "tag_count", type=integer(1, 8), default=1, show_default=True)
@click.option("--rate", type=finite(0.1, MAX_RATE_HZ), default=10.0, show_default=True,
              help="Epochs per second per tag.")
@click.option("--duration", type=finite(0.1, MAX_SECONDS), default=60.0, show_default=True, help="Seconds (walk).")
@click.option("--speed", type=finite(0.0, 100.0), default=1.0, show_default=True, help="Walking speed, m/s.")
@click.option("--noise", default=None, metavar="S[,S...]", help="Ranging noise std per anchor (m); default Table 1.")
@click.option("--scale-factor-error", "sf_text", default=None, metavar="E[,E...]",
              help="Scale-factor error per anchor (tag T0); default Table 1 (0.00744,0.00829,0.05141).")
@click.option("--bias", "bias_text", default=None, metavar="B[,B...]",
              help="Bias per anchor in metres (tag T0); default Table 1 (0.25933,0.39504,0.57882).")
@click.option("--no-errors", is_flag=True, help="No scale-factor error or bias (noise only).")
@click.option("--nlos-rate", type=FRACTION, default=0.0, show_default=True,
              help="Share of ranges with a positive NLOS excess.")
@click.option("--nlos-mean", type=finite(0.0, 1e3), default=0.8, show_default=True, help="Mean NLOS excess (m).")
@click.option("--dropout", type=FRACTION, default=0.0, show_default=True,
              help="Share of single ranges missing.")
@click.option("--epoch-loss", type=FRACTION, default=0.0, show_default=True,
              help="Share of whole reports lost.")
@click.option("--jitter", type=finite(0.0, 10.0), default=0.002, show_default=True,
              help="Timestamp jitter std (s).")
@click.option("--points", type=integer(2, 200), default=10, show_default=True,
              help="Reference points (calibration).")
@click.option("--epochs-per-point", type=integer(1, 100_000), default=70, show_default=True)
@click.option("--seed", type=SEED, default=0, show_default=True)
@click.option("--anchor-ranges", "aa_noise", type=finite(0.0, 1e3), default=None, metavar="SIGMA",
              help="Also write anchor_ranges.mcap: ma-style anchor-anchor reports (every pair) with noise SIGMA (m).")
@click.option("--anchor-ranges-bias", "aa_bias", type=finite(-1e3, 1e3), default=0.05, show_default=True, metavar="M",
              help="Common bias of the anchor-anchor reports (m).")
@click.option("--anchor-ranges-rate", "aa_rate", type=finite(0.1, MAX_RATE_HZ), default=10.0, show_default=True,
              metavar="HZ", help="Anchor-anchor reports per second (over --duration).")
@click.option("--start", "start_s", type=finite(0.0, 1e10), default=None, metavar="T",
              help="Time of the first epoch, Unix seconds [default: 1765584000, 2025-12-13 00:00 UTC]; e.g. to "
                   "put a calibration session before a walk.")
@click.option("--scenario", "preset", type=click.Choice(list(SCENARIO_PRESETS)), default="paper", show_default=True,
              help="A named scenario: paper (the options above), high-anchors (issue 13's 3D case: 4 anchors "
                   "at z 3.6 m over a 6 x 6 m room, tag at 1.0 m, bias -0.3 m, noise 0.05 m, 0.3 % of A1's ranges "
                   "0.07 m, a 0.5 s +10 m burst on A2 at 30 s). Fault options add to a preset's faults.")
@click.option("--near-zero", multiple=True, metavar="ANCHOR:SHARE[:VALUE]",
              help="Walk faults (times in s from the start; repeatable): a share of ANCHOR's ranges replaced by "
                   "VALUE m [0.07].")
@click.option("--spike-burst", multiple=True, metavar="ANCHOR:START:DURATION[:METRES]",
              help="+METRES [10] on every ANCHOR range from START for DURATION s.")
@click.option("--blocked", multiple=True, metavar="ANCHOR[:START:END]",
              help="ANCHOR blocked (NLOS) over the whole run or START..END s: each range gets a positive excess "
                   "(--blocked-excess, --blocked-shape).")
@click.option("--blocked-excess", nargs=2, type=finite(0.0, 1e3), default=(1.0, 2.0), show_default=True,
              metavar="LOW HIGH", help="Excess of a blocked anchor's ranges (m).")
@click.option("--blocked-shape", type=click.Choice(["uniform", "exponential"]), default="uniform", show_default=True,
              help="uniform in LOW..HIGH, or LOW + an exponential of mean (HIGH - LOW) / 2.")
@click.option("--gap", multiple=True, metavar="START:DURATION", help="No epoch from START for DURATION s.")
@click.option("--time-jump", multiple=True, metavar="AT:BACK",
              help="From AT s on, every epoch's t is BACK s earlier (a spliced log: t jumps back).")
@click.option("--stale", multiple=True, metavar="ANCHOR:START:DURATION",
              help="ANCHOR's last range before START repeated, bit for bit, for DURATION s (a logger's stale value).")
@click.option("--swap", multiple=True, metavar="A,B", help="Anchors A and B's ranges exchanged in the log "
              "(as if their positions were swapped in the site).")
@click.option("--misplace", multiple=True, metavar="A:DX,DY", help="A mis-surveyed anchor: site.json has A moved "
              "by DX, DY m while the ranges are measured from its true position.")
@click.option("--static", "static_xy", nargs=2, type=HEIGHT, default=None, metavar="X Y",
              help="The tag stands still at X Y for the whole walk (a static session).")
@click.pass_context
def command(ctx: click.Context, out_dir: str, mode: SimMode, log_format: LogFormats, output: str | None,
            mcap_compression: Compression, anchor_count: int, layout: Layout,
            room: tuple[float, float], anchor_height: float | None, anchor_height_step: float,
            tag_height: float | None, tag_count: int,
            rate: float, duration: float, speed: float, noise: str | None, sf_text: str | None,
            bias_text: str | None, no_errors: bool, nlos_rate: float, nlos_mean: float, dropout: float,
            epoch_loss: float, jitter: float, points: int, epochs_per_point: int, seed: int,
            start_s: float | None, preset: str, near_zero: tuple[str, ...], spike_burst: tuple[str, ...],
            blocked: tuple[str, ...], blocked_excess: tuple[float, float], blocked_shape: str,
            gap: tuple[str, ...], time_jump: tuple[str, ...], stale: tuple[str, ...], swap: tuple[str, ...],
            misplace: tuple[str, ...], static_xy: tuple[float, float] | None,
            aa_noise: float | None, aa_bias: float, aa_rate: float, force: bool) -> None:
    """Write a simulated scenario with known truth.

    Ranges follow the paper's Eq. (2), (1 + dSF) r + B + noise, with Table 1's per-channel errors by
    default. Files written to DIR: site.json, walk.mcap / walk.csv (or calibration.*), truth.csv,
    path.csv (the walking loop as a reference path) and errors.json (the injected errors, in the
    calibration-table format, so `uwb localize --calibration DIR/errors.json` is the ideal calibration).
    A file already in DIR under one of these names (a site.json of yours, an earlier run's files) is never
    replaced without --force: simulate refuses before writing anything.

    \b
    Examples:
      uwb simulate -d demo
      uwb simulate -d cal --mode calibration --points 10 --epochs-per-point 70
      uwb simulate --anchors 4 --layout corners --nlos-rate 0.03 --seed 7 -o - --log-format csv
      uwb simulate -d high --scenario high-anchors
      uwb simulate -d blocked --anchors 4 --layout corners --static 5 4 --blocked A1
      uwb simulate -d faults --near-zero A0:0.01 --spike-burst A1:20:0.5 --gap 30:8 --time-jump 45:20

    Fault options (and --scenario high-anchors) change the walk only: a calibration session is never faulted.
    """
    from uwbcli.simulate import Scenario, layout_anchors, scenario_preset

    aa = (aa_noise, aa_bias, aa_rate) if aa_noise is not None else None  # anchor-anchor reports beside the walk
    if start_s is not None and not math.isfinite(start_s):
        raise click.BadParameter(f"{start_s} is not a time", param_hint="--start")
    check_simulated_epochs(duration, rate, tag_count)
    faults = faults_from_options(near_zero, spike_burst, blocked, blocked_excess, blocked_shape, gap, time_jump,
                                 stale, swap, misplace)
    if static_xy is not None:
        faults["static_xy"] = (float(static_xy[0]), float(static_xy[1]))
    if mode != "walk" and (preset != "paper" or any(faults.values())):
        raise click.UsageError("--scenario and the fault options simulate a walk (--mode walk)")
    if preset != "paper":
        given = [name for name in PRESET_FIXES
                 if ctx.get_parameter_source(name) not in (click.core.ParameterSource.DEFAULT, None)]
        if given:
            flag = "--" + {"anchor_count": "anchors", "sf_text": "scale-factor-error", "bias_text": "bias"}.get(
                given[0], given[0]).replace("_", "-")
            raise click.UsageError(f"{flag} cannot be combined with --scenario {preset} (the scenario fixes the "
                                   "anchors and the channel errors)")
        with _fault_options():
            scn = scenario_preset(preset, tags=[f"T{k}" for k in range(tag_count)], rate_hz=rate, duration_s=duration,
                                  speed_mps=speed, nlos_rate=nlos_rate, nlos_mean_m=nlos_mean, dropout_rate=dropout,
                                  epoch_loss_rate=epoch_loss, time_jitter_s=jitter, seed=seed,
                                  **({"t0": start_s} if start_s is not None else {}),
                                  **faults)
        _write(scn, mode, out_dir, log_format, output, seed, points, epochs_per_point, aa, mcap_compression, force)
        return

    if anchor_height is not None and anchor_height_step > anchor_height:
        raise click.BadParameter(f"{anchor_height_step} puts anchors below the floor (--anchor-height "
                                 f"{anchor_height})", param_hint="--anchor-height-step")
    anchors = layout_anchors(anchor_count, layout, room, anchor_height, anchor_height_step)
    if anchor_height is not None and tag_height is None:
        tag_height = 1.0
    if anchor_height is None and tag_height is not None:
        raise click.UsageError("--tag-height needs --anchor-height (a 3D site)")
    tags = [f"T{k}" for k in range(tag_count)]
    w, h = room
    with _fault_options():
        scn = Scenario(anchors=anchors, tags=tags, rate_hz=rate, duration_s=duration, speed_mps=speed,
                       loop=(0.2 * w, 0.19 * h, 0.8 * w, 0.69 * h), nlos_rate=nlos_rate, nlos_mean_m=nlos_mean,
                       dropout_rate=dropout, epoch_loss_rate=epoch_loss, time_jitter_s=jitter,
                       tag_height=tag_height, seed=seed, **faults)
    if start_s is not None:
        scn.t0 = start_s
    noise_list, sf_list, bias_list = (_floats(noise, "--noise"), _floats(sf_text, "--scale-factor-error"),
                                      _floats(bias_text, "--bias"))
    for values, name in ((noise_list, "--noise"), (sf_list, "--scale-factor-error"), (bias_list, "--bias")):
        if values is not None and len(values) not in (1, anchor_count):
            raise click.BadParameter(f"give 1 or {anchor_count} values, got {len(values)}", param_hint=name)
    if noise_list or sf_list or bias_list or no_errors:
        scn.override_errors(noise_list, sf_list, bias_list, no_errors)
    _write(scn, mode, out_dir, log_format, output, seed, points, epochs_per_point, aa, mcap_compression, force)


def _write(scn: Scenario, mode: SimMode, out_dir: str, log_format: LogFormats, output: str | None, seed: int,
           points: int, epochs_per_point: int, anchor_ranges: tuple[float, float, float] | None = None,
           compression: Compression = "zstd", force: bool = False) -> None:
    from uwbcli.simulate import simulate_calibration, simulate_walk
    from uwbcli.simulate.files import refuse_existing_files, simulated_file_names

    writes_mcap = log_format != "csv" or (anchor_ranges is not None and output is None)
    refuse_unless_mcap("mcap" if writes_mcap else "csv", "mcap_compression", hint="--log-format mcap or both")
    if output is None:  # nothing in DIR is replaced by accident (the user's site.json, a recording)
        refuse_existing_files(out_dir, simulated_file_names(mode, log_format, anchor_ranges is not None), force)

    sim = simulate_walk(scn) if mode == "walk" else simulate_calibration(scn, points, epochs_per_point)
    if output is not None:
        sim.write_log(output, "csv" if log_format == "csv" else "mcap", compression)
        log(f"uwb simulate: {len(sim.epochs)} epochs ({mode}, seed {seed}) -> {output}")
        return
    written = sim.write_files(out_dir, mode, log_format, compression)
    if anchor_ranges is not None:
        noise, bias, rate = anchor_ranges
        written.append(_write_anchor_ranges(out_dir, scn, scn.duration_s, rate, noise, bias, compression))
    log(f"uwb simulate: {len(sim.epochs)} epochs ({mode}) -> {out_dir}/: {', '.join(written)}")


def _write_anchor_ranges(out_dir: str, scn: Scenario, duration: float, rate: float, noise: float,
                         bias: float, compression: Compression = "zstd") -> str:
    """anchor_ranges.mcap beside the walk: what `uwb survey` reads (the same time base as the walk)."""
    import os

    from uwbcli.io.anchor_ranges import write_anchor_ranges
    from uwbcli.simulate.files import ANCHOR_RANGES_FILE
    from uwbcli.survey.simulated import AnchorRangeErrors, simulate_anchor_ranges

    reports = simulate_anchor_ranges(scn.anchors, duration, rate, scn.t0, AnchorRangeErrors(noise, bias), scn.seed)
    write_anchor_ranges(reports, os.path.join(out_dir, ANCHOR_RANGES_FILE), compression)
    return ANCHOR_RANGES_FILE
