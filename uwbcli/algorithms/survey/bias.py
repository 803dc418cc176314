"""The joint survey estimate's own O(sigma^2) bias, and its correction (selfcal's second-order propagation,
docs/selfcal.md "The bias of the joint estimate", extended to the anchor coordinates).

The channel unknowns and the anchors are structural parameters among thousands of incidental ones (the track):
the joint least-squares estimate is biased by O(sigma^2) however long the walk (Neyman-Scott); along the weak
direction (a common scale-factor error with a dilated track) that bias moves the free anchors by decimetres.
For one draw eps of whitened range noise (each channel at its estimated noise and correlation time,
:func:`~uwbcli.algorithms.selfcal.covariance.channel_noise_draw`):

    H d1 = J^T eps,    H d2 = -sum_i [ 1/2 (d1^T Hess_i d1) J_i^T + (J_i d1 - eps_i) Hess_i d1 ]

with Hess_i the Hessian of range residual i = w ((1 + s_c) |p_k - a| + B_c - r) over (p_k, a, s_c). With
g = (p - a) / d, M = (1 + s) w / d (I - g g^T) and delta = d1_p - d1_a:

    (Hess_i d1)_p = M delta + w g d1_s,   (Hess_i d1)_a = -(Hess_i d1)_p,   (Hess_i d1)_s = w g . delta

E[d2] (the mean over draws) is the bias; the estimate minus it is the corrected one. The pair rows (a few
medians of hundreds of reports) are treated as noise-free, like the motion and prior rows.
"""

from __future__ import annotations

import numpy as np

from uwbcli.algorithms.progress import Work
from uwbcli.algorithms.selfcal.covariance import channel_noise, channel_noise_draw
from uwbcli.algorithms.selfcal.problem import correlation_samples
from uwbcli.algorithms.selfcal.solver import NormalSolver
from uwbcli.algorithms.survey.problem import SurveyProblem

BIAS_DRAWS = 16
NOISE_DRAWS = 8


def second_order_bias(prob: SurveyProblem, z: np.ndarray, draws: int = BIAS_DRAWS, seed: int = 0,
                      solver: NormalSolver | None = None, work: Work | None = None) -> np.ndarray:
    """E[d2] (nx,) at the solution ``z``: subtract it from ``z``. ``work``: told after each draw (the
    channels' noise, 2 x ``NOISE_DRAWS`` first-order draws, then ``draws`` second-order ones)."""
    rng = np.random.default_rng(seed)
    J = prob.jacobian(z)
    solver = solver or NormalSolver(prob, (J.T @ J).tocsr())
    tau = correlation_samples(prob.jj, prob.range_residuals_m(z), prob.m)
    steps = (work or Work()).plan(("noise draws", 2 * NOISE_DRAWS), ("bias draws", 2.0 * draws))
    sigma_c = np.nan_to_num(channel_noise(prob, z, tau, NOISE_DRAWS, seed, solver, steps.part("noise draws")))
    second = steps.part("bias draws")
    kk, jj, nr, ns, m = prob.kk, prob.jj, prob.nr, prob.ns, prob.m
    rows = prob.range_rows(z)
    dx, dy, d, w, hpp = rows.dx, rows.dy, rows.d, rows.w, rows.g  # hpp: (1 + s_c) w / d
    gx, gy = dx / d, dy / d
    mxx, myy, mxy = hpp * (1.0 - gx * gx), hpp * (1.0 - gy * gy), -hpp * gx * gy
    ux, uy = w * gx, w * gy
    acol = prob.anchor_col[prob.ch_anchor[jj]]  # (nr, 2) column of the row's anchor x, y (-1 if fixed)
    Jr = J[:nr]
    bias = np.zeros(prob.nx)
    for k in range(draws):
        second.at(k / max(draws, 1))
        eps = w * channel_noise_draw(rng, jj, sigma_c, tau)
        d1 = solver.solve(-(Jr.T @ eps), 0.0)
        a = Jr @ d1 - eps
        d1p = np.append(d1, 0.0)  # index -1: a fixed coordinate moves by 0
        vx = d1[4 * kk] - d1p[acol[:, 0]]
        vy = d1[4 * kk + 1] - d1p[acol[:, 1]]
        vs = d1[ns + m + jj]
        hx = mxx * vx + mxy * vy + ux * vs
        hy = mxy * vx + myy * vy + uy * vs
        hs = ux * vx + uy * vy
        quad = vx * (mxx * vx + mxy * vy) + vy * (mxy * vx + myy * vy) + 2.0 * vs * hs
        g = Jr.T @ (0.5 * quad)
        g[:ns] += np.bincount(4 * kk, a * hx, ns) + np.bincount(4 * kk + 1, a * hy, ns)
        g[ns + m:ns + 2 * m] += np.bincount(jj, a * hs, m)
        gg = np.zeros(prob.nx + 1)
        np.add.at(gg, acol[:, 0], -a * hx)
        np.add.at(gg, acol[:, 1], -a * hy)
        g += gg[:-1]
        bias += solver.solve(g, 0.0)
    return bias / draws
