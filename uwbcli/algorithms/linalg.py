"""The small dense linear algebra the filters and the smoother share (4-8 states, a few ranges).

Three primitives write into arrays the caller owns (the filters' scratch, allocated once per run, so an epoch
allocates nothing): :func:`dot_into`, :func:`cholesky_into` and :func:`cho_solve_into`. They are numpy in
Python and plain loops in compiled kernels (``jit.overload``: on 4-8 states the loops beat a BLAS/LAPACK
call and its allocations). :func:`chol_lower_into` and :func:`spd_solve_into` are written once on top of
them; :func:`dot`, :func:`chol_lower` and :func:`spd_solve` return new arrays (the smoother's pass).
"""

from __future__ import annotations

import math

import numpy as np

from uwbcli.algorithms.jit import njit, overload


def dot_into(A: np.ndarray, B: np.ndarray, out: np.ndarray) -> np.ndarray:
    """out = A B, a matrix or vector product (``np.dot``); returns out. Compiled kernels run the loops below."""
    out[...] = np.dot(A, B)
    return out


@overload(dot_into)
def _dot_into_loops(A, B, out):  # numba types; the signature must match the loops'
    if A.ndim == 2 and B.ndim == 2:
        def matrix(A, B, out):
            for i in range(A.shape[0]):
                for j in range(B.shape[1]):
                    s = 0.0
                    for k in range(A.shape[1]):
                        s += A[i, k] * B[k, j]
                    out[i, j] = s
            return out
        return matrix
    if A.ndim == 2 and B.ndim == 1:
        def vector(A, B, out):
            for i in range(A.shape[0]):
                s = 0.0
                for k in range(A.shape[1]):
                    s += A[i, k] * B[k]
                out[i] = s
            return out
        return vector
    return None


def dot(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A B as a new array (``np.dot``); compiled kernels run :func:`dot_into`'s loops into a new array."""
    product: np.ndarray = np.dot(A, B)
    return product


@overload(dot)
def _dot_new(A, B):
    if B.ndim == 1:
        def vector(A, B):
            return dot_into(A, B, np.empty(A.shape[0]))
        return vector
    def matrix(A, B):
        return dot_into(A, B, np.empty((A.shape[0], B.shape[1])))
    return matrix


def cholesky_into(A: np.ndarray, C: np.ndarray) -> bool:
    """The lower Cholesky factor A = C C^T into C; False (C not usable) when A is not positive definite.
    numpy's LAPACK in Python; compiled kernels run the loops below."""
    try:
        C[...] = np.linalg.cholesky(A)
        return True
    except np.linalg.LinAlgError:
        C[...] = 0.0
        return False


@overload(cholesky_into)
def _cholesky_into_loops(A, C):
    def loops(A, C):
        n = A.shape[0]
        C[:] = 0.0
        for j in range(n):
            d = A[j, j]
            for k in range(j):
                d -= C[j, k] * C[j, k]
            if not d > 0.0:
                return False
            C[j, j] = math.sqrt(d)
            for i in range(j + 1, n):
                e = A[j, i]
                for k in range(j):
                    e -= C[i, k] * C[j, k]
                C[i, j] = e / C[j, j]
        return True
    return loops


def cho_solve_into(C: np.ndarray, B: np.ndarray, X: np.ndarray) -> np.ndarray:
    """X = (C C^T)^-1 B for a lower triangular C (m, m) and B (m, k): C Y = B, then C^T X = Y; returns X.
    numpy in Python; compiled kernels run the substitutions below."""
    X[...] = np.linalg.solve(C.T, np.linalg.solve(C, B))
    return X


@overload(cho_solve_into)
def _cho_solve_into_loops(C, B, X):
    def loops(C, B, X):  # row by row, every column at once: the columns' divisions overlap
        m, k = B.shape
        for i in range(m):  # forward: C y = b
            for c in range(k):
                e = B[i, c]
                for j in range(i):
                    e -= C[i, j] * X[j, c]
                X[i, c] = e / C[i, i]
        for i in range(m - 1, -1, -1):  # back: C^T x = y
            for c in range(k):
                e = X[i, c]
                for j in range(i + 1, m):
                    e -= C[j, i] * X[j, c]
                X[i, c] = e / C[i, i]
        return X
    return loops


@njit
def chol_lower_into(P: np.ndarray, C: np.ndarray) -> np.ndarray:
    """The lower Cholesky factor of P into C; a P that lost definiteness is repaired first (eigenvalues
    >= 1e-12). Returns C."""
    if cholesky_into(P, C):
        return C
    w, V = np.linalg.eigh((P + P.T) / 2)
    cholesky_into((V * np.maximum(w, 1e-12)) @ V.T, C)
    return C


@njit
def spd_solve_into(S: np.ndarray, B: np.ndarray, C: np.ndarray, X: np.ndarray) -> np.ndarray:
    """X = S^-1 B for a symmetric positive definite S (m, m) and B (m, k): S = C C^T (C: the factor's
    scratch, (m, m)), then C Y = B, C^T X = Y. An S that lost definiteness is repaired first. Returns X."""
    return cho_solve_into(chol_lower_into(S, C), B, X)


@njit
def chol_lower(P: np.ndarray) -> np.ndarray:
    """The lower Cholesky factor of P as a new array (:func:`chol_lower_into`)."""
    return chol_lower_into(P, np.empty(P.shape))


@njit
def spd_solve(S: np.ndarray, B: np.ndarray) -> np.ndarray:
    """S^-1 B as a new array (:func:`spd_solve_into`)."""
    return spd_solve_into(S, B, np.empty(S.shape), np.empty(B.shape))


def symmetrize_into(A: np.ndarray, out: np.ndarray) -> np.ndarray:
    """out = (A + A^T) / 2 (A and out distinct); returns out. numpy in Python, a loop compiled."""
    out[...] = (A + A.T) / 2
    return out


@overload(symmetrize_into)
def _symmetrize_into_loops(A, out):
    def loops(A, out):
        for i in range(A.shape[0]):
            for j in range(A.shape[1]):
                out[i, j] = (A[i, j] + A[j, i]) / 2
        return out
    return loops
