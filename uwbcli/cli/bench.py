"""`uwb bench`: every method on a log (or on simulated runs): accuracy against truth, time per epoch, plots."""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import click

from uwbcli.cli.common import (
    FRACTION,
    HEIGHT,
    INTEGRITY_KEYS,
    MAX_RATE_HZ,
    MAX_SECONDS,
    SEED,
    SIGMA,
    check_simulated_epochs,
    finite,
    gate_option,
    integer,
    integrity_limits,
    integrity_options,
    log,
    robust_loss_value,
    robust_option,
    warn,
)

if TYPE_CHECKING:
    from uwbcli.algorithms.base import Tuning
    from uwbcli.bench.result import BenchResult
    from uwbcli.simulate import Scenario


def _methods(text: str) -> list[str]:
    from uwbcli.algorithms import METHOD_NAMES

    if text.strip().lower() == "all":
        return list(METHOD_NAMES)
    names = [n.strip().lower() for n in text.split(",") if n.strip()]
    for n in names:
        if n not in METHOD_NAMES:
            raise click.BadParameter(f"unknown method {n!r} (known: {', '.join(METHOD_NAMES)}, all)",
                                     param_hint="--algo")
    if not names:
        raise click.BadParameter("names no method", param_hint="--algo")
    return list(dict.fromkeys(names))


def _gates(values: tuple[str, ...]) -> list[tuple[str, float]]:
    from uwbcli.bench.stats import parse_gate

    out = []
    for v in values:
        try:
            out.append(parse_gate(v))
        except ValueError as err:
            raise click.BadParameter(str(err), param_hint="--fail-above") from None
    return out


def _print_table(headers: list[str], rows: list[list[str]], title: str, caption: str, to_stderr: bool) -> None:
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    table = Table(title=escape(title), title_justify="left", caption=escape(caption), caption_justify="left")
    for i, h in enumerate(headers):
        table.add_column(escape(h), justify="left" if i == 0 else "right", no_wrap=i == 0)
    for r in rows:
        table.add_row(*map(escape, r))
    Console(stderr=to_stderr, highlight=False, soft_wrap=False, width=200 if not sys.stdout.isatty() else None
            ).print(table)


def _emit(headers: list[str], rows: list[list[str]], title: str, caption: str, table_to_stderr: bool,
          json_path: str | None, to_json: Callable[[], Any], markdown_path: str | None,
          to_markdown: Callable[[], str]) -> None:
    """The table (stdout, or stderr when a report takes stdout), then the JSON and markdown reports asked for."""
    _print_table(headers, rows, title, caption, table_to_stderr)
    if json_path:
        from uwbcli.io.provenance import with_metadata

        _write_text(json_path, json.dumps(with_metadata(to_json()), indent=2) + "\n")
    if markdown_path:
        _write_text(markdown_path, to_markdown())


def _write_text(path: str, text: str) -> None:
    from uwbcli.io.streams import open_text_output

    with open_text_output(path) as out:
        out.write(text)


@click.command("bench", epilog="""\b
Examples:
  uwb bench walk.mcap --site site.json --truth truth.csv
  uwb bench walk.csv --site site.json --path path.csv --algo ils,dsrm,ckf-c --plot figs/
  uwb bench lias.csv --site site.json --truth truth.csv --tag-height 0.97 --json report.json
  uwb bench calib.csv --site site.json                 # scored at the labelled reference points
  uwb bench --simulate --monte-carlo 20 --json -       # 20 seeds of the paper's scenario
  uwb bench walk.csv --site site.json --truth truth.csv --fail-above rmse_m=0.5   # exit 3 if worse
  uwb bench walk.csv --site site.json --truth truth.csv --fail-above max_ok_error_m=1  # an ok fix 1 m off
\b
The table goes to stdout, or to stderr when --json - or --markdown - takes stdout.
Exit codes: 0 ok, 1 bad input, 2 usage error, 3 a --fail-above gate tripped. See docs/bench.md.""")
@click.argument("log_path", metavar="[LOG]", required=False)
@click.option("--site", "site_path", metavar="SITE.json", help="Site file (required with LOG).")
@click.option("--truth", "truth_path", metavar="TRUTH.csv", help="Trajectory t,x,y[,z] or t,tag,x,y[,z].")
@click.option("--path", "path_path", metavar="PATH.csv", help="Reference path x,y: error = distance to it.")
@click.option("--max-gap", type=finite(0.0, MAX_SECONDS), default=None, metavar="S",
              help="Truth samples must lie within S seconds on both sides of an estimate "
                   "[default: max(0.5 s, 5 x the truth's median step)].")
@click.option("--algo", "algo", default="all", show_default=True, metavar="LIST|all",
              help="Comma-separated methods (see `uwb methods`).")
@click.option("--calibration", "calibration_path", metavar="CAL.json", help="Compensate ranges with Eq. 5 first.")
@click.option("--channel-truth", "channel_truth_path", metavar="CAL.json",
              help="The channels' true errors (a calibration table: uwb simulate's errors.json, or a reference-point "
                   "calibration): methods that estimate every channel (selfcal) get channel_bias_max_m and "
                   "channel_scale_max. A simulated bench uses its injected errors.")
@click.option("--tag-height", type=HEIGHT, default=None, metavar="M", help="Tag height (m) for 3D anchors.")
@click.option("--range-sigma", type=SIGMA, default=None, metavar="M",
              help="Ranging noise sigma of the methods and of the Cramer-Rao bound [default: 0.1].")
@click.option("--json", "json_path", metavar="OUT", help="Write the JSON report (- for stdout).")
@click.option("--markdown", "markdown_path", metavar="OUT", help="Write a markdown report (- for stdout).")
@click.option("--plot", "plot_dir", metavar="DIR", help="Write PNG figures to DIR (needs matplotlib).")
@click.option("--mcap", "mcap_path", metavar="OUT.mcap",
              help="Write every method's track and the truth as one MCAP for Foxglove (docs/foxglove.md).")
@click.option("--repeat", type=integer(1, 1000), default=3, show_default=True,
              help="Timed runs per method (the median is reported).")
@click.option("--simulate", is_flag=True, help="Bench the simulated paper scenario instead of a LOG.")
@click.option("--monte-carlo", "runs", type=integer(1, 10_000), default=None, metavar="N",
              help="With --simulate (implied): N seeds, mean/std/min/max of every figure.")
@click.option("--seed", type=SEED, default=0, show_default=True, help="Simulation: the first seed.")
@click.option("--duration", type=finite(0.0, MAX_SECONDS, lo_open=True), default=60.0, show_default=True,
              help="Simulation: seconds (duration x rate at most 2,000,000 epochs).")
@click.option("--rate", type=finite(0.0, MAX_RATE_HZ, lo_open=True), default=10.0, show_default=True,
              help="Simulation: epochs per second.")
@click.option("--noise", type=SIGMA, default=None, metavar="M",
              help="Simulation: ranging noise of every channel [default: Table 1's].")
@click.option("--nlos-rate", type=FRACTION, default=0.0, show_default=True,
              help="Simulation: share of ranges with an NLOS excess.")
@click.option("--scenario", "preset", type=click.Choice(["paper", "high-anchors"]), default="paper", show_default=True,
              help="Simulation: the named scenario of `uwb simulate --scenario` (high-anchors: issue 13's 3D case).")
@click.option("--fail-above", "fail_above", multiple=True, metavar="METRIC=VALUE",
              help="Exit 3 if a method's METRIC (e.g. rmse_m, p95_m) exceeds VALUE; repeatable.")
@click.option("--score", "scoring", type=click.Choice(["ok", "all"]), default="ok", show_default=True,
              help="Which fixes the error figures and the bound are over: those with status ok (what a script "
                   "keeping status == ok keeps), or every fix whatever its status.")
@click.option("--smooth", is_flag=True,
              help="Also score every filter RTS-smoothed over the whole log: a row <name>+rts (e.g. ckf-c+rts).")
@gate_option
@robust_option
@integrity_options
def command(log_path: str | None, site_path: str | None, truth_path: str | None, path_path: str | None,
            max_gap: float | None, algo: str, calibration_path: str | None, channel_truth_path: str | None,
            tag_height: float | None, range_sigma: float | None, json_path: str | None, markdown_path: str | None,
            plot_dir: str | None, mcap_path: str | None,
            repeat: int, simulate: bool, runs: int | None, seed: int, duration: float, rate: float,
            noise: float | None, nlos_rate: float, preset: str, fail_above: tuple[str, ...], scoring: str, smooth: bool,
            gate: float | None, robust: str | None, **integrity: float) -> int:
    """Run methods on LOG and score them: RMSE, mean, median, p95, max, CEP50/95, fix share, time per epoch
    and the Cramer-Rao bound, against a truth trajectory, a reference path, or the labelled reference points.

    LOG is a range log (MCAP or CSV). Without LOG, --simulate / --monte-carlo N bench the paper's scenario
    (uwbcli.simulate) regenerated with N seeds.
    """
    methods = _methods(algo)
    gates = _gates(fail_above)
    on_stdout = [name for name, path in (("--json", json_path), ("--markdown", markdown_path),
                                         ("--mcap", mcap_path)) if path == "-"]
    if len(on_stdout) > 1:
        raise click.UsageError(f"{on_stdout[0]} - and {on_stdout[1]} - cannot both take stdout")
    simulated = simulate or runs is not None
    if simulated and log_path:
        raise click.UsageError("--simulate/--monte-carlo regenerate the log: drop LOG (or drop the option)")
    if not simulated and not log_path:
        raise click.UsageError("give a LOG (or --simulate / --monte-carlo N)")
    if truth_path and path_path:
        raise click.UsageError("give --truth or --path, not both")
    if simulated and (truth_path or path_path or site_path or calibration_path or channel_truth_path):
        raise click.UsageError("a simulated bench uses the simulation's own site and truth: drop "
                               "--site/--truth/--path/--calibration/--channel-truth")
    if not simulated and not site_path:
        raise click.UsageError("Missing option '--site'.")
    if simulated:
        check_simulated_epochs(duration, rate)
    if (runs or 1) > 1 and plot_dir:
        raise click.UsageError("--plot draws one run: use it without --monte-carlo (or --monte-carlo 1)")
    table_to_stderr = "-" in (json_path, markdown_path, mcap_path)
    from uwbcli.io.streams import refuse_input_as_output

    inputs = [log_path, site_path, truth_path, path_path, calibration_path, channel_truth_path]
    refuse_input_as_output(json_path, inputs, what="--json")
    refuse_input_as_output(markdown_path, inputs, what="--markdown")
    refuse_input_as_output(mcap_path, inputs, what="--mcap")
    if mcap_path and (runs or 1) > 1:
        raise click.UsageError("--mcap writes one run: use it without --monte-carlo (or --monte-carlo 1)")

    from uwbcli.algorithms.base import Tuning
    from uwbcli.localize import can_smooth

    tuning = Tuning(gate_sigma=gate, robust_loss=robust_loss_value(robust),
                    integrity=integrity_limits(**{k: integrity[k] for k in INTEGRITY_KEYS}))
    if range_sigma is not None:
        tuning = tuning.replace(range_sigma_m=range_sigma)
    if smooth and not any(can_smooth(m) for m in methods):
        warn("--smooth: none of the methods is a filter; no +rts row")
    if simulated and (runs or 1) > 1:
        return _monte_carlo(methods, gates, tuning, runs or 1, seed, duration, rate, noise, nlos_rate, repeat,
                            json_path, markdown_path, table_to_stderr, smooth, preset, scoring)
    result = _single(log_path, site_path, truth_path, path_path, max_gap, methods, calibration_path,
                     channel_truth_path, tag_height, tuning, repeat, seed, duration, rate, noise, nlos_rate, smooth,
                     preset, scoring)
    if mcap_path:
        from uwbcli.bench.mcap import write_bench_mcap
        from uwbcli.io.streams import open_binary_output

        with open_binary_output(mcap_path) as stream:
            write_bench_mcap(result, stream)
        log(f"uwb bench: wrote {mcap_path if mcap_path != '-' else '<stdout>'}")
    return _finish(result, gates, json_path, markdown_path, plot_dir, table_to_stderr)


def _scenario(seed: int, duration: float, rate: float, noise: float | None, nlos_rate: float,
              preset: str = "paper") -> Scenario:
    from uwbcli.simulate import scenario_preset

    return scenario_preset(preset, seed=seed, duration_s=duration, rate_hz=rate, noise_std_m=noise,
                           nlos_rate=nlos_rate)


def _single(log_path: str | None, site_path: str | None, truth_path: str | None, path_path: str | None,
            max_gap: float | None, methods: list[str], calibration_path: str | None,
            channel_truth_path: str | None, tag_height: float | None, tuning: Tuning, repeat: int, seed: int,
            duration: float, rate: float, noise: float | None, nlos_rate: float,
            smooth: bool = False, preset: str = "paper", scoring: str = "ok") -> BenchResult:
    from uwbcli.bench.runner import run_bench
    from uwbcli.bench.truth_match import TruthSpec

    progress = lambda line: log(f"uwb bench: {line}")  # noqa: E731
    if log_path is None:  # one simulated run, scored against its own truth
        from uwbcli.bench.montecarlo import bench_simulation

        return bench_simulation(_scenario(seed, duration, rate, noise, nlos_rate, preset), seed, methods,
                                log=f"simulated {preset} scenario (seed {seed})", tolerance_s=max_gap, tuning=tuning,
                                repeat=repeat, progress=progress, smooth=smooth,
                                scoring=scoring)  # type: ignore[arg-type]

    from uwbcli.io.calibration_file import read_calibration
    from uwbcli.io.rangelog import RangeLogInfo, load_range_table
    from uwbcli.io.site import read_site
    from uwbcli.io.truth import read_path_csv, read_truth_csv

    site = read_site(site_path)  # type: ignore[arg-type]
    calibration = read_calibration(calibration_path) if calibration_path else None
    if truth_path:
        spec = TruthSpec(trajectory=read_truth_csv(truth_path), tolerance_s=max_gap)
    elif path_path:
        spec = TruthSpec(path=read_path_csv(path_path), path_source=path_path)
    else:
        spec = TruthSpec()
    if channel_truth_path:
        spec.channels = read_calibration(channel_truth_path)
    infos: list[RangeLogInfo] = []
    table = load_range_table(log_path, infos=infos)
    for line in infos[0].warnings():  # damaged or cut-short MCAP
        warn(line)
    return run_bench(table, site, spec, methods, log=log_path, site_name=site_path or "", tuning=tuning,
                     calibration=calibration, calibration_name=calibration_path, tag_height=tag_height,
                     repeat=repeat, progress=progress, smooth=smooth, scoring=scoring)  # type: ignore[arg-type]


def _finish(result: BenchResult, gates: list[tuple[str, float]], json_path: str | None, markdown_path: str | None,
            plot_dir: str | None, table_to_stderr: bool) -> int:
    from uwbcli.bench import report

    for w in result.warnings:
        warn(w)
    t = result.truth
    tol = f" (truth within {t.tolerance_s:.3g} s)" if t.tolerance_s is not None else ""
    headers, rows = report.table_rows(result)
    _emit(headers, rows, f"uwb bench {result.log}", _caption(result, tol), table_to_stderr,
          json_path, lambda: report.to_json(result), markdown_path, lambda: report.to_markdown(result))
    if plot_dir:
        from uwbcli.bench.plots import write_all

        for path in write_all(result, plot_dir):
            log(f"uwb bench: wrote {path}")
    return _gate(report.gate_failures(result, gates))


def _caption(result: BenchResult, tol: str) -> str:
    """The table's footnote: what was scored, how the bound was averaged, the fixes without a finite bound."""
    from uwbcli.bench.stats import Stat

    t = result.truth
    which = "the fixes with status ok" if result.scoring == "ok" else "every fix (any status)"
    undefined = [(m.name, int(m.stats.get(Stat.CRLB_UNDEFINED.value, 0))) for m in result.ranked()]
    undefined = [(n, k) for n, k in undefined if k]
    note = ("; no finite bound at " + ", ".join(f"{k} ({n})" for n, k in undefined) + " scored fix(es)"
            if undefined else "")
    return (f"{t.matched} of {t.epochs} epochs matched to the {t.kind}{tol}; figures over {which}; us/epoch: "
            f"median of {result.repeat} run(s); CRLB: each method's own bound (crlb_model in the JSON), RMS over "
            f"the same fixes, range sigma {result.range_sigma_m:g} m{note}")


def _gate(failures: list[str]) -> int:
    for f in failures:
        click.echo(f"uwb: fail-above: {f}", err=True)
    return 3 if failures else 0


def _monte_carlo(methods: list[str], gates: list[tuple[str, float]], tuning: Tuning, runs: int, seed: int,
                 duration: float, rate: float, noise: float | None, nlos_rate: float, repeat: int,
                 json_path: str | None, markdown_path: str | None, table_to_stderr: bool, smooth: bool = False,
                 preset: str = "paper", scoring: str = "ok") -> int:
    from uwbcli.bench import report
    from uwbcli.bench.montecarlo import run_monte_carlo

    info = {"name": f"{preset} scenario (uwbcli.simulate)", "duration_s": duration, "rate_hz": rate,
            "noise_std_m": noise, "nlos_rate": nlos_rate}
    seeds = list(range(seed, seed + runs))
    result = run_monte_carlo(lambda s: _scenario(s, duration, rate, noise, nlos_rate, preset), seeds, methods,
                             tuning=tuning, repeat=repeat, scenario_info=info,
                             progress=lambda line: log(f"uwb bench: {line}"), smooth=smooth,
                             scoring=scoring)  # type: ignore[arg-type]
    for w in result.warnings:
        warn(w)
    headers, rows = report.mc_table_rows(result)
    _emit(headers, rows, f"uwb bench: Monte Carlo, {runs} simulated runs",
          f"the paper scenario, seeds {seeds[0]}..{seeds[-1]}; each figure: mean ± std [min, max] over the runs",
          table_to_stderr, json_path, lambda: report.mc_to_json(result), markdown_path,
          lambda: report.mc_to_markdown(result))
    return _gate(report.mc_gate_failures(result, gates))
