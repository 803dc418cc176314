"""The small dense linear algebra the filters and the smoother share (4-8 states, a few ranges).

Three primitives, :func:`dot`, :func:`cholesky` and :func:`cho_solve`, are numpy in Python and plain loops in
compiled kernels (``jit.overload``: on 4-8 states the loops beat a BLAS/LAPACK call and its allocations);
:func:`chol_lower` and :func:`spd_solve` are written once on top of them.
"""

from __future__ import annotations

import math

import numpy as np

from uwbcli.algorithms.jit import njit, overload


def dot(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A B, a matrix or vector product (``np.dot``). Compiled kernels run the loops below instead: on 4-8
    states they are faster than a BLAS call."""
    product: np.ndarray = np.dot(A, B)
    return product


@overload(dot)
def _dot_loops(A, B):  # numba types; the signature must match the loops'
    if A.ndim == 2 and B.ndim == 2:
        def matrix(A, B):
            C = np.zeros((A.shape[0], B.shape[1]))
            for i in range(A.shape[0]):
                for k in range(A.shape[1]):
                    a = A[i, k]
                    for j in range(B.shape[1]):
                        C[i, j] += a * B[k, j]
            return C
        return matrix
    if A.ndim == 2 and B.ndim == 1:
        def vector(A, B):
            c = np.zeros(A.shape[0])
            for i in range(A.shape[0]):
                for k in range(A.shape[1]):
                    c[i] += A[i, k] * B[k]
            return c
        return vector
    return None


def cholesky(A: np.ndarray) -> tuple[np.ndarray, bool]:
    """(C, ok): the lower Cholesky factor A = C C^T; ok is False (C not usable) when A is not positive definite.
    numpy's LAPACK in Python; compiled kernels run the loops below."""
    try:
        return np.linalg.cholesky(A), True
    except np.linalg.LinAlgError:
        return np.zeros_like(A), False


@overload(cholesky)
def _cholesky_loops(A):
    def loops(A):
        n = A.shape[0]
        C = np.zeros((n, n))
        for j in range(n):
            d = A[j, j]
            for k in range(j):
                d -= C[j, k] * C[j, k]
            if not d > 0.0:
                return C, False
            C[j, j] = math.sqrt(d)
            for i in range(j + 1, n):
                e = A[j, i]
                for k in range(j):
                    e -= C[i, k] * C[j, k]
                C[i, j] = e / C[j, j]
        return C, True
    return loops


def cho_solve(C: np.ndarray, B: np.ndarray) -> np.ndarray:
    """(C C^T)^-1 B for a lower triangular C (m, m) and B (m, k): C Y = B, then C^T X = Y.
    numpy in Python; compiled kernels run the substitutions below."""
    return np.linalg.solve(C.T, np.linalg.solve(C, B))


@overload(cho_solve)
def _cho_solve_loops(C, B):
    def loops(C, B):
        m, k = B.shape
        X = np.empty((m, k))
        for c in range(k):
            for i in range(m):  # forward: C y = b
                e = B[i, c]
                for j in range(i):
                    e -= C[i, j] * X[j, c]
                X[i, c] = e / C[i, i]
            for i in range(m - 1, -1, -1):  # back: C^T x = y
                e = X[i, c]
                for j in range(i + 1, m):
                    e -= C[j, i] * X[j, c]
                X[i, c] = e / C[i, i]
        return X
    return loops


@njit
def chol_lower(P: np.ndarray) -> np.ndarray:
    """The lower Cholesky factor of P; a P that lost definiteness is repaired first (eigenvalues >= 1e-12)."""
    C, ok = cholesky(P)
    if ok:
        return C
    w, V = np.linalg.eigh((P + P.T) / 2)
    C, ok = cholesky((V * np.maximum(w, 1e-12)) @ V.T)
    return C


@njit
def spd_solve(S: np.ndarray, B: np.ndarray) -> np.ndarray:
    """S^-1 B for a symmetric positive definite S (m, m) and B (m, k): S = C C^T, then C Y = B, C^T X = Y.
    An S that lost definiteness is repaired first (:func:`chol_lower`)."""
    return cho_solve(chol_lower(S), B)
