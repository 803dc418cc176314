"""The banded Cholesky factorisation and triangular solves of selfcal's direct solver (``selfcal/solver.py``).

selfcal's state block (4 states an epoch, half-bandwidth 6: 24,000 columns on a 10 minute walk at 10 Hz) is
factored 13-15 times a calibration, and solved for 6 columns (the channels' border) after each factorisation
and for 8-16 noise draws at once. LAPACK's ``pbtrf`` factors column by column with two BLAS calls each (a scale
and a rank-1 update of a 6 x 6 triangle: 1.3-2 ms a factorisation here, mostly the calls) and ``tbtrs`` solves
one column after the other (each row's short dot product and division wait for the row before). The loops
below do the same arithmetic in the same order in place (``A = U^T U``, U upper, LAPACK's upper banded layout):
the factor in about 1.1 ms, and the solves with every column of a row at once, so that the columns' chains
overlap. :func:`band_cholesky` and :func:`band_solve` are kernels (``jit.njit``): plain Python calls LAPACK,
compiled code (the ahead-of-time module, or numba's JIT) runs the loops, each update a fused multiply-add as
OpenBLAS's axpy and dot kernels do it on x86-64 with FMA: the results are the same bit for bit
(tests/algorithms/test_aot.py), so a calibration gives the same numbers either way.
"""

from __future__ import annotations

import math

import numpy as np

from uwbcli.algorithms.jit import njit, overload


def band_cholesky_into(abT: np.ndarray) -> int:
    """The upper Cholesky factor U (``A = U^T U``) of the symmetric positive definite A in place: ``abT`` is the
    transpose (N, u + 1) of A's upper banded form ``ab`` (u + 1, N) held column-major, so that
    ``abT[j, u + i - j] = A[i, j]`` for ``j - u <= i <= j`` (row j of abT: column j of the band, contiguous).
    Returns 0, or k > 0 when the leading minor of order k is not positive definite (LAPACK's info). LAPACK's
    pbtrf in Python; compiled kernels run the loops below."""
    from scipy.linalg.lapack import dpbtrf

    ab = abT.T
    cf, info = dpbtrf(ab, lower=0, overwrite_ab=1)
    if not np.shares_memory(cf, ab):  # pbtrf worked on a copy (not column-major): the factor into abT
        ab[...] = cf
    return int(info)


SELFCAL_BAND = 6  # selfcal's half-bandwidth (4 states an epoch, the motion rows couple two epochs' positions)


@overload(band_cholesky_into)
def _band_cholesky_loops(abT):  # numba types
    fma = _fused_multiply_add()
    w = SELFCAL_BAND  # a constant of the compiled code: its loops' trip counts are known, so unrolled

    def loops(abT):  # pbtf2's order: column j finished, then its rank-1 update of the next u columns
        n, width = abT.shape
        u = width - 1
        for j in range(n):
            ajj = abT[j, u]
            if not ajj > 0.0:
                return j + 1
            ajj = math.sqrt(ajj)
            abT[j, u] = ajj
            scale = 1.0 / ajj  # as pbtf2: times the reciprocal
            if u == w and j + w < n:  # selfcal's band, a full window: the same operations, 3x faster
                for a in range(1, w + 1):
                    abT[j + a, w - a] *= scale
                for b in range(1, w + 1):
                    minus_ub = -abT[j + b, w - b]
                    for a in range(1, b + 1):
                        abT[j + b, w + a - b] = fma(minus_ub, abT[j + a, w - a], abT[j + b, w + a - b])
                continue
            kn = min(u, n - 1 - j)
            for a in range(1, kn + 1):
                abT[j + a, u - a] *= scale  # U[j, j + a]
            for b in range(1, kn + 1):
                minus_ub = -abT[j + b, u - b]
                for a in range(1, b + 1):  # A[j + a, j + b] -= U[j, j + a] U[j, j + b], rounded once as BLAS's axpy
                    abT[j + b, u + a - b] = fma(minus_ub, abT[j + a, u - a], abT[j + b, u + a - b])
        return 0
    return loops


def _fused_multiply_add():  # numba's: built when a kernel is compiled (importing this module imports no numba)
    from numba.core import types
    from numba.extending import intrinsic

    @intrinsic
    def fma(typingctx, a, b, c):
        def codegen(context, builder, signature, args):
            return builder.fma(*args)  # llvm.fma: a b + c rounded once
        return types.float64(types.float64, types.float64, types.float64), codegen
    return fma


@njit
def band_cholesky(abT: np.ndarray) -> int:
    """:func:`band_cholesky_into` as a kernel Python calls (compiled: the loops; plain: LAPACK)."""
    return band_cholesky_into(abT)


def band_solve_into(abT: np.ndarray, bT: np.ndarray, transposed: bool) -> int:
    """``U^-T b`` (``transposed``) or ``U^-1 b`` in place for the factor of :func:`band_cholesky_into` (``abT``)
    and k right-hand sides ``b`` (N, k) held column-major, given as ``bT`` (k, N), its transpose; returns 0, or
    j + 1 when U[j, j] is 0 (LAPACK's info). LAPACK's tbtrs in Python; compiled kernels run the loops below,
    every column of a row at once (the columns' chains overlap: 1.3-2.7x faster than tbtrs from 6 columns on),
    in the order of OpenBLAS's tbsv (a fused dot product from the band's first entry, then the division;
    upwards, a fused axpy per column), so the same bit for bit."""
    from scipy.linalg.lapack import dtbtrs

    b = bT.T
    x, info = dtbtrs(abT.T, b, uplo="U", trans="T" if transposed else "N", overwrite_b=1)
    if not np.shares_memory(x, b):
        b[...] = x
    return int(info)


@overload(band_solve_into)
def _band_solve_loops(abT, bT, transposed):  # numba types
    fma = _fused_multiply_add()

    def loops(abT, bT, transposed):
        n, width = abT.shape
        u = width - 1
        k = bT.shape[0]
        for j in range(n):
            if abT[j, u] == 0.0:
                return j + 1
        if transposed:  # forward: b[j] = (b[j] - U[j - l:j, j] . b[j - l:j]) / U[j, j]
            s = np.empty(k)
            for j in range(n):
                span = min(j, u)
                s[:] = 0.0
                for t in range(span):
                    c = abT[j, u - span + t]  # U[j - span + t, j]
                    for col in range(k):
                        s[col] = fma(c, bT[col, j - span + t], s[col])
                for col in range(k):
                    bT[col, j] = (bT[col, j] - s[col]) / abT[j, u]
        else:  # backward: b[j] /= U[j, j], then b[j - l:j] -= b[j] U[j - l:j, j]
            for j in range(n - 1, -1, -1):
                span = min(j, u)
                for col in range(k):
                    bT[col, j] = bT[col, j] / abT[j, u]
                for t in range(span):
                    c = abT[j, u - span + t]
                    for col in range(k):
                        bT[col, j - span + t] = fma(-bT[col, j], c, bT[col, j - span + t])
        return 0
    return loops


@njit
def band_solve(abT: np.ndarray, bT: np.ndarray, transposed: bool) -> int:
    """:func:`band_solve_into` as a kernel Python calls (compiled: the loops; plain: LAPACK)."""
    return band_solve_into(abT, bT, transposed)
