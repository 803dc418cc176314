"""selfcal: one batch estimate of a tag's whole trajectory and of every channel's bias and scale-factor error.

Beyond the paper (issue 8). No reference points: the walk itself calibrates the channels. The model is
paper Eq. 2 for every tag-anchor range, ``r_kj = (1 + s_j) |p_k - a_j| + B_j + u``, with a constant-velocity
motion prior between epochs, solved as one sparse nonlinear least-squares problem with an analytic sparse
Jacobian: by default Levenberg-Marquardt with a direct banded-Cholesky + Schur-complement step per iteration
(:func:`_lm_solve`; O(n), immune to the conditioning of 100 Hz motion rows), or ``solver="scipy"``
(``scipy.optimize.least_squares``, method "trf", ``x_scale="jac"``, lsmr). Dense logs: range errors
correlated in time are re-weighted by their measured correlation time (:func:`correlation_samples`).

Unknowns: per epoch k the state ``[x, y, vx, vy]`` (4 n), then per used anchor j its bias ``B_j``, then its
scale-factor error ``s_j`` (2 m). Residuals, all whitened (unit variance under the model):

* range, one per range: ``((1 + s_j) d_kj + B_j - r_kj) / sigma``, ``d_kj = sqrt(|p_k - a_j|^2 + dz_j^2)``
  (``dz_j`` = anchor height minus tag height, 0 for a 2D site);
* motion, four per step k -> k+1 (two per axis): ``W(dt) [p' - p - dt v, v' - v]`` with ``W = L^-1``,
  ``L L^T = Q(dt) = q [[dt^3/3, dt^2/2], [dt^2/2, dt]]`` (white-acceleration PSD q; the real time step dt,
  floored at ``DT_FLOOR_S`` inside Q only);
* priors: ``(B_j - mean) / BIAS_PRIOR_SIGMA_M`` and ``(s_j - mean) / SCALE_PRIOR_SIGMA`` (means 0: weak priors).

Two passes. 1, the channels: q = max(``tuning.accel_psd``, ``CHANNEL_FIT_ACCEL_PSD``) (a prior stiffer than
the walk cuts its turns and the channel errors absorb that), then the joint estimate's own O(sigma^2) bias
(one unknown position per epoch: the incidental-parameter effect, -0.17 m in B on the paper walk) is measured
by propagating noise draws through the second-order expansion of the solution (:func:`_propagate_noise`) and
subtracted. 2, the track: q = ``tuning.accel_psd`` with the channels held at pass 1's values.

Robust loss (``loss="huber"`` or ``"cauchy"``) applies to the range residuals only (the motion and prior rows
stay quadratic): Huber with its corner at ``HUBER_K`` = 1.5 sigma, Cauchy with scale ``CAUCHY_K`` = 2.385 sigma
(95 % efficiency at the Gaussian), by iteratively reweighted least squares (scipy's own ``loss=`` stalled on
this problem: 100 evaluations without converging). Covariance: ``(J^T W J)^-1`` at the solution (W: the
robust weights), the channel block by a Schur complement over a sparse LU of the state block, the per-epoch
position sigmas by a block-tridiagonal recursion plus the channel correction. See docs/selfcal.md.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from uwbcli.algorithms.base import STATUS_NO_CONVERGENCE, STATUS_OK, STATUS_PREDICTED, Estimator, Tuning
from uwbcli.errors import UwbError

if TYPE_CHECKING:
    from uwbcli.model import CalibrationTable, ChannelCalibration
    from uwbcli.model import RangeTable, Site

BIAS_PRIOR_SIGMA_M = 1.0  # prior B_j ~ N(0, 1 m^2)
SCALE_PRIOR_SIGMA = 0.05  # prior s_j ~ N(0, 0.05^2) (Table 1: 0.007-0.051)
CHANNEL_FIT_ACCEL_PSD = 20.0  # pass 1's motion prior is at least this loose (m^2/s^3): see self_calibrate
CHANNEL_PIN_SIGMA = 1e-6  # pass 2 holds the channels at pass 1's estimates by priors this tight
KNOWN_SIGMA_M = 0.02  # 1-sigma of a surveyed point's position (a tag stood on a marked spot)
KNOWN_DISAGREE_SIGMAS = 3.0  # a surveyed point whose ranges miss it by more (median, in range sigmas): warned
BIAS_DRAWS = 16  # noise draws that average the second-order bias term (about 3 % of it stays as scatter)
NOISE_DRAWS = 8  # noise draws that measure a fitted residual's share of the noise variance
HUBER_K = 1.5  # Huber corner, in range sigmas
CAUCHY_K = 2.385  # Cauchy scale, in range sigmas (95 % asymptotic efficiency at the Gaussian)
REJECT_SIGMA = 3.0  # a range whose final residual exceeds this many sigmas counts as rejected
INIT_FIX_SIGMA = 1.5  # the ILS fixes' assumed 1-sigma, in range sigmas (a typical GDOP), for the first smoothing
IRLS_ROUNDS = 8  # robust losses: at most this many reweighted refits
LSMR_TOL = 1e-10  # the trust-region subproblem's lsmr tolerances (scipy's default stalls on the weak direction)
CORR_MIN_SAMPLES = 2.0  # a channel whose residual correlation time is below this many samples counts as white
DT_FLOOR_S = 0.01  # Q(dt) uses max(dt, this): keeps 100 Hz logs with 1 ms steps well conditioned
LOSSES = ("linear", "huber", "cauchy")
SOLVERS = ("lm", "scipy")  # own Levenberg-Marquardt with a direct sparse solve; scipy's least_squares (trf/lsmr)
BIAS_CORRECTIONS = ("second-order", "none")

# observability warnings
MIN_DURATION_S = 20.0
MIN_EXTENT_M = 1.0
MIN_ANCHORS = 3
MIN_CHANNEL_RANGES = 20  # an anchor with fewer ranges is left out (its bias and scale cannot be told apart)
MIN_SOLVABLE_SHARE = 0.5  # below this share of epochs with >= 3 anchors the track rests on the motion prior
MAX_PLAUSIBLE_SCALE = 0.5  # |s_j| beyond it (UWB channels are within +-0.1): the fit went astray
MIN_DISTANCE_SPREAD_M = 1.0  # per channel: max - min tag-anchor distance; below it s_j and B_j trade
BIAS_STD_WARN_M = 0.05
SCALE_STD_WARN = 0.01
REJECTED_SHARE_WARN = 0.10


@dataclass
class SelfCalResult:
    """The batch solution: per-epoch track, per-anchor channel errors with 1-sigma, solver diagnostics."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    sx: np.ndarray
    sy: np.ndarray
    anchor_ids: list[str]
    bias_m: np.ndarray  # per anchor (NaN: anchor without ranges)
    bias_std_m: np.ndarray
    scale_factor_error: np.ndarray
    scale_factor_error_std: np.ndarray
    noise_m: np.ndarray  # per anchor: the ranging noise 1-sigma (robust; corrected for what the fit absorbs)
    correlation_samples: np.ndarray  # per anchor: the residuals' correlation time in samples (1: white)
    before: np.ndarray  # (m, 2) per anchor: mean, std of measured - distance from the track (NaN: no ranges)
    after: np.ndarray  # (m, 2) the same after Eq. 5 with the estimated errors
    ranges_used: np.ndarray  # per anchor: how many ranges entered the fit
    downweighted: np.ndarray  # per anchor: ranges the robust loss down-weighted (|z| beyond its corner)
    rejected: np.ndarray  # per anchor: ranges whose final residual exceeds REJECT_SIGMA sigmas
    status: list[str]  # per epoch
    cost: float
    iterations: int  # Jacobian evaluations of the solver
    function_evaluations: int
    converged: bool
    solver_message: str
    residual_rms_m: float  # RMS of the range residuals (m) at the solution
    noise_scale: float  # sqrt(chi-square per dof): measured noise / assumed (tuning.range_sigma_m)
    bias_correction: np.ndarray  # (2 m') what the second-order bias correction added to [B, s] of used anchors
    loss: str
    seconds: float
    warnings: list[str] = field(default_factory=list)
    channel_covariance: np.ndarray | None = None  # (2 m', 2 m') over used anchors: biases then scales


# ------------------------------------------------------------------------------------------ the problem


class _Problem:
    """Residuals and the analytic sparse Jacobian of one tag's walk (structure built once)."""

    def __init__(self, t: np.ndarray, ranges: np.ndarray, anchors_xy: np.ndarray, dz: np.ndarray,
                 sigma: float, accel_psd: float, bias_prior_sigma: float, scale_prior_sigma: float,
                 known_xy: np.ndarray | None = None, known_sigma_m: float = 0.02) -> None:
        from scipy import sparse

        self.n = n = len(t)
        self.m = m = anchors_xy.shape[0]
        self.anchors = anchors_xy
        self.dz2 = dz ** 2
        self.sigma = sigma
        valid = np.isfinite(ranges)
        self.kk, self.jj = np.nonzero(valid)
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
        mrows, mcols, mvals = [], [], []
        row0 = 0
        for axis in (0, 1):
            p0, v0, p1, v1 = 4 * k + axis, 4 * k + 2 + axis, 4 * (k + 1) + axis, 4 * (k + 1) + 2 + axis
            e1 = row0 + 4 * k + 2 * axis
            e2 = e1 + 1
            # e1 = w11 (p1 - p0 - dt v0)
            mrows += [e1, e1, e1]
            mcols += [p0, v0, p1]
            mvals += [-w11, -w11 * dt, w11]
            # e2 = w21 (p1 - p0 - dt v0) + w22 (v1 - v0)
            mrows += [e2, e2, e2, e2]
            mcols += [p0, v0, p1, v1]
            mvals += [-w21, -w21 * dt - w22, w21, w22]
        self.nm = nm = 4 * (n - 1)
        self.motion = sparse.csr_matrix(
            (np.concatenate(mvals), (np.concatenate(mrows), np.concatenate(mcols))), shape=(nm, self.nx))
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
        # ---- the full Jacobian's structure: range rows (4 per range), motion, known-position and prior rows
        mc = self.motion.tocoo()
        rr = np.arange(nr)
        rows = np.concatenate([np.repeat(rr, 4), nr + mc.row, nr + nm + np.arange(nk), nr + nm + nk + np.arange(2 * m)])
        cols = np.concatenate([
            np.column_stack([4 * self.kk, 4 * self.kk + 1, self.ns + self.jj, self.ns + m + self.jj]).ravel(),
            mc.col, known_cols, self.ns + np.arange(2 * m)])
        self._linear_vals = np.concatenate([mc.data, np.full(nk, self.known_w)])  # motion, then known rows
        self._known_cols = known_cols
        order = sparse.csr_matrix((np.arange(len(rows), dtype=float) + 1.0, (rows, cols)),
                                  shape=(self.nrows, self.nx))
        order.sort_indices()
        self._perm = order.data.astype(np.int64) - 1  # CSR slot -> position in our value vector
        self._indices = order.indices.copy()
        self._indptr = order.indptr.copy()

    def split(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        states = z[:self.ns].reshape(self.n, 4)
        return states, z[self.ns:self.ns + self.m], z[self.ns + self.m:]

    def _geometry(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        states, bias, scale = self.split(z)
        dx = states[self.kk, 0] - self.anchors[self.jj, 0]
        dy = states[self.kk, 1] - self.anchors[self.jj, 1]
        d = np.sqrt(dx * dx + dy * dy + self.dz2[self.jj])
        return dx, dy, np.maximum(d, 1e-9), bias, scale

    def residuals(self, z: np.ndarray) -> np.ndarray:
        _, _, d, bias, scale = self._geometry(z)
        rng = self.root_w * self.corr_w * ((1.0 + scale[self.jj]) * d + bias[self.jj] - self.r) / self.sigma
        return np.concatenate([rng, self.motion @ z, self.known_w * z[self._known_cols] - self.known_target,
                               self.prior_w * (z[self.ns:] - self.prior_mean)])

    def jacobian(self, z: np.ndarray):
        from scipy import sparse

        dx, dy, d, _, scale = self._geometry(z)
        w = self.root_w * self.corr_w / self.sigma
        g = (1.0 + scale[self.jj]) * w / d
        rvals = np.column_stack([g * dx, g * dy, w, d * w]).ravel()
        vals = np.concatenate([rvals, self._linear_vals, self.prior_w])
        return sparse.csr_matrix((vals[self._perm], self._indices, self._indptr), shape=(self.nrows, self.nx))

    def range_residuals_m(self, z: np.ndarray) -> np.ndarray:
        """Unweighted range residuals (m)."""
        _, _, d, bias, scale = self._geometry(z)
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


def robust_weights(kind: str, zw: np.ndarray, k: float) -> np.ndarray:
    """IRLS weights rho'(z^2) of whitened range residuals at scale k (1 for the linear loss)."""
    a = np.abs(zw)
    if kind == "huber":
        return np.where(a > k, k / np.maximum(a, 1e-300), 1.0)
    if kind == "cauchy":
        return 1.0 / (1.0 + (a / k) ** 2)
    return np.ones_like(a)


# --------------------------------------------------------------------------------------- initialisation


def _initial_guess(t: np.ndarray, ranges: np.ndarray, anchors_xy: np.ndarray, dz: np.ndarray,
                   tuning: Tuning) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-epoch ILS fixes on median-bias-corrected (horizontal) ranges (gaps interpolated) and the channel
    biases: the median residual at those fixes (three rounds). Returns fixes (n, 2), biases, has-own-fix."""
    from uwbcli.algorithms.ils import ils_solve

    m = anchors_xy.shape[0]

    def horizontal(r: np.ndarray) -> np.ndarray:
        if not np.any(dz):
            return r
        from uwbcli.model import horizontal_ranges

        return horizontal_ranges(r, dz, 0.0)

    bias = np.zeros(m)
    p = None
    for _ in range(3):
        fix, _, _ = ils_solve(anchors_xy, horizontal(np.maximum(ranges - bias, 0.0)), tuning, False)
        good = np.isfinite(fix).all(axis=1)
        if not good.any():
            break
        p = fix[:, :2]
        d = np.sqrt(((p[:, None, :] - anchors_xy[None, :, :]) ** 2).sum(axis=2) + dz[None, :] ** 2)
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


def _smooth_states(motion, p: np.ndarray, good: np.ndarray, sigma_p: float) -> np.ndarray:
    """States [x, y, vx, vy] (n, 4) that best fit fixes p (where ``good``, 1-sigma ``sigma_p``) under the
    motion rows: one sparse linear least-squares solve (what an RTS smoother of the fixes would give)."""
    from scipy import sparse
    from scipy.sparse.linalg import splu

    n = len(p)
    ns = 4 * n
    Ms = motion[:, :ns]
    rows = np.flatnonzero(good)
    cols = np.concatenate([4 * rows, 4 * rows + 1])
    P = sparse.csr_matrix((np.full(2 * len(rows), 1.0 / sigma_p), (np.arange(2 * len(rows)), cols)),
                          shape=(2 * len(rows), ns))
    y = np.concatenate([p[rows, 0], p[rows, 1]]) / sigma_p
    N = (Ms.T @ Ms + P.T @ P).tocsc()
    N = N + sparse.identity(ns, format="csc") * 1e-9  # epochs before/after every fix: keep N regular
    return splu(N).solve(P.T @ y).reshape(n, 4)



# ------------------------------------------------------------------------------------ the LM solver


@dataclass
class _Solution:
    """What the solvers give back (the fields of scipy's OptimizeResult that are used)."""

    x: np.ndarray
    cost: float
    nfev: int
    njev: int
    status: int  # scipy's codes: 0 evaluation budget spent, 1 gtol, 2 ftol, 3 xtol, 4 ftol and xtol; < 0 failed
    message: str


class _NormalSolver:
    """Direct solve of ``(J^T J + mu diag(J^T J)) delta = -g`` for one LM step.

    The state block A of the normal matrix is banded (block-tridiagonal in the 4-state epochs, half-bandwidth
    ``band`` <= 7); the 2 m channel unknowns are a dense border B, C. A banded Cholesky of A (LAPACK pbtrf via
    ``scipy.linalg.cholesky_banded``) solves A [B, g_s] in O(n), then the channel step comes from the small
    Schur complement ``C - B^T A^-1 B``. Direct, so immune to the conditioning of the 100 Hz motion rows."""

    def __init__(self, prob: _Problem, H) -> None:
        ns = prob.ns
        A = H[:ns, :ns]
        Ac = A.tocoo()
        band = int(np.max(Ac.col - Ac.row)) if Ac.nnz else 0
        self.ab = np.zeros((band + 1, ns))
        for k in range(band + 1):
            self.ab[band - k, k:] = A.diagonal(k)
        self.band = band
        self.B = H[:ns, ns:].toarray()
        self.C = H[ns:, ns:].toarray()
        self.ns = ns
        self.diag = np.maximum(H.diagonal(), 1e-12)
        self._factored: tuple[float, tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None

    def _factor(self, mu: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The banded Cholesky factor of A + mu D, A^-1 B and the Schur complement; the last one is kept, so
        repeated solves at one damping (the noise propagation's) factor once."""
        from scipy.linalg import cho_solve_banded, cholesky_banded

        if self._factored is not None and self._factored[0] == mu:
            return self._factored[1]
        ns, u = self.ns, self.band
        ab = self.ab.copy()
        ab[u] += mu * self.diag[:ns]
        cf = cholesky_banded(ab, lower=False, check_finite=False)
        XB = cho_solve_banded((cf, False), self.B, check_finite=False)
        S = self.C + np.diag(mu * self.diag[ns:]) - self.B.T @ XB
        self._factored = (mu, (cf, XB, S))
        return cf, XB, S

    def channel_covariance(self) -> np.ndarray:
        """The channel block of (J^T J)^-1: the inverse Schur complement (undamped)."""
        return np.linalg.inv(self._factor(0.0)[2])

    def solve(self, g: np.ndarray, mu: float) -> np.ndarray:
        from scipy.linalg import cho_solve_banded

        cf, XB, S = self._factor(mu)
        Xg = cho_solve_banded((cf, False), g[:self.ns], check_finite=False)
        dc = np.linalg.solve(S, -g[self.ns:] + self.B.T @ Xg)
        ds = -Xg - XB @ dc
        return np.concatenate([ds, dc])


def _lm_solve(prob: _Problem, x0: np.ndarray, max_nfev: int, ftol: float = 1e-10, xtol: float = 1e-10,
              gtol: float = 1e-10) -> _Solution:
    """Levenberg-Marquardt with Marquardt's diagonal scaling (the analogue of ``x_scale="jac"``), Nielsen's
    damping update and scipy's stopping tests (ftol on the relative cost drop, xtol on the step, gtol on the
    gradient's max-norm); each step by :class:`_NormalSolver` (direct, no lsmr)."""
    z = np.array(x0, dtype=float)
    r = prob.residuals(z)
    cost = 0.5 * float(r @ r)
    nfev, njev = 1, 0
    mu, nu = 1e-6, 2.0
    status, message = 0, "the evaluation budget was spent"
    while nfev < max_nfev:
        J = prob.jacobian(z)
        njev += 1
        g = J.T @ r
        if float(np.max(np.abs(g), initial=0.0)) < gtol:
            status, message = 1, "gtol: the gradient vanishes"
            break
        H = (J.T @ J).tocsr()
        ns = _NormalSolver(prob, H)
        accepted = False
        while nfev < max_nfev:
            try:
                dz = ns.solve(g, mu)
            except np.linalg.LinAlgError:
                mu, nu = mu * nu, nu * 2.0
                continue
            z_new = z + dz
            r_new = prob.residuals(z_new)
            nfev += 1
            cost_new = 0.5 * float(r_new @ r_new)
            pred = 0.5 * float(dz @ (mu * ns.diag * dz - g))  # predicted drop of the damped model
            drop = cost - cost_new
            if np.isfinite(cost_new) and drop > 0 and pred > 0:
                rho = drop / pred
                mu *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
                nu = 2.0
                f_ok = drop < ftol * cost
                x_ok = float(np.linalg.norm(dz)) < xtol * (xtol + float(np.linalg.norm(z)))
                z, r, cost = z_new, r_new, cost_new
                accepted = True
                if f_ok or x_ok:
                    status = 4 if f_ok and x_ok else 2 if f_ok else 3
                    message = {2: "ftol: the cost no longer drops", 3: "xtol: the step is negligible",
                               4: "ftol and xtol"}[status]
                break
            if float(np.linalg.norm(dz)) < xtol * (xtol + float(np.linalg.norm(z))):
                status, message = 3, "xtol: the step is negligible"  # at the minimum to rounding
                break
            mu, nu = mu * nu, nu * 2.0
        if status:
            break
        if not accepted:
            break
    return _Solution(x=z, cost=cost, nfev=nfev, njev=njev, status=status, message=message)



# ------------------------------------------------------------------------------------------- covariance


def _block_tridiagonal_inverse_diag(D: np.ndarray, E: np.ndarray) -> np.ndarray:
    """Diagonal blocks of A^-1 for a symmetric block-tridiagonal A (diagonal D (n,b,b), upper E (n-1,b,b))."""
    n = len(D)
    Sf = np.empty_like(D)
    Sb = np.empty_like(D)
    Sf[0] = D[0]
    for k in range(1, n):
        Sf[k] = D[k] - E[k - 1].T @ np.linalg.solve(Sf[k - 1], E[k - 1])
    Sb[n - 1] = D[n - 1]
    for k in range(n - 2, -1, -1):
        Sb[k] = D[k] - E[k] @ np.linalg.solve(Sb[k + 1], E[k].T)
    return np.linalg.inv(Sf + Sb - D)


def _position_covariance(prob: _Problem, z: np.ndarray, channel_cov: np.ndarray) -> np.ndarray:
    """(n, 2, 2) each epoch's position block of (J^T W J)^-1 without a dense inverse: a block-tridiagonal
    recursion over the state block A plus the channels' share ``X C X^T`` (X = A^-1 B from a sparse LU of A; C
    the channel covariance, from the channel pass: in the track pass the channels are pinned)."""
    from scipy.sparse.linalg import splu

    J = prob.jacobian(z)  # the IRLS and correlation weights are already in J
    H = (J.T @ J).tocsc()
    ns, n = prob.ns, prob.n
    A = H[:ns, :ns].tocsc()
    X = splu(A).solve(H[:ns, ns:].toarray())
    Ac = A.tocoo()
    bi, bj = Ac.row // 4, Ac.col // 4
    D = np.zeros((n, 4, 4))
    E = np.zeros((max(n - 1, 0), 4, 4))
    on = bi == bj
    D[bi[on], Ac.row[on] % 4, Ac.col[on] % 4] = Ac.data[on]
    up = bj == bi + 1
    E[bi[up], Ac.row[up] % 4, Ac.col[up] % 4] = Ac.data[up]
    Xp = X.reshape(n, 4, -1)[:, :2, :]  # rows of A^-1 B for x and y of each epoch
    return _block_tridiagonal_inverse_diag(D, E)[:, :2, :2] + np.einsum("nia,ab,njb->nij", Xp, channel_cov, Xp)


def residual_scale(prob: _Problem, z: np.ndarray) -> np.ndarray:
    """Per channel, the normalised MAD (m) of the range residuals at the solution (robust to the NLOS spikes a
    robust loss let through). A fitted residual is smaller than the noise: with 3 anchors each epoch's 2
    position unknowns absorb about 2 of its 3 ranges; :func:`_propagate_noise` measures by how much."""
    from uwbcli.calibration import MAD_TO_SIGMA

    e = prob.range_residuals_m(z)
    out = np.full(prob.m, np.nan)
    for j in range(prob.m):
        ej = e[prob.jj == j]
        if len(ej) >= MIN_CHANNEL_RANGES:
            out[j] = MAD_TO_SIGMA * float(np.median(np.abs(ej - np.median(ej))))
    return out


def _channel_noise_draw(rng: np.random.Generator, jj: np.ndarray, sigma_j: np.ndarray,
                        tau_j: np.ndarray) -> np.ndarray:
    """One draw of range noise for every range row: per channel, in time order, a stationary AR(1) sequence of
    1-sigma ``sigma_j`` whose integrated correlation time is ``tau_j`` samples (rho = (tau - 1) / (tau + 1);
    white when tau = 1)."""
    from scipy.signal import lfilter

    out = np.empty(len(jj))
    for j in range(len(sigma_j)):
        idx = np.flatnonzero(jj == j)
        if not len(idx):
            continue
        rho = (tau_j[j] - 1.0) / (tau_j[j] + 1.0)
        w = rng.standard_normal(len(idx) + 1)
        e = lfilter([math.sqrt(1.0 - rho * rho)], [1.0, -rho], w[1:], zi=[rho * w[0]])[0]
        out[idx] = sigma_j[j] * e
    return out


# ----------------------------------------------------------------------------------------------- solver


@dataclass
class _FitOptions:
    loss: str
    k: float  # the robust loss's scale, in range sigmas
    solver: str
    max_nfev: int


def _fit(prob: _Problem, start: np.ndarray, opt: _FitOptions) -> _Solution:
    """The linear-loss fit, then (robust losses) IRLS: weights from the residuals, refit, until they settle.
    (scipy's own robust losses stall here: 100 evaluations without converging, see docs/selfcal.md)"""
    prob.root_w = np.ones(prob.nr)
    sol = None
    nfev = njev = 0
    for rounds in range(IRLS_ROUNDS if opt.loss != "linear" else 1):
        x_start = start if sol is None else sol.x
        if opt.solver == "lm":
            sol = _lm_solve(prob, x_start, opt.max_nfev)
        else:
            from scipy.optimize import least_squares

            sol = least_squares(prob.residuals, x_start, jac=prob.jacobian, method="trf", x_scale="jac",
                                tr_solver="lsmr", tr_options={"atol": LSMR_TOL, "btol": LSMR_TOL},
                                max_nfev=opt.max_nfev, ftol=1e-10, xtol=1e-10, gtol=1e-10)
            sol = _Solution(x=sol.x, cost=float(sol.cost), nfev=int(sol.nfev), njev=int(sol.njev or 0),
                            status=int(sol.status), message=str(sol.message))
        nfev, njev = nfev + sol.nfev, njev + sol.njev
        if opt.loss == "linear":
            break
        new = np.sqrt(robust_weights(opt.loss, prob.range_residuals_m(sol.x) / prob.sigma, opt.k))
        if float(np.max(np.abs(new - prob.root_w))) < 1e-3 or rounds == IRLS_ROUNDS - 1:
            break  # the weights stay those the solution minimised (the covariance and propagation use them)
        prob.root_w = new
    sol.nfev, sol.njev = nfev, njev
    return sol


@dataclass
class _Propagation:
    bias: np.ndarray | None  # (nx,) the mean second-order term: the estimator's O(sigma^2) bias
    residual_ratio: np.ndarray  # per channel: E[first-order range residual^2] / sigma_j^2


def _propagate_noise(prob: _Problem, z: np.ndarray, sigma_j: np.ndarray, tau_j: np.ndarray, draws: int,
                     seed: int, second_order: bool = True, solver: _NormalSolver | None = None) -> _Propagation:
    """Range noise pushed through the solution's expansion, over ``draws`` draws (each channel at ``sigma_j``
    and correlation time ``tau_j``, :func:`_channel_noise_draw`). For one draw eps (whitened range noise):

        H d1 = J^T eps,    H d2 = -sum_i [ 1/2 (d1^T Hess_i d1) J_i^T + (J_i d1 - eps_i) Hess_i d1 ]

    (H = J^T J, Hess_i the Hessian of range residual i over x_k, y_k, s_j; the motion and prior rows are linear
    and carry no noise: the walk is one fixed path, not a draw from the motion prior). E[d2] is the bias; the
    first-order residuals ``J_i d1 - eps_i`` give how much smaller a fitted residual is than the noise. Box's
    (1971) closed form of E[d2], -1/2 H^-1 J^T tr(H^-1 Hess_i), assumes noise on every row; on the paper walk it
    gives 2 % of the bias (its second term vanishes only then). Two banded solves per draw, no refit; ``solver``:
    the normal matrix at ``z`` already factored (:func:`_normal_solver`)."""
    rng = np.random.default_rng(seed)
    J = prob.jacobian(z)
    solver = solver or _NormalSolver(prob, (J.T @ J).tocsr())
    kk, jj, nr, ns, m = prob.kk, prob.jj, prob.nr, prob.ns, prob.m
    dx, dy, d, _, scale = prob._geometry(z)
    w = prob.root_w * prob.corr_w / prob.sigma
    hpp = (1.0 + scale[jj]) * w / d  # Hess over (x, y): hpp * (I - g g^T), g = (dx, dy) / d
    hxx, hyy, hxy = hpp * (1.0 - dx * dx / d ** 2), hpp * (1.0 - dy * dy / d ** 2), -hpp * dx * dy / d ** 2
    ux, uy = w * dx / d, w * dy / d  # Hess over (x, s) and (y, s)
    Jr = J[:nr]
    bias = np.zeros(prob.nx)
    res2 = np.zeros(m)
    for _ in range(draws):
        noise = _channel_noise_draw(rng, jj, sigma_j, tau_j)
        eps = w * noise
        d1 = solver.solve(-(Jr.T @ eps), 0.0)
        a = Jr @ d1 - eps  # the first-order range residual (whitened)
        res2 += np.bincount(jj, (a / np.maximum(w, 1e-300)) ** 2, m)
        if not second_order:
            continue
        vx, vy, vs = d1[4 * kk], d1[4 * kk + 1], d1[ns + m + jj]
        hx = hxx * vx + hxy * vy + ux * vs  # Hess_i d1: its x, y and s components
        hy = hxy * vx + hyy * vy + uy * vs
        hs = ux * vx + uy * vy
        quad = vx * hx + vy * hy + vs * hs  # d1^T Hess_i d1
        g = Jr.T @ (0.5 * quad)
        g[:ns] += np.bincount(4 * kk, a * hx, ns) + np.bincount(4 * kk + 1, a * hy, ns)
        g[ns + m:] += np.bincount(jj, a * hs, m)
        bias += solver.solve(g, 0.0)
    var = np.maximum(np.bincount(jj, minlength=m), 1) * draws * sigma_j ** 2
    ratio = np.divide(res2, var, out=np.ones(m), where=var > 0)  # a noise-free channel: 1 (nothing to scale)
    return _Propagation(bias / draws if second_order else None, ratio)


def channel_noise(prob: _Problem, z: np.ndarray, tau_j: np.ndarray, draws: int, seed: int,
                  solver: _NormalSolver | None = None) -> np.ndarray:
    """Per channel, the ranging noise 1-sigma (m): the residual scale over the square root of the fitted
    residual's share of the noise variance, found by propagation (twice: the share depends a little on how the
    channels' noise levels compare, since one epoch's position mixes its ranges' residuals)."""
    raw = residual_scale(prob, z)
    sigma_j = np.nan_to_num(raw)  # a channel with too few ranges: no noise drawn, NaN reported
    for _ in range(2):
        ratio = _propagate_noise(prob, z, sigma_j, tau_j, draws, seed, False, solver).residual_ratio
        sigma_j = np.nan_to_num(raw) / np.sqrt(np.maximum(ratio, 0.01))
    return np.where(np.isfinite(raw), sigma_j, np.nan)


def self_calibrate(t: np.ndarray, ranges: np.ndarray, anchors_xy: np.ndarray, tuning: Tuning | None = None,
                   loss: str = "linear", anchor_ids: list[str] | None = None, *,
                   anchor_dz: np.ndarray | None = None, bias_prior_sigma_m: float = BIAS_PRIOR_SIGMA_M,
                   scale_prior_sigma: float = SCALE_PRIOR_SIGMA, robust_k: float | None = None,
                   covariance: bool = True, bias_correction: str = "second-order", bias_draws: int = BIAS_DRAWS,
                   seed: int = 0, max_nfev: int | None = None, solver: str = "lm",
                   correlated_noise: bool = True, known_xy: np.ndarray | None = None,
                   known_sigma_m: float = KNOWN_SIGMA_M) -> SelfCalResult:
    """Batch trajectory + per-channel bias and scale-factor error of one tag's walk (see the module text).

    ``t`` (n,) seconds, non-decreasing; ``ranges`` (n, m) metres, NaN = no range; ``anchors_xy`` (m, 2).
    ``anchor_dz`` (m,): anchor height minus tag height for 3D ranges (the model then uses the 3D distance, so
    the channel errors are those of the raw ranges); default 0 (ranges already horizontal).
    ``loss``: "linear", "huber" (corner ``robust_k`` sigmas, default 1.5) or "cauchy" (scale default 2.385).
    ``correlated_noise``: after the first fit, each channel's residual correlation time tau_j (samples) is
    measured and its ranges re-weighted by 1 / tau_j (``sigma * sqrt(tau_j)``: one independent range per
    correlation time), then refitted; white channels (tau_j < 2) keep their weight.
    ``bias_correction``: "second-order" (default) subtracts the joint estimate's O(sigma^2) bias
    (:func:`_propagate_noise`, ``bias_draws`` noise draws seeded by ``seed``); "none" keeps the raw estimate
    (on the paper walk biased by about -0.17 m in bias and +0.03 in scale, along the weak direction).
    ``solver``: "lm" (default: Levenberg-Marquardt with a direct banded/Schur solve per step) or "scipy"
    (``least_squares``, trf/lsmr; slow on 100 Hz logs).
    ``known_xy`` (n, 2): the surveyed position of epochs the tag stood on a reference point (NaN elsewhere), as
    rows ``(x_k - px) / known_sigma_m``, ``(y_k - py) / known_sigma_m``.
    Two passes: the channels under a loose motion prior (``max(accel_psd, CHANNEL_FIT_ACCEL_PSD)``), then the
    track under ``tuning.accel_psd`` with the channels held at their (corrected) estimates.
    Raises :class:`UwbError` for bad input (no ranges, times going backwards, unknown loss or solver).
    """

    start = time.perf_counter()
    tuning = tuning or Tuning()
    if loss not in LOSSES:
        raise UwbError(f"unknown loss {loss!r} (known: {', '.join(LOSSES)})")
    if solver not in SOLVERS:
        raise UwbError(f"unknown solver {solver!r} (known: {', '.join(SOLVERS)})")
    if bias_correction not in BIAS_CORRECTIONS:
        raise UwbError(f"unknown bias correction {bias_correction!r} (known: {', '.join(BIAS_CORRECTIONS)})")
    t = np.asarray(t, dtype=float).ravel()
    ranges = np.array(ranges, dtype=float, ndmin=2)
    anchors_xy = np.asarray(anchors_xy, dtype=float)[:, :2]
    n, m_all = ranges.shape
    if len(t) != n:
        raise UwbError(f"{len(t)} times but {n} range rows")
    if anchors_xy.shape[0] != m_all:
        raise UwbError(f"{anchors_xy.shape[0]} anchors but {m_all} range columns")
    ids = list(anchor_ids) if anchor_ids is not None else [f"A{j}" for j in range(m_all)]
    dz_all = np.zeros(m_all) if anchor_dz is None else np.asarray(anchor_dz, dtype=float).ravel()
    if len(dz_all) != m_all or not np.all(np.isfinite(dz_all)):
        raise UwbError(f"anchor_dz needs {m_all} finite heights (anchor minus tag), got {anchor_dz!r}")
    if robust_k is not None and not robust_k > 0:
        raise UwbError(f"the robust loss's scale must be positive, got {robust_k}")
    if known_xy is not None:
        known_xy = np.asarray(known_xy, dtype=float)
        if known_xy.shape != (n, 2):
            raise UwbError(f"known_xy needs one (x, y) row per epoch, shape ({n}, 2); got {known_xy.shape}")
        if not (math.isfinite(known_sigma_m) and known_sigma_m > 0):
            raise UwbError(f"the known positions' 1-sigma must be a positive number, got {known_sigma_m}")
    if n == 0:
        raise UwbError("selfcal needs a log with epochs; this one is empty")
    if not np.all(np.isfinite(t)):
        raise UwbError("selfcal: a time stamp is not a number")
    back = np.flatnonzero(np.diff(t) < 0)
    if len(back):
        raise UwbError(f"selfcal needs epochs in time order; time goes backwards at epoch {int(back[0]) + 1}")
    ranges = np.where(ranges >= 0, ranges, np.nan)  # negative or NaN: no range
    counts = np.isfinite(ranges).sum(axis=0)
    if not counts.any():
        raise UwbError("selfcal: the log holds no range")
    used = counts >= MIN_CHANNEL_RANGES
    if not used.any():
        raise UwbError(f"selfcal needs at least {MIN_CHANNEL_RANGES} ranges to an anchor; this log has at most "
                       f"{int(counts.max())}")
    warnings: list[str] = []
    for a, c in zip(ids, counts.tolist()):
        if 0 < c < MIN_CHANNEL_RANGES:
            warnings.append(f"anchor {a}: only {c} range(s) (< {MIN_CHANNEL_RANGES}): its channel errors are not "
                            f"estimated and its ranges are left out")
    ranges = np.where(used[None, :], ranges, np.nan)
    solvable = int(np.count_nonzero(np.isfinite(ranges).sum(axis=1) >= MIN_ANCHORS))
    if int(used.sum()) >= MIN_ANCHORS and solvable < MIN_SOLVABLE_SHARE * n:
        warnings.append(f"only {solvable} of {n} epochs have ranges to {MIN_ANCHORS} or more anchors: the track "
                        f"between them rests on the motion prior and the channel errors are not observable")
    mu = int(used.sum())
    if mu < MIN_ANCHORS:
        warnings.append(f"only {mu} anchor(s) have {MIN_CHANNEL_RANGES} or more ranges; selfcal needs at least {MIN_ANCHORS} to fix a 2D "
                        f"position, the track and the channel errors are not observable")
    r_used = ranges[:, used]
    a_used = anchors_xy[used]
    dz = dz_all[used]
    sigma = float(tuning.range_sigma_m)
    opt = _FitOptions(loss, float(robust_k if robust_k is not None else (HUBER_K if loss == "huber" else CAUCHY_K)),
                      solver, max_nfev or 100)
    # ---- pass 1: the channels, under a motion prior no stiffer than a walk's turns
    prob = _Problem(t, r_used, a_used, dz, sigma, max(float(tuning.accel_psd), CHANNEL_FIT_ACCEL_PSD),
                    bias_prior_sigma_m, scale_prior_sigma, known_xy, known_sigma_m)
    p0, bias0, good0 = _initial_guess(t, r_used, a_used, dz, tuning)
    states0 = _smooth_states(prob.motion, p0, good0, INIT_FIX_SIGMA * sigma)
    sol = _fit(prob, np.concatenate([states0.ravel(), bias0, np.zeros(mu)]), opt)
    tau = np.ones(mu)
    if correlated_noise:
        tau = correlation_samples(prob.jj, prob.range_residuals_m(sol.x), mu)
        tau = np.where(tau < CORR_MIN_SAMPLES, 1.0, tau)
        if np.any(tau > 1.0):
            prob.corr_w = 1.0 / np.sqrt(tau[prob.jj])
            sol = _fit(prob, sol.x, opt)
    solutions = [sol]
    z = sol.x
    cov_c = None
    noise_m = np.full(mu, np.nan)
    correction = np.zeros(2 * mu)
    try:
        J1 = prob.jacobian(z)
        normal = _NormalSolver(prob, (J1.T @ J1).tocsr())  # factored once: covariance, noise, bias
        cov_c = normal.channel_covariance()
        if mu >= MIN_ANCHORS:
            noise_m = channel_noise(prob, z, tau, NOISE_DRAWS, seed, normal)
        if bias_correction == "second-order" and bias_draws > 0 and mu >= MIN_ANCHORS:
            delta = _propagate_noise(prob, z, np.nan_to_num(noise_m), tau, int(bias_draws), seed, True, normal).bias
            z = z - delta
            correction = -delta[prob.ns:]
    except (np.linalg.LinAlgError, RuntimeError) as err:  # singular: say so rather than fail
        warnings.append(f"the covariance could not be computed ({err}); the channel errors are not observable")
    # ---- pass 2: the track, under the tuned motion prior, with the channels held at their estimates
    track = _Problem(t, r_used, a_used, dz, sigma, float(tuning.accel_psd), CHANNEL_PIN_SIGMA, CHANNEL_PIN_SIGMA,
                     known_xy, known_sigma_m)
    track.corr_w = prob.corr_w
    track.prior_mean = z[prob.ns:].copy()
    sol2 = _fit(track, z, opt)
    solutions.append(sol2)
    z = sol2.x
    states = track.split(z)[0]
    bias_u, scale_u = track.prior_mean[:mu], track.prior_mean[mu:]  # exactly the pass-1 values
    sx = np.full(n, np.nan)
    sy = np.full(n, np.nan)
    if covariance and cov_c is not None:
        try:
            pos = _position_covariance(track, z, cov_c)
            sx, sy = (np.sqrt(np.maximum(pos[:, i, i], 0.0)) for i in (0, 1))
        except (np.linalg.LinAlgError, RuntimeError) as err:
            warnings.append(f"the track's covariance could not be computed ({err})")
    std_c = np.sqrt(np.diag(cov_c)) if cov_c is not None else np.full(2 * mu, np.nan)
    bias_std_u, scale_std_u = std_c[:mu], std_c[mu:]
    # noise scale: chi-square per degree of freedom of the whole (whitened) track problem
    chi2 = float(np.sum(track.residuals(z) ** 2))
    noise_scale = math.sqrt(chi2 / max(track.nrows - track.nx, 1))
    zw = track.range_residuals_m(z) / sigma
    down_u = np.bincount(track.jj, (np.abs(zw) > opt.k) & (loss != "linear"), mu).astype(int)
    rej_u = np.bincount(track.jj, np.abs(zw) > REJECT_SIGMA, mu).astype(int)

    def full(values: np.ndarray, fill: float = np.nan, dtype: Any = float) -> np.ndarray:
        """Per used anchor -> per anchor of the log."""
        out = np.full(m_all, fill, dtype=dtype)
        out[used] = values
        return out

    # warnings about observability and data
    duration = float(t[-1] - t[0])
    if duration < MIN_DURATION_S:
        warnings.append(f"the walk lasts {duration:.2f} s (< {MIN_DURATION_S:.0f} s): too short to separate the "
                        f"channel biases and scale-factor errors from the track")
    extent = float(math.hypot(np.ptp(states[:, 0]), np.ptp(states[:, 1])))
    if extent < MIN_EXTENT_M:
        warnings.append(f"the path spans {extent:.2f} m (< {MIN_EXTENT_M:.0f} m): too little motion to observe "
                        f"the channel errors (a static tag cannot tell a bias from a position)")
    _, _, dist, _, _ = track._geometry(z)
    dmin = np.full(mu, np.inf)
    dmax = np.full(mu, -np.inf)
    np.minimum.at(dmin, track.jj, dist)
    np.maximum.at(dmax, track.jj, dist)
    used_ids = [a for a, u in zip(ids, used) if u]
    for j, a in enumerate(used_ids):
        spread = dmax[j] - dmin[j]
        if spread < MIN_DISTANCE_SPREAD_M:
            warnings.append(f"anchor {a}: its distances span only {spread:.2f} m (< {MIN_DISTANCE_SPREAD_M:.0f} m): "
                            f"its scale-factor error and bias are not separable")
        if np.isfinite(bias_std_u[j]) and (bias_std_u[j] > BIAS_STD_WARN_M or scale_std_u[j] > SCALE_STD_WARN):
            warnings.append(f"anchor {a}: weakly observable: bias 1-sigma {bias_std_u[j]:.3f} m, scale-factor "
                            f"error 1-sigma {scale_std_u[j]:.4f} (thresholds {BIAS_STD_WARN_M} m, "
                            f"{SCALE_STD_WARN}); walk longer, over more of the area")
        share = rej_u[j] / max(counts[used][j], 1)
        if share > REJECTED_SHARE_WARN:
            warnings.append(f"anchor {a}: {rej_u[j]} of {counts[used][j]} ranges ({100 * share:.0f} %) are beyond "
                            f"{REJECT_SIGMA:.0f} sigma of the model (NLOS? wrong site?)")
    for a, sj in zip(used_ids, scale_u.tolist()):
        if not abs(sj) <= MAX_PLAUSIBLE_SCALE:
            warnings.append(f"anchor {a}: the fit went astray (scale-factor error {sj:+.3f}; UWB channels are within "
                            f"+-0.1): this is not a usable calibration")
    if track.nk:  # the ranges on each surveyed point against the point: a wrong label or site shows here
        spot = np.full((n, 2), np.nan)
        spot[track.known_k] = track.known_target.reshape(-1, 2) / track.known_w
        on = np.isfinite(spot[track.kk, 0])
        points_xy, group = np.unique(np.round(spot[track.kk[on]], 6), axis=0, return_inverse=True)
        miss = np.abs(zw[on]) * sigma
        median_miss = np.array([np.median(miss[group.ravel() == g]) for g in range(len(points_xy))])
        g = int(np.argmax(median_miss))
        if median_miss[g] > KNOWN_DISAGREE_SIGMAS * sigma:
            warnings.append(f"the ranges on the surveyed point at ({points_xy[g][0]:.2f}, {points_xy[g][1]:.2f}) miss "
                            f"it by {median_miss[g]:.2f} m (median): a wrong point label or site coordinates? The "
                            f"channel errors are then wrong too")
    unused = [a for a, c in zip(ids, counts.tolist()) if c == 0]
    if unused:
        warnings.append(f"no range to anchor(s) {', '.join(unused)}: their channel errors are not estimated")
    converged = all(s.status > 0 for s in solutions)
    if not converged:
        warnings.append(f"the solver stopped before converging ({'; '.join(s.message for s in solutions)})")
    has_fix = np.isfinite(ranges).sum(axis=1) >= MIN_ANCHORS
    status = [STATUS_NO_CONVERGENCE if not converged else STATUS_OK if h else STATUS_PREDICTED
              for h in has_fix.tolist()]
    rr = zw * sigma
    # the walk's before/after statistics: measured - distance from the estimated track, raw and after Eq. 5
    raw = track.r - dist
    after = (track.r - bias_u[track.jj]) / (1.0 + scale_u[track.jj]) - dist
    before_u, after_u = (np.array([[np.mean(e[track.jj == j]), np.std(e[track.jj == j], ddof=1)]
                                   if np.count_nonzero(track.jj == j) > 1 else [np.nan, np.nan] for j in range(mu)])
                         for e in (raw, after))
    before_all = np.full((m_all, 2), np.nan)
    after_all = np.full((m_all, 2), np.nan)
    before_all[used], after_all[used] = before_u, after_u
    return SelfCalResult(
        t=t, x=states[:, 0].copy(), y=states[:, 1].copy(), vx=states[:, 2].copy(), vy=states[:, 3].copy(),
        sx=sx, sy=sy, anchor_ids=ids, bias_m=full(bias_u), bias_std_m=full(bias_std_u),
        scale_factor_error=full(scale_u), scale_factor_error_std=full(scale_std_u), noise_m=full(noise_m),
        correlation_samples=full(tau), before=before_all, after=after_all, ranges_used=counts.astype(int), downweighted=full(down_u, 0, int),
        rejected=full(rej_u, 0, int), status=status, cost=float(sol2.cost),
        iterations=sum(s.njev for s in solutions), function_evaluations=sum(s.nfev for s in solutions),
        converged=converged, solver_message="; ".join(s.message for s in solutions),
        residual_rms_m=float(np.sqrt(np.mean(rr ** 2))) if len(rr) else float("nan"), loss=loss,
        noise_scale=noise_scale, bias_correction=correction,
        seconds=time.perf_counter() - start, warnings=warnings, channel_covariance=cov_c)


# ------------------------------------------------------------------------------------------- estimator


class SelfCal(Estimator):
    """The registry's face of :func:`self_calibrate`: a whole log at once (``run``), never a live stream."""

    name = "selfcal"
    family = "batch"
    summary = "Batch self-calibration: whole track + per-anchor bias and scale error, CV prior, robust LSQ"
    equations = "Eq. 2 (+ CV motion prior, beyond the paper)"

    def __init__(self, anchors: np.ndarray, tuning: Tuning | None = None, anchor_ids: list[str] | None = None,
                 loss: str | None = None) -> None:
        super().__init__(anchors, tuning, anchor_ids)
        loss = loss or self.tuning.robust_loss or "huber"  # `--robust` chooses; Huber by default
        if loss not in LOSSES:
            raise UwbError(f"unknown loss {loss!r} (known: {', '.join(LOSSES)})")
        self.loss = loss
        self.result: SelfCalResult | None = None

    @property
    def columns(self) -> list[str]:
        return (["vx", "vy"] + [f"bias_{a}" for a in self.anchor_ids]
                + [f"scale_{a}" for a in self.anchor_ids] + ["sx", "sy", "status"])

    def step(self, t: float, ranges: np.ndarray) -> dict[str, Any]:
        raise UwbError("selfcal works on a whole log; it cannot run on a live stream")

    def run(self, t: np.ndarray, ranges: np.ndarray) -> dict[str, Any]:
        """The whole log at once; rows out in the order they came in (solved in time order: a log whose rows
        are not, e.g. merged captures, is sorted first). ``self.result`` keeps the time-ordered solution."""
        t = np.asarray(t, dtype=float)
        order = np.argsort(t, kind="stable")
        res = self_calibrate(t[order], np.asarray(ranges, dtype=float)[order], self.anchors, self.tuning, self.loss,
                             self.anchor_ids)
        self.result = res
        back = np.empty_like(order)
        back[order] = np.arange(len(order))
        n = len(res.x)
        out: dict[str, Any] = {"x": res.x[back], "y": res.y[back], "vx": res.vx[back], "vy": res.vy[back]}
        for j, a in enumerate(self.anchor_ids):
            out[f"bias_{a}"] = np.full(n, res.bias_m[j])
        for j, a in enumerate(self.anchor_ids):
            out[f"scale_{a}"] = np.full(n, res.scale_factor_error[j])
        out["sx"], out["sy"], out["status"] = res.sx[back], res.sy[back], [res.status[k] for k in back]
        return out


# ----------------------------------------------------------------------------------------- calibration


def result_to_channels(result: SelfCalResult, tag: str) -> list["ChannelCalibration"]:
    """One :class:`ChannelCalibration` per anchor the result estimated (``extra``: 1-sigma, noise, robust counts;
    ``before`` / ``after``: the ranges against the estimated track, not against a survey)."""
    from uwbcli.model import ChannelCalibration, ErrorStats

    def stats(row: np.ndarray) -> ErrorStats | None:
        return ErrorStats(float(row[0]), float(row[1])) if np.all(np.isfinite(row)) else None

    out = []
    for j, a in enumerate(result.anchor_ids):
        if not np.isfinite(result.bias_m[j]):
            continue
        out.append(ChannelCalibration(
            tag=tag, anchor=a, scale_factor_error=float(result.scale_factor_error[j]),
            bias_m=float(result.bias_m[j]), samples=int(result.ranges_used[j]), points=0,
            before=stats(result.before[j]), after=stats(result.after[j]),
            extra={"scale_factor_error_std": _opt(result.scale_factor_error_std[j]),
                   "bias_std_m": _opt(result.bias_std_m[j]), "noise_std_m": _opt(result.noise_m[j]),
                   "correlation_samples": _opt(result.correlation_samples[j]),
                   "rejected": int(result.rejected[j]), "downweighted": int(result.downweighted[j])}))
    return out


def result_to_calibration(result: SelfCalResult, tag: str = "T0") -> "CalibrationTable":
    """A calibration table (uwb-calibration/1) of one tag's self-calibration."""
    from uwbcli.model import CalibrationTable

    return CalibrationTable(channels=result_to_channels(result, tag), common_bias_m=None,
                            extra={"method": "self-calibration from a walk", "loss": result.loss})


def _opt(value: float) -> float | None:
    value = float(value)
    return value if math.isfinite(value) else None


def _point_epoch_warnings(points: list[str | None], site: "Site", tag_height: float | None) -> list[str]:
    """What is off about a tag's point-labelled epochs joined to a walk: labels that switch back and forth (a
    point session recorded at the same time as the walk, so the two interleave), or, on a 3D site, points at
    another height than the tag's (the model has one tag height per tag)."""
    out = []
    labels = [p is not None for p in points]
    switches = sum(1 for a, b in zip(points, points[1:]) if a != b)
    distinct = {p for p in points if p is not None}
    if any(labels) and not all(labels) and switches > 2 * len(distinct) + 2:
        out.append(f"the point-labelled epochs interleave with the walk ({switches} label changes for "
                   f"{len(distinct)} point(s)): were the sessions recorded at the same time? Their times must not "
                   f"overlap")
    if tag_height is not None:
        for p in sorted(distinct):
            xyz = site.reference_points[p]
            if len(xyz) > 2 and abs(xyz[2] - tag_height) > 0.05:
                out.append(f"point {p} is at z = {xyz[2]:.2f} m but the tag height is {tag_height:.2f} m: its "
                           f"epochs are modelled at the tag height")
    return out


def calibration_from_walk(table: "RangeTable", site: "Site", tuning: Tuning | None = None, loss: str = "huber",
                          tag_height: float | None = None, source: str | None = None
                          ) -> tuple["CalibrationTable", list[str]]:
    """The calibration table of a walk log (reference points optional): :func:`self_calibrate` per tag.

    Channels are (tag, anchor). With 3D anchors the model uses the 3D distance with the tag at the site's
    ``tag_height`` (or ``tag_height``), so the table holds the errors of the raw ranges, as Eq. 5 applies them
    (before the horizontal reduction). Epochs with a ``point`` label (a reference-point session joined to the
    walk) are at that point's surveyed position (``known_xy``, 1-sigma ``KNOWN_SIGMA_M``): a few of them pin the
    weak direction that a walk alone leaves. Warnings are prefixed with the tag. Raises :class:`UwbError` for an
    anchor the site lacks, a point it lacks, 3D anchors without a tag height, or an empty log.
    """
    from uwbcli.model import CalibrationTable

    unknown = [a for a in table.anchors if a not in site.anchors and np.isfinite(
        table.ranges[:, table.anchors.index(a)]).any()]
    if unknown:
        raise UwbError(f"the log has ranges to anchor(s) {', '.join(unknown)} that the site does not define "
                       f"(site anchors: {', '.join(site.anchor_ids)})", source=source)
    if len(table) == 0:
        raise UwbError("the log holds no epoch", source=source)
    ids = site.anchor_ids
    xy = site.anchor_xy()
    dz = np.zeros(len(ids))
    if site.dim == 3:
        h = tag_height if tag_height is not None else site.tag_height
        if h is None:
            raise UwbError("the site's anchors have z but no tag height is known: add \"tag_height\" to the site "
                           "file or pass --tag-height", source=source)
        dz = site.anchor_array()[:, 2] - float(h)
    unknown_points = sorted({p for p in table.points if p is not None and p not in site.reference_points})
    if unknown_points:
        raise UwbError(f"point(s) {', '.join(unknown_points)} of the log are not reference points of the site "
                       f"(site points: {', '.join(site.reference_points) or 'none'})", source=source)
    channels = []
    warnings: list[str] = []
    per_tag: dict[str, Any] = {}
    for tag in table.tag_ids():
        sub = table.select_tag(tag)
        r = np.full((len(sub), len(ids)), np.nan)
        for k, a in enumerate(sub.anchors):
            if a in site.anchors:
                r[:, ids.index(a)] = sub.ranges[:, k]
        order = np.argsort(sub.t, kind="stable")
        ts, rs = sub.t[order], r[order]
        same = np.flatnonzero((np.diff(ts) == 0) & np.all((rs[1:] == rs[:-1]) | (np.isnan(rs[1:]) & np.isnan(rs[:-1])),
                                                             axis=1))
        if len(same):
            raise UwbError(f"tag {tag}: {len(same)} epoch(s) appear twice (first at t={ts[same[0]]:.6f}): is one "
                           f"log given twice (e.g. walk.csv and walk.mcap)?", source=source)
        points = [sub.points[k] for k in order]
        known = np.array([site.reference_points[p][:2] if p is not None else (np.nan, np.nan) for p in points],
                         dtype=float)
        warnings.extend(f"tag {tag}: {w}" for w in _point_epoch_warnings(points, site, h if site.dim == 3 else None))
        res = self_calibrate(ts, rs, xy, tuning, loss, ids, anchor_dz=dz, covariance=True,
                             known_xy=known if np.isfinite(known).any() else None)
        tag_channels = result_to_channels(res, tag)
        for ch in tag_channels:
            ch.points = len({p for p in points if p is not None})
        channels.extend(tag_channels)
        warnings.extend(f"tag {tag}: {w}" for w in res.warnings)
        per_tag[tag] = {"epochs": len(sub), "duration_s": float(sub.t.max() - sub.t.min()),
                        "range_residual_rms_m": res.residual_rms_m, "converged": res.converged}
    extra = {"method": "self-calibration from a walk", "loss": loss, "tags": per_tag}
    return CalibrationTable(channels=channels, common_bias_m=None, extra=extra), warnings
