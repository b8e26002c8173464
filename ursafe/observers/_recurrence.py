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

from typing import Any

import numpy as np
from scipy.linalg import lapack

#: Longest stretch processed at once (bounds the memory of the transition products).
SEGMENT = 8192
_DEBUG = True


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
        out[start + 1 : stop + 1] = _segment(a[start + 1 : stop + 1], b[start + 1 : stop + 1],
                                             out[start])
        start = stop
    return out


def _segment(a: np.ndarray, b: np.ndarray, x0: np.ndarray) -> np.ndarray:
    steps, m = b.shape
    dense = a.ndim == 3
    if steps <= 32:
        return _sequential(a, b, x0)
    L = max(8, int(np.sqrt(steps)))
    C = -(-steps // L)
    pad = C * L - steps
    if pad:
        if dense:
            a = np.concatenate([a, np.broadcast_to(np.eye(m), (pad, m, m))])
        else:
            a = np.concatenate([a, np.ones((pad, m))])
        b = np.concatenate([b, np.zeros((pad, m))])
    if dense:
        A = a.reshape(C, L, m, m)
        Bv = b.reshape(C, L, m, 1)
        y = np.empty((C, L, m, 1))
        Phi = np.empty((C, L, m, m))
        y[:, 0] = Bv[:, 0]
        Phi[:, 0] = A[:, 0]
        for j in range(1, L):
            np.matmul(A[:, j], y[:, j - 1], out=y[:, j])
            y[:, j] += Bv[:, j]
            np.matmul(A[:, j], Phi[:, j - 1], out=Phi[:, j])
        xs = np.empty((C, m, 1))
        xs[0, :, 0] = x0
        for c in range(1, C):
            xs[c] = Phi[c - 1, L - 1] @ xs[c - 1] + y[c - 1, L - 1]
        x = y + Phi @ xs[:, None]
        return x.reshape(C * L, m)[:steps]
    A = a.reshape(C, L, m)
    Bv = b.reshape(C, L, m)
    y = np.empty((C, L, m))
    Phi = np.empty((C, L, m))
    y[:, 0] = Bv[:, 0]
    Phi[:, 0] = A[:, 0]
    for j in range(1, L):
        np.multiply(A[:, j], y[:, j - 1], out=y[:, j])
        y[:, j] += Bv[:, j]
        np.multiply(A[:, j], Phi[:, j - 1], out=Phi[:, j])
    xs = np.empty((C, m))
    xs[0] = x0
    for c in range(1, C):
        xs[c] = Phi[c - 1, L - 1] * xs[c - 1] + y[c - 1, L - 1]
    x = y + Phi * xs[:, None]
    return x.reshape(C * L, m)[:steps]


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


# --------------------------------------------------------------------------------------
# nonlinear recurrences: parallel shooting with exact verification
# --------------------------------------------------------------------------------------
def parallel_shooting(
    step: Any,
    x0: tuple[np.ndarray, ...],
    inputs: tuple[np.ndarray, ...],
    chunk: int = 128,
    warmup: int | None = None,
    rtol: float = 1e-13,
) -> np.ndarray:
    """Run a contracting nonlinear recurrence ``x_k = f(x_{k-1}, in_k)`` in parallel chunks.

    The time axis is cut into ``C`` chunks of ``chunk`` steps that are all advanced
    at once (every array gets a leading chunk axis, so one NumPy call serves ``C``
    samples). A chunk's unknown start state is first guessed by a warm-up run over
    the ``warmup`` steps before it, started from ``x0``: the observers and the
    Riccati recursion forget their initial state, so the warm-up usually lands on
    the exact trajectory. Then the result is **verified**: chunk 0 starts from the
    true ``x0``; chunk ``c`` is accepted only if its start equals (to ``rtol``
    relative to the state's magnitude) the end of the accepted chunk ``c-1``;
    otherwise it is re-run from that end, and so on. The output therefore equals the
    sequential recurrence to rounding whatever the contraction (at worst the cost
    of ``C`` re-runs).

    Parameters
    ----------
    step : callable
        ``step(state, inp) -> (state, out)``; ``state`` is a tuple of arrays with a
        leading batch axis, ``inp`` a tuple of the inputs of one time step with the
        same batch axis, ``out`` an array (batch, ...) recorded for that step.
    x0 : tuple of ndarray
        Initial state (no batch axis).
    inputs : tuple of ndarray
        Per-step inputs, each (S, ...) for ``S`` steps.
    chunk : int
        Steps per chunk.
    warmup : int, optional
        Warm-up steps for the start guesses (default ``chunk``).
    rtol : float
        Acceptance tolerance of a chunk start, relative to max |state|.

    Returns
    -------
    ndarray, shape (S, ...)
        The recorded outputs of every step.
    """
    S = inputs[0].shape[0]
    L = int(chunk)
    W = L if warmup is None else min(int(warmup), L)
    C = -(-S // L)
    if C <= 2:
        L, C, W = S, 1, 0
    pad = C * L - S
    inp = []
    for a in inputs:
        if pad:
            a = np.concatenate([a, np.repeat(a[-1:], pad, axis=0)])
        inp.append(a.reshape((C, L) + a.shape[1:]))

    def run(idx: np.ndarray | slice, state: tuple[np.ndarray, ...], j0: int, j1: int,
            src: np.ndarray | slice, record: np.ndarray | None) -> tuple[np.ndarray, ...]:
        for j in range(j0, j1):
            state, o = step(state, tuple(a[src, j] for a in inp))
            if record is not None:
                record[idx, j] = o
        return state

    starts = tuple(np.repeat(x[None], C, axis=0) for x in x0)
    if W > 0 and C > 1:
        warm = tuple(np.repeat(x[None], C - 1, axis=0) for x in x0)
        warm = run(slice(None), warm, L - W, L, slice(0, C - 1), None)
        for s, w in zip(starts, warm, strict=True):
            s[1:] = w
    # probe the output shape with one step of chunk 0
    _, o0 = step(tuple(s[:1] for s in starts), tuple(a[:1, 0] for a in inp))
    outs = np.empty((C, L) + o0.shape[1:])
    ends = run(slice(None), starts, 0, L, slice(None), outs)
    ends = tuple(e.copy() for e in ends)
    verified = 1
    scale = [max(float(np.max(np.abs(e))), 1e-300) for e in ends]

    def close(c: int) -> bool:
        return all(
            float(np.max(np.abs(s[c] - e[c - 1]))) <= rtol * sc
            for s, e, sc in zip(starts, ends, scale, strict=True)
        )

    while True:
        while verified < C and close(verified):
            verified += 1
        if verified >= C:
            break
        rerun = np.array([c for c in range(verified, C) if not close(c)])
        if _DEBUG: print("rerun", verified, C, len(rerun))
        for s, e in zip(starts, ends, strict=True):
            s[rerun] = e[rerun - 1]
        new = run(rerun, tuple(s[rerun] for s in starts), 0, L, rerun, outs)
        for e, v in zip(ends, new, strict=True):
            e[rerun] = v
    return outs.reshape((C * L,) + outs.shape[2:])[:S]
