"""Channel calibration (paper section 2): the table, fitting it at reference points, applying it (Eq. 5).

Model, Eq. (2) without the environmental term: ``measured = (1 + dSF) * true + B + u`` for each tag-anchor
channel. Fit, Eq. (3)-(4): least squares of ``measured - true = [true, 1] [dSF, B]^T`` over the samples taken
on surveyed points (:func:`fit_calibration`, :func:`fit_channel`; Huber IRLS with ``robust=True``).
Compensation, Eq. (5): ``r = (measured - B) / (1 + dSF)`` (:class:`CalibrationApplier`). See
docs/calibration.md.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from uwbcli.errors import UwbError
from uwbcli.model.calibration import CalibrationTable, ChannelCalibration, ErrorStats

if TYPE_CHECKING:
    import numpy as np

    from uwbcli.model import RangeTable, Site

# ------------------------------------------------------------------------------------------------- fitting
#
# Everything below is vectorised over channels: samples are flattened to (channel index, true distance,
# measured range) triples and every per-channel sum is one ``np.bincount``.

HUBER_K = 1.345  # Huber's tuning constant: 95 % efficiency at the Gaussian
MAD_TO_SIGMA = 1.4826  # 1 / Phi^-1(3/4): MAD -> sigma for Gaussian residuals
DISTINCT_TOLERANCE_M = 1e-6  # true distances closer than this count as one distance (singular fit)


@dataclass
class ChannelFit:
    """The fit of Eq. (3)-(4) for one channel (arrays of these come out of :func:`fit_grouped`)."""

    scale_factor_error: float
    bias_m: float
    scale_factor_error_std: float | None  # standard error of the estimate; None when n <= 2 (no dof)
    bias_std_m: float | None
    samples: int
    downweighted: int = 0  # robust fit: samples with a Huber weight below 1


@dataclass
class _Grouped:
    dsf: "np.ndarray"
    bias: "np.ndarray"
    dsf_se: "np.ndarray"  # NaN where undefined
    bias_se: "np.ndarray"
    n: "np.ndarray"
    downweighted: "np.ndarray"
    residual: "np.ndarray"  # per sample: y - dSF r - B (metres, measured-range units)
    weight: "np.ndarray"  # per sample: the final IRLS weight (1 for least squares)


def _group_median(values: "np.ndarray", group: "np.ndarray", count: "np.ndarray") -> "np.ndarray":
    """Median of ``values`` within each group (groups with no sample give NaN)."""
    import numpy as np

    order = np.lexsort((values, group))
    v = values[order]
    start = np.concatenate([[0], np.cumsum(count)[:-1]])
    lo = start + (count - 1) // 2
    hi = start + count // 2
    ok = count > 0
    out = np.full(len(count), np.nan)
    out[ok] = 0.5 * (v[lo[ok]] + v[hi[ok]])
    return out


def _wls(group: "np.ndarray", r: "np.ndarray", y: "np.ndarray", w: "np.ndarray", k: int):
    """Weighted least squares of y = dSF r + B per group, on centred sums (well conditioned)."""
    import numpy as np

    sw = np.bincount(group, w, k)
    with np.errstate(invalid="ignore", divide="ignore"):
        mr = np.bincount(group, w * r, k) / sw
        my = np.bincount(group, w * y, k) / sw
        rc = r - mr[group]
        yc = y - my[group]
        srr = np.bincount(group, w * rc * rc, k)
        sry = np.bincount(group, w * rc * yc, k)
        dsf = sry / srr
    bias = my - dsf * mr
    return dsf, bias


def fit_grouped(group: "np.ndarray", true_m: "np.ndarray", measured_m: "np.ndarray", n_groups: int, *,
                robust: bool = False, huber_k: float = HUBER_K, max_iterations: int = 50,
                tolerance: float = 1e-12) -> _Grouped:
    """Eq. (3)-(4) for many channels at once: ``measured - true = dSF * true + B`` per ``group``.

    Least squares (the paper), or with ``robust`` a Huber M-estimate by iteratively reweighted least squares:
    weights ``min(1, k / |e / s|)`` with ``s = 1.4826 * MAD`` of the channel's residuals, re-estimated at each
    iteration (so NLOS excesses, which are positive and large, get weight ~ k s / e). Standard errors: OLS
    ``s^2 (H^T H)^-1`` with ``s^2 = sum e^2 / (n - 2)``; Huber: Huber's (1981) asymptotic covariance
    ``K^2 [sum psi^2 / (n - 2)] / mean(psi')^2 * s^2 (H^T H)^-1`` (statsmodels RLM's "H1").
    Groups with fewer than 2 distinct distances give NaN parameters (callers check :func:`distinct_counts`).
    """
    import numpy as np

    group = np.asarray(group, dtype=np.intp)
    r = np.asarray(true_m, dtype=float)
    y = np.asarray(measured_m, dtype=float) - r
    k = n_groups
    n = np.bincount(group, minlength=k)
    w = np.ones_like(r)
    dsf, bias = _wls(group, r, y, w, k)
    e = y - dsf[group] * r - bias[group]
    scale = np.full(k, np.nan)
    if robust:
        for _ in range(max_iterations):
            med = _group_median(e, group, n)
            scale = MAD_TO_SIGMA * _group_median(np.abs(e - med[group]), group, n)
            # a channel whose residuals are mostly identical (mm-quantised ranges): fall back to their std
            sd = np.sqrt(np.bincount(group, e * e, k) / np.maximum(n, 1))
            scale = np.where(scale > 0, scale, sd)
            s = scale[group]
            with np.errstate(invalid="ignore", divide="ignore"):
                z = np.abs(e) / s
            w = np.where((s > 0) & (z > huber_k), huber_k / np.where(z > 0, z, 1.0), 1.0)
            new_dsf, new_bias = _wls(group, r, y, w, k)
            change = np.nanmax(np.abs(np.concatenate([new_dsf - dsf, new_bias - bias])), initial=0.0)
            dsf, bias = new_dsf, new_bias
            e = y - dsf[group] * r - bias[group]
            if not change > tolerance:
                break
    # (H^T H)^-1 of the unweighted design: [[1/Srr, -mr/Srr], [., 1/n + mr^2/Srr]]
    with np.errstate(invalid="ignore", divide="ignore"):
        mr = np.bincount(group, r, k) / n
        srr = np.bincount(group, (r - mr[group]) ** 2, k)
        dof = np.where(n > 2, n - 2, np.nan)
        if robust:
            s = scale[group]
            z = np.where(s > 0, e / np.where(s > 0, s, 1.0), 0.0)
            psi = np.clip(z, -huber_k, huber_k)
            dpsi = (np.abs(z) <= huber_k).astype(float)
            m = np.bincount(group, dpsi, k) / n
            var_d = np.bincount(group, (dpsi - m[group]) ** 2, k) / n
            kappa = 1.0 + 2.0 / n * var_d / m ** 2
            s2 = kappa ** 2 * (np.bincount(group, psi * psi, k) / dof) / m ** 2 * scale ** 2
        else:
            s2 = np.bincount(group, e * e, k) / dof
        dsf_se = np.sqrt(s2 / srr)
        bias_se = np.sqrt(s2 * (1.0 / n + mr ** 2 / srr))
    downweighted = np.bincount(group, (w < 1.0).astype(float), k).astype(int)
    return _Grouped(dsf, bias, dsf_se, bias_se, n, downweighted, e, w)


def fit_channel(true_m: "np.ndarray", measured_m: "np.ndarray", *, robust: bool = False,
                huber_k: float = HUBER_K) -> ChannelFit:
    """Eq. (4) for one channel: ``measured = (1 + dSF) true + B`` from paired samples (metres).

    Raises :class:`UwbError` when the samples hold fewer than two distinct true distances (H is singular).
    """
    import numpy as np

    r = np.asarray(true_m, dtype=float).ravel()
    meas = np.asarray(measured_m, dtype=float).ravel()
    if r.shape != meas.shape:
        raise UwbError(f"{len(r)} true distances but {len(meas)} measured ranges")
    ok = np.isfinite(r) & np.isfinite(meas)
    r, meas = r[ok], meas[ok]
    group = np.zeros(len(r), dtype=np.intp)
    if distinct_counts(group, r, 1)[0] < 2:
        raise UwbError("the samples hold fewer than 2 distinct true distances: scale factor and bias are not "
                       "separable (Eq. 4 is singular)")
    g = fit_grouped(group, r, meas, 1, robust=robust, huber_k=huber_k)
    return ChannelFit(float(g.dsf[0]), float(g.bias[0]), _opt(g.dsf_se[0]), _opt(g.bias_se[0]), int(g.n[0]),
                      int(g.downweighted[0]))


def _opt(value: float) -> float | None:
    import math

    value = float(value)
    return value if math.isfinite(value) else None


def distinct_counts(group: "np.ndarray", values: "np.ndarray", n_groups: int,
                    tolerance: float = DISTINCT_TOLERANCE_M) -> "np.ndarray":
    """How many distinct values (to ``tolerance``) each group holds."""
    import numpy as np

    if len(values) == 0:
        return np.zeros(n_groups, dtype=int)
    q = np.round(np.asarray(values, dtype=float) / tolerance).astype(np.int64)
    pairs = np.unique(np.column_stack([np.asarray(group, dtype=np.int64), q]), axis=0)
    return np.bincount(pairs[:, 0], minlength=n_groups)


def reference_distances(table: "RangeTable", site: "Site", source: str | None = None) -> "np.ndarray":
    """True tag-anchor distances (n, m) of a range table's labelled epochs (NaN where unlabelled).

    3D when the site's anchors (and so its reference points) have z. Errors name an unknown point label or
    an anchor of the log that the site lacks.
    """
    import numpy as np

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


def fit_calibration(table: "RangeTable", site: "Site", *, robust: bool = False, huber_k: float = HUBER_K,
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
    import numpy as np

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

    def mean_std(values: "np.ndarray") -> tuple["np.ndarray", "np.ndarray"]:
        mean = np.bincount(g, values, len(kept)) / nk
        var = np.bincount(g, (values - mean[g]) ** 2, len(kept)) / np.maximum(nk - 1, 1)
        return mean, np.sqrt(var)

    bm, bs = mean_std(err_before)
    am, as_ = mean_std(err_after)
    by_point = _by_point(g, point_of_row[rows], r, fit, err_after, len(kept))
    channels = []
    for i, c in enumerate(kept):
        extra: dict[str, Any] = {"scale_factor_error_std": _opt(fit.dsf_se[i]), "bias_std_m": _opt(fit.bias_se[i])}
        extra.update({key: _opt(values[i]) for key, values in by_point.items()})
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
    common, common_se = _common_bias(err_before, np.zeros(len(err_before), dtype=np.intp), 1, robust, huber_k)
    by_tag, _ = _common_bias(err_before, tag_of_sample, len(tags), robust, huber_k)
    table_extra: dict[str, Any] = {
        "method": "huber" if robust else "least-squares",
        "common_bias_std_m": _opt(common_se[0]),
        "common_bias_by_tag_m": {t: float(b) for t, b in zip(tags, by_tag)},
    }
    if robust:
        table_extra["huber_k"] = huber_k
        table_extra["scale"] = "1.4826 MAD of the channel's residuals, re-estimated each iteration"
    return CalibrationTable(channels=channels, common_bias_m=float(common[0]), extra=table_extra)


def _by_point(g: "np.ndarray", point: "np.ndarray", r: "np.ndarray", fit: _Grouped, err_after: "np.ndarray",
              k: int) -> dict[str, "np.ndarray"]:
    """What the per-point structure of the residuals says (samples at one point are not independent).

    * ``scale_factor_error_std_by_point``, ``bias_std_by_point_m``: cluster-robust (sandwich, clusters =
      reference points, G/(G-1) correction) standard errors. They hold when a point's samples share an error
      (pose, orientation, multipath at that spot) that the per-sample ones treat as independent noise.
    * ``between_point_std_m``: the std across points of the per-point mean error after calibration;
      ``within_point_std_m``: the pooled std of the samples around their point's mean (the noise).
    """
    import numpy as np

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


def _common_bias(err: "np.ndarray", group: "np.ndarray", k: int, robust: bool,
                 huber_k: float) -> tuple["np.ndarray", "np.ndarray"]:
    """One bias per group with dSF = 0: the mean of the errors, or their Huber location (IRLS, MAD scale)."""
    import numpy as np

    n = np.bincount(group, minlength=k).astype(float)
    w = np.ones_like(err)
    loc = np.bincount(group, err, k) / n
    if robust:
        for _ in range(50):
            e = err - loc[group]
            s = MAD_TO_SIGMA * _group_median(np.abs(e - _group_median(e, group, n.astype(int))[group]), group,
                                             n.astype(int))
            s = np.where(s > 0, s, np.sqrt(np.bincount(group, e * e, k) / n))[group]
            with np.errstate(invalid="ignore", divide="ignore"):
                z = np.abs(e) / s
            w = np.where((s > 0) & (z > huber_k), huber_k / np.where(z > 0, z, 1.0), 1.0)
            new = np.bincount(group, w * err, k) / np.bincount(group, w, k)
            done = np.nanmax(np.abs(new - loc)) <= 1e-12
            loc = new
            if done:
                break
    with np.errstate(invalid="ignore", divide="ignore"):
        var = np.bincount(group, (err - loc[group]) ** 2, k) / np.maximum(n - 1, 1)
        se = np.sqrt(var / n)  # robust: the plain formula, a slight overstatement when outliers are present
    return loc, se
