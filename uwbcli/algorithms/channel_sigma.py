"""The channels' errors of Eq. 2 in a fix's reported 1-sigma (``sx``, ``sy``).

Eq. 2: a channel's range is ``r_i = (1 + dSF_i) d_i + beta_i + v_i``. Every method's own covariance (the
least-squares ``(H^T H)^-1 s^2`` or a filter's P) carries the noise v_i only (``R = s^2 I``); a constant bias
beta_i or scale-factor error dSF_i that the method does not estimate moves the fix without showing in it. To
first order a constant range error e (m,) moves a least-squares fix by ``G e``, G the position rows of
``(H^T H)^-1 H^T`` at the fix (H: rows u_i^T, the horizontal part of the unit vector from anchor i to the tag,
the slant geometry of Eq. 2 with the anchor's height above the tag), and a filter's fix, in steady state, by as
much. With the channels' errors independent, ``E[e e^T] = S = diag(sb^2 + (ss d_i)^2)`` (sb: the bias sigma, ss:
the scale-factor sigma, d_i the range), independent of the noise, so the variances add::

    reported covariance = own position block + G S G^T

(A model-free fix on calibrated ranges with one spare range or none also carries the range fault its integrity
test cannot tell from the noise: that is the test's concern, raim.add_fault_term, added by the method.)

What a method estimates is not in its term: one common bias (``-c``: H gets a column of ones, Eq. 14, so only
the channels' spread is left), one bias per channel (``-ec``, Eq. 24: the scale errors only, sb = 0, on
uncalibrated ranges; a calibration's residual is not a constant per channel, so calibrated it keeps sb), every
channel's bias and scale (selfcal: no term). A filter's fix on an epoch with fewer ranges than G needs (1 range;
G is 0 there) is the prediction from the tag's earlier epochs plus a partial update: the channels' errors it
carries are those epochs', so it gets the tag's last term (:func:`carry_channel_term`; a model-free fix is this
epoch's alone and keeps its own sigma there). Only the REPORTED sigma changes: the estimator, its P, gain, x, y
and status do not (the localize stage adds the term where it assembles a track's columns: localize/batch.py for
a whole table, localize/localizer.py for a chunk and for one epoch, the same function each time).

The values (``Tuning.channel_sigma``; None: the defaults below, by whether a calibration table was applied).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Literal

import numpy as np

from uwbcli.model import tag_rows

if TYPE_CHECKING:
    from uwbcli.algorithms.base import Estimator, Tuning

# Uncalibrated DW1000-class channels: Table 1 of the paper (its three channels' biases 0.259, 0.395, 0.579 m and
# scale-factor errors 0.0074, 0.0083, 0.0514): their root-mean-square, the sigma of a channel drawn from them
UNCALIBRATED_BIAS_SIGMA_M = 0.43  # sqrt(mean(beta^2)) = 0.431 m
UNCALIBRATED_SCALE_SIGMA = 0.030  # sqrt(mean(dSF^2)) = 0.0303
# Calibrated (Eq. 5 applied): what the calibration leaves, docs/calibration.md's LIAS table: a between-point std
# after calibration of 0.03-0.08 m (a range error that depends on where the tag is); its middle. The scale
# factor is what the calibration fits, so none is left.
CALIBRATED_BIAS_SIGMA_M = 0.05
CALIBRATED_SCALE_SIGMA = 0.0

ChannelStates = Literal["none", "common", "each", "all"]  # which channel errors a method estimates
ChannelCarry = dict[str, np.ndarray]  # tag -> the (2, 2) term of its latest row that had one (carry_channel_term)


def channel_states(cls: type[Estimator]) -> ChannelStates:
    """What of Eq. 2's channel errors ``cls`` estimates: ``none``, one ``common`` bias (-c), a bias per channel
    (``each``, -ec), or every channel's bias and scale (``all``: selfcal)."""
    if cls.family == "batch":
        return "all"
    mode = getattr(cls, "bias_mode", None)  # the tracking filters' (tracking.py)
    if mode in ("common", "each"):
        return mode
    return "common" if cls.name == "ils-c" else "none"


def valid_channel_sigma(bias_sigma_m: float, scale_sigma: float) -> bool:
    """Whether (bias sigma m, scale-factor sigma) is one ``Tuning.channel_sigma`` may hold: a bias sigma 0-1000 m,
    a scale sigma 0 to below 1 (NaN is neither); the library's check and ``--channel-sigma``'s (cli/common.py)."""
    return 0.0 <= bias_sigma_m <= 1e3 and 0.0 <= scale_sigma < 1.0


def channel_sigmas(tuning: Tuning, calibrated: bool) -> tuple[float, float]:
    """(bias sigma m, scale-factor sigma): ``tuning.channel_sigma``, or the defaults above (``calibrated``: a
    calibration table was applied to every channel)."""
    if tuning.channel_sigma is not None:
        b, s = (float(v) for v in tuning.channel_sigma)
        if not valid_channel_sigma(b, s):
            raise ValueError(f"Tuning.channel_sigma {tuning.channel_sigma!r}: bias sigma 0-1000 m, scale 0 to below 1")
        return b, s
    if calibrated:
        return CALIBRATED_BIAS_SIGMA_M, CALIBRATED_SCALE_SIGMA
    return UNCALIBRATED_BIAS_SIGMA_M, UNCALIBRATED_SCALE_SIGMA


def channel_gain(xy: np.ndarray, available: np.ndarray, anchors_xy: np.ndarray, anchor_dz: np.ndarray,
                 common: bool = False, z: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(G_x, G_y, d), each (n, m): G_x, G_y the position rows of ``(H^T H)^-1 H^T`` at the least-squares fix ``xy``
    (n, 2) from the ranges ``available`` (n, m bool), so that a constant range error e moves the fix by ``G e``
    (first order); d each anchor's slant range at the fix (Eq. 2's d_i). H's rows: u_i^T, the horizontal part
    of the unit vector from anchor i to the tag, ``anchor_dz`` (m,) each anchor's height above the tag (0 on a
    2D site); ``z`` (n,): the fix's own height offset when the height is an unknown too (``solve_z``: H gets
    the z column); ``common``: a common bias is estimated (H gets a column of ones, Eq. 14). G is 0 where the
    fix's H has fewer rows than unknowns or is singular, and where no fix (nothing to say from that epoch's
    geometry)."""
    xy = np.asarray(xy, dtype=float)
    n, m = len(xy), len(anchors_xy)
    fixed = np.isfinite(xy).all(axis=1)
    xy = np.where(fixed[:, None], xy, 0.0)  # no fix: no row of H (below), and no NaN in the sums
    dz = np.broadcast_to(np.asarray(anchor_dz, dtype=float), (n, m))
    if z is not None:
        dz = dz - np.where(fixed, np.asarray(z, dtype=float), 0.0)[:, None]
    a = np.asarray(anchors_xy, dtype=float)
    dx, dy = xy[:, :1] - a[None, :, 0], xy[:, 1:2] - a[None, :, 1]  # (n, m) each
    d = np.sqrt(dx * dx + dy * dy + dz * dz)  # slant range at the fix
    use = np.asarray(available, dtype=bool) & fixed[:, None] & (d > 0)
    inv_d = np.divide(1.0, d, out=np.zeros((n, m)), where=use)  # 0: no range, so the row of H is 0
    cols = [dx * inv_d, dy * inv_d]  # u_i = dr_i / dp: H's columns as (n, m) arrays
    if z is not None:
        cols.append(-dz * inv_d)  # dr_i / dz
    if common:
        cols.append(use.astype(float))  # dr_i / d(common bias)
    k = len(cols)
    normal: list[list[np.ndarray]] = [[] for _ in range(k)]  # H^T H, symmetric: entry arrays (n,)
    for i in range(k):
        normal[i] = [normal[j][i] if j < i else (cols[i] * cols[j]).sum(axis=1) for j in range(k)]
    rows, det = _inverse_rows(normal)  # rows 0, 1 of (H^T H)^-1, each k arrays (n,), times det
    trace = sum(normal[i][i] for i in range(k))
    ok = (use.sum(axis=1) >= k) & (det > 1e-9 * np.maximum(trace, 1e-300) ** k)
    scale = np.divide(1.0, det, out=np.zeros(n), where=ok)[:, None]
    gx, gy = (sum(row[i][:, None] * cols[i] for i in range(k)) * scale for row in rows)
    return gx, gy, np.where(use, d, 0.0)


def _inverse_rows(a: list[list[np.ndarray]]) -> tuple[list[list[np.ndarray]], np.ndarray]:
    """Rows 0 and 1 of the adjugate of the symmetric k x k matrices ``a`` (entry arrays), and their
    determinants: ``inv = adj / det``, in closed form for k = 2, 3 (a batched LAPACK inverse cost more than the
    rest of the term: 5 us an epoch), by ``np.linalg`` beyond (4 unknowns: solve_z with a common bias)."""
    k = len(a)
    if k == 2:
        return [[a[1][1], -a[0][1]], [-a[0][1], a[0][0]]], a[0][0] * a[1][1] - a[0][1] * a[0][1]
    if k == 3:
        c00 = a[1][1] * a[2][2] - a[1][2] * a[1][2]
        c01 = a[0][2] * a[1][2] - a[0][1] * a[2][2]
        c02 = a[0][1] * a[1][2] - a[1][1] * a[0][2]
        c11 = a[0][0] * a[2][2] - a[0][2] * a[0][2]
        c12 = a[0][1] * a[0][2] - a[0][0] * a[1][2]
        return [[c00, c01, c02], [c01, c11, c12]], a[0][0] * c00 + a[0][1] * c01 + a[0][2] * c02
    full = np.stack([np.stack(row, axis=-1) for row in a], axis=-2)  # (n, k, k)
    det = np.linalg.det(full)
    good = det != 0
    inv = np.zeros_like(full)
    inv[good] = np.linalg.inv(full[good]) * det[good, None, None]
    return [[inv[:, r, i] for i in range(k)] for r in (0, 1)], det


def channel_covariance(xy: np.ndarray, available: np.ndarray, anchors_xy: np.ndarray, anchor_dz: np.ndarray,
                       bias_sigma: float | np.ndarray, scale_sigma: float | np.ndarray, common: bool = False,
                       z: np.ndarray | None = None) -> np.ndarray:
    """(n, 2, 2): ``G S G^T``, the position covariance the channels' independent constant errors put into the
    fix, S = diag(bias_sigma^2 + (scale_sigma d_i)^2) (Eq. 2: beta_i and dSF_i d_i); the arguments as
    :func:`channel_gain`'s (0 where its G is)."""
    gx, gy, d = channel_gain(xy, available, anchors_xy, anchor_dz, common, z)
    s = bias_sigma ** 2 + (scale_sigma * d) ** 2
    sgx = s * gx
    cxy = (sgx * gy).sum(axis=1)
    return np.stack([np.stack([(sgx * gx).sum(axis=1), cxy], axis=1),
                     np.stack([cxy, (s * gy * gy).sum(axis=1)], axis=1)], axis=1)


def carry_channel_term(cov: np.ndarray, fixed: np.ndarray, tags: Sequence[str], last: ChannelCarry) -> None:
    """A filter's rows (module text): each row of ``cov`` (n, 2, 2) with a fix (``fixed``, n bool) whose own term
    is empty (G = 0) takes the term of its tag's latest row before it that had one, in place; ``last``: each
    tag's latest term from the rows before these (a tag's first rows before any term keep none), updated to
    these rows'. A log cut into blocks anywhere, fed in order with one ``last``, gives the rows of one block."""
    own = (cov[:, 0, 0] > 0) | (cov[:, 1, 1] > 0)
    if own.all():
        if len(own):  # every row its own term (4 anchors, no dropout): only the last ones to keep
            for tag, rows in tag_rows(tags).items():
                last[tag] = cov[rows[-1]].copy()
        return
    for tag, rows in tag_rows(tags).items():
        has = own[rows]
        latest = np.maximum.accumulate(np.where(has, np.arange(len(rows)), -1))  # this tag's latest own term
        fill = ~has & fixed[rows]
        before = fill & (latest >= 0)
        cov[rows[before]] = cov[rows[latest[before]]]
        if tag in last:
            cov[rows[fill & (latest < 0)]] = last[tag]
        if has.any():
            last[tag] = cov[rows[latest[-1]]].copy()


def add_channel_term(out: dict, ranges: np.ndarray, anchors_xy: np.ndarray, anchor_dz: np.ndarray | None,
                     cls: type[Estimator], tuning: Tuning, calibrated: bool | np.ndarray,
                     tag_height: float | None = None,
                     tags: Sequence[str] = (), carry: ChannelCarry | None = None) -> None:
    """``out``'s ``sx``, ``sy`` (n,) (a method's run or step: arrays or floats) with the channels' unmodelled
    errors added (module text), in place; ``ranges`` (n, m) the ranges the method was given (NaN: none). Nothing
    changes when the method has no sx, sy, estimates every channel, or both sigmas are 0 (the noise-only
    sigmas, exactly). A filter's rows (``tags`` (n,) their tags, ``carry`` the terms of the rows before them:
    a whole table's is ``{}``, a stream's lives as long as its estimators) carry a term where theirs is empty
    (:func:`carry_channel_term`). ``calibrated``: whether a calibration table was applied to the ranges, one
    value or one per row (a row with a range on a channel the table lacks is not: localize/ranges.py
    ``uncompensated``, the same however the log is cut)."""
    if "sx" not in out or "sy" not in out:
        return
    states = channel_states(cls)
    (cal_bias, cal_scale), (raw_bias, raw_scale) = channel_sigmas(tuning, True), channel_sigmas(tuning, False)
    if states == "each":
        raw_bias = 0.0  # Eq. 24: the per-channel biases are states; but what a calibration leaves depends on where
        # the tag is (docs/calibration.md), which a slowly walking bias does not follow: measured on LIAS
        # fast calibrated, ekf-ec 15.6 % beyond 3 sigma with sb = 0 there, as ekf without the term (15.4 %)
    rows_calibrated = np.asarray(calibrated, dtype=bool)
    some, every = bool(rows_calibrated.any()), bool(rows_calibrated.all())
    if states == "all" or ((not some or (cal_bias == 0.0 and cal_scale == 0.0))
                           and (every or (raw_bias == 0.0 and raw_scale == 0.0))):
        return
    scalar = np.ndim(out["sx"]) == 0
    sx, sy = np.atleast_1d(np.asarray(out["sx"], dtype=float)), np.atleast_1d(np.asarray(out["sy"], dtype=float))
    if not len(sx):
        return
    xy = np.column_stack([np.atleast_1d(np.asarray(out["x"], dtype=float)),
                          np.atleast_1d(np.asarray(out["y"], dtype=float))])
    r = np.atleast_2d(np.asarray(ranges, dtype=float))
    dz = np.zeros(len(anchors_xy)) if anchor_dz is None else np.asarray(anchor_dz, dtype=float)
    z = None
    if tuning.solve_z and "z" in out:  # the fix's own height: its offset from the nominal tag height
        z = np.atleast_1d(np.asarray(out["z"], dtype=float)) - (tag_height or 0.0)
    available = np.isfinite(r)
    # per row (n, 1), broadcast against the ranges in S; or one pair for every row
    bias: float | np.ndarray = np.where(rows_calibrated, cal_bias, raw_bias)[:, None] if rows_calibrated.ndim else (
        cal_bias if every else raw_bias)
    scale: float | np.ndarray = np.where(rows_calibrated, cal_scale, raw_scale)[:, None] if rows_calibrated.ndim \
        else (cal_scale if every else raw_scale)
    cov = channel_covariance(xy, available, anchors_xy, dz, bias, scale, states == "common", z)
    if states == "common":  # an epoch with too few ranges to tell a common bias (a filter's 2 ranges): the
        # channels' whole errors, as for a method without one (its bias state is the prior's, not this
        # epoch's; with no term there, 4 corners with 30 % dropouts had ekf-c 25-28 % beyond 3 sigma)
        short = (cov[:, 0, 0] == 0) & (available.sum(axis=1) >= 2 + (z is not None))
        if short.any():
            short_bias, short_scale = ((bias[short], scale[short]) if isinstance(bias, np.ndarray)
                                       and isinstance(scale, np.ndarray) else (bias, scale))
            cov[short] = channel_covariance(xy[short], available[short], anchors_xy, dz, short_bias, short_scale,
                                            False, None if z is None else z[short])
    if cls.family == "filter" and carry is not None:
        carry_channel_term(cov, np.isfinite(xy).all(axis=1), tags, carry)
    sx = np.where(cov[:, 0, 0] > 0, np.sqrt(sx ** 2 + cov[:, 0, 0]), sx)  # a row without a term: its sigma as it was
    sy = np.where(cov[:, 1, 1] > 0, np.sqrt(sy ** 2 + cov[:, 1, 1]), sy)
    if scalar:
        out["sx"], out["sy"] = float(sx[0]), float(sy[0])
    else:
        out["sx"], out["sy"] = sx, sy
