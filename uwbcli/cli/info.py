"""`uwb info`: what a range log holds (tags, anchors, epochs, rate, gaps, time anomalies, device counters)."""

from __future__ import annotations

import json

import click

from uwbcli.errors import UwbError


@click.command("info")
@click.argument("log_path", metavar="LOG")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
def command(log_path: str, as_json: bool) -> None:
    """Summarise a range log (MCAP or CSV, a file or -) on stdout."""
    from uwbcli.io.rangelog import RangeLogInfo, read_range_log
    from uwbcli.io.schemas import TOPIC_ANCHOR_RANGES, TOPIC_TRACK
    from uwbcli.io.summary import summarise

    info = RangeLogInfo(log_path, allow_foreign=True)  # a foreign MCAP is listed, not refused
    try:
        summary = summarise(read_range_log(log_path, info), info)
    except UwbError:
        if not _is_csv_track(log_path):
            raise
        summary = {"source": log_path, "format": "csv", "epochs": 0}
    if summary["epochs"] == 0 and log_path != "-" and (TOPIC_TRACK in summary.get("other_topics", {})
                                                       or summary["format"] == "csv" and _is_csv_track(log_path)):
        from uwbcli.io.summary import summarise_track
        from uwbcli.io.track import read_track

        summary["track"] = summarise_track(read_track(log_path))
        if summary["format"] == "csv":  # a CSV track is not a range log: only its track summary
            _print_track(summary, as_json)
            return
    if TOPIC_ANCHOR_RANGES in summary["other_topics"] and log_path != "-":  # stdin cannot be read twice
        from uwbcli.io.anchor_ranges import read_anchor_ranges

        aa = read_anchor_ranges([log_path])
        summary["anchor_ranges"] = {"reports": aa.reports, "ranges": len(aa.ranges), "pairs": aa.counts()}
    if as_json:
        click.echo(json.dumps(summary, indent=2))
        return
    if "track" in summary:
        _print_track(summary, False)
    else:
        _print_range_log(summary)
    _print_mcap(summary)


def _is_csv_track(path: str) -> bool:
    """Whether a file starts with a track's header (``t,tag,x,y``) rather than a range log's."""
    if path == "-":
        return False
    try:
        with open(path, "rb") as f:
            return f.readline(4096).lstrip(b"\xef\xbb\xbf").startswith(b"t,tag,x,y")
    except OSError:
        return False


def _print_track(summary: dict, as_json: bool) -> None:
    if as_json:
        click.echo(json.dumps(summary, indent=2))
        return
    tr = summary["track"]
    click.echo(f"{summary['source']}: {summary['format']} track, {tr['rows']} rows, {len(tr['tags'])} tag(s), "
               f"{tr['duration_s']:.3f} s; columns {','.join(tr['columns'])}")
    for tag, t in tr["tags"].items():
        statuses = ", ".join(f"{n} {s}" for s, n in sorted(t["statuses"].items(), key=lambda kv: -kv[1]))
        click.echo(f"  tag {tag}: {t['rows']} rows, {t['fixes']} fixes, {t['duration_s']:.3f} s"
                   + (f"; status {statuses}" if statuses else ""))


def _print_range_log(summary: dict) -> None:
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


def _print_mcap(summary: dict) -> None:
    from uwbcli.io.schemas import TOPIC_RANGES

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
