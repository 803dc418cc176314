"""`uwb info`: what a range log holds (tags, anchors, epochs, rate, gaps, time anomalies, device counters)."""

from __future__ import annotations

import json
from typing import Any

import click

from uwbcli.cli.common import dask_option, exit_if_failed, jobs_option, run_logs, workers_of
from uwbcli.cli.parsing import Command
from uwbcli.cli.ros_options import ros_read_options
from uwbcli.cli.tables import TextTable, print_tables, table_option


@click.command("info", cls=Command)
@click.argument("log_paths", metavar="LOG...", nargs=-1, required=True)
@click.option("--json", "as_json", is_flag=True,
              help="Print the summary as JSON (several LOGs: a JSON array of the summaries of those read, in input "
                   "order).")
@jobs_option
@dask_option
@ros_read_options
@table_option("tsv, markdown, json: the tags and anchors tables only")
def command(log_paths: tuple[str, ...], as_json: bool, jobs: int, dask_address: str | None,
            table_style: str) -> None:
    """Summarise range logs (MCAP or CSV, files, quoted globs or -) on stdout, one after the other: a line, a
    table of its tags, a table of its anchors, then what else it holds (time anomalies, topics, metadata,
    damage). A bad LOG among several is one error line naming it; the others are summarised (--json: their
    summaries), exit 1 at the end."""
    from uwbcli.io.many import expand_inputs
    from uwbcli.io.streams import display_name, refuse_input_as_output
    from uwbcli.io.summary import summarise_file

    inputs = expand_inputs(log_paths)
    refuse_input_as_output("-", inputs)  # `uwb info walk.csv >> walk.csv` would append the report to the log
    workers = workers_of(jobs, dask_address)

    def named(i: int, summary: dict[str, Any]) -> None:  # as given (a Dask worker was given it absolute)
        summary["source"] = display_name(inputs[i])
        if not as_json:
            _print(summary, table_style)

    done, failures = run_logs(summarise_file, [(p,) for p in inputs], inputs, workers, named)
    summaries = [summary for _, summary in done]
    if as_json and (summaries or len(inputs) > 1):  # several: the good logs' summaries (each names its source)
        click.echo(json.dumps(summaries[0] if list(log_paths) == inputs and len(inputs) == 1 else summaries, indent=2))
    exit_if_failed(failures)


def _print(summary: dict[str, Any], table_style: str) -> None:
    if "track" in summary and summary["format"] == "csv":  # a CSV track: only its track summary
        _print_track(summary)
        return
    tables = {"tags": TextTable(["tag", "epochs", "rate Hz", "gaps", "gap > s", "longest gap s"],
                                [[tag, str(t["epochs"]), f"{t['rate_hz']:.2f}", str(t["gaps"]),
                                  f"{t['gap_threshold_s']:.3f}", f"{t['longest_gap_s']:.3f}"]
                                 for tag, t in summary["tags"].items()]),
              "anchors": TextTable(["anchor", "ranges", "min m", "max m"],
                                   [[anchor, str(a["ranges"]), f"{a['min_m']:.3f}", f"{a['max_m']:.3f}"]
                                    for anchor, a in summary["anchors"].items()])}
    if table_style != "auto":  # for scripts: the tables only (--json has everything)
        print_tables(tables, table_style)
        return
    if "track" in summary:
        _print_track(summary)
    else:
        _print_range_log(summary, tables)
    _print_mcap(summary)


def _print_track(summary: dict) -> None:
    tr = summary["track"]
    click.echo(f"{summary['source']}: {summary['format']} track, {tr['rows']} rows, {len(tr['tags'])} tag(s), "
               f"{tr['duration_s']:.3f} s; columns {','.join(tr['columns'])}")
    for tag, t in tr["tags"].items():
        statuses = ", ".join(f"{n} {s}" for s, n in sorted(t["statuses"].items(), key=lambda kv: -kv[1]))
        click.echo(f"  tag {tag}: {t['rows']} rows, {t['fixes']} fixes, {t['duration_s']:.3f} s"
                   + (f"; status {statuses}" if statuses else ""))


def _print_range_log(summary: dict, tables: dict[str, TextTable]) -> None:
    order = "" if summary["in_time_order"] else " (span max-min: the log is not in time order)"
    click.echo(f"{summary['source']}: {summary['format']}, {summary['epochs']} epochs, "
               f"{summary['duration_s']:.3f} s{order}")
    if summary["not_range_log"]:  # in --json too
        click.echo(f"  not a range log: {summary['not_range_log']}")
    if not summary["in_time_order"]:
        click.echo(f"  first epoch t={summary['first_t']:.3f}, last epoch t={summary['last_t']:.3f}")
    for line in summary["time_warnings"]:
        click.echo(f"  time: {line}")
    print_tables(tables)
    if summary["points"]:
        click.echo(f"  reference points: {', '.join(summary['points'])}")


def _print_mcap(summary: dict) -> None:
    from uwbcli.io.schemas import TOPIC_RANGES

    for t in summary["topics"]:
        if t["topic"] == TOPIC_RANGES:
            continue
        ros = summary["ros_topics"].get(t["topic"])
        if ros is not None:  # a ROS bag's range topic: what it mapped to
            skipped = f", {ros['skipped']} without a reading skipped" if ros["skipped"] else ""
            click.echo(f"  topic {t['topic']}: {t['messages']} messages ({ros['type']}): {ros['ranges']} ranges "
                       f"read as {ros['map']}{skipped}")
        elif t["uwb"] and summary["format"] not in ("ros1", "ros2"):
            click.echo(f"  topic {t['topic']}: {t['messages']} messages")
        elif summary["not_range_log"]:  # uwb's own ROS track: its topics are uwb's
            click.echo(f"  topic {t['topic']}: {t['messages']} messages ({t['schema']})")
        else:
            click.echo(f"  topic {t['topic']}: {t['messages']} messages (schema {t['schema'] or '-'}, "
                       f"{t['message_encoding'] or '-'}): not uwb's, skipped")
    if summary["format"] in ("ros1", "ros2") and not summary["ros_topics"] and not summary["truncated"] and \
            not summary["not_range_log"]:
        click.echo("  no topic of a known range type: name one with --ros-topic TOPIC:range=FIELD,anchor=FIELD "
                   "(docs/ros.md)")
    if "anchor_ranges" in summary:
        aa = summary["anchor_ranges"]
        pairs = ", ".join(f"{k} {n}" for k, n in aa["pairs"].items())
        click.echo(f"  anchor-anchor ranges (ma): {aa['ranges']} in {aa['reports']} reports, {len(aa['pairs'])} "
                   f"pairs ({pairs}): `uwb survey` can place the anchors")
    for name, meta in summary["metadata"].items():
        click.echo(f"  metadata {name}: " + ", ".join(f"{k}={v}" for k, v in meta.items()))
    for line in summary["warnings"]:  # damaged chunks (skipped, the later ones read), then a cut-short end
        click.echo(f"  {line.removeprefix(summary['source'] + ': ')}")
