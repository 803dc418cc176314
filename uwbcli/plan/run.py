"""`uwb plan`: the site's anchors after the what-if changes, the room's grid, the map, the suggestions."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from uwbcli.errors import UwbError, UwbUsageError
from uwbcli.model import Site
from uwbcli.plan.maps import (
    BoundModel,
    GreedyResult,
    Grid,
    MapSummary,
    bound_at,
    check_work,
    greedy,
    room_grid,
    summarise,
    wall_candidates,
)
from uwbcli.plan.mirror import NearLine, near_line

ROOM_MARGIN_M = 0.0  # without --room: the anchors' bounding box
WALL_STEP_M = 0.5


@dataclass
class PlanOptions:
    room: tuple[float, float, float, float] | None = None  # x0, y0, x1, y1
    cell_m: float = 0.25
    model: BoundModel = field(default_factory=BoundModel)
    remove: list[str] = field(default_factory=list)
    add: list[tuple[float, ...]] = field(default_factory=list)
    suggest: int = 0
    candidates: np.ndarray | None = None
    candidate_labels: list[str] | None = None
    at: np.ndarray | None = None  # evaluate at these positions instead of a grid (e.g. a truth track)


@dataclass
class PlanResult:
    anchor_ids: list[str]
    anchors: np.ndarray
    grid: Grid | None
    points: np.ndarray
    bound: np.ndarray
    summary: MapSummary
    suggestions: GreedyResult
    model: BoundModel
    rms_m: float  # RMS of the bound over the points (what bench's CRLB column is over a truth track)
    near_line: NearLine | None = None  # the anchors (after the what-ifs) are nearly in a line: a mirror ambiguity


SAME_POINT_M = 0.01  # an --add this close to a kept anchor (horizontally) is that anchor: the devices' range resolution


def plan_anchors(site: Site, opts: PlanOptions) -> tuple[list[str], np.ndarray]:
    unknown = [a for a in opts.remove if a not in site.anchors]
    if unknown:
        raise UwbError(f"--remove names anchor(s) {', '.join(unknown)} that the site does not have "
                       f"(site anchors: {', '.join(site.anchor_ids)})", field="--remove")
    ids = [a for a in site.anchor_ids if a not in opts.remove]
    rows = [site.anchors[a] for a in ids]
    for k, p in enumerate(opts.add):
        if len(p) != site.dim:
            raise UwbError(f"--add {','.join(map(str, p))}: give {site.dim} coordinates like the site's anchors",
                           field="--add")
        on = [a for a, q in zip(ids, rows) if float(np.hypot(q[0] - p[0], q[1] - p[1])) < SAME_POINT_M]
        if on:  # on top of a kept anchor: its ranges twice, not a new anchor (two --add at one point: cli/plan.py)
            raise UwbUsageError(f"{','.join(map(str, p))} is where anchor {on[0]} is (--remove {on[0]} too, to move "
                                "it)", field="--add")
        ids.append(f"+{k + 1}")
        rows.append(tuple(p))
    if not rows:
        raise UwbError("no anchor left after --remove")
    return ids, np.array(rows, dtype=float)


def plan(site: Site, opts: PlanOptions) -> PlanResult:
    ids, anchors = plan_anchors(site, opts)
    model = opts.model
    if site.dim == 3 and model.tag_height is None:
        raise UwbError("the site's anchors have z but no tag height is known: add \"tag_height\" to the site file "
                       "or pass --tag-height")
    if opts.room is not None:
        x0, y0, x1, y1 = opts.room
    else:
        lo, hi = anchors[:, :2].min(axis=0) - ROOM_MARGIN_M, anchors[:, :2].max(axis=0) + ROOM_MARGIN_M
        x0, y0, x1, y1 = float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])
        if x1 - x0 < opts.cell_m or y1 - y0 < opts.cell_m:
            raise UwbError("the anchors span no area (collinear?): give the room with --room W H")
    grid = None
    if opts.at is not None:
        points = np.asarray(opts.at, dtype=float)[:, :2]
    else:
        grid = room_grid(x0, y0, x1, y1, opts.cell_m)
        points = grid.points
    check_work(len(points), len(anchors), model.bias)
    if opts.suggest:
        if opts.candidates is not None:
            cand = np.asarray(opts.candidates, dtype=float)
            if cand.shape[1] != anchors.shape[1]:
                raise UwbError(f"the candidates have {cand.shape[1]} coordinates, the site's anchors "
                               f"{anchors.shape[1]}", field="--candidates")
        else:
            z = float(np.mean(anchors[:, 2])) if anchors.shape[1] == 3 else None
            cand = wall_candidates(x0, y0, x1, y1, WALL_STEP_M, z)
        check_work(len(points), len(anchors) + opts.suggest, model.bias, maps=min(opts.suggest, len(cand)) * len(cand))
    bound = bound_at(points, anchors, model)
    finite = bound[np.isfinite(bound)]
    if not finite.size and not opts.suggest:  # (with --suggest the added anchors may give fixes)
        raise UwbError(f"the anchors give a fix at none of the {len(points):,} points (the bound is singular "
                       f"everywhere: anchors {', '.join(ids)} at {len({tuple(p) for p in anchors.tolist()})} "
                       "distinct place(s)?): no numbers to report")
    rms = float(np.sqrt(np.mean(finite ** 2))) if finite.size else float("nan")
    suggestions = GreedyResult()
    if opts.suggest:
        suggestions = greedy(points, anchors, cand, opts.suggest, model, opts.candidate_labels)
    summary = summarise(points, bound, model.sigma_m)
    line = near_line(anchors)
    summary.mirror_ambiguous = line is not None
    return PlanResult(ids, anchors, grid, points, bound, summary, suggestions, model, rms, line)
