"""`uwb bench`: every method on a log (or on simulated runs): accuracy against truth, time per epoch, plots."""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import click

from uwbcli.bench import MAX_GAP_S, MAX_REPEAT
from uwbcli.cli.bench_output import caption, emit, gate, point_table, warn_all, write_plots
from uwbcli.cli.common import (
    FRACTION,
    HEIGHT,
    INTEGRITY_KEYS,
    MAX_RATE_HZ,
    MAX_SECONDS,
    SEED,
    SIGMA,
    channel_sigma_option,
    check_simulated_epochs,
    dask_option,
    finite,
    gate_option,
    integer,
    integrity_limits,
    integrity_options,
    jobs_option,
    log,
    mcap_compression_option,
    point_from_filename_option,
    refuse_unless_mcap,
    robust_loss_value,
    robust_option,
    warn,
    warn_calibration_site,
    workers_of,
)
from uwbcli.cli.parsing import Command
from uwbcli.cli.ros_options import ros_read_options
from uwbcli.cli.tables import table_option

if TYPE_CHECKING:
    import re

    from uwbcli.algorithms.base import Tuning
    from uwbcli.bench.result import BenchResult
    from uwbcli.io.mcap_write_fast import Compression
    from uwbcli.parallel import Workers
    from uwbcli.simulate import Scenario


def _methods(text: str) -> list[str]:
    from uwbcli.bench.files import method_names
    from uwbcli.errors import UwbError

    try:
        return list(method_names(text))
    except UwbError as err:
        raise click.BadParameter(err.message, param_hint="--algo") from None


def _gates(values: tuple[str, ...]) -> list[tuple[str, float]]:
    from uwbcli.bench.stats import parse_gate

    out = []
    for v in values:
        try:
            out.append(parse_gate(v))
        except ValueError as err:
            raise click.BadParameter(str(err), param_hint="--fail-above") from None
    return out


@click.command("bench", cls=Command, epilog="""\b
Examples:
  uwb bench walk.mcap --site site.json --truth truth.csv
  uwb bench walk.csv --site site.json --path path.csv --algo ils,dsrm,ckf-c --plot figs/
  uwb bench lias.csv --site site.json --truth truth.csv --tag-height 0.97 --json report.json
  uwb bench calib.csv --site site.json                 # scored at the labelled reference points
  uwb bench --simulate --monte-carlo 20 --json -       # 20 seeds of the paper's scenario
  uwb bench walk.csv --site site.json --truth truth.csv --fail-above rmse_m=0.5   # exit 3 if worse
  uwb bench walk.csv --site site.json --truth truth.csv --fail-above max_ok_error_m=1  # an ok fix 1 m off
  uwb bench 'static/p*.csv' --site site.json --point-from-filename '(P\\d+)' --jobs 4 --json all.json
\b
The table goes to stdout, or to stderr when --json - or --markdown - takes stdout.
Exit codes: 0 ok, 1 bad input, 2 usage error, 3 a --fail-above gate tripped. See docs/bench.md.""")
@click.argument("log_paths", metavar="[LOG]...", nargs=-1)
@click.option("--site", "site_path", metavar="SITE.json", help="Site file (required with LOG).")
@click.option("--truth", "truth_path", metavar="TRUTH.csv", help="Trajectory t,x,y[,z] or t,tag,x,y[,z].")
@click.option("--path", "path_path", metavar="PATH.csv", help="Reference path x,y: error = distance to it.")
@click.option("--max-gap", type=finite(0.0, MAX_GAP_S), default=None, metavar="S",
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
@channel_sigma_option
@click.option("--json", "json_path", metavar="OUT", help="Write the JSON report (- for stdout).")
@click.option("--markdown", "markdown_path", metavar="OUT", help="Write a markdown report (- for stdout).")
@click.option("--plot", "plot_dir", metavar="DIR",
              help="Write the figures to DIR (needs matplotlib): tracks, biases, error_cdf, error_time, "
                   "time_per_epoch.")
@click.option("--plot-format", type=click.Choice(["png", "svg", "pdf"]), default="png", show_default=True,
              help="The figures' file format (with --plot).")
@click.option("--dpi", type=integer(20, 1200), default=100, show_default=True,
              help="Resolution of PNG figures (with --plot).")
@click.option("--mcap", "mcap_path", metavar="OUT.mcap",
              help="Write every method's track and the truth as one MCAP for Foxglove (docs/foxglove.md).")
@mcap_compression_option
@click.option("--repeat", type=integer(1, MAX_REPEAT), default=3, show_default=True,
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
@click.option("-q", "--quiet", is_flag=True, help="No progress (bar on a terminal, a line per method elsewhere).")
@table_option("stdout, or stderr when a report takes stdout")
@gate_option
@robust_option
@integrity_options
@ros_read_options
@point_from_filename_option
@jobs_option
@dask_option
def command(log_paths: tuple[str, ...], site_path: str | None, truth_path: str | None, path_path: str | None,
            max_gap: float | None, algo: str, calibration_path: str | None, channel_truth_path: str | None,
            tag_height: float | None, range_sigma: float | None, channel_sigma: tuple[float, float] | None,
            json_path: str | None, markdown_path: str | None,
            plot_dir: str | None, plot_format: str, dpi: int, mcap_path: str | None, mcap_compression: Compression,
            repeat: int, simulate: bool, runs: int | None, seed: int, duration: float, rate: float,
            noise: float | None, nlos_rate: float, preset: str, fail_above: tuple[str, ...], scoring: str, smooth: bool,
            quiet: bool, table_style: str, gate: float | None, robust: str | None,
            point_regex: re.Pattern[str] | None, jobs: int, dask_address: str | None, **integrity: Any) -> int:
    """Run methods on LOG and score them: RMSE, mean, median, p95, max, CEP50/95, fix share, time per epoch
    and the Cramer-Rao bound, against a truth trajectory, a reference path, or the labelled reference points.

    LOG is a range log (MCAP or CSV). Without LOG, --simulate / --monte-carlo N bench the paper's scenario
    (uwbcli.simulate) regenerated with N seeds. Scored at the reference points (static logs), every method
    also gets each point's mean-position error.

    Several LOGs (or quoted globs) give one combined report: the pooled figures (every file's scored fixes
    together), a row per file, the per-point mean-position errors; --json writes format uwb-bench-files/1,
    --plot DIR each log's figures to DIR/<log name>/. --point-from-filename labels each file's epochs with
    the point its name names. --jobs N runs the logs (or the Monte-Carlo runs) in N processes, --dask ADDRESS
    on a Dask cluster; only the timings (us/epoch) differ from a sequential run. A bad LOG among several is one
    error line naming it; the report pools the others (its logs list names them) and the exit code is 1.
    """
    from uwbcli.io.many import expand_inputs
    from uwbcli.io.streams import refuse_shared_output

    inputs = expand_inputs(log_paths)
    log_path = inputs[0] if inputs else None
    methods = _methods(algo)
    gates = _gates(fail_above)
    reports = {"--json": json_path, "--markdown": markdown_path, "--mcap": mcap_path}
    table = {} if "-" in reports.values() else {"the table": "-"}  # on stdout unless a report is (then on stderr)
    refuse_shared_output(table | reports)  # two on stdout (`-`, /dev/stdout), in one file (`--markdown r.md > r.md`)
    refuse_unless_mcap("mcap" if mcap_path else None, "mcap_compression", hint="--mcap OUT.mcap")
    simulated = simulate or runs is not None
    if simulated and inputs:
        raise click.UsageError("--simulate/--monte-carlo regenerate the log: drop LOG (or drop the option)")
    if not simulated and not log_path:
        raise click.UsageError("give a LOG (or --simulate / --monte-carlo N)")
    if not simulated:  # (a simulated bench has its own truth: --max-gap is its tolerance)
        from uwbcli.bench.files import check_truth_choice

        check_truth_choice(truth_path, path_path, max_gap)
    if simulated and (truth_path or path_path or site_path or calibration_path or channel_truth_path):
        raise click.UsageError("a simulated bench uses the simulation's own site and truth: drop "
                               "--site/--truth/--path/--calibration/--channel-truth")
    if not simulated and not site_path:
        raise click.UsageError("Missing option '--site'.")
    if simulated:
        check_simulated_epochs(duration, rate)
    if point_regex is not None and (simulated or truth_path or path_path):
        raise click.UsageError("--point-from-filename scores static logs at their reference points: drop "
                               "--truth/--path/--simulate")
    if (runs or 1) > 1 and plot_dir:
        raise click.UsageError("--plot draws one run: use it without --monte-carlo (or --monte-carlo 1)")
    table_to_stderr = "-" in (json_path, markdown_path, mcap_path)
    from uwbcli.io.streams import refuse_input_as_output

    named = [*inputs, site_path, truth_path, path_path, calibration_path, channel_truth_path]
    refuse_input_as_output(json_path, named, what="--json")
    refuse_input_as_output(markdown_path, named, what="--markdown")
    refuse_input_as_output(mcap_path, named, what="--mcap")
    refuse_input_as_output("-", named)  # the table (or a report) on stdout, appended to an input by `>>`
    if plot_dir and os.path.exists(plot_dir) and not os.path.isdir(plot_dir):  # found before the methods run
        raise click.UsageError(f"--plot {plot_dir}: is a file; --plot takes a folder for the figures")
    many = bool(inputs) and (len(inputs) > 1 or inputs != list(log_paths))  # several logs, or a pattern
    if plot_dir:  # a figure's file that is an input, a recording or a range log: refused now, not after the work
        _refuse_figures_over(plot_dir, plot_format, inputs if many else [], named)
    if mcap_path and (runs or 1) > 1:
        raise click.UsageError("--mcap writes one run: use it without --monte-carlo (or --monte-carlo 1)")

    from uwbcli.algorithms.base import Tuning
    from uwbcli.bench.files import bench_job
    from uwbcli.localize import can_smooth, method_class

    tuning = Tuning(gate_sigma=gate, robust_loss=robust_loss_value(robust),
                    integrity=integrity_limits(**{k: integrity[k] for k in INTEGRITY_KEYS}),
                    channel_sigma=channel_sigma)
    if range_sigma is not None:
        tuning = tuning.replace(range_sigma_m=range_sigma)
    if smooth and not any(can_smooth(m) for m in methods):
        warn("--smooth: none of the methods is a filter; no +rts row")
    if gate is not None and not any(method_class(m).family == "filter" for m in methods):  # as localize warns
        warn(f"--gate: none of {', '.join(methods)} is a filter; the results are the same without it")
    workers = workers_of(jobs, dask_address)
    if simulated and (runs or 1) > 1:
        return _monte_carlo(methods, gates, tuning, runs or 1, seed, duration, rate, noise, nlos_rate, repeat,
                            json_path, markdown_path, table_to_stderr, smooth, preset, scoring, table_style, quiet,
                            workers)
    plot = (plot_dir, plot_format, dpi)
    job = None if simulated else bench_job(  # the files read once (a bad one is one error, stdin read once)
        site_path or "", methods, tuning, truth_path, path_path, max_gap, calibration_path, channel_truth_path,
        tag_height, repeat, smooth, scoring)  # type: ignore[arg-type]
    if job is not None:
        warn_calibration_site(job.calibration, site_path)
    if job is not None and many:
        if mcap_path:
            raise click.UsageError("--mcap writes one log's tracks: give one LOG")
        from uwbcli.cli.bench_output import bench_many

        return bench_many(inputs, job, point_regex, workers, gates, json_path, markdown_path, plot, table_to_stderr,
                          table_style)
    from uwbcli.cli.progress import ProgressBar

    with ProgressBar("uwb bench", quiet) as bar:
        if job is not None:
            from uwbcli.bench.files import bench_log
            from uwbcli.io.many import point_from_filename

            point = point_from_filename(point_regex, inputs[0]) if point_regex is not None else None
            result, _ = bench_log(inputs[0], job, point, progress=bar.update, on_read=warn_all)  # damaged MCAP
        else:
            result = _single(seed, duration, rate, noise, nlos_rate, methods, max_gap, tuning, repeat, smooth, preset,
                             scoring, bar.update)
    if mcap_path:
        from uwbcli.bench.mcap import write_bench_mcap
        from uwbcli.io.streams import open_binary_output

        with open_binary_output(mcap_path) as stream:
            write_bench_mcap(result, stream, mcap_compression)
        log(f"uwb bench: wrote {mcap_path if mcap_path != '-' else '<stdout>'}")
    return _finish(result, gates, json_path, markdown_path, plot, table_to_stderr, table_style)


def _scenario(seed: int, duration: float, rate: float, noise: float | None, nlos_rate: float,
              preset: str = "paper") -> Scenario:
    from uwbcli.simulate import scenario_preset

    return scenario_preset(preset, seed=seed, duration_s=duration, rate_hz=rate, noise_std_m=noise,
                           nlos_rate=nlos_rate)


def _refuse_figures_over(plot_dir: str, fmt: str, logs: list[str], named: list[str | None]) -> None:
    """Each figure ``--plot`` may write (``DIR/<name>.<fmt>``, with several ``logs`` ``DIR/<log name>/...``) that
    exists already passes the output checks every output does (:func:`refuse_input_as_output`): a truth file
    named ``tracks.png`` in DIR was replaced by the figure."""
    from uwbcli.bench.plots import FIGURE_NAMES, figure_path
    from uwbcli.io.many import unique_names
    from uwbcli.io.streams import refuse_input_as_output

    for folder in unique_names(logs, plot_dir) if logs else [plot_dir]:
        for name in FIGURE_NAMES:
            path = figure_path(folder, name, fmt)
            if os.path.lexists(path):
                refuse_input_as_output(path, named, what="--plot")


def _single(seed: int, duration: float, rate: float, noise: float | None, nlos_rate: float, methods: list[str],
            max_gap: float | None, tuning: Tuning, repeat: int, smooth: bool, preset: str, scoring: str,
            progress: Callable[[int, int, str], None]) -> BenchResult:
    """One simulated run, scored against its own truth."""
    from uwbcli.bench.montecarlo import bench_simulation

    return bench_simulation(_scenario(seed, duration, rate, noise, nlos_rate, preset), seed, methods,
                            log=f"simulated {preset} scenario (seed {seed})", tolerance_s=max_gap, tuning=tuning,
                            repeat=repeat, progress=progress, smooth=smooth,
                            scoring=scoring)  # type: ignore[arg-type]


def _finish(result: BenchResult, gates: list[tuple[str, float]], json_path: str | None, markdown_path: str | None,
            plot: tuple[str | None, str, int], table_to_stderr: bool, table_style: str = "auto") -> int:
    from uwbcli.bench import report

    for w in result.warnings:
        warn(w)
    t = result.truth
    tol = f" (truth within {t.tolerance_s:.3g} s)" if t.tolerance_s is not None else ""
    headers, rows = report.table_rows(result)
    emit(headers, rows, f"uwb bench {result.log}", caption(result, tol), table_to_stderr,
          json_path, lambda: report.to_json(result), markdown_path, lambda: report.to_markdown(result), table_style)
    point_table(result, table_to_stderr, table_style)
    if plot[0]:
        write_plots(result, plot)
    return gate(report.gate_failures(result, gates))


def _monte_carlo(methods: list[str], gates: list[tuple[str, float]], tuning: Tuning, runs: int, seed: int,
                 duration: float, rate: float, noise: float | None, nlos_rate: float, repeat: int,
                 json_path: str | None, markdown_path: str | None, table_to_stderr: bool, smooth: bool = False,
                 preset: str = "paper", scoring: str = "ok", table_style: str = "auto", quiet: bool = False,
                 workers: Workers | None = None) -> int:
    from uwbcli.bench import report
    from uwbcli.bench.montecarlo import run_monte_carlo
    from uwbcli.cli.progress import ProgressBar

    info = {"name": f"{preset} scenario (uwbcli.simulate)", "duration_s": duration, "rate_hz": rate,
            "noise_std_m": noise, "nlos_rate": nlos_rate}
    seeds = list(range(seed, seed + runs))
    from uwbcli.parallel import SEQUENTIAL

    with ProgressBar("uwb bench", quiet) as bar:
        result = run_monte_carlo(lambda s: _scenario(s, duration, rate, noise, nlos_rate, preset), seeds, methods,
                                 tuning=tuning, repeat=repeat, scenario_info=info, progress=bar.update, smooth=smooth,
                                 scoring=scoring, workers=workers or SEQUENTIAL)  # type: ignore[arg-type]
    for w in result.warnings:
        warn(w)
    headers, rows = report.mc_table_rows(result)
    emit(headers, rows, f"uwb bench: Monte Carlo, {runs} simulated runs",
          f"the paper scenario, seeds {seeds[0]}..{seeds[-1]}; each figure: mean ± std [min, max] over the runs",
          table_to_stderr, json_path, lambda: report.mc_to_json(result), markdown_path,
          lambda: report.mc_to_markdown(result), table_style)
    return gate(report.mc_gate_failures(result, gates))
