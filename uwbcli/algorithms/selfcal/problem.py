"""selfcal's sparse problem: the whitened residuals and their analytic sparse Jacobian, and the start.

Unknowns: per epoch k the state ``[x, y, vx, vy]`` (4 n), then per used anchor j its bias ``B_j``, then its
scale-factor error ``s_j`` (2 m). Residuals, all whitened (unit variance under the model):

* range, one per range: ``((1 + s_j) d_kj + B_j - r_kj) / sigma``, ``d_kj = sqrt(|p_k - a_j|^2 + dz_kj^2)``
  (``dz_kj`` = anchor height minus the tag's height at epoch k, 0 for a 2D site: a tag standing on a surveyed
  point is at that point's z);
* motion, four per step k -> k+1 (two per axis): ``W(dt) [p' - p - dt v, v' - v]`` with ``W = L^-1``,
  ``L L^T = Q(dt) = q [[dt^3/3, dt^2/2], [dt^2/2, dt]]`` (white-acceleration PSD q; the real time step dt,
  floored at ``DT_FLOOR_S`` inside Q only);
* known position, two per epoch on a surveyed point: ``(x_k - px) / s``, ``(y_k - py) / s``;
* priors: ``(B_j - mean) / bias_prior_sigma`` and ``(s_j - mean) / scale_prior_sigma``.

The start (:func:`initial_guess`, :func:`smooth_states`): per-epoch ILS fixes on median-bias-corrected ranges,
smoothed under the motion rows. Dense logs: :func:`correlation_samples` measures how correlated in time each
channel's residuals are (the range rows are then re-weighted by ``corr_w``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from uwbcli.algorithms.base import Tuning
from uwbcli.algorithms.ils import ils_fixes
from uwbcli.algorithms.selfcal.options import DT_FLOOR_S, KNOWN_SIGMA_M, START_BIAS_ROUNDS
from uwbcli.model import horizontal_ranges

if TYPE_CHECKING:
    from scipy.sparse import csr_matrix

Geometry = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]  # dx, dy, d per range row; B, s


class RangeRows(NamedTuple):
    """Per range row at ``z`` (:meth:`Problem.range_rows`), its whitened residual
    ``w ((1 + s_j) d + B_j - r)`` and what its Jacobian row is made of: over x_k, y_k ``g dx``, ``g dy``
    (``jx``, ``jy``), over B_j ``w``, over s_j ``d w`` (``js``)."""

    dx: np.ndarray  # x_k - the anchor's x
    dy: np.ndarray
    d: np.ndarray  # the distance (floored at 1e-9)
    w: np.ndarray  # the row's weight, root_w corr_w / sigma: its derivative over B_j
    g: np.ndarray  # (1 + s_j) w / d
    jx: np.ndarray  # g dx: over x_k
    jy: np.ndarray  # g dy: over y_k
    js: np.ndarray  # d w: over s_j

    def values(self) -> np.ndarray:
        """The four entries of every row, row by row, in column order x_k, y_k, B_j, s_j (4 nr)."""
        return np.column_stack([self.jx, self.jy, self.w, self.js]).ravel()


class Problem:
    """Residuals and the analytic sparse Jacobian of one tag's walk (structure built once)."""

    def __init__(self, t: np.ndarray, ranges: np.ndarray, anchors_xy: np.ndarray, dz: np.ndarray,
                 sigma: float, accel_psd: float, bias_prior_sigma: float, scale_prior_sigma: float,
                 known_xy: np.ndarray | None = None, known_sigma_m: float = KNOWN_SIGMA_M) -> None:
        from scipy import sparse

        self.n = n = len(t)
        self.m = m = anchors_xy.shape[0]
        self.anchors = anchors_xy
        self.sigma = sigma
        valid = np.isfinite(ranges)
        self.kk, self.jj = np.nonzero(valid)
        dz = np.broadcast_to(np.asarray(dz, dtype=float), ranges.shape)
        self.dz2 = dz[self.kk, self.jj] ** 2  # per range row: one anchor height above the tag per epoch
        self.r = ranges[self.kk, self.jj]
        self.nr = nr = len(self.r)
        self.root_w = np.ones(nr)  # sqrt of the IRLS weights of the range rows (robust losses)
        self.corr_w = np.ones(nr)  # sqrt of 1 / (correlation time in samples) per range row (dense logs)
        self.ns = 4 * n  # state unknowns
        self.nx = 4 * n + 2 * m
        # ---- motion rows: linear, constant
        dt = np.diff(t)
        dtq = np.maximum(dt, DT_FLOOR_S)
        q = accel_psd
        l11 = np.sqrt(q * dtq ** 3 / 3.0)
        l21 = (q * dtq ** 2 / 2.0) / l11
        l22 = np.sqrt(np.maximum(q * dtq - l21 ** 2, 1e-300))
        w11, w21, w22 = 1.0 / l11, -l21 / (l11 * l22), 1.0 / l22
        k = np.arange(n - 1)
        # per step k four rows, in order: per axis e1 = w11 (p1 - p0 - dt v0) over (p0, v0, p1), then
        # e2 = w21 (p1 - p0 - dt v0) + w22 (v1 - v0) over (p0, v0, p1, v1); columns ascending, CSR built directly
        self.nm = nm = 4 * (n - 1)
        r1 = (-w11, -w11 * dt, w11)  # e1's coefficients of p0, v0, p1
        r2 = (-w21, -w21 * dt - w22, w21, w22)  # e2's of p0, v0, p1, v1
        vals, cols = [], []
        for axis in (0, 1):
            p0 = 4 * k + axis
            vals += [*r1, *r2]
            cols += [p0, p0 + 2, p0 + 4, p0, p0 + 2, p0 + 4, p0 + 6]
        indptr = np.concatenate([[0], np.cumsum(np.tile([3, 4, 3, 4], n - 1))])
        self.motion = sparse.csr_matrix((np.column_stack(vals).ravel(), np.column_stack(cols).ravel(), indptr),
                                        shape=(nm, self.nx))
        # ---- the motion rows' share of the normal matrix, M^T M, in LAPACK's upper banded form (built once):
        # each step's two rows per axis touch p_k, v_k, p_k+1, v_k+1 (columns 0, 2, 4, 6 apart)
        self.band = u = min(6, self.ns - 1)
        self.motion_band = np.zeros((u + 1, self.ns), order="F")  # column-major: LAPACK factors it as is
        e1 = (*r1, 0.0)  # over (p0, v0, p1, v1), as e2
        for axis in (0, 1):
            for a in range(4):
                for b in range(a, 4):  # columns 4 k + 2 a + axis and 4 k + 2 b + axis, every step k: a strided slice
                    c0 = 2 * b + axis
                    self.motion_band[u - 2 * (b - a), c0:c0 + 4 * (n - 1):4] += e1[a] * e1[b] + r2[a] * r2[b]
        # ---- known-position rows (epochs on a surveyed point): (x_k - px) / s, (y_k - py) / s; linear, constant
        known = np.zeros((0, 2)) if known_xy is None else np.asarray(known_xy, dtype=float)
        self.known_k = np.flatnonzero(np.isfinite(known).all(axis=1)) if len(known) else np.zeros(0, dtype=int)
        self.nk = nk = 2 * len(self.known_k)
        self.known_w = 1.0 / known_sigma_m
        self.known_target = self.known_w * known[self.known_k].ravel() if nk else np.zeros(0)
        known_cols = np.column_stack([4 * self.known_k, 4 * self.known_k + 1]).ravel()
        # ---- prior rows
        self.prior_w = np.concatenate([np.full(m, 1.0 / bias_prior_sigma), np.full(m, 1.0 / scale_prior_sigma)])
        self.prior_mean = np.zeros(2 * m)
        self.nrows = nr + nm + nk + 2 * m
        self._known_cols = known_cols
        mc = self.motion.tocoo()
        self._motion_rc = (mc.row, mc.col)
        self._linear_vals = np.concatenate([mc.data, np.full(nk, self.known_w)])  # motion, then known rows
        self.direct_normal = type(self).jacobian is Problem.jacobian and type(self).residuals is Problem.residuals
        self._structure: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._motion_t: csr_matrix | None = None
        self._geometry: tuple[np.ndarray, Geometry] | None = None
        self._border_at = self.jj * self.ns + 4 * self.kk  # column-major flat index of B[4 k, j] per range row
        # the columns of each range row's four entries (x_k, y_k, B_j, s_j), row by row
        self._range_cols = np.column_stack([4 * self.kk, 4 * self.kk + 1, self.ns + self.jj,
                                            self.ns + m + self.jj]).ravel()

    def _jacobian_structure(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The full Jacobian's CSR structure (built on first use): range rows (4 per range), motion, known-position
        and prior rows; the CSR slot -> value-vector permutation, indices and indptr."""
        if self._structure is not None:
            return self._structure
        from scipy import sparse

        nr, nm, nk, m = self.nr, self.nm, self.nk, self.m
        mrow, mcol = self._motion_rc
        rr = np.arange(nr)
        rows = np.concatenate([np.repeat(rr, 4), nr + mrow, nr + nm + np.arange(nk), nr + nm + nk + np.arange(2 * m)])
        cols = np.concatenate([self._range_cols, mcol, self._known_cols, self.ns + np.arange(2 * m)])
        order = sparse.csr_matrix((np.arange(len(rows), dtype=float) + 1.0, (rows, cols)),
                                  shape=(self.nrows, self.nx))
        order.sort_indices()
        perm = order.data.astype(np.int64) - 1  # CSR slot -> position in our value vector
        self._structure = (perm, order.indices.copy(), order.indptr.copy())
        return self._structure

    def split(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        states = z[:self.ns].reshape(self.n, 4)
        return states, z[self.ns:self.ns + self.m], z[self.ns + self.m:]

    def geometry(self, z: np.ndarray) -> Geometry:
        """Per range row the tag-anchor offsets dx, dy and distance d at ``z``, and the channels' B and s. The
        last one is kept (this class's rows only): the solvers ask for the residuals and then the normal
        equations or the Jacobian at the same ``z``."""
        cached = self._geometry
        if cached is not None and np.array_equal(cached[0], z):
            return cached[1]
        states, bias, scale = self.split(z)
        dx = states[self.kk, 0] - self.anchors[self.jj, 0]
        dy = states[self.kk, 1] - self.anchors[self.jj, 1]
        d = np.sqrt(dx * dx + dy * dy + self.dz2)
        out: Geometry = (dx, dy, np.maximum(d, 1e-9), bias.copy(), scale.copy())
        if self.direct_normal:
            self._geometry = (np.array(z, dtype=float), out)
        return out

    def range_rows(self, z: np.ndarray) -> RangeRows:
        """The range rows' geometry, weights and Jacobian entries at ``z`` (:class:`RangeRows`): what
        :meth:`jacobian`, :meth:`range_jacobian`, :meth:`normal_equations` and the noise propagation
        (covariance.py, survey/bias.py) build on. The weights are read at each call (IRLS changes them)."""
        dx, dy, d, _, scale = self.geometry(z)
        w = self.root_w * self.corr_w / self.sigma
        g = (1.0 + scale[self.jj]) * w / d
        return RangeRows(dx, dy, d, w, g, g * dx, g * dy, d * w)

    def residuals(self, z: np.ndarray) -> np.ndarray:
        rng = self.root_w * self.corr_w * self.range_residuals_m(z) / self.sigma
        return np.concatenate([rng, self.motion @ z, self.known_w * z[self._known_cols] - self.known_target,
                               self.prior_w * (z[self.ns:] - self.prior_mean)])

    def jacobian(self, z: np.ndarray) -> csr_matrix:
        from scipy import sparse

        perm, indices, indptr = self._jacobian_structure()
        vals = np.concatenate([self.range_rows(z).values(), self._linear_vals, self.prior_w])
        return sparse.csr_matrix((vals[perm], indices, indptr), shape=(self.nrows, self.nx))

    def range_jacobian(self, z: np.ndarray) -> csr_matrix:
        """The range rows of :meth:`jacobian` (nr, nx): for this class's own rows built directly (four entries a
        row, columns x_k, y_k, B_j, s_j in order), else sliced from the whole Jacobian."""
        if not self.direct_normal:
            return self.jacobian(z)[:self.nr]
        from scipy import sparse

        return sparse.csr_matrix((self.range_rows(z).values(), self._range_cols, np.arange(0, 4 * self.nr + 1, 4)),
                                 shape=(self.nr, self.nx))

    def normal_equations(self, z: np.ndarray, r: np.ndarray | None = None, newton: bool = False
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
        """``J^T J`` at ``z`` assembled directly, without J: the state block in LAPACK's upper banded form
        (``band`` + 1, ns) (the motion rows' constant share plus each epoch's 2 x 2 range block), the dense
        border B (ns, 2 m) and C (2 m, 2 m); and the gradient ``J^T r`` for residuals ``r`` (None without).
        ``newton`` (with ``r``): the Hessian of the cost instead, ``J^T J + sum_i r_i Hess_i`` (range rows).
        Only for this class's own rows (``direct_normal``): a subclass with more rows or unknowns uses J."""
        dx, dy, d, w, gs, jx, jy, js = self.range_rows(z)  # the range row's Jacobian: x_k, y_k, (B_j: w), s_j
        n, m, ns, u, kk, jj = self.n, self.m, self.ns, self.band, self.kk, self.jj
        ab = self.motion_band.copy(order="F")
        known = 4 * self.known_k
        ab[u, known] += self.known_w ** 2
        ab[u, known + 1] += self.known_w ** 2
        ab[u, 0::4] += np.bincount(kk, jx * jx, n)
        ab[u, 1::4] += np.bincount(kk, jy * jy, n)
        ab[u - 1, 1::4] += np.bincount(kk, jx * jy, n)
        B = np.zeros((ns, 2 * m), order="F")  # column-major, as LAPACK takes it
        flat = B.ravel(order="F")  # a view; one range per (epoch, anchor): no sums
        at = self._border_at
        flat[at] = jx * w  # B[4 k, j]
        flat[at + 1] = jy * w  # B[4 k + 1, j]
        flat[at + m * ns] = jx * js  # B[4 k, m + j]
        flat[at + m * ns + 1] = jy * js
        C = np.zeros((2 * m, 2 * m))
        i = np.arange(m)
        pw2 = self.prior_w ** 2
        C[i, i] = np.bincount(jj, w * w, m) + pw2[:m]
        C[m + i, m + i] = np.bincount(jj, js * js, m) + pw2[m:]
        C[i, m + i] = C[m + i, i] = np.bincount(jj, w * js, m)
        if r is None:
            return ab, B, C, None
        nr, nm, nk = self.nr, self.nm, self.nk
        rr = r[:nr]
        if newton:  # + sum_i r_i Hess_i, the range rows' curvature, in the same slots (Hess over (s, s) is 0)
            c = rr * gs / (d * d)  # Hess_i over (x, y): (1 + s_j) w / d (I - u u^T), u = (dx, dy) / d
            ab[u, 0::4] += np.bincount(kk, c * (d * d - dx * dx), n)
            ab[u, 1::4] += np.bincount(kk, c * (d * d - dy * dy), n)
            ab[u - 1, 1::4] -= np.bincount(kk, c * dx * dy, n)
            rs = rr * w / d  # over (x, s) and (y, s): w dx / d, w dy / d
            flat[at + m * ns] += rs * dx
            flat[at + m * ns + 1] += rs * dy
        g = np.zeros(self.nx)
        g[:ns] = self.motion_t @ r[nr:nr + nm]
        g[0:ns:4] += np.bincount(kk, jx * rr, n)
        g[1:ns:4] += np.bincount(kk, jy * rr, n)
        g[self._known_cols] += self.known_w * r[nr + nm:nr + nm + nk]
        rp = self.prior_w * r[nr + nm + nk:]
        g[ns:ns + m] = np.bincount(jj, w * rr, m) + rp[:m]
        g[ns + m:] = np.bincount(jj, js * rr, m) + rp[m:]
        return ab, B, C, g

    @property
    def motion_t(self) -> csr_matrix:
        """The motion rows' transpose over the states (CSR, built on first use)."""
        if self._motion_t is None:
            self._motion_t = self.motion[:, :self.ns].T.tocsr()
        return self._motion_t

    def range_residuals_m(self, z: np.ndarray) -> np.ndarray:
        """Unweighted range residuals (m)."""
        _, _, d, bias, scale = self.geometry(z)
        return (1.0 + scale[self.jj]) * d + bias[self.jj] - self.r


def correlation_samples(jj: np.ndarray, residuals: np.ndarray, m: int) -> np.ndarray:
    """Per channel, the integrated autocorrelation time (in samples, >= 1) of the range residuals in time
    order: ``1 + 2 sum_l rho_l`` over the lags before the autocorrelation first drops to zero or below (at most a
    quarter of the channel's ranges). 1 for white noise; about 100 on the 100 Hz LIAS logs (about 1 s)."""
    out = np.ones(m)
    for j in range(m):
        e = residuals[jj == j]
        n = len(e)
        if n < 16:
            continue
        e = e - e.mean()
        f = np.fft.rfft(e, 2 * n)
        ac = np.fft.irfft(f * np.conj(f))[: n // 4]
        if ac[0] <= 0:
            continue
        ac = ac / ac[0]
        stop = np.flatnonzero(ac[1:] <= 0)
        end = int(stop[0]) + 1 if len(stop) else len(ac)
        out[j] = max(1.0, 1.0 + 2.0 * float(np.sum(ac[1:end])))
    return out


def initial_guess(t: np.ndarray, ranges: np.ndarray, anchors_xy: np.ndarray, dz: np.ndarray,
                   tuning: Tuning) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-epoch ILS fixes on the (horizontal) ranges (gaps interpolated) and the channel biases: the median
    residual at those fixes; with ``START_BIAS_ROUNDS`` > 1 the fixes again on the bias-corrected ranges, and so
    on. ``dz``: (m,) or (n, m) anchor heights above the tag. Returns fixes (n, 2), biases, has-own-fix."""
    m = anchors_xy.shape[0]
    dz = np.broadcast_to(np.asarray(dz, dtype=float), ranges.shape)

    def horizontal(r: np.ndarray) -> np.ndarray:
        if not np.any(dz):
            return r
        return horizontal_ranges(r, dz, 0.0)

    bias = np.zeros(m)
    p = None
    for _ in range(START_BIAS_ROUNDS):
        fix = ils_fixes(anchors_xy, horizontal(np.maximum(ranges - bias, 0.0)), tuning, False)
        good = np.isfinite(fix).all(axis=1)
        if not good.any():
            break
        p = fix[:, :2]
        d = np.sqrt(((p[:, None, :] - anchors_xy[None, :, :]) ** 2).sum(axis=2) + dz ** 2)
        res = ranges - d
        with np.errstate(all="ignore"):
            med = np.nanmedian(np.where(good[:, None], res, np.nan), axis=0)
        bias = np.where(np.isfinite(med), med, 0.0)
    n = len(t)
    if p is None or not np.isfinite(p).all(axis=1).any():
        # no epoch has an own fix: start everything at the anchors' centroid
        p = np.tile(anchors_xy.mean(axis=0), (n, 1))
        bias = np.zeros(m)
    good = np.isfinite(p).all(axis=1)
    rel = t - t[0]
    p = np.column_stack([np.interp(rel, rel[good], p[good, a]) for a in (0, 1)])
    return p, bias, good


def smooth_states(motion: csr_matrix | np.ndarray, p: np.ndarray, good: np.ndarray, sigma_p: float) -> np.ndarray:
    """States [x, y, vx, vy] (n, 4) that best fit fixes p (where ``good``, 1-sigma ``sigma_p``) under the
    motion rows: one banded linear least-squares solve (what an RTS smoother of the fixes would give).
    ``motion``: the motion rows (sparse), or their normal matrix M^T M over the states in upper banded form
    (:attr:`Problem.motion_band`)."""
    from scipy.linalg import cho_solve_banded, cholesky_banded

    n = len(p)
    ns = 4 * n
    if isinstance(motion, np.ndarray):
        ab = motion.copy()
    else:
        Ms = motion[:, :ns]
        N = (Ms.T @ Ms).tocsr()
        u = min(6, ns - 1)  # the motion rows couple p_k, v_k, p_k+1, v_k+1: columns up to 6 apart
        ab = np.zeros((u + 1, ns))
        for k in range(u + 1):
            ab[u - k, k:] = N.diagonal(k)
    u = ab.shape[0] - 1
    rows = np.flatnonzero(good)
    wp = 1.0 / sigma_p ** 2
    rhs = np.zeros(ns)
    for axis in (0, 1):
        ab[u, 4 * rows + axis] += wp
        rhs[4 * rows + axis] = p[rows, axis] * wp
    ab[u] += 1e-9  # epochs before/after every fix: keep N regular
    cf = cholesky_banded(ab, lower=False, check_finite=False)
    return cho_solve_banded((cf, False), rhs, check_finite=False).reshape(n, 4)
