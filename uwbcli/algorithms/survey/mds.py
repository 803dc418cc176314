"""Anchor positions from anchor-anchor ranges: robust pair statistics, a classical MDS start, the frame, and a
nonlinear least-squares refinement with its covariance.

Measurement (Eq. 2 for an anchor pair, one common bias b for the anchor-anchor reports):

    r_ij = |a_i - a_j| + b + u,   |a_i - a_j| = sqrt(|x_i - x_j|^2 + (z_i - z_j)^2),   u ~ N(0, s^2)

1. Pair statistics (:func:`pair_statistics`): per pair the median of its ranges (robust to NLOS spikes) and its
   1-sigma ``1.2533 * MAD-sigma / sqrt(N)`` (the median's efficiency under Gaussian noise; the given noise in
   place of MAD-sigma for a pair of fewer than ``MIN_NOISE_RANGES`` ranges).
2. Start (:func:`classical_mds`): the horizontal distances ``h_ij = sqrt(d_ij^2 - dz_ij^2)`` (heights given),
   missing pairs completed by shortest paths (an upper bound), double centring ``B = -1/2 C H^2 C``
   (``C = I - 11^T/m``), ``X = V_2 sqrt(L_2)`` from the two largest eigenpairs (Torgerson 1952; Borg & Groenen,
   Modern Multidimensional Scaling, ch. 12).
3. Frame (:func:`convention_frame`, :func:`align`): DecaRangeRTLS's (A0 at the origin, A1 on +x, A2 at +y), or
   the rigid (Kabsch) fit to the anchors held at known coordinates.
4. Refinement (:func:`refine`): Gauss-Newton / LM (scipy ``least_squares``, a dense problem of 2 m unknowns) of
   the whitened pair residuals ``(|a_i - a_j| + b - d_ij) / s_ij`` over the free coordinates (and b when the
   pairs leave redundancy for it), covariance ``(J^T J)^-1`` scaled by the reduced chi-square when above 1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uwbcli.model.median import median

MEDIAN_EFFICIENCY = 1.2533  # sqrt(pi / 2): the median's standard error over the mean's (Gaussian noise)
MIN_PAIR_SIGMA_M = 1e-3  # floor of a pair's 1-sigma (millimetre reports)
MIN_NOISE_RANGES = 5  # a pair with fewer ranges does not measure its noise: the default (--pair-sigma) serves


@dataclass
class PairStats:
    """Per anchor pair (i < j): median range, 1-sigma of that median, noise 1-sigma, count."""

    i: np.ndarray
    j: np.ndarray
    d: np.ndarray
    sigma: np.ndarray
    noise: np.ndarray
    count: np.ndarray


def pair_statistics(i: np.ndarray, j: np.ndarray, r: np.ndarray, default_noise: float) -> PairStats:
    """Robust statistics of each pair's ranges (pairs given as anchor indices; either order); the noise of a
    pair with fewer than ``MIN_NOISE_RANGES`` ranges (or whose ranges are all equal) is ``default_noise``."""
    lo, hi = np.minimum(i, j), np.maximum(i, j)
    keys = sorted(set(zip(lo.tolist(), hi.tolist())))
    d, noise, n = np.zeros(len(keys)), np.zeros(len(keys)), np.zeros(len(keys), dtype=int)
    for k, (a, b) in enumerate(keys):
        v = r[(lo == a) & (hi == b)]
        d[k] = median(v)
        mad = 1.4826 * median(np.abs(v - d[k])) if len(v) >= MIN_NOISE_RANGES else default_noise
        noise[k] = mad if mad > 0 else default_noise
        n[k] = len(v)
    ai = np.array([a for a, _ in keys], dtype=int)
    bj = np.array([b for _, b in keys], dtype=int)
    sigma = np.maximum(MEDIAN_EFFICIENCY * noise / np.sqrt(np.maximum(n, 1)), MIN_PAIR_SIGMA_M)
    return PairStats(ai, bj, d, sigma, noise, n)


def distance_matrix(stats: PairStats, m: int) -> np.ndarray:
    D = np.full((m, m), np.nan)
    D[stats.i, stats.j] = D[stats.j, stats.i] = stats.d
    np.fill_diagonal(D, 0.0)
    return D


def shortest_paths(D: np.ndarray) -> np.ndarray:
    """Missing distances completed by the shortest path through measured pairs (Floyd-Warshall)."""
    G = np.where(np.isfinite(D), D, np.inf)
    for k in range(len(G)):
        G = np.minimum(G, G[:, k:k + 1] + G[k:k + 1, :])
    return G


def classical_mds(D: np.ndarray, dim: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Torgerson's classical MDS of a complete distance matrix: coordinates (m, dim) and every eigenvalue of B
    (descending; a third eigenvalue near the noise level says the anchors are planar)."""
    m = len(D)
    C = np.eye(m) - np.ones((m, m)) / m
    B = -0.5 * C @ (D ** 2) @ C
    w, V = np.linalg.eigh(B)
    order = np.argsort(w)[::-1]
    w, V = w[order], V[:, order]
    X = V[:, :dim] * np.sqrt(np.maximum(w[:dim], 0.0))
    return X, w


def convention_frame(X: np.ndarray) -> np.ndarray:
    """DecaRangeRTLS's frame: anchor 0 at the origin, anchor 1 on +x, anchor 2 at y > 0 (a reflection if need
    be). Horizontal coordinates (m, 2)."""
    Y = X[:, :2] - X[0, :2]
    ang = np.arctan2(Y[1, 1], Y[1, 0])
    c, s = np.cos(-ang), np.sin(-ang)
    Y = Y @ np.array([[c, s], [-s, c]])
    if len(Y) > 2 and Y[2, 1] < 0:
        Y[:, 1] = -Y[:, 1]
    return Y


def kabsch(P: np.ndarray, Q: np.ndarray, reflection: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Rotation R (and translation t) minimising sum |R p + t - q|^2 (Kabsch 1976); ``reflection`` allows an
    improper R (an MDS start has no handedness)."""
    pc, qc = P.mean(axis=0), Q.mean(axis=0)
    U, _, Vt = np.linalg.svd((P - pc).T @ (Q - qc))
    R = (U @ Vt).T
    if not reflection and np.linalg.det(R) < 0:
        U[:, -1] = -U[:, -1]
        R = (U @ Vt).T
    return R, qc - R @ pc


def align(X: np.ndarray, idx: np.ndarray, target: np.ndarray, reflection: bool = True) -> np.ndarray:
    """Horizontal coordinates X moved rigidly onto ``target`` at rows ``idx`` (>= 2 rows)."""
    R, t = kabsch(X[idx, :2], target[:, :2], reflection)
    return X[:, :2] @ R.T + t


@dataclass
class Refined:
    xy: np.ndarray  # (m, d): horizontal coordinates (d = 2) or x, y, z (d = 3, heights estimated)
    cov: np.ndarray  # (m, d, d) 1-sigma covariance of each anchor's coordinates (0 where fixed)
    bias: float  # the anchor-anchor reports' common bias (m), estimated or as given
    bias_sigma: float  # NaN when not estimated
    rms_whitened: float  # sqrt(chi^2 / dof): 1 when the pair sigmas are right
    residuals_m: np.ndarray  # per pair
    chi2: float  # sum of the squared whitened residuals
    singular: bool  # the Jacobian is rank-deficient: some coordinate combination is not determined
    dof: int = 0  # pairs minus unknowns (0: no redundancy, no test of the fit)
    jacobian: np.ndarray | None = None  # (pairs, unknowns) whitened, at the solution (the fit test's culprit)


def refine(xy0: np.ndarray, dz2: np.ndarray, stats: PairStats, free: np.ndarray, bias0: float,
           fit_bias: bool) -> Refined:
    """LM refinement of the free coordinates (``free`` (m, d) bool; d = 2: horizontal, with ``dz2`` (m, m) the
    squared height differences, 0 for a 2D site; d = 3: x, y, z, ``dz2`` zeros) and, when ``fit_bias``, the
    common bias."""
    from scipy.optimize import least_squares

    m, dim = xy0.shape
    cols = np.flatnonzero(free.ravel())
    i, j, w = stats.i, stats.j, 1.0 / stats.sigma
    dz2p = dz2[i, j]

    def unpack(x: np.ndarray) -> tuple[np.ndarray, float]:
        p = xy0.ravel().copy()
        p[cols] = x[:len(cols)]
        return p.reshape(m, dim), (x[-1] if fit_bias else bias0)

    def model(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        p, b = unpack(x)
        diff = p[i] - p[j]
        return diff, np.sqrt((diff ** 2).sum(axis=1) + dz2p), b

    def fun(x: np.ndarray) -> np.ndarray:
        _, d, b = model(x)
        return w * (d + b - stats.d)

    def jac(x: np.ndarray) -> np.ndarray:
        diff, d, _ = model(x)
        g = diff / np.maximum(d, 1e-9)[:, None] * w[:, None]
        J = np.zeros((len(i), dim * m))
        rows = np.arange(len(i))
        for axis in range(dim):
            J[rows, dim * i + axis] += g[:, axis]
            J[rows, dim * j + axis] -= g[:, axis]
        J = J[:, cols]
        return np.column_stack([J, w]) if fit_bias else J

    x0 = xy0.ravel()[cols]
    if fit_bias:
        x0 = np.append(x0, bias0)
    sol = least_squares(fun, x0, jac=jac, method="lm", xtol=1e-12, ftol=1e-12)
    J = jac(sol.x)
    redundancy = len(i) - len(sol.x)
    dof = max(redundancy, 1)
    chi2 = float(sol.fun @ sol.fun)
    scale = max(chi2 / dof, 1.0) if len(i) > len(sol.x) else 1.0
    sv = np.linalg.svd(J, compute_uv=False)
    singular = bool(len(sv) < J.shape[1] or sv[-1] < 1e-9 * sv[0])
    cov_x = np.linalg.pinv(J.T @ J) * scale
    full = np.zeros((dim * m, dim * m))
    full[np.ix_(cols, cols)] = cov_x[:len(cols), :len(cols)]
    cov = np.stack([full[dim * k:dim * k + dim, dim * k:dim * k + dim] for k in range(m)])
    p, b = unpack(sol.x)
    _, d, _ = model(sol.x)
    return Refined(p, cov, float(b), float(np.sqrt(cov_x[-1, -1])) if fit_bias else float("nan"),
                   float(np.sqrt(chi2 / dof)), d + b - stats.d, chi2, singular, max(redundancy, 0), J)
