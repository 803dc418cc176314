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

from dataclasses import dataclass
from typing import Any, Iterable

import numpy as np

from uwbcli.algorithms.robust import POINT_FIT_HUBER_K
from uwbcli.calibrate.common import finite_or_none
from uwbcli.calibrate.fit import GroupedFit, common_bias, distinct_counts, fit_grouped
from uwbcli.errors import UwbError
from uwbcli.model import CalibrationTable, ChannelCalibration, Epoch, ErrorStats, RangeTable, Site


@dataclass
class PointCalibration:
    """What :func:`calibrate_at_points` gives: the table and what the caller may want to say about it."""

    table: CalibrationTable
    unlabelled: int  # epochs without a point label: ignored
    absent_channels: list[str]  # "T0-A3": channels of the sessions' tags with no range at the points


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
    cal = fit_calibration(table, site, robust=robust, huber_k=huber_k, min_points=min_points, source=source)
    fitted = {(c.tag, c.anchor) for c in cal.channels}
    absent = [f"{t}-{a}" for t in table.tag_ids() for a in site.anchor_ids if (t, a) not in fitted]
    return PointCalibration(cal, unlabelled, absent)


def reference_distances(table: RangeTable, site: Site, source: str | None = None) -> np.ndarray:
    """True tag-anchor distances (n, m) of a range table's labelled epochs (NaN where unlabelled).

    3D when the site's anchors (and so its reference points) have z. Errors name an unknown point label or
    an anchor of the log that the site lacks.
    """
    unknown_anchors = [a for a in table.anchors if a not in site.anchors]
    if unknown_anchors:
        raise UwbError(f"the log has ranges to anchor(s) {', '.join(unknown_anchors)} that the site does not "
                       f"define (site anchors: {', '.join(site.anchor_ids)})", source=source)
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
    coords = np.array([site.reference_points[p] for p in labels], dtype=float)
    idx = np.array([index.get(p, -1) if p is not None else -1 for p in table.points], dtype=np.intp)
    anchors = site.anchor_array(table.anchors)
    rows = idx >= 0
    d = coords[idx[rows]][:, None, :] - anchors[None, :, :]
    out[rows] = np.sqrt((d ** 2).sum(axis=2))
    return out


def fit_calibration(table: RangeTable, site: Site, *, robust: bool = False, huber_k: float = POINT_FIT_HUBER_K,
                    min_points: int = 2, source: str | None = None) -> CalibrationTable:
    """The calibration table of a labelled range log (section 4.1): Eq. (3)-(4) per channel (tag, anchor).

    Only epochs with a ``point`` label are used; each channel's samples are its non-empty ranges there.
    ``before`` is the error ``measured - true``; ``after`` is ``Eq. 5 (measured) - true``. Per channel,
    ``extra`` holds the standard errors ``scale_factor_error_std`` and ``bias_std_m`` (and, robust,
    ``downweighted``: samples with Huber weight < 1).

    ``common_bias_m`` is the least-squares channel-common bias: one B over every sample of every channel
    with dSF = 0, i.e. the mean of ``measured - true`` (the robust fit: its Huber location) -- what the
    ``-C`` methods estimate. Per tag (each tag's filter has its own) it is in ``extra["common_bias_by_tag_m"]``.

    Raises :class:`UwbError`: no labelled epoch; an unknown label or anchor; a channel whose samples come
    from fewer than ``min_points`` distinct points or 2 distinct true distances (singular fit).
    """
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
    for c in np.nonzero(present)[0]:
        name = f"{tags[c // m]}-{anchor_order[c % m]}"
        if n_dist[c] < 2:
            raise UwbError(f"channel {name}: its {counts[c]} samples come from {n_dist[c]} distinct true "
                           f"distance(s); the fit of scale factor and bias needs at least 2 (Eq. 4 is singular): "
                           f"record at more reference points", source=source)
        if n_points[c] < min_points:
            raise UwbError(f"channel {name}: samples at {n_points[c]} reference point(s), fewer than "
                           f"--min-points {min_points}: record at more reference points", source=source)
    # renumber present channels densely
    dense = np.cumsum(present) - 1
    g = dense[group_all]
    kept = np.nonzero(present)[0]
    fit = fit_grouped(g, r, y, len(kept), robust=robust, huber_k=huber_k)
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
    channels = []
    for i, c in enumerate(kept):
        extra: dict[str, Any] = {"scale_factor_error_std": finite_or_none(fit.dsf_se[i]),
                                 "bias_std_m": finite_or_none(fit.bias_se[i])}
        extra.update({key: finite_or_none(values[i]) for key, values in by_point.items()})
        if robust:
            extra["downweighted"] = int(fit.downweighted[i])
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
    # inv = [[m00, -m10], [-m10, m11]] / det ; cov = inv A inv
    i11, i10, i00 = m00 / det, -m10 / det, m11 / det
    with np.errstate(invalid="ignore", divide="ignore"):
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


