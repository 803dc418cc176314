"""ILS's batched Gauss-Newton (paper Eq. 8-11) and the range model it iterates: every epoch of a log in the same
arrays, anchor-major, the epochs still moving packed together as the others stop (:func:`gauss_newton`)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from uwbcli.algorithms.geometry import range_residuals, solve_normal_into
from uwbcli.model.record import FrozenRecord


class RangeModel(FrozenRecord):
    """The range model of one solve: ``anchors`` (m, d) with d position unknowns, the anchors' heights above
    the tag ``dz`` (slant ranges with a known tag height; None: 2D or full 3D) and whether a common bias is
    the last unknown."""

    anchors: np.ndarray
    dz: np.ndarray | None
    with_bias: bool

    def __init__(self, anchors: np.ndarray, dz: np.ndarray | None, with_bias: bool) -> None:
        self._init(anchors=anchors, dz=dz, with_bias=with_bias)

    @property
    def npos(self) -> int:
        return self.anchors.shape[1]

    @property
    def unknowns(self) -> int:
        return self.npos + int(self.with_bias)

    def bias(self, x: np.ndarray) -> np.ndarray | None:
        return x[:, self.npos] if self.with_bias else None

    def residuals(self, ranges: np.ndarray, x: np.ndarray) -> np.ndarray:
        return range_residuals(self.anchors, ranges, x, self.bias(x), self.dz)



def gauss_newton(model: RangeModel, ranges: np.ndarray, x0: np.ndarray, max_iterations: int, tolerance: float,
                 weight: Callable[[np.ndarray], np.ndarray] | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eq. 8-9 (Eq. 10-11 with bias) for every epoch from starts x0 (n, unknowns).

    ``weight``: robust IRLS weights of the range residuals (m), recomputed at every iterate (default: 1).

    Returns the solutions, a converged flag and a solvable flag (False: singular geometry); rows whose
    start is NaN are left NaN and unsolvable. The epochs still moving are a working set held anchor-major
    ((m, n) arrays, the Jacobian (unknowns, m, n)), packed again whenever half of it has stopped, and the
    normal equations are solved in closed form (:func:`~uwbcli.algorithms.geometry.solve_normal`); an
    epoch's iterates do not depend on the others in the set (beyond the last bits of a sum: the m terms are
    added in another order for a set of one epoch, and H^T H's once packed, see :meth:`_Work.normal_equations`).
    The operations write into the set's buffers (:class:`_Work`).
    """
    k, u = model.npos, model.unknowns
    x = np.array(x0, dtype=float)
    valid = np.isfinite(ranges)
    solvable = np.isfinite(x).all(axis=1)
    converged = np.zeros(len(x), dtype=bool)
    rows = np.flatnonzero(solvable)
    xs = x[rows].T.copy()  # (unknowns, n) of the working set
    r = np.ascontiguousarray(np.where(valid, ranges, 0.0)[rows].T)  # (m, n), anchor-major like the buffers
    v = np.ascontiguousarray(valid[rows].T, dtype=float)
    dz2 = None if model.dz is None else np.broadcast_to((model.dz ** 2)[:, None], r.shape).copy()
    live = np.ones(len(rows), dtype=bool)
    anchors = model.anchors.T[:, :, None]  # (d, m, 1)
    tol, tiny = np.array(tolerance), np.array(1e-9)  # 0-d: cheaper operands than Python floats
    work, packed = _Work(k, u, r.shape), False
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for _ in range(max_iterations):
            n_live = np.count_nonzero(live)
            if n_live == 0:
                break
            if 2 * n_live <= len(rows):  # pack the working set
                x[rows] = xs.T
                rows, xs, r, v, live = rows[live], xs[:, live], r[:, live], v[:, live], live[live]
                dz2 = None if dz2 is None else dz2[:, :n_live]
                work, packed = _Work(k, u, r.shape), True
            d, rho, t, e, H, HW, dx = work.d, work.rho, work.t, work.e, work.H, work.HW, work.dx
            np.subtract(xs[:k, None, :], anchors, out=d)  # Eq. 8 (Eq. 10), as in unit_vectors
            _squares(d, k, rho, H[:k])  # H's position rows: scratch until the Jacobian is written
            if dz2 is not None:
                np.add(rho, dz2, out=rho)
            np.sqrt(rho, out=rho)
            np.maximum(rho, tiny, out=rho)
            np.divide(d, rho, out=H[:k])
            if model.with_bias:  # Eq. 9b (Eq. 11)
                np.add(rho, xs[k], out=t)
                np.subtract(r, t, out=e)
            else:
                np.subtract(r, rho, out=e)
            if weight is None:
                w = v
            else:
                w = weight(e)
                np.multiply(v, w, out=w)
            np.multiply(H, w, out=HW)  # the normal equations H^T W H dx = H^T W e
            np.multiply(e, w, out=e)
            _, ok = solve_normal_into(*work.normal_equations(HW, H, e, packed and weight is None), dx)
            if np.count_nonzero(ok) < len(ok):
                solvable[rows[live & ~ok]] = False
                live &= ok
            np.add(xs, dx, out=xs, where=live)  # Eq. 9a
            done = np.less(np.sqrt(_squares(dx, k, work.step, work.sq), out=work.step), tol)
            done &= live
            converged[rows[done]] = True
            live ^= done
    x[rows] = xs.T
    x[~solvable] = np.nan
    return x, converged, solvable


def _squares(a: np.ndarray, k: int, out: np.ndarray, scratch: np.ndarray) -> np.ndarray:
    """``a[0]^2 + a[1]^2 (+ a[2]^2 for k = 3)`` into ``out``, added in that order (``scratch``: a[:k]'s shape)."""
    np.multiply(a[:k], a[:k], out=scratch)
    np.add(scratch[0], scratch[1], out=out)
    if k == 3:
        np.add(out, scratch[2], out=out)
    return out


class _Work:
    """The buffers of one :func:`gauss_newton` working set of shape (m, n): offsets ``d`` (d, m, n), ranges
    ``rho`` and a scratch ``t`` (m, n), residuals ``e`` (then e W), the Jacobian ``H`` (unknowns, m, n; with
    bias its last row stays 1) and H W, the products ``P`` (unknowns, unknowns, m, n), the step ``dx``
    (unknowns, n), its squares and length."""

    def __init__(self, k: int, u: int, shape: tuple[int, ...]) -> None:
        self.d = np.empty((k,) + shape)
        self.rho, self.t, self.e = np.empty(shape), np.empty(shape), np.empty(shape)
        self.H, self.HW = np.ones((u,) + shape), np.empty((u,) + shape)
        self.P = np.empty((u, u) + shape)  # the products of the normal equations' sums, two of those sums
        self.A, self.odd = np.empty((u, u, shape[1])), np.empty((u, u, shape[1]))
        self.dx = np.empty((u, shape[1]))
        self.step, self.sq = np.empty(shape[1]), np.empty((k, shape[1]))

    def normal_equations(self, HW: np.ndarray, H: np.ndarray, ew: np.ndarray, lanes: bool
                         ) -> tuple[np.ndarray, np.ndarray]:
        """H^T W H (u, u, n) and H^T W e (u, n) from H W, H (u, m, n) and e W (m, n), the m terms added in the
        order of the einsums ``imn,jmn->ijn`` and ``imn,mn->in`` of the arrays this loop once made (their order
        followed the layout, and the golden tracks pin the bits): anchor-major arrays, in turn from 0 (the
        einsums here); one epoch, einsum's own order; ``lanes`` (H^T H of a packed set without weights, once
        epoch-major arrays) in two lanes, the even and the odd terms from 0, then their sum. The einsum gave
        that at 10-40 x the cost; beyond 7 anchors its lanes are ordered otherwise, so there it still runs."""
        n, m = H.shape[-1], H.shape[1]
        g = np.einsum("imn,mn->in", H, ew)
        if not lanes or n == 1:
            return np.einsum("imn,jmn->ijn", HW, H), g
        if m > 7:
            return np.einsum("imn,jmn->ijn", _epoch_major(HW), _epoch_major(H)), g
        P = np.multiply(HW[:, None], H[None], out=self.P)
        A = np.add(P[:, :, 0], P[:, :, 2], out=self.A)
        for j in range(4, m, 2):
            A += P[:, :, j]
        odd = P[:, :, 1] if m < 4 else np.add(P[:, :, 1], P[:, :, 3], out=self.odd)
        for j in range(5, m, 2):
            odd += P[:, :, j]
        A += odd
        A += 0.0  # the lanes start from 0: an all-zero sum is +0
        return A, g


def _epoch_major(a: np.ndarray) -> np.ndarray:
    """``a`` (j, m, n) laid out epoch-major (``H[..., live]``'s layout: what the working set once was)."""
    return np.ascontiguousarray(np.moveaxis(a, -1, 0)).transpose(1, 2, 0)
