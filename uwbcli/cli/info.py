"""`uwb info`: what a range log holds (tags, anchors, epochs, rate, gaps, time anomalies, device counters)."""

from __future__ import annotations

import json
from typing import Any

import click

from uwbcli.cli.common import dask_option, jobs_option, workers_of


@click.command("info")
@click.argument("log_paths", metavar="LOG...", nargs=-1, required=True)
@click.option("--json", "as_json", is_flag=True,
              help="Print the summary as JSON (several LOGs: a JSON array of summaries, in input order).")
@jobs_option
@dask_option
def command(log_paths: tuple[str, ...], as_json: bool, jobs: int, dask_address: str | None) -> None:
    """Summarise range logs (MCAP or CSV, files, quoted globs or -) on stdout, one after the other."""
    from uwbcli.io.many import expand_inputs
    from uwbcli.io.summary import summarise_file
    from uwbcli.parallel import run_units

    inputs = expand_inputs(log_paths)
    summaries = run_units(summarise_file, [(p,) for p in inputs], workers_of(jobs, dask_address),
                          None if as_json else lambda i, summary: _print(summary))
    if as_json:
        click.echo(json.dumps(summaries[0] if list(log_paths) == inputs and len(inputs) == 1 else summaries, indent=2))


def _print(summary: dict[str, Any]) -> None:
    from uwbcli.io.schemas import TOPIC_RANGES
    order = "" if summary["in_time_order"] else " (span max-min: the log is not in time order)"
    click.echo(f"{summary['source']}: {summary['format']}, {summary['epochs']} epochs, "
               f"{summary['duration_s']:.3f} s{order}")
    if not summary["in_time_order"]:
        click.echo(f"  first epoch t={summary['first_t']:.3f}, last epoch t={summary['last_t']:.3f}")
    for line in summary["time_warnings"]:
        click.echo(f"  time: {line}")
    for tag, t in summary["tags"].items():
        click.echo(f"  tag {tag}: {t['epochs']} epochs, {t['rate_hz']:.2f} Hz, {t['gaps']} gaps > "
                   f"{t['gap_threshold_s']:.3f} s (longest {t['longest_gap_s']:.3f} s)")
    for anchor, a in summary["anchors"].items():
        click.echo(f"  anchor {anchor}: {a['ranges']} ranges, {a['min_m']:.3f} .. {a['max_m']:.3f} m")
    if summary["points"]:
        click.echo(f"  reference points: {', '.join(summary['points'])}")
    for t in summary["topics"]:
        if t["topic"] == TOPIC_RANGES:
            continue
        if t["uwb"]:
            click.echo(f"  topic {t['topic']}: {t['messages']} messages")
        else:
            click.echo(f"  topic {t['topic']}: {t['messages']} messages (schema {t['schema'] or '-'}, "
                       f"{t['message_encoding'] or '-'}): not uwb's, skipped")
    if "anchor_ranges" in summary:
        aa = summary["anchor_ranges"]
        pairs = ", ".join(f"{k} {n}" for k, n in aa["pairs"].items())
        click.echo(f"  anchor-anchor ranges (ma): {aa['ranges']} in {aa['reports']} reports, {len(aa['pairs'])} "
                   f"pairs ({pairs}): `uwb survey` can place the anchors")
    for name, meta in summary["metadata"].items():
        click.echo(f"  metadata {name}: " + ", ".join(f"{k}={v}" for k, v in meta.items()))
    for line in summary["warnings"]:  # damaged chunks (skipped, the later ones read), then a cut-short end
        click.echo(f"  {line.removeprefix(summary['source'] + ': ')}")
