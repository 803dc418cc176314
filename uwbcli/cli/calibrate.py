"""``uwb calibrate``: per-channel scale-factor error and bias from sessions on surveyed points (Eq. 3-4).

The calibration table (JSON) goes to ``-o`` (default stdout); the Table-1-style summary always goes to
stderr, so ``uwb calibrate ... -o - > cal.json`` and ``-o cal.json`` show the same thing.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import click

from uwbcli.cli.common import (
    HEIGHT,
    finite,
    integer,
    log,
    output_option,
    point_from_filename_option,
    site_option,
    warn,
)
from uwbcli.cli.parsing import Command
from uwbcli.cli.ros_options import ros_read_options
from uwbcli.cli.tables import table_option

if TYPE_CHECKING:
    import re
    from collections.abc import Iterable, Iterator

    from uwbcli.algorithms.robust import Loss
    from uwbcli.model import CalibrationTable, Epoch


@click.command("calibrate", cls=Command)
@click.argument("logs", nargs=-1, required=False, metavar="LOG...")
@site_option()
@click.option("--from-walk", "walk_path", metavar="WALK",
              help="Self-calibrate from an ordinary walk log instead (selfcal, docs/selfcal.md); reference-point "
                   "LOGs given too join it as epochs at known positions.")
@click.option("--loss", type=click.Choice(["linear", "huber", "cauchy"]), default="huber", show_default=True,
              help="With --from-walk: the loss on the range residuals.")
@click.option("--tag-height", type=HEIGHT, default=None, metavar="M",
              help="With --from-walk and 3D anchors: the tag height (default: the site's tag_height).")
@output_option(help_text="Calibration table (JSON), or - for stdout.")
@click.option("--robust", is_flag=True,
              help="Huber M-estimate (IRLS, k = --huber-k on a 1.4826*MAD scale) instead of least squares: "
                   "resists NLOS outliers.")
@click.option("--huber-k", type=finite(0.1, 100.0), default=1.345, show_default=True,
              help="Huber threshold in robust sigmas (with --robust).")
@click.option("--min-points", type=integer(2, 100_000), default=2, show_default=True,
              help="Reject a channel whose samples come from fewer reference points than this.")
@click.option("-q", "--quiet", is_flag=True, help="Do not print the summary table or progress on stderr.")
@table_option("on stderr")
@ros_read_options
@point_from_filename_option
def command(logs: tuple[str, ...], site_path: str, walk_path: str | None, loss: Loss, tag_height: float | None,
            output: str, robust: bool, huber_k: float, min_points: int, quiet: bool, table_style: str,
            point_regex: re.Pattern[str] | None) -> None:
    """Fit each tag-anchor channel's scale-factor error and bias at surveyed reference points.

    \b
    LOG... are range logs (MCAP or CSV, files or - for stdin) whose epochs carry a `point` label naming a
    reference point of the site (record them with `uwb record --point P03`). Per channel (tag, anchor):
        measured - true = dSF * true + B      (paper Eq. 3, least squares Eq. 4)
    with true the 3D distance when the site has z. Writes the calibration table that
    `uwb localize --calibration` and `uwb bench --calibration` apply with Eq. 5:
        r = (measured - B) / (1 + dSF)
    The summary table (Table 1 of the paper) is printed on stderr. See docs/calibration.md.

    \b
    --from-walk WALK instead fits every channel's scale-factor error and bias from an ordinary walk (no
    reference points needed): one batch estimate of the whole track and the channel errors (selfcal, loss
    --loss). Reference-point LOGs given with it (or point-labelled epochs in WALK) join the walk as epochs at
    their surveyed positions: a few seconds on 2-3 points make a short walk as good as a long one.
    Its observability warnings go to stderr.

    \b
    Examples:
      uwb calibrate p01.mcap p02.mcap p03.mcap --site site.json -o cal.json
      uwb calibrate --from-walk walk.mcap --site site.json -o cal.json
      uwb calibrate --from-walk walk.mcap p01.mcap p07.mcap --site site.json -o cal.json
      uwb calibrate 'sessions/*.csv' --point-from-filename '(P\\d+)' --site site.json -o cal.json

    LOG... may be quoted globs (expanded here, sorted). --point-from-filename labels the epochs of each LOG
    that have no point label with the point its file name names.
    """
    from uwbcli.io.many import expand_inputs
    from uwbcli.io.streams import refuse_input_as_output

    logs = tuple(expand_inputs(logs)) if logs else logs

    refuse_input_as_output(output, [*logs, site_path, walk_path])
    if walk_path is not None:
        if sum(1 for p in (walk_path, *logs) if p == "-") > 1:
            raise click.UsageError("stdin (-) can be read only once")
        if walk_path != "-" and walk_path in logs:
            raise click.UsageError(f"{walk_path} is given both as --from-walk and as a reference-point LOG")
        _from_walk(walk_path, logs, site_path, output, loss, tag_height, quiet, table_style, point_regex)
        return
    if not logs:
        raise click.UsageError("give reference-point LOG... (or --from-walk WALK)")
    from uwbcli.calibrate import calibrate_at_points
    from uwbcli.io.calibration_file import write_calibration
    from uwbcli.io.rangelog import RangeLogInfo, read_range_log
    from uwbcli.io.site import read_site
    from uwbcli.io.streams import display_name

    if sum(1 for p in logs if p == "-") > 1:
        raise click.UsageError("stdin (-) can be read only once")
    site = read_site(site_path)
    names = ", ".join(display_name(p) for p in logs) if len(logs) <= 3 else f"{len(logs)} logs"
    infos = [RangeLogInfo(display_name(p)) for p in logs]
    result = calibrate_at_points(((i.source, _labelled(read_range_log(p, i), p, point_regex))
                                  for p, i in zip(logs, infos)), site,
                                 display_name(site_path), robust=robust, huber_k=huber_k, min_points=min_points,
                                 source=names)
    for line in (w for i in infos for w in i.warnings()):  # damaged or cut-short MCAPs
        warn(line)
    if result.unlabelled and not quiet:
        log(f"uwb: ignored {result.unlabelled} epoch(s) without a point label")
    for w in result.warnings:
        warn(w)
    if result.absent_channels:
        warn(f"no range at the reference points for channel(s) {', '.join(result.absent_channels)}: not in the table")
    write_calibration(result.table, output)
    if not quiet:
        _print_table(result.table, table_style)


def _labelled(epochs: Iterable[Epoch], path: str, pattern: re.Pattern[str] | None) -> Iterator[Epoch]:
    """``epochs`` with the point ``path``'s name names (``--point-from-filename``) where they have none."""
    if pattern is None:
        yield from epochs
        return
    from uwbcli.io.many import point_from_filename

    point = point_from_filename(pattern, path)
    for e in epochs:
        yield e if e.point is not None else e.replace(point=point)


def _from_walk(walk_path: str, logs: tuple[str, ...], site_path: str, output: str, loss: Loss,
               tag_height: float | None, quiet: bool, table_style: str = "auto",
               point_regex: re.Pattern[str] | None = None) -> None:
    from uwbcli.calibrate import calibration_from_walk, join_walk
    from uwbcli.io.calibration_file import write_calibration
    from uwbcli.io.rangelog import RangeLogInfo, read_range_log
    from uwbcli.io.site import read_site_for_ranges
    from uwbcli.io.streams import display_name

    site = read_site_for_ranges(site_path, tag_height)
    infos = [RangeLogInfo(display_name(p)) for p in (walk_path, *logs)]
    table = join_walk(read_range_log(walk_path, infos[0]),
                      ((i.source, _labelled(read_range_log(p, i), p, point_regex)) for p, i in zip(logs, infos[1:])),
                      warn)
    for line in (w for i in infos for w in i.warnings()):  # damaged or cut-short MCAPs
        warn(line)
    names = ", ".join(display_name(p) for p in (walk_path, *logs))
    from uwbcli.cli.progress import solve_bar

    with solve_bar("uwb calibrate: selfcal", quiet) as bar:
        cal, warnings = calibration_from_walk(table, site, None, loss, tag_height=tag_height, source=names,
                                              progress=bar.update)
    for w in warnings:
        warn(w)
    write_calibration(cal, output)
    if not quiet:
        _print_table(cal, table_style)


def _print_table(cal: CalibrationTable, table_style: str = "auto") -> None:
    from uwbcli.algorithms.robust import ROBUST_LOSSES
    from uwbcli.calibrate import WALK_METHOD
    from uwbcli.cli.tables import TextTable, print_table

    method = cal.extra.get("method", "least-squares")
    title = f"Channel-wise calibration ({method}; model: measured = (1 + dSF) true + B)"
    walk = cal.extra.get("method") == WALK_METHOD
    caption = ("before / after: measured minus the distance from the estimated track, not from surveyed points "
               "(the after mean is 0 by construction, the after std is below the noise)") if walk else ""
    headers = ["channel", "dSF", "sd(dSF)", "B (m)", "sd(B) (m)", "before mean", "before std", "after mean",
               "after std", "samples", "points"]
    robust = method == "huber" or (walk and cal.extra.get("loss") in ROBUST_LOSSES)
    if robust:
        headers.append("w<1")  # samples the Huber weights reduced

    def num(value: float | None, fmt: str) -> str:
        return "-" if value is None else format(value, fmt)

    rows = []
    for c in cal.channels:
        row = [f"{c.tag}-{c.anchor}", f"{c.scale_factor_error:.5f}", num(c.extra.get("scale_factor_error_std"), ".5f"),
               f"{c.bias_m:.5f}", num(c.extra.get("bias_std_m"), ".5f"),
               num(c.before.mean_m if c.before else None, ".5f"), num(c.before.std_m if c.before else None, ".5f"),
               num(c.after.mean_m if c.after else None, ".2g"), num(c.after.std_m if c.after else None, ".5f"),
               str(c.samples), str(c.points)]
        if robust:
            row.append(str(c.extra.get("downweighted", 0)))
        rows.append(row)
    notes = []
    if cal.common_bias_m is not None:  # a self-calibration has no common-bias fit
        by_tag = cal.extra.get("common_bias_by_tag_m") or {}
        per_tag = ", ".join(f"{t} {b:.4f} m" for t, b in by_tag.items())
        notes.append(f"channel-common bias (one B over all samples, dSF = 0): {cal.common_bias_m:.4f} m"
                     + (f"; per tag: {per_tag}" if len(by_tag) > 1 else ""))
    print_table(TextTable(headers, rows, title, caption, notes=notes), table_style, err=True)
