"""The walk calibration stage: a calibration table from an ordinary walk (selfcal), reference points optional.

:func:`join_walk` puts the walk and any point sessions together (saying which session has no point label);
:func:`calibration_from_walk` runs :func:`uwbcli.algorithms.selfcal.self_calibrate` per tag and turns the
results into one table (:func:`result_to_calibration` for a single result). See docs/selfcal.md.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

from uwbcli.algorithms.base import Tuning
from uwbcli.algorithms.progress import Progress, work_of
from uwbcli.algorithms.robust import Loss
from uwbcli.algorithms.selfcal import SelfCalResult, self_calibrate
from uwbcli.calibrate.common import finite_or_none, time_order_once
from uwbcli.errors import UwbError
from uwbcli.model import CalibrationTable, ChannelCalibration, Epoch, ErrorStats, RangeTable, Site

WALK_METHOD = "self-calibration from a walk"  # the table's extra["method"]


def join_walk(walk: Iterable[Epoch], sessions: Iterable[tuple[str, Iterable[Epoch]]],
              warn: Callable[[str], None]) -> RangeTable:
    """The walk's epochs and the point sessions' ``(source, epochs)`` as one table. ``warn`` hears, as each
    session is read, when none of its epochs has a point label (its epochs then count as more walk)."""
    epochs = list(walk)
    for name, session in sessions:
        part = list(session)
        if all(e.point is None for e in part):
            warn(f"{name}: no epoch has a point label: its epochs count as more walk")
        epochs.extend(part)
    return RangeTable.from_epochs(epochs)


def result_to_channels(result: SelfCalResult, tag: str) -> list[ChannelCalibration]:
    """One :class:`ChannelCalibration` per anchor the result estimated (``extra``: 1-sigma, noise, robust counts;
    ``before`` / ``after``: the ranges against the estimated track, not against a survey)."""
    def stats(row: np.ndarray) -> ErrorStats | None:
        return ErrorStats(float(row[0]), float(row[1])) if np.all(np.isfinite(row)) else None

    out = []
    for j, a in enumerate(result.anchor_ids):
        if not np.isfinite(result.bias_m[j]):
            continue
        out.append(ChannelCalibration(
            tag=tag, anchor=a, scale_factor_error=float(result.scale_factor_error[j]),
            bias_m=float(result.bias_m[j]), samples=int(result.ranges_used[j]), points=0,
            before=stats(result.before[j]), after=stats(result.after[j]),
            extra={"scale_factor_error_std": finite_or_none(result.scale_factor_error_std[j]),
                   "bias_std_m": finite_or_none(result.bias_std_m[j]), "noise_std_m": finite_or_none(result.noise_m[j]),
                   "correlation_samples": finite_or_none(result.correlation_samples[j]),
                   "rejected": int(result.rejected[j]), "downweighted": int(result.downweighted[j])}))
    return out


def result_to_calibration(result: SelfCalResult, tag: str = "T0") -> CalibrationTable:
    """A calibration table (uwb-calibration/1) of one tag's self-calibration."""
    return CalibrationTable(channels=result_to_channels(result, tag), common_bias_m=None,
                            extra={"method": WALK_METHOD, "loss": result.loss})


def point_epoch_warnings(points: list[str | None], site: Site, tag_height: float | None) -> list[str]:
    """What is off about a tag's point-labelled epochs joined to a walk: labels that switch back and forth (a
    point session recorded at the same time as the walk, so the two interleave), or, on a 3D site, points at
    another height than the tag's: each point epoch is modelled at its point's own z, see
    :func:`calibration_from_walk`)."""
    out = []
    labels = [p is not None for p in points]
    switches = sum(1 for a, b in zip(points, points[1:]) if a != b)
    distinct = {p for p in points if p is not None}
    if any(labels) and not all(labels) and switches > 2 * len(distinct) + 2:
        out.append(f"the point-labelled epochs interleave with the walk ({switches} label changes for "
                   f"{len(distinct)} point(s)): were the sessions recorded at the same time? Their times must not "
                   f"overlap")
    return out


def calibration_from_walk(table: RangeTable, site: Site, tuning: Tuning | None = None, loss: Loss = "huber",
                          tag_height: float | None = None, source: str | None = None,
                          progress: Progress | None = None) -> tuple[CalibrationTable, list[str]]:
    """The calibration table of a walk log (reference points optional): :func:`self_calibrate` per tag.

    Channels are (tag, anchor). With 3D anchors the model uses the 3D distance with the tag at the site's
    ``tag_height`` (or ``tag_height``), and an epoch on a reference point at that point's own z (points at
    several heights may join one walk; a point without z is at the tag height), so the table holds the errors
    of the raw ranges, as Eq. 5 applies them (before the horizontal reduction). Epochs with a ``point`` label (a
    reference-point session joined to the walk) are at that point's surveyed position (``known_xy``, 1-sigma
    ``KNOWN_SIGMA_M``): a few of them pin the weak direction that a walk alone leaves. Warnings are prefixed
    with the tag. Raises :class:`UwbError` for an anchor the site lacks, a point it lacks, 3D anchors without
    a tag height, or an empty log. ``progress``: ``(done, total, stage)`` over every tag's solve, each tag's
    share by its epochs (:mod:`uwbcli.algorithms.progress`).
    """
    _check_walk(table, site, source)
    ids = site.anchor_ids
    xy = site.anchor_xy()
    h, dz = _tag_height(site, tag_height, source)
    _check_points(table, site, source)
    channels = []
    from uwbcli.model.scale import scale_warnings

    warnings: list[str] = scale_warnings(site, table.ranges, h, source, table.anchors)  # ranges in mm: said first
    per_tag: dict[str, Any] = {}
    tags = table.tag_ids()
    subs = [table.select_tag(tag) for tag in tags]
    work = work_of(progress)
    parts = work.split([len(sub) for sub in subs], [f"tag {tag}" for tag in tags] if len(tags) > 1 else None)
    for tag, sub, part in zip(tags, subs, parts):
        ts, rs, points = _tag_walk(sub, site, tag, source)
        known = np.array([site.reference_points[p][:2] if p is not None else (np.nan, np.nan) for p in points],
                         dtype=float)
        warnings.extend(f"tag {tag}: {w}" for w in point_epoch_warnings(points, site, h))
        res = self_calibrate(ts, rs, xy, tuning, loss, ids, anchor_dz=_epoch_dz(site, points, h, dz), covariance=True,
                             known_xy=known if np.isfinite(known).any() else None, progress=part)
        tag_channels = result_to_channels(res, tag)
        for ch in tag_channels:
            ch.points = len({p for p in points if p is not None})
        channels.extend(tag_channels)
        warnings.extend(f"tag {tag}: {w}" for w in res.warnings)
        per_tag[tag] = {"epochs": len(sub), "duration_s": float(sub.t.max() - sub.t.min()),
                        "range_residual_rms_m": res.residual_rms_m, "converged": res.converged}
    work.finish()
    extra = {"method": WALK_METHOD, "loss": loss, "tags": per_tag}
    return CalibrationTable(channels=channels, common_bias_m=None, extra=extra), warnings


def _check_walk(table: RangeTable, site: Site, source: str | None) -> None:
    """A walk with at least one epoch, whose anchors with a range the site has."""
    site.check_ranged_anchors(table.anchors, table.ranges, source)
    if len(table) == 0:
        raise UwbError("the log holds no epoch", source=source)


def _check_points(table: RangeTable, site: Site, source: str | None) -> None:
    unknown_points = sorted({p for p in table.points if p is not None and p not in site.reference_points})
    if unknown_points:
        raise UwbError(f"point(s) {', '.join(unknown_points)} of the log are not reference points of the site "
                       f"(site points: {', '.join(site.reference_points) or 'none'})", source=source)


def _tag_height(site: Site, tag_height: float | None, source: str | None) -> tuple[float | None, np.ndarray]:
    """The tag height (None on a 2D site) and each anchor's height above it (0 on a 2D site)."""
    h = site.resolve_tag_height(tag_height, source)
    if h is None:
        return None, np.zeros(len(site.anchor_ids))
    return h, site.anchor_array()[:, 2] - h


def _epoch_dz(site: Site, points: list[str | None], h: float | None, dz: np.ndarray) -> np.ndarray:
    """(n, m) each epoch's anchor heights above the tag: ``dz`` (the walk at the tag height ``h``), or on a
    reference point with z, the anchors' z minus the point's."""
    out = np.tile(dz, (len(points), 1))
    if h is None:
        return out
    z = site.anchor_array()[:, 2]
    for k, p in enumerate(points):
        if p is not None and len(site.reference_points[p]) > 2:
            out[k] = z - site.reference_points[p][2]
    return out


def _tag_walk(sub: RangeTable, site: Site, tag: str, source: str | None
              ) -> tuple[np.ndarray, np.ndarray, list[str | None]]:
    """One tag's epochs in time order: times, ranges in the site's anchor order, point labels. Raises
    :class:`UwbError` for epochs that appear twice (one log given twice)."""
    ids = site.anchor_ids
    r = np.full((len(sub), len(ids)), np.nan)
    for k, a in enumerate(sub.anchors):
        if a in site.anchors:
            r[:, ids.index(a)] = sub.ranges[:, k]
    order = time_order_once(sub.t, r, tag, source)
    return sub.t[order], r[order], [sub.points[k] for k in order]
