"""Matching estimates to truth: a trajectory interpolated in time, a reference path, or labelled points.

Trajectory: for each estimate (time t, tag g) take the truth of tag g (or the single untagged trajectory),
find the truth samples just before and just after t, and interpolate linearly between them. An estimate is
*matched* only when both neighbours exist and each is within ``tolerance_s`` of t (an estimate at a truth
sample, within 1 ms, is matched by that sample alone: the first and last estimates too, when the truth starts
a fraction of a millisecond after the log or ends before it; a tag moves a few mm in 1 ms); others are left
out of the statistics and counted.

Path: the error is the distance from the estimate to the nearest point of the polyline (as the paper judged
its walk, which had no reference equipment); every epoch is scored.

Points: epochs labelled with a reference point (the range log's ``point`` column) are scored against the
site's coordinates of that point; unlabelled epochs are left out.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from uwbcli.bench.result import TruthInfo, TruthKind
from uwbcli.errors import UwbError
from uwbcli.model.median import median
from uwbcli.model.scale import position_unit_warning

if TYPE_CHECKING:
    import numpy as np

    from uwbcli.io.truth import TruthTrajectory
    from uwbcli.model import CalibrationTable, RangeTable, Site


DEFAULT_MIN_GAP_S = 0.5  # the default tolerance is max(0.5 s, 5 x the truth's median sample step)
GAP_STEPS = 5.0
SAME_TIME_S = 1e-3  # an estimate this close to a truth sample is at that sample (clocks rounded, a truth a beat late)


@dataclass
class TruthSpec:
    """What to score against: a trajectory, a path polyline, or (neither) the log's reference points."""

    trajectory: TruthTrajectory | None = None
    path: np.ndarray | None = None
    path_source: str | None = None
    tolerance_s: float | None = None
    channels: CalibrationTable | None = None  # the channels' true errors (methods that estimate them: scored)


@dataclass
class TruthMatch:
    """Truth at each estimate: ``xy`` (n, 2) NaN where unmatched; ``matched`` (n,) bool.

    ``kind`` is "trajectory", "path" or "points"; ``tolerance_s`` is the gap allowed (trajectory only).
    For a path, ``xy`` is NaN and the error is computed from the estimate by :meth:`errors`.
    """

    kind: TruthKind
    matched: np.ndarray
    xy: np.ndarray
    tolerance_s: float | None = None
    path: np.ndarray | None = None

    @property
    def count(self) -> int:
        return int(self.matched.sum())

    def errors(self, est_xy: np.ndarray) -> np.ndarray:
        """Horizontal errors of the matched epochs (NaN where the estimate has no fix), in epoch order."""
        import numpy as np

        est = np.asarray(est_xy, dtype=float)[self.matched]
        if self.kind == "path":
            assert self.path is not None  # a path match carries its path
            return distance_to_path(est, self.path)[0]
        return np.hypot(est[:, 0] - self.xy[self.matched, 0], est[:, 1] - self.xy[self.matched, 1])

    def axis_errors(self, est_xy: np.ndarray) -> np.ndarray | None:
        """(estimate - truth) per axis, (matched, 2), in epoch order; None for a path (only a distance exists)."""
        import numpy as np

        if self.kind == "path":
            return None
        return np.asarray(est_xy, dtype=float)[self.matched] - self.xy[self.matched]

    def reference_xy(self, est_xy: np.ndarray) -> np.ndarray:
        """Where the tag was (best known) at each matched epoch: the truth, or the nearest path point."""
        import numpy as np

        if self.kind == "path":
            assert self.path is not None
            return distance_to_path(np.asarray(est_xy, dtype=float)[self.matched], self.path)[1]
        return self.xy[self.matched]


def default_tolerance(truth: TruthTrajectory) -> float:
    """max(0.5 s, 5 x the median step between truth samples)."""
    import numpy as np

    steps = [np.diff(t) for t, _ in truth.tracks.values() if len(t) > 1]
    step = median(np.concatenate(steps)) if steps else 0.0
    return max(DEFAULT_MIN_GAP_S, GAP_STEPS * step)


def _interpolate(tt: np.ndarray, xy: np.ndarray, t: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    import numpy as np

    n = len(tt)
    right = np.searchsorted(tt, t, side="left")  # first truth sample at or after t
    left = right - 1
    inside = (left >= 0) & (right < n)
    li, ri = np.clip(left, 0, n - 1), np.clip(right, 0, n - 1)
    same = min(SAME_TIME_S, tol)  # a tolerance below 1 ms is kept at the truth's samples too (the report's)
    exact = (np.abs(tt[ri] - t) <= same) | (np.abs(t - tt[li]) <= same)
    ok = exact | (inside & (t - tt[li] <= tol) & (tt[ri] - t <= tol))
    out = np.full((len(t), 2), np.nan)
    if ok.any():
        out[ok, 0] = np.interp(t[ok], tt, xy[:, 0])
        out[ok, 1] = np.interp(t[ok], tt, xy[:, 1])
    return out, ok


def match_trajectory(truth: TruthTrajectory, t: np.ndarray, tags: Sequence[str],
                     tolerance_s: float | None = None) -> TruthMatch:
    """Interpolate the truth at every estimate (see the module text). Raises if nothing matches."""
    import numpy as np

    t = np.asarray(t, dtype=float)
    tags = list(tags)
    tol = default_tolerance(truth) if tolerance_s is None else float(tolerance_s)
    if not 0 <= tol < math.inf:  # nan too
        raise UwbError(f"the truth tolerance must be a finite number of seconds >= 0, got {tol}", field="--max-gap")
    xy = np.full((len(t), 2), np.nan)
    matched = np.zeros(len(t), dtype=bool)
    log_tags = list(dict.fromkeys(tags))
    if truth.has_tags and not set(log_tags) & set(truth.tracks):
        raise UwbError(f"the truth has tags {', '.join(sorted(map(str, truth.tracks)))} but the log has "
                       f"{', '.join(log_tags)}: no tag in common", source=truth.source)
    tag_arr = np.asarray(tags, dtype=object)
    for tag in log_tags:
        track = truth.tracks.get(tag if truth.has_tags else None)
        if track is None:
            continue
        sel = np.flatnonzero(tag_arr == tag)
        out, ok = _interpolate(track[0], track[1][:, :2], t[sel], tol)
        xy[sel] = out
        matched[sel] = ok
    if not matched.any():
        spans = [(float(tt[0]), float(tt[-1])) for tt, _ in truth.tracks.values()]
        lo, hi = min(s[0] for s in spans), max(s[1] for s in spans)
        est = f"{t.min():.3f}..{t.max():.3f}" if len(t) else "none"
        raise UwbError(f"found no truth within {tol:g} s of any estimate (truth t={lo:.3f}..{hi:.3f}, "
                       f"estimates t={est}); same clock? try a larger --max-gap", source=truth.source)
    return TruthMatch(kind="trajectory", matched=matched, xy=xy, tolerance_s=tol)


def match_path(path_xy: np.ndarray, n: int) -> TruthMatch:
    """Every epoch is scored against the polyline."""
    import numpy as np

    return TruthMatch(kind="path", matched=np.ones(n, dtype=bool), xy=np.full((n, 2), np.nan),
                      path=np.asarray(path_xy, dtype=float))


def match_points(site: Site, points: Sequence[str | None]) -> TruthMatch:
    """Epochs labelled with a reference point get that point's coordinates; unknown labels are an error."""
    import numpy as np

    n = len(points)
    xy = np.full((n, 2), np.nan)
    matched = np.zeros(n, dtype=bool)
    for i, p in enumerate(points):
        if p is None:
            continue
        coords = site.reference_points.get(p)
        if coords is None:
            known = ", ".join(sorted(site.reference_points)) or "none"
            raise UwbError(f"epoch {i + 1} stands on point {p!r}, which the site does not survey (known: {known})")
        xy[i] = coords[:2]
        matched[i] = True
    if not matched.any():
        raise UwbError("the log has no epochs labelled with a reference point; pass --truth or --path")
    return TruthMatch(kind="points", matched=matched, xy=xy)


def distance_to_path(xy: np.ndarray, path: np.ndarray, chunk: int = 4096) -> tuple[np.ndarray, np.ndarray]:
    """Distance from each point (n, 2) to a polyline (k, 2), and the nearest point on it; NaN rows stay NaN."""
    import numpy as np

    xy = np.asarray(xy, dtype=float)
    a = path[:-1]
    d = path[1:] - a
    len2 = (d ** 2).sum(axis=1)
    len2 = np.where(len2 > 0, len2, 1.0)  # a repeated vertex is a point segment
    dist = np.full(len(xy), np.nan)
    near = np.full((len(xy), 2), np.nan)
    good = np.flatnonzero(np.isfinite(xy).all(axis=1))
    for start in range(0, len(good), chunk):
        idx = good[start:start + chunk]
        p = xy[idx]
        s = np.clip((((p[:, None, :] - a[None]) * d[None]).sum(axis=2)) / len2[None], 0.0, 1.0)
        q = a[None] + s[:, :, None] * d[None]
        dd = ((p[:, None, :] - q) ** 2).sum(axis=2)
        best = np.argmin(dd, axis=1)
        rows = np.arange(len(idx))
        dist[idx] = np.sqrt(dd[rows, best])
        near[idx] = q[rows, best]
    return dist, near


def match_truth(spec: TruthSpec, table: RangeTable, site: Site) -> tuple[TruthMatch, TruthInfo]:
    """The truth of every epoch of ``table`` as ``spec`` gives it, and how it was matched."""
    n = len(table)
    if spec.trajectory is not None:
        m = match_trajectory(spec.trajectory, table.t, table.tags, spec.tolerance_s)
        info = TruthInfo("trajectory", spec.trajectory.source, m.count, n, m.tolerance_s, list(spec.trajectory.notes))
        unit = position_unit_warning(site, m.xy[m.matched], spec.trajectory.source)  # a truth file in mm or cm
    elif spec.path is not None:
        m = match_path(spec.path, n)
        info = TruthInfo("path", spec.path_source, m.count, n)
        unit = position_unit_warning(site, spec.path, spec.path_source, "path")
    else:
        m = match_points(site, table.points)
        info = TruthInfo("points", "site reference points", m.count, n)
        unit = None
    if unit is not None:
        info.notes.append(unit)
    return m, info
