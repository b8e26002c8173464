"""Inverses of many small symmetric positive definite matrices at once.

A batch replay inverts one small SPD matrix per sample (the NDOB's
:math:`M_k + h_k y I`, Eq. 19-20). LAPACK through :func:`numpy.linalg.inv` factorises
them one by one, at some hundreds of nanoseconds each for a 6 x 6. Here the Cholesky
factorisation :math:`A = L L^T`, the triangular inverse :math:`W = L^{-1}` and the
product :math:`A^{-1} = W^T W` are written out element by element, each element an
array over a chunk of the batch: a few hundred NumPy calls per chunk of
:data:`CHUNK` matrices instead of one LAPACK call per matrix, the same arithmetic
(to rounding) as LAPACK's ``potrf`` / ``potri``. A matrix whose factorisation breaks
down (a pivot not positive, or not finite) is inverted by :func:`numpy.linalg.inv`
instead (the symmetric matrix of its lower triangle), so that the result is that of
LU for it (and :class:`numpy.linalg.LinAlgError` when it is singular).
"""

from __future__ import annotations

import numpy as np

__all__ = ["CHUNK", "spd_inverse"]

#: matrices per chunk: a chunk's working vectors stay in the processor's cache
CHUNK = 4096


def _chunk_inverse(T: np.ndarray, out: np.ndarray) -> np.ndarray:
    """``T`` (n, n, c): matrix elements over the chunk; ``out`` (n, n, c) gets the
    inverses. Returns the mask of the matrices whose factorisation broke down."""
    n = T.shape[0]
    c = T.shape[2]
    bad = np.zeros(c, dtype=bool)
    tmp = np.empty(c)
    L: list[list[np.ndarray]] = [[] for _ in range(n)]  # L[i][k], k <= i
    for j in range(n):
        d = T[j, j].copy()
        for k in range(j):
            np.multiply(L[j][k], L[j][k], out=tmp)
            d -= tmp
        bad |= ~(d > 0.0) | ~np.isfinite(d)  # not positive, not finite
        d[bad] = 1.0
        ljj = np.sqrt(d)
        L[j].append(ljj)
        inv = 1.0 / ljj
        for i in range(j + 1, n):
            x = T[i, j].copy()
            for k in range(j):
                np.multiply(L[i][k], L[j][k], out=tmp)
                x -= tmp
            x *= inv
            L[i].append(x)
    # W = L^-1 (lower): W[i][i] = 1 / L[i][i]; W[i][j] = -W[i][i] sum_{k=j}^{i-1} L[i][k] W[k][j]
    W: list[list[np.ndarray]] = [[] for _ in range(n)]
    for i in range(n):
        wii = 1.0 / L[i][i]
        for j in range(i):
            x = L[i][j] * W[j][j]
            for k in range(j + 1, i):
                np.multiply(L[i][k], W[k][j], out=tmp)
                x += tmp
            x *= wii
            np.negative(x, out=x)
            W[i].append(x)
        W[i].append(wii)
    # A^-1 = W^T W: X[i][j] = sum_{k >= i} W[k][i] W[k][j] (j <= i), symmetric
    for i in range(n):
        for j in range(i + 1):
            x = out[i, j]
            np.multiply(W[i][i], W[i][j], out=x)
            for k in range(i + 1, n):
                np.multiply(W[k][i], W[k][j], out=tmp)
                x += tmp
            if j != i:
                out[j, i] = x
    return bad


def spd_inverse(A: np.ndarray, chunk: int = CHUNK) -> np.ndarray:
    """The inverse of each symmetric positive definite matrix of ``A``.

    Parameters
    ----------
    A : (N, n, n) array; only its lower triangles are read (the matrices are taken
        as symmetric).
    chunk : matrices inverted together (the result does not depend on it).

    Returns
    -------
    (N, n, n) array of :math:`A_k^{-1}` (symmetric).

    Raises
    ------
    numpy.linalg.LinAlgError
        A matrix that is not positive definite is singular (the LU fallback).
    """
    A = np.asarray(A, dtype=float)
    N, n = A.shape[0], A.shape[1]
    out = np.empty_like(A)
    work = np.empty((n, n, min(chunk, max(N, 1))))
    for s in range(0, N, chunk):
        e = min(N, s + chunk)
        c = e - s
        T = np.ascontiguousarray(A[s:e].transpose(1, 2, 0))
        X = work[:, :, :c]
        with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
            bad = _chunk_inverse(T, X)  # a broken-down matrix's lanes: fallback below
        out[s:e] = X.transpose(2, 0, 1)
        if bad.any():
            idx = s + np.flatnonzero(bad)
            low = np.tril(A[idx])  # the matrices as the lower triangles define them
            out[idx] = np.linalg.inv(low + np.swapaxes(np.tril(A[idx], -1), 1, 2))
    return out
