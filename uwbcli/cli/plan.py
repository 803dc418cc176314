"""`uwb plan`: the position Cramér-Rao bound over a room for a site's anchors; what-if; where to add anchors."""

from __future__ import annotations

from typing import TYPE_CHECKING

import click

from uwbcli.cli.common import HEIGHT, SIGMA, finite, integer, log, site_option, warn
from uwbcli.cli.parsing import Command
from uwbcli.cli.tables import table_option
from uwbcli.model.numbers import parse_finite

if TYPE_CHECKING:
    from uwbcli.plan.run import PlanResult


def _coords(text: str) -> tuple[float, ...]:
    try:
        values = tuple(parse_finite(v, minimum=-1e6, maximum=1e6) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) not in (2, 3):
        raise click.BadParameter(f"expected X,Y or X,Y,Z, got {text!r}", param_hint="--add")
    return values


def _once(ctx: click.Context, param: click.Parameter, values: tuple[str, ...]) -> tuple[str, ...]:
    """``--remove ID`` / ``--add X,Y[,Z]`` each at most once per anchor (an ``--add`` by its coordinates, 5,8 and
    5.0,8.0 alike): a repeat is a usage error naming it (``--remove A0 --remove A0`` was taken as one removal, two
    ``--add`` at one point as two anchors there)."""
    seen: set[object] = set()
    for value in values:
        key = _coords(value) if param.name == "add" else value
        if key in seen:
            raise click.BadParameter(f"{value} given twice", ctx=ctx, param=param)
        seen.add(key)
    return values


def _mirror_warnings(res: PlanResult, whatif: bool) -> list[str]:
    """The warnings when the anchors (after the what-ifs), or they with the suggestions, are nearly in a line."""
    from uwbcli.algorithms.geometry import NEAR_LINE_SHARE

    out = []
    line, picks = res.near_line, res.suggestions.picks
    if line is not None:
        after = " (after --remove/--add)" if whatif else ""
        if line.move_anchor is None:
            fix = "add an anchor off the line (--add X,Y or --suggest 1)"
        else:
            fix = (f"move one anchor off the line: {res.anchor_ids[line.move_anchor]} by at least "
                   f"{line.move_off_m:.2f} m (the least that takes them {100 * NEAR_LINE_SHARE:g} % of the extent "
                   "off their line; farther is better), or add one off it (--suggest 1)")
        ended = next((k for k, p in enumerate(picks, 1) if not p.mirror_ambiguous), None)
        if ended is not None:
            at = ", ".join(f"{v:.2f}" for v in picks[ended - 1].position)
            fix += f"; suggestion {ended} ({picks[ended - 1].label} at {at}) takes them off it"
        out.append(f"anchors {', '.join(res.anchor_ids)}{after} lie nearly in a line (all within {line.spread_m:.2f} "
                   f"m of it over {line.extent_m:.1f} m): every position has a mirror image across it that fits "
                   "every range, so no snapshot method can tell the side and the bound above (a local one) does not "
                   f"show it; {fix}")
    if picks and picks[-1].mirror_ambiguous:
        out.append(f"with the {len(picks)} suggested anchor(s) the anchors still lie nearly in a line (a mirror "
                   "image of every position): no candidate is off it; give --candidates off the line")
    return out


@click.command("plan", cls=Command)
@site_option()
@click.option("-o", "--output", default=None, metavar="MAP.png", help="Write the heat map here (needs matplotlib).")
@click.option("--room", nargs=2, type=finite(0.0, 1e4, lo_open=True), default=None, metavar="W H",
              help="The room, from (0, 0) to (W, H) metres [default: the anchors' bounding box].")
@click.option("--cell", type=finite(0.001, 1e3), default=0.25, show_default=True, metavar="M", help="Grid cell size.")
@click.option("--range-sigma", type=SIGMA, default=0.1, show_default=True, metavar="M",
              help="Ranging noise 1-sigma of the bound (bench's default).")
@click.option("--bias", type=click.Choice(["none", "common", "per_channel"]), default="none", show_default=True,
              help="Bias model: none (calibrated), one common bias (ILS-C, EKF-C), one per channel (EKF-EC).")
@click.option("--bias-sigma", type=SIGMA, default=0.5, show_default=True, metavar="M",
              help="Prior 1-sigma of each channel's bias (--bias per_channel).")
@click.option("--tag-height", type=HEIGHT, default=None, metavar="Z",
              help="Tag height (3D site) [default: the site's].")
@click.option("--remove", "remove", multiple=True, metavar="ID", callback=_once,
              help="What if this anchor is removed (repeatable, once per anchor).")
@click.option("--add", "add", multiple=True, metavar="X,Y[,Z]", callback=_once,
              help="What if an anchor is added here (repeatable, once per point).")
@click.option("--suggest", type=integer(0, 16), default=0, show_default=True, metavar="N",
              help="Greedily suggest N more anchors (from --candidates, else every 0.5 m along the walls).")
@click.option("--candidates", "candidates_path", default=None, metavar="FILE",
              help="Candidate anchor positions: a site JSON (its anchors) or an x,y CSV.")
@click.option("--at", "at_path", default=None, metavar="TRUTH.csv",
              help="Evaluate at these positions (a truth trajectory) instead of a grid: its RMS is bench's CRLB.")
@click.option("--json", "json_path", default=None, metavar="FILE", help="Write the numbers as JSON (- for stdout).")
@table_option("the suggestions; on stderr when --json - or -o - takes stdout")
def command(site_path: str, output: str | None, room: tuple[float, float] | None, cell: float, range_sigma: float,
            bias: str, bias_sigma: float, tag_height: float | None, remove: tuple[str, ...], add: tuple[str, ...],
            suggest: int, candidates_path: str | None, at_path: str | None, json_path: str | None,
            table_style: str) -> None:
    """Map the position bound (CRLB, and GDOP) over the room for the site's anchors.

    The bound is the one `uwb bench` reports (same function). Prints mean, p95 and worst cell; with
    --suggest, where the next anchor(s) lower the mean bound most. Anchors nearly in a line (one wall) are
    warned and flagged (summary.mirror_ambiguous): the bound, a local one, hides the mirror image of every position.

    \b
    Examples:
      uwb plan --site site.json --room 10 8 -o map.png
      uwb plan --site site.json --remove A3 --add 5,8 --suggest 2
    """
    import numpy as np

    from uwbcli.io.jsonfile import write_json
    from uwbcli.io.site import read_site
    from uwbcli.io.streams import display_name, refuse_input_as_output, refuse_shared_output
    from uwbcli.plan.maps import BoundModel
    from uwbcli.plan.plot import have_matplotlib, map_format, write_map
    from uwbcli.plan.run import PlanOptions, plan

    refuse_shared_output({"-o": output, "--json": json_path})  # a PNG and JSON in one file or stream
    refuse_input_as_output(output, [site_path, candidates_path, at_path], what="-o")
    refuse_input_as_output("-", [site_path, candidates_path, at_path])  # the report on stdout (`>> site.json`)
    refuse_input_as_output(json_path, [site_path, candidates_path, at_path], what="--json")
    if output and have_matplotlib():
        map_format(output)  # a suffix that names no image format: refused before the bound is computed
    site = read_site(site_path)
    cand, labels = None, None
    if candidates_path:
        if candidates_path.lower().endswith(".json"):
            cs = read_site(candidates_path)
            cand, labels = cs.anchor_array(), cs.anchor_ids
        else:
            from uwbcli.io.truth import read_path_csv
            cand = read_path_csv(candidates_path, at_least=1, what="--candidates",
                                 trajectory="not candidate positions (evaluate at it with --at)")
    at = None
    if at_path:
        from uwbcli.io.truth import read_truth_csv
        truth = read_truth_csv(at_path, reference_path="--at takes a trajectory t,x,y[,z] (plan has no --path)")
        at = np.vstack([xyz[:, :2] for _, xyz in truth.tracks.values()])
    # the tag height as every stage checks it: a 3D site's (an error naming the site file), none on a 2D site (a
    # --tag-height given there is an error, as localize's: it was ignored without a word)
    h = site.resolve_tag_height(tag_height, display_name(site_path))
    opts = PlanOptions(room=(0.0, 0.0, room[0], room[1]) if room else None, cell_m=cell,
                       model=BoundModel(range_sigma, bias, bias_sigma, h),  # type: ignore[arg-type]
                       remove=list(remove), add=[_coords(a) for a in add], suggest=suggest, candidates=cand,
                       candidate_labels=labels, at=at)
    if candidates_path and not suggest:
        opts.suggest = len(cand) if cand is not None else 0
    res = plan(site, opts)
    s = res.summary
    on_stdout = "-" in (json_path, output)  # stdout carries the JSON or the map then: the report goes to stderr
    say = log if on_stdout else click.echo
    where = f"{len(res.points)} points of {at_path}" if at_path else \
        f"{len(res.points)} cells of {cell:g} m"
    say(f"anchors: {', '.join(res.anchor_ids)}; bias {bias}; range sigma {range_sigma:g} m; {where}")
    say(f"position CRLB: mean {s.mean_m:.4f} m, p95 {s.p95_m:.4f} m, worst {s.worst_m:.4f} m at "
               f"({s.worst_xy[0]:.2f}, {s.worst_xy[1]:.2f}); rms {res.rms_m:.4f} m; mean GDOP {s.mean_gdop:.2f}; "
               f"no fix in {100 * s.no_fix_share:.1f} % of the area")
    for line in _mirror_warnings(res, bool(remove or add)):
        warn(line)
    if res.suggestions.picks:
        from uwbcli.cli.tables import TextTable, print_table

        print_table(TextTable(["suggest", "anchor", "at", "mean CRLB m", "no fix %"],
                              [[str(k), p.label, ", ".join(f"{v:.2f}" for v in p.position), f"{p.mean_m:.4f}",
                                f"{100 * p.no_fix_share:.1f}"] for k, p in enumerate(res.suggestions.picks, 1)],
                              left={1, 2}), table_style, err=on_stdout)
    if json_path:
        doc = {"anchors": {a: list(map(float, p)) for a, p in zip(res.anchor_ids, res.anchors)},
               "bias": bias, "range_sigma_m": range_sigma, "bias_sigma_m": bias_sigma, "tag_height": h,
               "summary": s.to_dict(), "rms_m": res.rms_m,
               "near_line": res.near_line.to_dict(res.anchor_ids) if res.near_line else None,
               "suggestions": [{"label": p.label, "position": list(p.position), "mean_m": p.mean_m,
                                "no_fix_share": p.no_fix_share, "mirror_ambiguous": p.mirror_ambiguous}
                               for p in res.suggestions.picks]}
        from uwbcli.io.jsonfile import write_json

        write_json(doc, json_path)  # with the "metadata" record; atomic, or stdout for -
    if output:
        if res.grid is None:
            warn("no map with --at (the bound is evaluated at the given points only)")
        elif not have_matplotlib():
            warn("matplotlib is not installed (pip install 'uwbcli[plot]'): no map written, the numbers only")
        else:
            added = np.array([p.position for p in res.suggestions.picks]).reshape(-1, res.anchors.shape[1])
            write_map(output, res.grid.x, res.grid.y, res.bound.reshape(len(res.grid.y), len(res.grid.x)),
                      res.anchors, res.anchor_ids, added,
                      f"position CRLB, bias {bias}, sigma {range_sigma:g} m: mean {s.mean_m:.3f} m"
                      + ("; anchors nearly in a line: MIRROR AMBIGUOUS" if s.mirror_ambiguous else ""))
            log(f"uwb plan: map -> {output}")
