"""Channel calibration at surveyed reference points (paper section 2, Eq. 3-4).

Model, Eq. (2) without the environmental term: ``measured = (1 + dSF) * true + B + u`` for each tag-anchor
channel. Fit, Eq. (3)-(4): least squares of ``measured - true = [true, 1] [dSF, B]^T`` over the samples taken
on surveyed points (:func:`fit_calibration`; the fit itself, Huber IRLS with ``robust=True``, is
:mod:`uwbcli.calibrate.fit`).
The stage's entry point :func:`calibrate_at_points` keeps the labelled epochs of the point sessions (checking
their labels) and fits the table. Compensation, Eq. (5), is :class:`uwbcli.model.CalibrationApplier`. See
docs/calibration.md.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from uwbcli.algorithms.integrity import IntegrityLimits
from uwbcli.algorithms.robust import POINT_FIT_HUBER_K
from uwbcli.calibrate.common import finite_or_none, time_order_once
from uwbcli.calibrate.fit import GroupedFit, common_bias, distinct_counts, fit_grouped
from uwbcli.errors import UwbError
from uwbcli.model import CalibrationTable, ChannelCalibration, Epoch, ErrorStats, RangeTable, Site

# identifiability of a channel's (dSF, B) (docs/calibration.md, "When a channel is not identifiable")
MIN_DISTANCE_SPREAD_M = 0.5  # true distances spanning less: dSF is not identifiable, the bias alone is fitted
MAX_CONDITION = 1e4  # condition number of the channel's column-scaled 2x2 normal matrix above which: the same
SE_WARN_SCALE = 0.02  # a standard error of dSF above this (iid or by point, the larger): warned
SE_WARN_BIAS_M = 0.10  # ... of B above this (m): warned
BIAS_ONLY = "bias-only"  # a channel's extra["fit"] when dSF was not identifiable (dSF = 0)


@dataclass
class PointCalibration:
    """What :func:`calibrate_at_points` gives: the table and what the caller may want to say about it."""

    table: CalibrationTable
    unlabelled: int  # epochs without a point label: ignored
    absent_channels: list[str]  # "T0-A3": channels of the sessions' tags with no range at the points
    warnings: list[str] = field(default_factory=list)  # identifiability: bias-only channels, large errors


def labelled_epochs(epochs: Iterable[Epoch], site: Site, site_name: str, source: str | None = None
                    ) -> tuple[list[Epoch], int]:
    """The epochs of a point session that carry a point label, and how many did not. Raises :class:`UwbError`
    for a label that is not a reference point of the site (``site_name``: how to name the site file)."""
    out = []
    unlabelled = 0
    for epoch in epochs:
        if epoch.point is None:
            unlabelled += 1
            continue
        if epoch.point not in site.reference_points:
            raise UwbError(f"point {epoch.point!r} (tag {epoch.tag}, t={epoch.t}) is not a reference point "
                           f"of {site_name}", source=source)
        out.append(epoch)
    return out, unlabelled


def calibrate_at_points(sessions: Iterable[tuple[str, Iterable[Epoch]]], site: Site, site_name: str, *,
                        robust: bool = False, huber_k: float = POINT_FIT_HUBER_K, min_points: int = 2,
                        source: str | None = None) -> PointCalibration:
    """The stage: point sessions ``(source, epochs)`` in, the calibration table (:func:`fit_calibration` of
    their labelled epochs) out. ``source`` names all the sessions in the fit's errors."""
    epochs: list[Epoch] = []
    unlabelled = 0
    for name, session in sessions:
        labelled, ignored = labelled_epochs(session, site, site_name, name)
        epochs.extend(labelled)
        unlabelled += ignored
    table = RangeTable.from_epochs(epochs)
    for tag in table.tag_ids():  # one session given twice (p01.csv and p01.mcap): its samples would count twice
        sub = table.select_tag(tag)
        time_order_once(sub.t, sub.ranges, tag, source)
    from uwbcli.model.scale import scale_warnings

    warnings: list[str] = scale_warnings(site, table.ranges, None, source, table.anchors)  # ranges in mm: said first
    units = list(warnings)
    try:
        cal = fit_calibration(table, site, robust=robust, huber_k=huber_k, min_points=min_points, source=source,
                              warnings=warnings)
    except UwbError as err:  # a fit beyond the plausible: with ranges in mm, the likely reason goes with it
        if not units:
            raise
        raise UwbError(f"{err.message} ({units[0]})", source=err.source, line=err.line, field=err.field) from None
    fitted = {(c.tag, c.anchor) for c in cal.channels}
    absent = [f"{t}-{a}" for t in table.tag_ids() for a in site.anchor_ids if (t, a) not in fitted]
    return PointCalibration(cal, unlabelled, absent, warnings)


def reference_distances(table: RangeTable, site: Site, source: str | None = None) -> np.ndarray:
    """True tag-anchor distances (n, m) of a range table's labelled epochs (NaN where unlabelled).

    3D when the site's anchors have z: from each point's own (x, y, z), so points at several heights may
    share one session set; a point without z stands at the site's ``tag_height`` (:func:`_point_xyz`).
    Errors name an unknown point label or an anchor of the log that the site lacks.
    """
    site.check_anchors(table.anchors, source)
    labels = [p for p in dict.fromkeys(table.points) if p is not None]
    for label in labels:
        if label not in site.reference_points:
            known = ", ".join(list(site.reference_points)[:8]) or "none"
            more = ", ..." if len(site.reference_points) > 8 else ""
            raise UwbError(f"point {label!r} is not a reference point of the site (known: {known}{more})",
                           source=source)
    out = np.full(table.ranges.shape, np.nan)
    if not labels:
        return out
    index = {p: i for i, p in enumerate(labels)}
    coords = np.array([_point_xyz(site, p, source) for p in labels], dtype=float)
    idx = np.array([index.get(p, -1) if p is not None else -1 for p in table.points], dtype=np.intp)
    anchors = site.anchor_array(table.anchors)
    rows = idx >= 0
    d = coords[idx[rows]][:, None, :] - anchors[None, :, :]
    out[rows] = np.sqrt((d ** 2).sum(axis=2))
    return out


def _point_xyz(site: Site, point: str, source: str | None) -> tuple[float, ...]:
    """A reference point's coordinates in the anchors' dimension: on a 3D site a point given as (x, y) is at
    the site's tag height (:class:`UwbError` if the site has none)."""
    xyz = tuple(site.reference_points[point])
    if site.dim == 3 and len(xyz) == 2:
        if site.tag_height is None:
            raise UwbError(f"reference point {point!r} has no z and the site has no tag height: give the point's z "
                           f"or add \"tag_height\" to the site file", source=source)
        xyz = xyz + (float(site.tag_height),)
    return xyz


def fit_calibration(table: RangeTable, site: Site, *, robust: bool = False, huber_k: float = POINT_FIT_HUBER_K,
                    min_points: int = 2, source: str | None = None, limits: IntegrityLimits | None = None,
                    warnings: list[str] | None = None) -> CalibrationTable:
    """The calibration table of a labelled range log (section 4.1): Eq. (3)-(4) per channel (tag, anchor).

    Only epochs with a ``point`` label are used; each channel's samples are its non-empty ranges there.
    ``before`` is the error ``measured - true``; ``after`` is ``Eq. 5 (measured) - true``. Per channel,
    ``extra`` holds the standard errors ``scale_factor_error_std`` and ``bias_std_m`` (and, robust,
    ``downweighted``: samples with Huber weight < 1).

    ``common_bias_m`` is the least-squares channel-common bias: one B over every sample of every channel
    with dSF = 0, i.e. the mean of ``measured - true`` (the robust fit: its Huber location) -- what the
    ``-C`` methods estimate. Per tag (each tag's filter has its own) it is in ``extra["common_bias_by_tag_m"]``.

    Identifiability, per channel: where the true distances span less than ``MIN_DISTANCE_SPREAD_M`` (one
    distance, or points a few cm apart) or the column-scaled normal matrix has a condition number above
    ``MAX_CONDITION``, dSF is not identifiable: the bias alone is fitted (dSF = 0, ``extra["fit"] =
    "bias-only"``) and ``warnings`` says so; standard errors above ``SE_WARN_SCALE`` / ``SE_WARN_BIAS_M`` are
    warned about. A result beyond ``limits`` (``max_scale_error``, ``max_bias_m``) is refused.

    Raises :class:`UwbError`: no labelled epoch; an unknown label or anchor; a channel whose samples come
    from fewer than ``min_points`` distinct points (or from one point: 1 distinct true distance); a channel
    whose fit is implausible (beyond ``limits``, default :class:`IntegrityLimits`).
    """
    limits = limits or IntegrityLimits()
    warnings = warnings if warnings is not None else []
    if min_points < 2:
        raise UwbError(f"--min-points must be at least 2 (two distances separate scale factor from bias), "
                       f"got {min_points}")
    true = reference_distances(table, site, source)
    labelled = np.array([p is not None for p in table.points], dtype=bool)
    if not labelled.any():
        raise UwbError("no epoch carries a reference-point label (a 'point' column in CSV, 'point' in MCAP; "
                       "record calibration sessions with `uwb record --point P03`)", source=source)
    tags = list(dict.fromkeys(g for g, lab in zip(table.tags, labelled) if lab))
    anchor_order = [a for a in site.anchor_ids if a in table.anchors]
    col = np.array([table.anchors.index(a) for a in anchor_order], dtype=np.intp)
    tag_idx = np.array([tags.index(g) if lab else -1 for g, lab in zip(table.tags, labelled)], dtype=np.intp)
    m = len(anchor_order)
    meas = table.ranges[:, col]
    true = true[:, col]
    ok = labelled[:, None] & np.isfinite(meas) & np.isfinite(true)
    rows, cols = np.nonzero(ok)
    group_all = tag_idx[rows] * m + cols
    r = true[rows, cols]
    y = meas[rows, cols]
    k = len(tags) * m
    point_ids = {p: i for i, p in enumerate(dict.fromkeys(p for p in table.points if p is not None))}
    point_of_row = np.array([point_ids[p] if p is not None else -1 for p in table.points], dtype=np.int64)
    n_points = distinct_counts(group_all, point_of_row[rows].astype(float), k, tolerance=1.0)
    n_dist = distinct_counts(group_all, r, k)
    counts = np.bincount(group_all, minlength=k)
    present = counts > 0
    spread, condition = _identifiability(group_all, r, k)
    bias_only = np.zeros(k, dtype=bool)
    for c in np.nonzero(present)[0]:
        name = f"{tags[c // m]}-{anchor_order[c % m]}"
        if n_dist[c] < 2 and n_points[c] < 2:
            raise UwbError(f"channel {name}: its {counts[c]} samples come from {n_dist[c]} distinct true "
                           f"distance(s); the fit of scale factor and bias needs at least 2 (Eq. 4 is singular): "
                           f"record at more reference points", source=source)
        if n_points[c] < min_points:
            raise UwbError(f"channel {name}: samples at {n_points[c]} reference point(s), fewer than "
                           f"--min-points {min_points}: record at more reference points", source=source)
        if n_dist[c] < 2 or spread[c] < MIN_DISTANCE_SPREAD_M or not condition[c] <= MAX_CONDITION:
            bias_only[c] = True
            warnings.append(f"channel {name}: its true distances span only {spread[c]:.3f} m over {n_points[c]} "
                            f"point(s) (< {MIN_DISTANCE_SPREAD_M:g} m; normal matrix condition {condition[c]:.2g}): "
                            f"the scale-factor error is not identifiable, fitted the bias alone (dSF = 0)")
    # renumber present channels densely
    dense = np.cumsum(present) - 1
    g = dense[group_all]
    kept = np.nonzero(present)[0]
    fit = fit_grouped(g, r, y, len(kept), robust=robust, huber_k=huber_k)
    only = bias_only[kept]
    if only.any():  # dSF = 0: B is the location of measured - true (mean, or Huber's)
        loc, loc_se = common_bias(y - r, g, len(kept), robust, huber_k)
        fit.dsf = np.where(only, 0.0, fit.dsf)
        fit.bias = np.where(only, loc, fit.bias)
        fit.dsf_se = np.where(only, np.nan, fit.dsf_se)
        fit.bias_se = np.where(only, loc_se, fit.bias_se)
        rows_only = only[g]
        fit.residual = np.where(rows_only, y - r - fit.bias[g], fit.residual)
        fit.weight = np.where(rows_only, 1.0, fit.weight)
    for i, c in enumerate(kept):
        name = f"{tags[c // m]}-{anchor_order[c % m]}"
        dsf, b = float(fit.dsf[i]), float(fit.bias[i])
        if not (abs(dsf) <= limits.max_scale_error and abs(b) <= limits.max_bias_m):
            raise UwbError(f"channel {name}: the fit gives dSF {dsf:+.4f}, B {b:+.3f} m, beyond the plausible "
                           f"|dSF| <= {limits.max_scale_error:g}, |B| <= {limits.max_bias_m:g} m (its true distances "
                           f"span {spread[c]:.2f} m over {n_points[c]} points): record at points spread over more "
                           f"distances, or check the site and the point labels", source=source)
    err_before = y - r
    scale = 1.0 + fit.dsf
    err_after = fit.residual / scale[g]  # (y - B)/(1 + dSF) - r, rearranged
    nk = fit.n.astype(float)

    def mean_std(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        mean = np.bincount(g, values, len(kept)) / nk
        var = np.bincount(g, (values - mean[g]) ** 2, len(kept)) / np.maximum(nk - 1, 1)
        return mean, np.sqrt(var)

    bm, bs = mean_std(err_before)
    am, as_ = mean_std(err_after)
    by_point = _by_point(g, point_of_row[rows], r, fit, err_after, len(kept))
    for key in ("scale_factor_error_std_by_point", "bias_std_by_point_m"):  # a 2-parameter sandwich: not these
        by_point[key] = np.where(only, np.nan, by_point[key])
    for i, c in enumerate(kept):
        se_s = np.nanmax([fit.dsf_se[i], by_point["scale_factor_error_std_by_point"][i], 0.0])
        se_b = np.nanmax([fit.bias_se[i], by_point["bias_std_by_point_m"][i], 0.0])
        if se_s > SE_WARN_SCALE or se_b > SE_WARN_BIAS_M:
            warnings.append(f"channel {tags[c // m]}-{anchor_order[c % m]}: weakly identified: standard error of "
                            f"dSF {se_s:.4f}, of B {se_b:.3f} m (thresholds {SE_WARN_SCALE:g}, {SE_WARN_BIAS_M:g} m; "
                            f"the larger of the iid and by-point ones): record at more points, over more distances")
    channels = []
    for i, c in enumerate(kept):
        extra: dict[str, Any] = {"scale_factor_error_std": finite_or_none(fit.dsf_se[i]),
                                 "bias_std_m": finite_or_none(fit.bias_se[i])}
        extra.update({key: finite_or_none(values[i]) for key, values in by_point.items()})
        if robust:
            extra["downweighted"] = int(fit.downweighted[i])
        if only[i]:
            extra["fit"] = BIAS_ONLY
        channels.append(ChannelCalibration(
            tag=tags[c // m], anchor=anchor_order[c % m],
            scale_factor_error=float(fit.dsf[i]), bias_m=float(fit.bias[i]),
            samples=int(fit.n[i]), points=int(n_points[c]),
            before=ErrorStats(float(bm[i]), float(bs[i])), after=ErrorStats(float(am[i]), float(as_[i])),
            extra=extra,
        ))
    tag_of_sample = tag_idx[rows]
    common, common_se = common_bias(err_before, np.zeros(len(err_before), dtype=np.intp), 1, robust, huber_k)
    by_tag, _ = common_bias(err_before, tag_of_sample, len(tags), robust, huber_k)
    table_extra: dict[str, Any] = {
        "method": "huber" if robust else "least-squares",
        "common_bias_std_m": finite_or_none(common_se[0]),
        "common_bias_by_tag_m": {t: float(b) for t, b in zip(tags, by_tag)},
    }
    if robust:
        table_extra["huber_k"] = huber_k
        table_extra["scale"] = "1.4826 MAD of the channel's residuals, re-estimated each iteration"
    return CalibrationTable(channels=channels, common_bias_m=float(common[0]), extra=table_extra)


def _identifiability(group: np.ndarray, r: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Per channel: the span (max - min) of its true distances, and the condition number of its 2x2 normal
    matrix ``[[sum r^2, sum r], [sum r, n]]`` scaled to unit diagonal, ``(1 + c) / (1 - c)`` with ``c = sum r /
    sqrt(n sum r^2)`` (about ``4 (mean r / std r)^2``: large when the distances hardly vary)."""
    lo = np.full(k, np.inf)
    hi = np.full(k, -np.inf)
    np.minimum.at(lo, group, r)
    np.maximum.at(hi, group, r)
    n = np.bincount(group, minlength=k).astype(float)
    s1 = np.bincount(group, r, k)
    s2 = np.bincount(group, r * r, k)
    with np.errstate(invalid="ignore", divide="ignore"):
        c = np.clip(s1 / np.sqrt(n * s2), -1.0, 1.0)
        condition = np.where(c < 1.0, (1.0 + c) / (1.0 - c), np.inf)
    return hi - lo, condition


def _by_point(g: np.ndarray, point: np.ndarray, r: np.ndarray, fit: GroupedFit, err_after: np.ndarray,
              k: int) -> dict[str, np.ndarray]:
    """What the per-point structure of the residuals says (samples at one point are not independent).

    * ``scale_factor_error_std_by_point``, ``bias_std_by_point_m``: cluster-robust (sandwich, clusters =
      reference points, G/(G-1) correction) standard errors. They hold when a point's samples share an error
      (pose, orientation, multipath at that spot) that the per-sample ones treat as independent noise.
    * ``between_point_std_m``: the std across points of the per-point mean error after calibration;
      ``within_point_std_m``: the pooled std of the samples around their point's mean (the noise).
    """
    keys, cl = np.unique(g.astype(np.int64) * (int(point.max()) + 1) + point, return_inverse=True)
    chan = (keys // (int(point.max()) + 1)).astype(np.intp)
    n_cl = np.bincount(chan, minlength=k).astype(float)
    we = fit.weight * fit.residual
    s1 = np.bincount(cl, we * r)
    s0 = np.bincount(cl, we)
    a11 = np.bincount(chan, s1 * s1, k)
    a10 = np.bincount(chan, s1 * s0, k)
    a00 = np.bincount(chan, s0 * s0, k)
    w = fit.weight
    m11 = np.bincount(g, w * r * r, k)
    m10 = np.bincount(g, w * r, k)
    m00 = np.bincount(g, w, k)
    det = m11 * m00 - m10 * m10
    with np.errstate(invalid="ignore", divide="ignore"):
        # inv = [[m00, -m10], [-m10, m11]] / det ; cov = inv A inv
        i11, i10, i00 = m00 / det, -m10 / det, m11 / det
        corr = n_cl / (n_cl - 1)
        v_sf = corr * (i11 * i11 * a11 + 2 * i11 * i10 * a10 + i10 * i10 * a00)
        v_b = corr * (i10 * i10 * a11 + 2 * i10 * i00 * a10 + i00 * i00 * a00)
        size = np.bincount(cl).astype(float)
        mean_cl = np.bincount(cl, err_after) / size
        grand = np.bincount(chan, mean_cl, k) / n_cl
        between = np.sqrt(np.bincount(chan, (mean_cl - grand[chan]) ** 2, k) / (n_cl - 1))
        n = np.bincount(g, minlength=k).astype(float)
        within = np.sqrt(np.bincount(g, (err_after - mean_cl[cl]) ** 2, k) / (n - n_cl))
    return {"scale_factor_error_std_by_point": np.sqrt(v_sf), "bias_std_by_point_m": np.sqrt(v_b),
            "between_point_std_m": between, "within_point_std_m": within}


