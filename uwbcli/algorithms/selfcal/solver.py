"""selfcal's solvers: Levenberg-Marquardt with a direct banded-Cholesky + Schur-complement step per iteration
(:func:`lm_solve`; O(n), immune to the conditioning of 100 Hz motion rows), or scipy's ``least_squares``
(method "trf", ``x_scale="jac"``, lsmr: :func:`scipy_solve`); :func:`fit` wraps either in IRLS for the robust
losses (scipy's own ``loss=`` stalled on this problem: 100 evaluations without converging).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from uwbcli.algorithms.banded import band_cholesky, band_solve
from uwbcli.algorithms.progress import Work
from uwbcli.algorithms.robust import Loss, irls_weights, reweighting_loop
from uwbcli.algorithms.selfcal.options import IRLS_ROUNDS, LM_INITIAL_DAMPING, LSMR_TOL, ROUND_ITERATIONS, Solver
from uwbcli.algorithms.selfcal.problem import Problem

if TYPE_CHECKING:
    from scipy.sparse import csr_matrix


@dataclass
class Solution:
    """What the solvers give back (the fields of scipy's OptimizeResult that are used)."""

    x: np.ndarray
    cost: float
    nfev: int
    njev: int
    status: int  # scipy's codes: 0 evaluation budget spent, 1 gtol, 2 ftol, 3 xtol, 4 ftol and xtol; < 0 failed
    message: str


def banded_cholesky(ab: np.ndarray) -> np.ndarray:
    """The upper Cholesky factor U (``A = U^T U``) of the symmetric positive definite A held in upper banded form
    ``ab`` (column-major: factored in place; LAPACK's pbtrf, or its loops compiled, ``algorithms/banded.py``)."""
    ab = np.asfortranarray(ab)
    info = band_cholesky(ab.T)
    if info != 0:
        raise np.linalg.LinAlgError(f"the normal matrix is not positive definite (pbtrf info {info})")
    return ab


class NormalSolver:
    """Direct solve of ``(J^T J + mu diag(J^T J)) delta = -g`` for one LM step.

    The state block A of the normal matrix is banded (block-tridiagonal in the 4-state epochs, half-bandwidth
    ``band`` <= 7); the 2 m channel unknowns are a dense border B, C. A banded Cholesky of A (LAPACK pbtrf via
    ``scipy.linalg.cholesky_banded``, A = U^T U) and its triangular solves (tbtrs) give ``W = U^-T B`` once
    per factorisation and each step in O(n), the channel step from the small Schur complement
    ``C - B^T A^-1 B = C - W^T W``. Direct, so immune to the conditioning of the 100 Hz motion rows."""

    def __init__(self, prob: Problem, H: csr_matrix) -> None:
        ns = prob.ns
        A = H[:ns, :ns]
        Ac = A.tocoo()
        band = int(np.max(Ac.col - Ac.row)) if Ac.nnz else 0
        ab = np.zeros((band + 1, ns))
        for k in range(band + 1):
            ab[band - k, k:] = A.diagonal(k)
        self._setup(ab, H[:ns, ns:].toarray(), H[ns:, ns:].toarray())

    @classmethod
    def banded(cls, ab: np.ndarray, B: np.ndarray, C: np.ndarray) -> NormalSolver:
        """From the blocks themselves: the state block in upper banded form ``ab`` (band + 1, ns), B, C
        (:meth:`Problem.normal_equations`)."""
        solver = cls.__new__(cls)
        solver._setup(ab, B, C)
        return solver

    @classmethod
    def at(cls, prob: Problem, z: np.ndarray) -> NormalSolver:
        """The normal matrix ``J^T J`` of ``prob`` at ``z`` (assembled directly where the problem can)."""
        if prob.direct_normal:
            ab, B, C, _ = prob.normal_equations(z)
            return cls.banded(ab, B, C)
        J = prob.jacobian(z)
        return cls(prob, (J.T @ J).tocsr())

    def _setup(self, ab: np.ndarray, B: np.ndarray, C: np.ndarray) -> None:
        self.ab = ab
        self.band = ab.shape[0] - 1
        self.B = B
        self.C = C
        self.ns = ns = ab.shape[1]
        self.diag = np.maximum(np.concatenate([ab[self.band], np.diagonal(C)]), 1e-12)
        self._factored: tuple[float, tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None
        assert B.shape == (ns, C.shape[0])

    def factor(self, mu: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The banded Cholesky factor U of A + mu D (``A = U^T U``), W = U^-T B and the Schur complement
        ``S = C + mu D_c - W^T W``; the last one is kept, so repeated solves at one damping (the noise
        propagation's) factor once."""
        if self._factored is not None and self._factored[0] == mu:
            return self._factored[1]
        ns, u = self.ns, self.band
        ab = np.array(self.ab, order="F")  # column-major: LAPACK factors this copy in place
        ab[u] += mu * self.diag[:ns]
        cf = banded_cholesky(ab)
        W = _triangular(cf, self.B, "T")
        S = self.C + np.diag(mu * self.diag[ns:]) - W.T @ W
        self._factored = (mu, (cf, W, S))
        return cf, W, S

    def border_solve(self) -> np.ndarray:
        """A^-1 B (undamped): the states' response to the channel unknowns."""
        cf, W, _ = self.factor(0.0)
        return _triangular(cf, W, "N")

    def channel_covariance(self) -> np.ndarray:
        """The channel block of (J^T J)^-1: the inverse Schur complement (undamped)."""
        return np.linalg.inv(self.factor(0.0)[2])

    def solve(self, g: np.ndarray, mu: float) -> np.ndarray:
        """The step ``-(H + mu D)^-1 g`` (``g`` (nx,) or (nx, k) columns): ``y = U^-T g_s``, the channels from
        ``S dc = -g_c + W^T y``, then ``ds = -U^-1 (y + W dc)``."""
        cf, W, S = self.factor(mu)
        ns = self.ns
        y = _triangular(cf, np.array(g[:ns], order="F"), "T", overwrite=True)  # our column-major copy, in place
        dc = np.linalg.solve(S, -g[ns:] + W.T @ y)
        y += W @ dc
        out = np.empty(g.shape)
        np.negative(_triangular(cf, y, "N", overwrite=True), out=out[:ns])
        out[ns:] = dc
        return out


ROW_SOLVE_COLUMNS = 6  # from this many columns on, each row's columns at once (algorithms/banded.py) when compiled


def _triangular(cf: np.ndarray, b: np.ndarray, trans: str, overwrite: bool = False) -> np.ndarray:
    """``U^-1 b`` ("N") or ``U^-T b`` ("T") for the upper banded Cholesky factor ``cf`` (LAPACK tbtrs; for
    ``ROW_SOLVE_COLUMNS`` columns or more :func:`~uwbcli.algorithms.banded.band_solve`, compiled when bound:
    the same numbers); ``b`` (ns,) or (ns, k); ``overwrite``: ``b`` may be solved in place (if column-major)."""
    from scipy.linalg.lapack import dtbtrs

    if b.ndim == 2 and b.shape[1] >= ROW_SOLVE_COLUMNS:
        x = b if overwrite and b.flags.f_contiguous else np.array(b, order="F")
        info = band_solve(np.asfortranarray(cf).T, x.T, trans == "T")
        if info != 0:
            raise np.linalg.LinAlgError(f"the banded factor is singular (tbtrs info {info})")
        return x
    x, info = dtbtrs(cf, b if b.ndim == 2 else b[:, None], uplo="U", trans=trans, overwrite_b=int(overwrite))
    if info != 0:
        raise np.linalg.LinAlgError(f"the banded factor is singular (tbtrs info {info})")
    return x if b.ndim == 2 else x[:, 0]


def _normal_solver(prob: Problem, z: np.ndarray, r: np.ndarray, mu: float, newton: bool
                   ) -> tuple[NormalSolver, np.ndarray]:
    """The step's matrix and the gradient at ``z``: Newton's (``J^T J + sum_i r_i Hess_i``, the range rows'
    curvature) if ``newton`` and it is positive definite at damping ``mu``, else Gauss-Newton's ``J^T J``."""
    if newton:
        ab, B, C, g = prob.normal_equations(z, r, newton=True)
        solver = NormalSolver.banded(ab, B, C)
        try:
            solver.factor(mu)
            assert g is not None
            return solver, g
        except np.linalg.LinAlgError:  # not positive definite here: Gauss-Newton's matrix is
            pass
    ab, B, C, g = prob.normal_equations(z, r)
    assert g is not None
    return NormalSolver.banded(ab, B, C), g


def lm_solve(prob: Problem, x0: np.ndarray, max_nfev: int, ftol: float = 1e-10, xtol: float = 1e-10,
             gtol: float = 1e-10, on_iteration: Callable[[int], None] | None = None,
             gauss_newton_steps: int = 1) -> Solution:
    """Levenberg-Marquardt with Marquardt's diagonal scaling (the analogue of ``x_scale="jac"``), Nielsen's
    damping update and scipy's stopping tests (ftol on the relative cost drop, xtol on the step, gtol on the
    gradient's max-norm), the damping starting at ``LM_INITIAL_DAMPING``; each step by :class:`NormalSolver`
    (direct, no lsmr). The first
    ``gauss_newton_steps`` iterations take Gauss-Newton's ``J^T J``, the rest Newton's full Hessian (plus
    the range rows' curvature times their residuals: same sparsity; where it is not positive definite,
    ``J^T J``): at a noisy optimum Gauss-Newton converges only linearly (about 20x per iteration on the
    paper walk), Newton quadratically to the same minimum (the scipy path keeps Gauss-Newton). Only for
    problems that assemble their own normal equations (``direct_normal``); others take ``J^T J`` throughout.
    ``on_iteration(k)``: told after each of its iterations (k Jacobians so far), for progress only."""
    z = np.array(x0, dtype=float)
    r = prob.residuals(z)
    cost = 0.5 * float(r @ r)
    nfev, njev = 1, 0
    mu, nu = LM_INITIAL_DAMPING, 2.0
    status, message = 0, "the evaluation budget was spent"
    while nfev < max_nfev:
        njev += 1
        if prob.direct_normal:  # J^T J and J^T r assembled directly
            ns, g = _normal_solver(prob, z, r, mu, newton=njev > gauss_newton_steps)
        else:
            J = prob.jacobian(z)
            g = J.T @ r
            ns = NormalSolver(prob, (J.T @ J).tocsr())
        if float(np.max(np.abs(g), initial=0.0)) < gtol:
            status, message = 1, "gtol: the gradient vanishes"
            break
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
        if on_iteration is not None:
            on_iteration(njev)
        if status:
            break
        if not accepted:
            break
    return Solution(x=z, cost=cost, nfev=nfev, njev=njev, status=status, message=message)


def scipy_solve(prob: Problem, x0: np.ndarray, max_nfev: int) -> Solution:
    """The same problem by ``scipy.optimize.least_squares`` (trf, lsmr with tight tolerances)."""
    from scipy.optimize import least_squares

    sol = least_squares(prob.residuals, x0, jac=prob.jacobian, method="trf", x_scale="jac",
                        tr_solver="lsmr", tr_options={"atol": LSMR_TOL, "btol": LSMR_TOL},
                        max_nfev=max_nfev, ftol=1e-10, xtol=1e-10, gtol=1e-10)
    return Solution(x=sol.x, cost=float(sol.cost), nfev=int(sol.nfev), njev=int(sol.njev or 0),
                    status=int(sol.status), message=str(sol.message))


@dataclass
class FitOptions:
    loss: Loss
    k: float  # the robust loss's scale, in range sigmas
    solver: Solver
    max_nfev: int


def round_iterations(opt: FitOptions) -> list[int]:
    """The LM iterations each fit of :func:`fit` usually takes (``ROUND_ITERATIONS``; one fit for the linear
    loss, up to ``IRLS_ROUNDS`` for a robust one); their sum is a fit's weight in a progress plan."""
    rounds = IRLS_ROUNDS if opt.loss != "linear" else 1
    return [ROUND_ITERATIONS[min(r, len(ROUND_ITERATIONS) - 1)] for r in range(rounds)]


def fit(prob: Problem, start: np.ndarray, opt: FitOptions, work: Work | None = None) -> Solution:
    """The linear-loss fit, then (robust losses) IRLS: weights from the residuals, refit, until they settle
    (at most ``IRLS_ROUNDS`` fits). The problem keeps the weights its solution minimised (``prob.root_w``: the
    covariance and the noise propagation use them). ``work``: where the fits report their progress (each
    round's share and iterations as ``ROUND_ITERATIONS`` measured; the rest skipped once the weights settle)."""
    x = start
    nfev = njev = 0
    expected = round_iterations(opt)
    refits = len(expected) - 1
    work = work or Work()
    work.plan(*((f"LM round {r + 1}", e) for r, e in enumerate(expected)))
    rounds = 0

    def solve(root_w: np.ndarray) -> Solution:
        nonlocal x, nfev, njev, rounds
        prob.root_w = root_w
        step = work.part(f"LM round {rounds + 1}", f"{work.stage} round {rounds + 1}".strip())
        if opt.solver == "lm":
            sol = lm_solve(prob, x, opt.max_nfev, on_iteration=step.iterations(expected[rounds]),
                           gauss_newton_steps=1 if rounds == 0 else 0)  # later rounds start at the last optimum
        else:
            sol = scipy_solve(prob, x, opt.max_nfev)
        step.finish()
        rounds += 1
        nfev, njev, x = nfev + sol.nfev, njev + sol.njev, sol.x
        return sol

    def root_weights(sol: Solution) -> np.ndarray:
        return np.sqrt(irls_weights(opt.loss, prob.range_residuals_m(sol.x) / prob.sigma, opt.k))

    def settled(old: np.ndarray, new: np.ndarray) -> bool:
        return float(np.max(np.abs(new - old))) < 1e-3

    sol, _ = reweighting_loop(solve, root_weights, np.ones(prob.nr), refits, weights_settled=settled)
    sol.nfev, sol.njev = nfev, njev
    work.finish()
    return sol
