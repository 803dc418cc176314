"""The fit of paper Eq. (3)-(4), vectorised over channels: ``measured - true = dSF * true + B`` per channel.

Samples are flattened to (channel index, true distance, measured range) triples and every per-channel sum is
one ``np.bincount``. Least squares (the paper) or a Huber M-estimate by IRLS on a MAD scale
(:mod:`uwbcli.algorithms.robust`). The stage that feeds it is :mod:`uwbcli.calibrate.points`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uwbcli.algorithms.robust import POINT_FIT_HUBER_K, irls_weights, reweighting_loop, robust_scale
from uwbcli.calibrate.common import finite_or_none
from uwbcli.errors import UwbError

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
class GroupedFit:
    """What :func:`fit_grouped` gives per group (arrays over groups; ``residual``, ``weight`` per sample)."""

    dsf: np.ndarray
    bias: np.ndarray
    dsf_se: np.ndarray  # NaN where undefined
    bias_se: np.ndarray
    n: np.ndarray
    downweighted: np.ndarray
    residual: np.ndarray  # per sample: y - dSF r - B (metres, measured-range units)
    weight: np.ndarray  # per sample: the final IRLS weight (1 for least squares)


def _wls(group: np.ndarray, r: np.ndarray, y: np.ndarray, w: np.ndarray, k: int
         ) -> tuple[np.ndarray, np.ndarray]:
    """Weighted least squares of y = dSF r + B per group, on centred sums (well conditioned)."""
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


def _huber_weights(e: np.ndarray, group: np.ndarray, count: np.ndarray, k: int,
                   huber_k: float) -> tuple[np.ndarray, np.ndarray]:
    """Huber weights of residuals ``e`` on each group's robust scale, and that scale per group."""
    scale = robust_scale(e, group, count, k)
    s = scale[group]
    with np.errstate(invalid="ignore", divide="ignore"):
        z = np.where(s > 0, np.abs(e) / s, 0.0)
    return irls_weights("huber", z, huber_k), scale


def fit_grouped(group: np.ndarray, true_m: np.ndarray, measured_m: np.ndarray, n_groups: int, *,
                robust: bool = False, huber_k: float = POINT_FIT_HUBER_K, max_iterations: int = 50,
                tolerance: float = 1e-12) -> GroupedFit:
    """Eq. (3)-(4) for many channels at once: ``measured - true = dSF * true + B`` per ``group``.

    Least squares (the paper), or with ``robust`` a Huber M-estimate by iteratively reweighted least squares:
    weights ``min(1, k / |e / s|)`` with ``s = 1.4826 * MAD`` of the channel's residuals
    (:mod:`uwbcli.algorithms.robust`), re-estimated at each iteration (so NLOS excesses, which are positive and
    large, get weight ~ k s / e). Standard errors: OLS ``s^2 (H^T H)^-1`` with ``s^2 = sum e^2 / (n - 2)``;
    Huber: Huber's (1981) asymptotic covariance ``K^2 [sum psi^2 / (n - 2)] / mean(psi')^2 * s^2 (H^T H)^-1``
    (statsmodels RLM's "H1").
    Groups with fewer than 2 distinct distances give NaN parameters (callers check :func:`distinct_counts`).
    """
    group = np.asarray(group, dtype=np.intp)
    r = np.asarray(true_m, dtype=float)
    y = np.asarray(measured_m, dtype=float) - r
    k = n_groups
    n = np.bincount(group, minlength=k)
    Fit = tuple[np.ndarray, np.ndarray]  # dSF, B per group
    Weighting = tuple[np.ndarray, np.ndarray]  # weights per sample, scale per group

    def solve(weighting: Weighting) -> Fit:
        return _wls(group, r, y, weighting[0], k)

    def weights_at(fit: Fit) -> Weighting:
        return _huber_weights(y - fit[0][group] * r - fit[1][group], group, n, k, huber_k)

    def settled(old: Fit, new: Fit) -> bool:
        change = np.nanmax(np.abs(np.concatenate([new[0] - old[0], new[1] - old[1]])), initial=0.0)
        return not change > tolerance

    (dsf, bias), (w, scale) = reweighting_loop(solve, weights_at, (np.ones_like(r), np.full(k, np.nan)),
                                               max_iterations if robust else 0, solution_settled=settled)
    e = y - dsf[group] * r - bias[group]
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
    return GroupedFit(dsf, bias, dsf_se, bias_se, n, downweighted, e, w)


def fit_channel(true_m: np.ndarray, measured_m: np.ndarray, *, robust: bool = False,
                huber_k: float = POINT_FIT_HUBER_K) -> ChannelFit:
    """Eq. (4) for one channel: ``measured = (1 + dSF) true + B`` from paired samples (metres).

    Raises :class:`UwbError` when the samples hold fewer than two distinct true distances (H is singular).
    """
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
    return ChannelFit(float(g.dsf[0]), float(g.bias[0]), finite_or_none(g.dsf_se[0]), finite_or_none(g.bias_se[0]),
                      int(g.n[0]), int(g.downweighted[0]))


def distinct_counts(group: np.ndarray, values: np.ndarray, n_groups: int,
                    tolerance: float = DISTINCT_TOLERANCE_M) -> np.ndarray:
    """How many distinct values (to ``tolerance``) each group holds."""
    if len(values) == 0:
        return np.zeros(n_groups, dtype=int)
    q = np.round(np.asarray(values, dtype=float) / tolerance).astype(np.int64)
    pairs = np.unique(np.column_stack([np.asarray(group, dtype=np.int64), q]), axis=0)
    return np.bincount(pairs[:, 0], minlength=n_groups)


def common_bias(err: np.ndarray, group: np.ndarray, k: int, robust: bool,
                 huber_k: float) -> tuple[np.ndarray, np.ndarray]:
    """One bias per group with dSF = 0: the mean of the errors, or their Huber location (IRLS, MAD scale)."""
    count = np.bincount(group, minlength=k)
    n = count.astype(float)

    def solve(w: np.ndarray | None) -> np.ndarray:
        if w is None:
            return np.bincount(group, err, k) / n
        return np.bincount(group, w * err, k) / np.bincount(group, w, k)

    def settled(old: np.ndarray, new: np.ndarray) -> bool:
        return bool(np.nanmax(np.abs(new - old)) <= 1e-12)

    loc, _ = reweighting_loop(solve, lambda loc: _huber_weights(err - loc[group], group, count, k, huber_k)[0],
                              None, 50 if robust else 0, solution_settled=settled)
    with np.errstate(invalid="ignore", divide="ignore"):
        var = np.bincount(group, (err - loc[group]) ** 2, k) / np.maximum(n - 1, 1)
        se = np.sqrt(var / n)  # robust: the plain formula, a slight overstatement when outliers are present
    return loc, se
