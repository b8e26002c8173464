"""Fast exact solution of time-varying linear recurrences (the batch replay kernel).

Once the model terms of a whole log are known, the momentum, filtered-dynamics,
NDOB and Kalman observers all reduce to a recurrence

.. math:: x_k = A_k x_{k-1} + b_k, \\qquad k = 1, \\dots, N-1,

with ``A_k`` diagonal (one scalar per joint) or a small dense matrix. A Python
loop over ``N`` samples costs microseconds per sample; :func:`linear_recurrence`
instead cuts the time axis into ``C`` chunks of length ``B`` (about sqrt(N) each):

1. inside every chunk, all chunks at once (batched over chunks), the local
   solution started from zero and the transition products
   :math:`\\Phi_{c,j} = A_{c,j}\\cdots A_{c,1}`;
2. the chunk start states, sequentially over the ``C`` chunks;
3. :math:`x_{c,j} = y_{c,j} + \\Phi_{c,j} x_{c,0}` for every sample at once.

This is the same linear map as the sequential loop (only the rounding differs), so
the result matches the streaming observer to ~1e-12, at a cost of ``O(sqrt(N))``
Python iterations.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import lapack

#: Longest stretch processed at once (bounds the memory of the transition products).
SEGMENT = 8192


def linear_recurrence(a: np.ndarray, b: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """Solve :math:`x_k = A_k x_{k-1} + b_k` for ``k = 1..N-1`` with ``x_0`` given.

    Parameters
    ----------
    a : ndarray, shape (N, m) or (N, m, m)
        Diagonal (elementwise) or dense transition; row 0 is not used.
    b : ndarray, shape (N, m)
        Inputs; row 0 is not used.
    x0 : ndarray, shape (m,)
        Initial state.

    Returns
    -------
    ndarray, shape (N, m)
        ``x`` with ``x[0] = x0``.
    """
    b = np.asarray(b, dtype=float)
    N, m = b.shape
    out = np.empty((N, m))
    out[0] = x0
    start = 0
    while start < N - 1:
        stop = min(N - 1, start + SEGMENT)
        # rows start+1 .. stop
        out[start + 1 : stop + 1] = _segment(
            a[start + 1 : stop + 1], b[start + 1 : stop + 1], out[start]
        )
        start = stop
    return out


def _time_major(x: np.ndarray, C: int, L: int, fill: np.ndarray | float) -> np.ndarray:
    """``x`` (S, ...) as a contiguous (L, C, ...) array of C chunks of L steps, padded."""
    steps = x.shape[0]
    out = np.empty((L, C) + x.shape[1:])
    full = (C - 1) * L
    if C > 1:
        out[:, : C - 1] = x[:full].reshape((C - 1, L) + x.shape[1:]).swapaxes(0, 1)
    r = steps - full
    out[:r, C - 1] = x[full:]
    out[r:, C - 1] = fill
    return out


def _segment(a: np.ndarray, b: np.ndarray, x0: np.ndarray) -> np.ndarray:
    steps, m = b.shape
    if steps <= 32:
        return _sequential(a, b, x0)
    L = max(8, int(np.sqrt(steps)))
    C = -(-steps // L)
    # time-major (L, C, ...) layout: every step of the chunk loop reads contiguous slices
    if a.ndim == 3:
        A = _time_major(a, C, L, np.eye(m))
        Bv = _time_major(b, C, L, 0.0)[..., None]
        y = np.empty((L, C, m, 1))
        Phi = np.empty((L, C, m, m))
        y[0] = Bv[0]
        Phi[0] = A[0]
        for j in range(1, L):
            np.matmul(A[j], y[j - 1], out=y[j])
            y[j] += Bv[j]
            np.matmul(A[j], Phi[j - 1], out=Phi[j])
        xs = np.empty((C, m, 1))
        xs[0, :, 0] = x0
        for c in range(1, C):
            xs[c] = Phi[L - 1, c - 1] @ xs[c - 1] + y[L - 1, c - 1]
        x = y + Phi @ xs[None]
        return x[..., 0].transpose(1, 0, 2).reshape(C * L, m)[:steps]
    A = _time_major(a, C, L, 1.0)
    Bv = _time_major(b, C, L, 0.0)
    y = np.empty((L, C, m))
    Phi = np.empty((L, C, m))
    y[0] = Bv[0]
    Phi[0] = A[0]
    for j in range(1, L):
        np.multiply(A[j], y[j - 1], out=y[j])
        y[j] += Bv[j]
        np.multiply(A[j], Phi[j - 1], out=Phi[j])
    xs = np.empty((C, m))
    xs[0] = x0
    for c in range(1, C):
        xs[c] = Phi[L - 1, c - 1] * xs[c - 1] + y[L - 1, c - 1]
    x = y + Phi * xs[None]
    return x.transpose(1, 0, 2).reshape(C * L, m)[:steps]


def _sequential(a: np.ndarray, b: np.ndarray, x0: np.ndarray) -> np.ndarray:
    out = np.empty_like(b)
    x = np.asarray(x0, dtype=float)
    dense = a.ndim == 3
    for k in range(b.shape[0]):
        x = (a[k] @ x if dense else a[k] * x) + b[k]
        out[k] = x
    return out


def spd_solve(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Solve :math:`A X = B` for a symmetric positive definite ``A`` (LAPACK ``posv``).

    About 2 us for 6x6 against 5 us for :func:`numpy.linalg.solve` (the streaming
    observers call it once per step). Falls back to LU if the Cholesky factorisation
    fails (``A`` not positive definite to working precision).
    """
    _, x, info = lapack.dposv(A, B)
    if info != 0:
        return np.linalg.solve(A, B)
    return x


def linear_recurrence_many(
    a: list[np.ndarray], b: list[np.ndarray], x0: list[np.ndarray]
) -> list[np.ndarray]:
    """:func:`linear_recurrence` of several independent recurrences (one per log) at once.

    Diagonal transitions ``a[i]`` (N_i, m) are stacked on a batch axis, (N_max, logs x m),
    the shorter ones padded with ``a = 1``, ``b = 0``: one call solves all logs, with the
    Python-level cost of one log. Dense ones (N_i, m, m) are solved log by log: their
    work is the chunks' matrix products, not Python, and chaining the logs in one
    recurrence only copied them into arrays too large for the processor's caches (and
    for the allocator's reuse of freed memory).

    Returns
    -------
    list of (N_i, m) solutions, ``x[i][0] = x0[i]``.
    """
    if not a:
        return []
    m = b[0].shape[1]
    lens = [int(bi.shape[0]) for bi in b]
    if a[0].ndim == 2:
        B, Nmax = len(a), max(lens)
        A = np.ones((Nmax, B, m))
        Bv = np.zeros((Nmax, B, m))
        X0 = np.empty((B, m))
        for i, (ai, bi, xi) in enumerate(zip(a, b, x0, strict=True)):
            A[: lens[i], i] = ai
            Bv[: lens[i], i] = bi
            X0[i] = xi
        x = linear_recurrence(A.reshape(Nmax, B * m), Bv.reshape(Nmax, B * m), X0.ravel())
        x = x.reshape(Nmax, B, m)
        return [x[: lens[i], i].copy() for i in range(B)]
    return [linear_recurrence(ai, bi, xi) for ai, bi, xi in zip(a, b, x0, strict=True)]
