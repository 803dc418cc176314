"""What `uwb bench` prints and writes: the table (terminal, pipe or --table), the JSON and markdown reports, the
per-point table, the plots, the --fail-above verdict, and the several-logs report (pooled, per log)."""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import click

from uwbcli.cli.common import log, warn

if TYPE_CHECKING:
    import re

    from uwbcli.bench.files import BenchJob
    from uwbcli.bench.result import BenchResult
    from uwbcli.parallel import Workers


def emit(headers: list[str], rows: list[list[str]], title: str, caption: str, table_to_stderr: bool,
          json_path: str | None, to_json: Callable[[], Any], markdown_path: str | None,
          to_markdown: Callable[[], str], table_style: str = "auto") -> None:
    """The table (stdout, or stderr when a report takes stdout), then the JSON and markdown reports asked for."""
    from uwbcli.cli.tables import TextTable, print_table

    print_table(TextTable(headers, rows, title, caption), table_style, err=table_to_stderr)
    if json_path:
        from uwbcli.io.provenance import with_metadata

        _write_text(json_path, json.dumps(with_metadata(to_json()), indent=2) + "\n")
    if markdown_path:
        _write_text(markdown_path, to_markdown())


def _write_text(path: str, text: str) -> None:
    from uwbcli.io.streams import open_text_output

    with open_text_output(path) as out:
        out.write(text)


def warn_all(lines: list[str]) -> None:
    for line in lines:
        warn(line)


def point_table(result: BenchResult, to_stderr: bool, table_style: str = "auto") -> None:
    """Logs scored at reference points: each method's mean-position error at each point."""
    if result.truth.kind == "points":
        from uwbcli.bench.points import point_table as rows_of
        from uwbcli.cli.tables import TextTable, print_table

        headers, rows = rows_of(result.ranked())
        print_table(TextTable(headers, rows, "mean-position error at each reference point (m)",
                              "the distance from the mean of a method's scored fixes at a point to the surveyed "
                              "point"), table_style, err=to_stderr)


def write_plots(result: BenchResult, plot: tuple[str | None, str, int]) -> None:
    """``plot``: (folder, format, dpi)."""
    from uwbcli.bench.plots import write_all

    folder, fmt, dpi = plot
    for path in write_all(result, folder, fmt, dpi):  # type: ignore[arg-type]
        log(f"uwb bench: wrote {path}")


def bench_many(inputs: list[str], job: BenchJob, point_regex: re.Pattern[str] | None, workers: Workers,
               gates: list[tuple[str, float]], json_path: str | None, markdown_path: str | None,
               plot: tuple[str | None, str, int], table_to_stderr: bool, table_style: str = "auto") -> int:
    """Several logs: each benched as ``workers`` says, then the pooled table, a row per log, the points."""

    from uwbcli.bench import report
    from uwbcli.bench.files import bench_logs, files_gate_failures, files_table, files_to_json, files_to_markdown
    from uwbcli.cli.common import exit_if_failed, report_error, worker_contexts
    from uwbcli.cli.tables import TextTable, print_table
    from uwbcli.io.many import point_from_filename, unique_names

    plot_folders = unique_names(inputs, plot[0]) if plot[0] else []  # two logs of one name: refused up front
    points = [point_from_filename(point_regex, p) if point_regex else None for p in inputs]
    log(f"uwb bench: {len(inputs)} logs, {len(job.methods)} method(s), {workers.running(len(inputs))}")

    def done(i: int, read_warnings: list[str]) -> None:
        for line in read_warnings:
            warn(line)
        log(f"uwb bench: {i + 1}/{len(inputs)} {inputs[i]} done")

    results, pooled, failures = bench_logs(inputs, job, points, workers, done, worker_contexts(), report_error)
    if pooled is None:  # no log could be benched: each said why, no report
        exit_if_failed(failures)
        return 1
    t = pooled.truth
    tol = f" (truth within {t.tolerance_s:.3g} s)" if t.tolerance_s is not None else ""
    for w in pooled.warnings:
        warn(w)
    headers, rows = report.table_rows(pooled)
    emit(headers, rows, f"uwb bench: {len(results)} logs pooled{failures.note(len(inputs))}", caption(pooled, tol),
         table_to_stderr,
         json_path, lambda: files_to_json(results, pooled), markdown_path,
         lambda: files_to_markdown(results, pooled), table_style)
    headers, rows = files_table(results)
    print_table(TextTable(headers, rows, "RMSE (m) per log", "each log's own figures: --json has them all"),
                table_style, err=table_to_stderr)
    point_table(pooled, table_to_stderr, table_style)
    for r in results if plot[0] else []:
        write_plots(r, (plot_folders[inputs.index(r.log)], plot[1], plot[2]))
    code = gate(files_gate_failures(results, pooled, gates))
    exit_if_failed(failures)  # a bad log: exit 1, after the report of the others (and over a gate's 3)
    return code


def caption(result: BenchResult, tol: str) -> str:
    """The table's footnote: what was scored, how the bound was averaged, the fixes without a finite bound."""
    from uwbcli.bench.stats import Stat

    t = result.truth
    which = "the fixes with status ok" if result.scoring == "ok" else "every fix (any status)"
    undefined = [(m.name, int(m.stats.get(Stat.CRLB_UNDEFINED.value, 0))) for m in result.ranked()]
    undefined = [(n, k) for n, k in undefined if k]
    note = ("; no finite bound at " + ", ".join(f"{k} ({n})" for n, k in undefined) + " scored fix(es)"
            if undefined else "")
    return (f"{t.matched} of {t.epochs} epochs matched to the {t.kind}{tol}; figures over {which}; us/epoch: "
            f"median of {result.timed_runs()} run(s); CRLB: each method's own bound (crlb_model in the JSON), RMS over "
            f"the same fixes, range sigma {result.range_sigma_m:g} m{note}")


def gate(failures: list[str]) -> int:
    for f in failures:
        click.echo(f"uwb: fail-above: {f}", err=True)
    return 3 if failures else 0
