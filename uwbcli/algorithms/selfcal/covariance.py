"""selfcal's uncertainty: the track's position covariance, each channel's noise, and noise propagation.

Covariance: ``(J^T W J)^-1`` at the solution (W: the robust weights), the channel block by a Schur complement
(:meth:`NormalSolver.channel_covariance`), the per-epoch position sigmas from the state block's Schur
complements (two banded Cholesky factorisations) plus the channels' share (:func:`position_covariance`).
Noise: the channels' residual MAD scaled up by what the fit absorbs (:func:`channel_noise`). Range noise
pushed through the solution's second-order expansion gives the joint estimate's own O(sigma^2) bias, which
pass 1 subtracts (:func:`propagate_noise`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from uwbcli.algorithms.progress import Work
from uwbcli.algorithms.robust import mad_sigma
from uwbcli.algorithms.selfcal.options import MIN_CHANNEL_RANGES
from uwbcli.algorithms.selfcal.problem import Problem
from uwbcli.algorithms.selfcal.solver import NormalSolver, banded_cholesky

DRAW_BLOCK_VALUES = 2_000_000  # noise propagation: draws x ranges solved at once (about 16 MB a block array)


def _schur_blocks(D: np.ndarray, E: np.ndarray) -> np.ndarray:
    """The forward Schur complements ``S[0] = D[0]``, ``S[k] = D[k] - E[k-1]^T S[k-1]^-1 E[k-1]`` of a symmetric
    positive definite block-tridiagonal matrix, all at once: they are ``U_kk^T U_kk``, the diagonal blocks of
    its Cholesky factor ``A = U^T U`` (one banded LAPACK factorisation, pbtrf, instead of n small solves)."""
    from scipy.linalg import cholesky_banded

    n, b = D.shape[:2]
    u = 2 * b - 1  # the upper bandwidth of a block-tridiagonal matrix of b x b blocks
    i, j = np.triu_indices(b)
    k = np.arange(n)[:, None]
    ab = np.zeros((u + 1, n * b))
    ab[u + i - j, b * k + j] = D[:, i, j]  # the upper triangle of each diagonal block
    if n > 1:
        p, q = np.divmod(np.arange(b * b), b)  # every (row, column) of a block
        ab[u + p - q - b, b * k[:-1] + b + q] = E[:, p, q]  # each off-diagonal block, above the diagonal
    return factor_blocks(cholesky_banded(ab, lower=False, check_finite=False), n, b)


def factor_blocks(cf: np.ndarray, n: int, b: int) -> np.ndarray:
    """``U_kk^T U_kk`` for the b x b diagonal blocks of an upper banded Cholesky factor ``cf`` (u + 1, n b),
    u >= b - 1: the forward Schur complements of the factored matrix."""
    u = cf.shape[0] - 1
    i, j = np.triu_indices(b)
    U = np.zeros((n, b, b))
    U[:, i, j] = cf[u + i - j, b * np.arange(n)[:, None] + j]
    return U.transpose(0, 2, 1) @ U


def block_tridiagonal_inverse_diag(D: np.ndarray, E: np.ndarray | None, forward: np.ndarray | None = None,
                                   leading: int | None = None, backward: np.ndarray | None = None) -> np.ndarray:
    """Diagonal blocks of A^-1 for a symmetric positive definite block-tridiagonal A (diagonal D (n,b,b), upper
    E (n-1,b,b)): ``(Sf[k] + Sb[k] - D[k])^-1`` with Sf the Schur complements of elimination from the first
    block, Sb from the last (the same complements of the matrix in reversed order: its blocks reversed,
    each block's rows and columns reversed). ``forward``, ``backward``: Sf and Sb, if factors already gave them
    (then ``E`` is not needed). ``leading=2``:
    only each block's leading 2 x 2 (b = 4: the positions of [x, y, vx, vy]), in closed form."""
    if forward is None or backward is None:
        assert E is not None
        Er = np.transpose(E[::-1, ::-1, ::-1], (0, 2, 1))  # the upper blocks of the reversed matrix
        Sf = _schur_blocks(D, E) if forward is None else forward
        Sb = _schur_blocks(D[::-1, ::-1, ::-1], Er)[::-1, ::-1, ::-1] if backward is None else backward
    else:
        Sf, Sb = forward, backward
    M = Sf + Sb - D
    if leading is None:
        return np.linalg.inv(M)
    assert leading == 2 and M.shape[1] == 4
    return _inverse_2x2(M[:, :2, :2] - M[:, :2, 2:] @ _inverse_2x2(M[:, 2:, 2:]) @ M[:, 2:, :2])


def _inverse_2x2(M: np.ndarray) -> np.ndarray:
    """Inverses of (n, 2, 2) matrices (the adjugate over the determinant)."""
    a, b, c, d = M[:, 0, 0], M[:, 0, 1], M[:, 1, 0], M[:, 1, 1]
    det = a * d - b * c
    out = np.empty_like(M)
    out[:, 0, 0], out[:, 0, 1], out[:, 1, 0], out[:, 1, 1] = d / det, -b / det, -c / det, a / det
    return out


def position_covariance(prob: Problem, z: np.ndarray, channel_cov: np.ndarray) -> np.ndarray:
    """(n, 2, 2) each epoch's position block of (J^T W J)^-1 without a dense inverse: the diagonal blocks of
    the block-tridiagonal state block's inverse (from its Schur complements) plus the channels' share
    ``X C X^T`` (X = A^-1 B from the banded Cholesky of A; C the channel covariance, from the channel pass: in
    the track pass the channels are pinned)."""
    normal = NormalSolver.at(prob, z)  # the IRLS and correlation weights are in the normal matrix
    X = normal.border_solve()
    D = state_blocks(normal.ab, prob.n)
    Xp = X.reshape(prob.n, 4, -1)[:, :2, :]  # rows of A^-1 B for x and y of each epoch
    forward = factor_blocks(normal.factor(0.0)[0], prob.n, 4)
    backward = factor_blocks(banded_cholesky(reversed_band(normal.ab)), prob.n, 4)[::-1, ::-1, ::-1]
    return (block_tridiagonal_inverse_diag(D, None, forward, leading=2, backward=backward)
            + (Xp @ channel_cov) @ Xp.transpose(0, 2, 1))


def reversed_band(ab: np.ndarray) -> np.ndarray:
    """The upper banded form (u + 1, N) of ``P A P`` (every index reversed) from A's ``ab``: row k of the band
    holds the entries k - u off the diagonal, so its used part (from column u - k on) runs backwards."""
    u = ab.shape[0] - 1
    out = np.zeros(ab.shape, order="F")
    for k in range(u + 1):
        out[k, u - k:] = ab[k, u - k:][::-1]
    return out


def state_blocks(ab: np.ndarray, n: int) -> np.ndarray:
    """The diagonal blocks D (n, 4, 4) of the block-tridiagonal state block held in upper banded form ``ab``
    (band + 1, 4 n)."""
    u = ab.shape[0] - 1
    base = 4 * np.arange(n)[:, None]
    D = np.zeros((n, 4, 4))
    for i in range(4):
        for j in range(i, min(4, i + u + 1)):
            D[:, i, j] = D[:, j, i] = ab[u + i - j, base[:, 0] + j]
    return D


def residual_scale(prob: Problem, z: np.ndarray) -> np.ndarray:
    """Per channel, the normalised MAD (m) of the range residuals at the solution (robust to the NLOS spikes a
    robust loss let through). A fitted residual is smaller than the noise: with 3 anchors each epoch's 2
    position unknowns absorb about 2 of its 3 ranges; :func:`propagate_noise` measures by how much."""
    count = np.bincount(prob.jj, minlength=prob.m)
    scale = mad_sigma(prob.range_residuals_m(z), prob.jj, count)
    return np.where(count >= MIN_CHANNEL_RANGES, scale, np.nan)


def channel_noise_draw(rng: np.random.Generator, jj: np.ndarray, sigma_j: np.ndarray,
                       tau_j: np.ndarray) -> np.ndarray:
    """One draw of range noise for every range row: per channel, in time order, a stationary AR(1) sequence of
    1-sigma ``sigma_j`` whose integrated correlation time is ``tau_j`` samples (rho = (tau - 1) / (tau + 1);
    white when tau = 1)."""
    return channel_noise_draws(rng, jj, sigma_j, tau_j, 1)[:, 0]


def channel_noise_draws(rng: np.random.Generator, jj: np.ndarray, sigma_j: np.ndarray, tau_j: np.ndarray,
                        draws: int) -> np.ndarray:
    """``draws`` draws of :func:`channel_noise_draw` as columns (len(jj), draws), from ``rng`` in the same order
    (draw by draw, channel by channel): one call of the generator for all of them (its stream is the same as
    call by call) and each channel's AR(1) filter over every draw at once."""
    rows = [np.flatnonzero(jj == j) for j in range(len(sigma_j))]
    rho = (np.asarray(tau_j, dtype=float) - 1.0) / (np.asarray(tau_j, dtype=float) + 1.0)
    sizes = [len(idx) + 1 if len(idx) else 0 for idx in rows]  # a channel without ranges draws nothing
    white = rng.standard_normal(draws * sum(sizes)).reshape(draws, sum(sizes))
    out = np.empty((len(jj), draws))
    start = 0
    for j, idx in enumerate(rows):
        if not len(idx):
            continue
        out[idx] = (sigma_j[j] * ar1_filter(white[:, start:start + sizes[j]], float(rho[j]))).T
        start += sizes[j]
    return out


def ar1_filter(w: np.ndarray, rho: float) -> np.ndarray:
    """``e[n] = sqrt(1 - rho^2) w[n+1] + rho e[n-1]``, ``e[-1] = w[0]``: the stationary AR(1) sequence of the
    white draws ``w`` (len(w) - 1 values; along the last axis, each row its own sequence), what
    ``scipy.signal.lfilter([b0], [1, -rho], w[1:], zi=[rho w[0]])``
    gives (to a few units in the last place; exactly for rho = 0), without importing scipy.signal (1-3 s of a
    calibration's start-up): a parallel prefix scan, log2(n) vector passes (after the pass with shift s, e[n]
    holds the last 2 s terms of the sum over rho^i b[n - i])."""
    e = math.sqrt(1.0 - rho * rho) * w[..., 1:]
    e[..., 0] += rho * w[..., 0]
    shift, power = 1, rho
    while rho != 0.0 and shift < e.shape[-1]:
        e[..., shift:] = e[..., shift:] + power * e[..., :-shift]
        shift, power = 2 * shift, power * power
    return e


@dataclass
class Propagation:
    bias: np.ndarray | None  # (nx,) the mean second-order term: the estimator's O(sigma^2) bias
    residual_ratio: np.ndarray  # per channel: E[first-order range residual^2] / sigma_j^2


def propagate_noise(prob: Problem, z: np.ndarray, sigma_j: np.ndarray, tau_j: np.ndarray, draws: int,
                    seed: int, second_order: bool = True, solver: NormalSolver | None = None,
                    work: Work | None = None) -> Propagation:
    """Range noise pushed through the solution's expansion, over ``draws`` draws (each channel at ``sigma_j``
    and correlation time ``tau_j``, :func:`channel_noise_draw`). For one draw eps (whitened range noise):

        H d1 = J^T eps,    H d2 = -sum_i [ 1/2 (d1^T Hess_i d1) J_i^T + (J_i d1 - eps_i) Hess_i d1 ]

    (H = J^T J, Hess_i the Hessian of range residual i over x_k, y_k, s_j; the motion and prior rows are linear
    and carry no noise: the walk is one fixed path, not a draw from the motion prior). E[d2] is the bias; the
    first-order residuals ``J_i d1 - eps_i`` give how much smaller a fitted residual is than the noise. Box's
    (1971) closed form of E[d2], -1/2 H^-1 J^T tr(H^-1 Hess_i), assumes noise on every row; on the paper walk it
    gives 2 % of the bias (its second term vanishes only then). One banded solve per draw (the draws in blocks of
    columns), one for the mean of their second-order right-hand sides (E[d2] = H^-1 E[g]), no refit;
    ``solver``: the normal matrix at ``z`` already factored (:class:`NormalSolver`); ``work``: told after each
    block of draws."""
    rng = np.random.default_rng(seed)
    solver = solver or NormalSolver.at(prob, z)
    kk, jj, nr, ns, m, n = prob.kk, prob.jj, prob.nr, prob.ns, prob.m, prob.n
    rows = prob.range_rows(z)
    dx, dy, d, w = rows.dx, rows.dy, rows.d, rows.w
    hpp = rows.g  # (1 + s_j) w / d; Hess over (x, y): hpp * (I - g g^T), g = (dx, dy) / d
    hxx, hyy, hxy = hpp * (1.0 - dx * dx / d ** 2), hpp * (1.0 - dy * dy / d ** 2), -hpp * dx * dy / d ** 2
    ux, uy = w * dx / d, w * dy / d  # Hess over (x, s) and (y, s)
    Jr = prob.range_jacobian(z)
    g_sum = np.zeros(prob.nx)
    res2 = np.zeros(m)
    block = max(1, min(draws, DRAW_BLOCK_VALUES // max(nr, 1)))  # draws solved together (bounded memory)
    for k0 in range(0, draws, block):
        if work is not None:
            work.at(k0 / max(draws, 1))
        eps = w[:, None] * channel_noise_draws(rng, jj, sigma_j, tau_j, min(block, draws - k0))
        d1 = solver.solve(-(Jr.T @ eps), 0.0)
        a = Jr @ d1 - eps  # the first-order range residual (whitened)
        res2 += np.bincount(jj, ((a / np.maximum(w, 1e-300)[:, None]) ** 2).sum(axis=1), m)
        if not second_order:
            continue
        vx, vy, vs = d1[4 * kk], d1[4 * kk + 1], d1[ns + m + jj]
        # only the draws' sum of g is needed (E[d2] = H^-1 E[g]) and g is linear in the per-row products of
        # a, vx, vy, vs: those products summed over the draws first, then the rows' Hessians applied once
        xx, yy, xy, xs, ys = (np.einsum("ij,ij->i", p, q) for p, q in
                              ((vx, vx), (vy, vy), (vx, vy), (vx, vs), (vy, vs)))
        ax, ay, a_s = (np.einsum("ij,ij->i", a, v) for v in (vx, vy, vs))
        quad = hxx * xx + hyy * yy + 2.0 * (hxy * xy + ux * xs + uy * ys)  # sum of d1^T Hess_i d1
        g = Jr.T @ (0.5 * quad)
        g[0:ns:4] += np.bincount(kk, hxx * ax + hxy * ay + ux * a_s, n)  # sum of a_i (Hess_i d1): x, y, s
        g[1:ns:4] += np.bincount(kk, hxy * ax + hyy * ay + uy * a_s, n)
        g[ns + m:] += np.bincount(jj, ux * ax + uy * ay, m)
        g_sum += g
    var = np.maximum(np.bincount(jj, minlength=m), 1) * draws * sigma_j ** 2
    ratio = np.divide(res2, var, out=np.ones(m), where=var > 0)  # a noise-free channel: 1 (nothing to scale)
    return Propagation(solver.solve(g_sum, 0.0) / draws if second_order else None, ratio)


def channel_noise(prob: Problem, z: np.ndarray, tau_j: np.ndarray, draws: int, seed: int,
                  solver: NormalSolver | None = None, work: Work | None = None) -> np.ndarray:
    """Per channel, the ranging noise 1-sigma (m): the residual scale over the square root of the fitted
    residual's share of the noise variance, found by propagation (twice: the share depends a little on how the
    channels' noise levels compare, since one epoch's position mixes its ranges' residuals). ``work``: its
    progress, the two propagations half each."""
    raw = residual_scale(prob, z)
    sigma_j = np.nan_to_num(raw)  # a channel with too few ranges: no noise drawn, NaN reported
    for half in (work or Work()).split([1.0, 1.0]):
        ratio = propagate_noise(prob, z, sigma_j, tau_j, draws, seed, False, solver, half).residual_ratio
        sigma_j = np.nan_to_num(raw) / np.sqrt(np.maximum(ratio, 0.01))
    return np.where(np.isfinite(raw), sigma_j, np.nan)
