"""The survey's sparse problem: selfcal's :class:`~uwbcli.algorithms.selfcal.problem.Problem` (track states,
per-channel bias and scale, motion, known-position and prior rows) with the anchors' free coordinates, the
anchor-anchor pair rows and their common bias as more unknowns of the dense border.

Unknowns ``z = [states (4 n), B_c (C), s_c (C), free anchor coordinates (F), b_aa (0 or 1)]``; channel c is one
(tag, anchor) pair whose anchor is ``ch_anchor[c]``. Rows, all whitened:

* selfcal's rows (range, motion, known position, priors), with the channel's anchor position now an unknown:
  ``d r_kc / d a = -(1 + s_c) (p_k - a) / d_kc`` (the negative of the tag's column);
* one row per anchor pair (median of its reports, :mod:`.mds`): ``(|a_i - a_j| + b_aa - d_ij) / s_ij``.

Several tags (or sessions) are stacked in one track; the motion rows across a segment break are zeroed, so each
segment has its own motion. The border (2 C + F + 1 unknowns) is dense and small: selfcal's
:class:`~uwbcli.algorithms.selfcal.solver.NormalSolver` (banded Cholesky + Schur complement) solves it as is,
and its ``channel_covariance`` is the border's covariance, anchors included.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from uwbcli.algorithms.selfcal.problem import Problem

if TYPE_CHECKING:
    from scipy.sparse import csr_matrix

    from uwbcli.algorithms.survey.mds import PairStats


class SurveyProblem(Problem):
    """selfcal's walk problem with anchors (some coordinates free) and anchor-anchor pair rows."""

    def __init__(self, t: np.ndarray, ranges: np.ndarray, ch_anchor: np.ndarray, anchors_xy: np.ndarray,
                 free: np.ndarray, dz: np.ndarray, sigma: float, accel_psd: float, bias_prior_sigma: float,
                 scale_prior_sigma: float, known_xy: np.ndarray | None = None, breaks: np.ndarray | None = None,
                 pairs: PairStats | None = None, anchor_dz2: np.ndarray | None = None,
                 fit_pair_bias: bool = False, known_sigma_m: float | None = None) -> None:
        from scipy import sparse

        extra = {} if known_sigma_m is None else {"known_sigma_m": known_sigma_m}
        super().__init__(t, ranges, anchors_xy[ch_anchor], dz, sigma, accel_psd, bias_prior_sigma,
                         scale_prior_sigma, known_xy, **extra)
        self.ch_anchor = np.asarray(ch_anchor, dtype=int)
        self.anchor_xy0 = np.array(anchors_xy, dtype=float)
        self.free = np.asarray(free, dtype=bool)
        self.free_cols = np.flatnonzero(self.free.ravel())  # into anchor_xy.ravel()
        self.nxb = self.nx  # selfcal's unknowns
        col = np.full(self.free.size, -1)
        col[self.free_cols] = self.nxb + np.arange(len(self.free_cols))
        self.anchor_col = col.reshape(self.free.shape)  # (A, 2) column of each free coordinate, -1 if fixed
        self.fit_pair_bias = fit_pair_bias and pairs is not None
        self.pair_bias_col = self.nxb + len(self.free_cols)
        self.nx = self.pair_bias_col + (1 if self.fit_pair_bias else 0)
        self.nrows_base = self.nrows
        if breaks is not None and len(breaks):  # no motion row across a segment break (epoch k -> k + 1)
            mc = self.motion.tocoo()
            cut = np.isin(mc.row // 4, np.asarray(breaks))
            data = np.where(cut, 0.0, mc.data)
            self._linear_vals[:len(data)] = data
            self.motion = sparse.csr_matrix((data, (mc.row, mc.col)), shape=mc.shape)
        self.pairs = pairs
        self.pair_dz2 = (np.zeros(0) if pairs is None else
                         (np.zeros(len(pairs.d)) if anchor_dz2 is None else anchor_dz2[pairs.i, pairs.j]))
        self.np_rows = 0 if pairs is None else len(pairs.d)
        self.pair_bias0 = 0.0

    # -- the anchors at z ----------------------------------------------------------------------------
    def anchor_positions(self, z: np.ndarray) -> np.ndarray:
        p = self.anchor_xy0.ravel().copy()
        p[self.free_cols] = z[self.nxb:self.nxb + len(self.free_cols)]
        return p.reshape(self.anchor_xy0.shape)

    def pair_bias(self, z: np.ndarray) -> float:
        return float(z[self.pair_bias_col]) if self.fit_pair_bias else self.pair_bias0

    def geometry(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        if len(z) == self.nx:
            self.anchors = self.anchor_positions(z)[self.ch_anchor]
        return super().geometry(z[:self.nxb])

    def _pair_model(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        assert self.pairs is not None
        a = self.anchor_positions(z)
        diff = a[self.pairs.i] - a[self.pairs.j]
        d = np.sqrt((diff ** 2).sum(axis=1) + self.pair_dz2)
        return diff, np.maximum(d, 1e-9), 1.0 / self.pairs.sigma

    # -- residuals and Jacobian ----------------------------------------------------------------------
    def residuals(self, z: np.ndarray) -> np.ndarray:
        self.geometry(z)
        base = super().residuals(z[:self.nxb])
        if not self.np_rows:
            return base
        assert self.pairs is not None
        _, d, w = self._pair_model(z)
        return np.concatenate([base, w * (d + self.pair_bias(z) - self.pairs.d)])

    def jacobian(self, z: np.ndarray) -> csr_matrix:
        from scipy import sparse

        self.geometry(z)
        J = super().jacobian(z[:self.nxb])  # shape (nrows_base, nx): selfcal's columns filled
        dx, dy, d, _, scale = super().geometry(z[:self.nxb])
        # the anchor columns are the tag's (Problem.range_rows' g dx, g dy) negated, but with g's products in
        # this order, left to right: its own bits (rows.g groups w = root_w corr_w / sigma first)
        g = (1.0 + scale[self.jj]) * self.root_w * self.corr_w / self.sigma / d
        rows, cols, vals = [], [], []
        a_of_row = self.ch_anchor[self.jj]
        for axis, comp in ((0, dx), (1, dy)):
            c = self.anchor_col[a_of_row, axis]
            keep = c >= 0
            rows.append(np.flatnonzero(keep))
            cols.append(c[keep])
            vals.append(-g[keep] * comp[keep])
        A = sparse.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                              shape=(self.nrows_base, self.nx))
        J = (J + A).tocsr()
        if not self.np_rows:
            return J
        assert self.pairs is not None
        diff, dd, w = self._pair_model(z)
        prow, pcol, pval = [], [], []
        k = np.arange(self.np_rows)
        for ends, sign in ((self.pairs.i, 1.0), (self.pairs.j, -1.0)):
            for axis in (0, 1):
                c = self.anchor_col[ends, axis]
                keep = c >= 0
                prow.append(k[keep])
                pcol.append(c[keep])
                pval.append(sign * w[keep] * diff[keep, axis] / dd[keep])
        if self.fit_pair_bias:
            prow.append(k)
            pcol.append(np.full(self.np_rows, self.pair_bias_col))
            pval.append(w)
        P = sparse.csr_matrix((np.concatenate(pval), (np.concatenate(prow), np.concatenate(pcol))),
                              shape=(self.np_rows, self.nx))
        return sparse.vstack([J, P], format="csr")
