"""The doctor's walk fit (doctor/walkfit.py) against scipy's ``least_squares`` on the same cost: its normal
equations are assembled from the Jacobian's sparsity and the epochs' blocks eliminated, so a wrong block shows
as a different minimum or covariance."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import least_squares

from uwbcli.doctor.walkfit import ANCHOR_PRIOR_M, BIAS_PRIOR_M, HUBER_K, SCALE_PRIOR, WalkData, fit_walk

ANCHORS = np.array([[0.0, 0.0], [8.0, 0.5], [7.5, 6.0], [0.5, 6.5], [4.0, 3.2]])
DZ = np.array([1.2, 1.3, 1.1, 1.2, 1.4])
SCALE = 0.05


def _walk(seed: int, tags: int, outliers: int) -> tuple[WalkData, np.ndarray]:
    """A two-loop walk per tag, channel errors on every channel, one anchor surveyed 0.3 m off (the free one in
    the fit is anchor 1), a few ranges dropped and ``outliers`` 1-3 m NLOS-like excesses (Huber's work)."""
    rng = np.random.default_rng(seed)
    n, m = 40 * tags, len(ANCHORS)
    t = np.linspace(0, 4 * np.pi, n)
    truth = np.c_[4 + 2.5 * np.cos(t), 3.2 + 2.2 * np.sin(1.5 * t)]
    tag_names = [f"T{i % tags}" for i in range(n)]
    channel = np.array([i % tags for i in range(n)])[:, None] * m + np.arange(m)[None, :]
    scale_err = rng.normal(0, 0.01, tags * m)
    bias = 0.2 + rng.normal(0, 0.05, tags * m)
    real = ANCHORS.copy()
    real[1] += [0.3, -0.2]
    d = np.sqrt(((truth[:, None] - real[None]) ** 2).sum(axis=2) + DZ ** 2)
    ranges = (1 + scale_err[channel]) * d + bias[channel] + rng.normal(0, 0.03, (n, m))
    ranges[rng.random((n, m)) < 0.08] = np.nan
    hit = rng.choice(n * m, outliers, replace=False)
    ranges.flat[hit] += rng.uniform(1, 3, outliers)
    start = truth + rng.normal(0, 0.2, truth.shape)
    return WalkData.build(tag_names, ranges, DZ, start, 0.2, True), truth


def _scipy_fit(data: WalkData, free: int | None) -> least_squares:
    """The same cost: residuals r - (1 + s_c) d - b_c under Huber at HUBER_K * SCALE, priors as plain residuals
    (their weights: prior = scale^2 / sigma^2 in fit_walk's units)."""
    n, m = data.ranges.shape
    nc = data.channels
    have = np.isfinite(data.ranges)
    na = 2 if free is not None else 0

    def unpack(x):
        p = x[:2 * n].reshape(n, 2)
        g = x[2 * n:]
        return p, g

    def fun(x):
        p, g = unpack(x)
        a = ANCHORS.copy()
        if free is not None:
            a[free] = g[:2]
        s, b = g[na:na + nc][data.channel], g[na + nc:][data.channel]
        d = np.sqrt(((p[:, None] - a[None]) ** 2).sum(axis=2) + data.anchor_dz ** 2)
        res = (data.ranges - (1 + s) * d - b)[have]
        prior = np.r_[(g[:na] - ANCHORS[free]) / ANCHOR_PRIOR_M if free is not None else [],
                      g[na:na + nc] / SCALE_PRIOR, (g[na + nc:] - data.bias0) / BIAS_PRIOR_M] * SCALE
        return np.r_[res, prior]

    x0 = np.r_[data.start_xy.ravel(), ANCHORS[free] if free is not None else [], np.zeros(nc),
               np.full(nc, data.bias0)]
    out = least_squares(fun, x0, loss="huber", f_scale=HUBER_K * SCALE, xtol=1e-12, ftol=1e-12, gtol=1e-12)
    out.fun, out.fun_at = fun(out.x), fun  # the plain residuals (scipy's fun is the same), and the function
    return out


@pytest.mark.slow
@pytest.mark.parametrize(("seed", "tags", "free"), [(1, 1, None), (2, 2, 1), (3, 1, 1), (4, 2, None)])
def test_the_walk_fit_is_scipys_minimum(seed, tags, free):
    data, _ = _walk(seed, tags, outliers=6)
    fit = fit_walk(data, ANCHORS, SCALE, free=free)
    ref = _scipy_fit(data, free)
    n, nc, na = data.epochs, data.channels, 2 if free is not None else 0
    g = ref.x[2 * n:]
    # the same minimum: scipy's cost is 0.5 * sum(f_scale^2 rho((f / f_scale)^2)), fit_walk's the same sum
    # (r^2 small, 2 c |r| - c^2 beyond) over scale^2 without the 0.5; fit_walk stops when a step gains less than
    # 1e-7 of the cost, which along the free anchor's flat valley (anchor, s_c, b_c trade) is 0.03 of 674 short
    scipy_cost = 2 * ref.cost / SCALE ** 2
    assert scipy_cost * (1 - 1e-9) <= fit.cost <= scipy_cost * (1 + 1e-4)
    # the channel terms where 80 epochs determine them (on one tag's 40, s_c and b_c trade along s_c d + b_c:
    # s_c moves by 1e-3 within that cost tolerance)
    if tags == 2:
        np.testing.assert_allclose(fit.scale_errors, g[na:na + nc], atol=1e-4)
        np.testing.assert_allclose(fit.biases, g[na + nc:], atol=5e-4)
    if free is not None:
        np.testing.assert_allclose(fit.anchor_xy, g[:2], atol=5e-4)
        # its covariance: the Gauss-Newton one of the free anchor, every other unknown eliminated, at the
        # Huber weights of the minimum (IRLS: min(1, c / |r|)); J by central differences of the plain residuals
        f0 = ref.fun
        h = 1e-6
        J = np.stack([(ref.fun_at(ref.x + h * e) - ref.fun_at(ref.x - h * e)) / (2 * h)
                      for e in np.eye(len(ref.x))], axis=1)
        c = HUBER_K * SCALE
        w = np.minimum(1.0, c / np.maximum(np.abs(f0), 1e-300))
        w[len(f0) - (na + 2 * nc):] = 1.0  # the priors: plain squares in fit_walk
        cov = SCALE ** 2 * np.linalg.pinv(J.T @ (w[:, None] * J))[2 * n:2 * n + 2, 2 * n:2 * n + 2]
        np.testing.assert_allclose(fit.anchor_cov, cov, rtol=1e-4, atol=1e-10)
