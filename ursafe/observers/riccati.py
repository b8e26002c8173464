"""The Kalman observer's covariance recursion for whole logs, segments in parallel.

The Riccati recursion of the Kalman observer (paper Eq. 28, §3.1.4) does not depend
on the measurements, only on the time steps and on :math:`R_k = \\hat M_k R_{\\dot q}
\\hat M_k^T`. Run sample by sample it costs a dozen NumPy calls per sample. Here the
steps of one or many logs are cut into ``C`` segments of ``L`` steps, and all segments
advance together, one batched NumPy call per operation and step (a leading batch axis
over segments of every log):

1. pass 1 starts every segment from its log's :math:`P_0` (exact for a log's first
   segment, a guess for the others);
2. each later pass restarts a segment from the end of its predecessor in the pass
   before, and only the segments whose start changed are run again;
3. it stops when no start changes (bitwise, up to ``tol``).

A segment that starts from the exact covariance computes the exact recursion, so
after pass ``j`` at least the first ``j`` segments of each log are exact: the result
is the sequential recursion (to rounding, ~1e-15), whatever the convergence. The
covariance recursion is contractive (a stable filter forgets its initial covariance
exponentially), so in practice two or three passes suffice and the cost is
``passes x L`` Python-level steps instead of ``N``.

The prediction uses the block structure of Eq. (28): with
:math:`P = [[A, B], [C, D]]`, :math:`\\Phi = [[I, \\Delta t I], [0, I]]`, :math:`H = [I\\; 0]`,

.. math::
    P^- = \\begin{bmatrix} A + \\Delta t(B + C) + \\Delta t^2 D & B + \\Delta t D \\\\
    C + \\Delta t D & D \\end{bmatrix} + Q_d, \\qquad
    K^T = S^{-1}P^-_{1:n,:}, \\quad S = P^-_{11} + R, \\qquad P = P^- - K P^-_{1:n,:}

followed by :math:`P \\leftarrow (P + P^T)/2`, as in the streaming step: without it the
conventional update amplifies its own rounding errors in the asymmetric part of
:math:`P` (two solutions differing by 1e-14 part by O(1) within 200 samples of a
UR10e log), and neither segments nor two implementations could agree.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ursafe.errors import InputError

__all__ = ["kalman_gains"]

#: Default segment length [steps] (long enough for the recursion to forget a wrong
#: start within one segment for the usual tunings; short enough for few Python steps).
SEGMENT = 256


def _qd_blocks(dt: np.ndarray, Q_p: np.ndarray, Q_tau: np.ndarray) -> tuple[np.ndarray, ...]:
    d = dt[:, None]
    return Q_p * d + Q_tau * d**3 / 3.0, Q_tau * d**2 / 2.0, Q_tau * d


def _solver():
    """``solve(S, B, out)``: batched :math:`S^{-1}B` into ``out``; call it inside
    :func:`_singular_raises`.

    NumPy's solve gufunc called directly (``numpy.linalg.solve`` adds some 10 us of
    Python per call, the dominant cost of a step here); the public function when the
    gufunc is not where NumPy 2 keeps it.
    """
    try:
        from numpy.linalg import _umath_linalg

        gufunc = _umath_linalg.solve
    except (ImportError, AttributeError):  # pragma: no cover - other NumPy layouts
        gufunc = None

    def solve(S: np.ndarray, B: np.ndarray, out: np.ndarray) -> None:
        if gufunc is None:  # pragma: no cover
            out[...] = np.linalg.solve(S, B)
        else:
            gufunc(S, B, out=out, signature="dd->d")

    return solve


def _raise_singular(kind: str, flag: int) -> None:
    raise np.linalg.LinAlgError("singular matrix")


def _singular_raises() -> Any:
    """The floating-point state under which the solve gufunc raises on a singular
    matrix (as :func:`numpy.linalg.solve` sets it)."""
    return np.errstate(
        call=_raise_singular, invalid="call", over="ignore", divide="ignore", under="ignore"
    )


def kalman_gains(
    dts: Sequence[np.ndarray],
    Rs: Sequence[np.ndarray],
    P0s: Sequence[np.ndarray],
    Q_p: np.ndarray,
    Q_tau: np.ndarray,
    segment: int | None = None,
    tol: float = 1e-14,
) -> tuple[list[np.ndarray], int]:
    """Kalman gains of the observer of Eq. (28) for one or many logs.

    Parameters
    ----------
    dts : sequence of (K_i,) time steps of log ``i`` [s] (``K_i = N_i - 1``).
    Rs : sequence of (K_i, n, n) measurement covariances of the steps (samples 1..N-1).
    P0s : sequence of (2n, 2n) initial covariances.
    Q_p, Q_tau : (n,) noise intensities.
    segment : steps per segment (default :data:`SEGMENT`).
    tol : a segment is run again when its start moved by more than
        ``tol * max|P|`` (0: any change; the default is a few rounding errors).

    Returns
    -------
    gains : list of (K_i, n, 2n) arrays :math:`K_k^T` per log.
    passes : the number of passes made.

    Raises
    ------
    InputError
        The innovation covariance of some step is not positive definite.
    """
    n = int(np.asarray(Q_p).shape[0])
    L = SEGMENT if segment is None else int(segment)
    if L < 1:
        raise InputError(f"kalman: segment length must be >= 1, got {L}")
    # the segments: (log, first step, length)
    segs: list[tuple[int, int, int]] = []
    for i, dt in enumerate(dts):
        K = int(dt.shape[0])
        segs += [(i, s, min(L, K - s)) for s in range(0, K, L)]
    out = [np.empty((int(dt.shape[0]), n, 2 * n)) for dt in dts]
    C = len(segs)
    if C == 0:
        return out, 0
    # padded time-major inputs (L, C, ...): dt = 0 and R = I after a segment's end
    DT = np.zeros((L, C))
    R = np.broadcast_to(np.eye(n), (L, C, n, n)).copy()
    for c, (i, s, ln) in enumerate(segs):
        DT[:ln, c] = dts[i][s : s + ln]
        R[:ln, c] = Rs[i][s : s + ln]
    q11, q12, q22 = (x.reshape(L, C, n) for x in _qd_blocks(DT.ravel(), Q_p, Q_tau))
    qdiag = np.concatenate([q11, q22], axis=2)  # (L, C, 2n): the diagonal of Q_d
    lens = np.array([ln for _, _, ln in segs])
    first = np.array([s == 0 for _, s, _ in segs])
    # start covariances (C, 2n, 2n): the log's P0 everywhere in pass 1
    start = np.stack([np.asarray(P0s[i], dtype=float) for i, _, _ in segs])
    end = np.empty_like(start)
    active = np.arange(C)
    passes = 0
    m = 2 * n
    solve = _solver()
    with _singular_raises():
        while active.size:
            passes += 1
            every = active.size == C
            sel = slice(None) if every else active
            dt_a = DT[:, sel][..., None, None]
            dt2_a = dt_a * dt_a
            R_a, qd_a, q12_a = R[:, sel], qdiag[:, sel], q12[:, sel]
            ends = {}
            for j, ln in enumerate(lens[active]):
                ends.setdefault(int(ln) - 1, []).append(j)
            P = start[active]
            Pp = np.empty_like(P)
            flat = Pp.reshape(-1, m * m)  # the diagonals of Pp and of its blocks, as strided views
            diag, up, low = flat[:, :: m + 1], flat[:, n : n * m : m + 1], flat[:, n * m :: m + 1]
            G = np.empty((L, active.size, n, m))
            for k in range(int(lens[active].max())):
                d = dt_a[k]
                A, B, Cl, D = P[:, :n, :n], P[:, :n, n:], P[:, n:, :n], P[:, n:, n:]
                dD = d * D
                Pp[:, :n, :n] = A + d * (B + Cl) + dt2_a[k] * D
                Pp[:, :n, n:] = B + dD
                Pp[:, n:, :n] = Cl + dD
                Pp[:, n:, n:] = D
                diag += qd_a[k]
                up += q12_a[k]
                low += q12_a[k]
                top = Pp[:, :n]
                Kt = G[k]
                try:
                    solve(top[:, :, :n] + R_a[k], top, Kt)
                except np.linalg.LinAlgError:
                    raise InputError(
                        f"kalman: innovation covariance singular near step {k} of a segment"
                    ) from None
                P = Pp - np.matmul(Kt.transpose(0, 2, 1), top)
                P += P.transpose(0, 2, 1)
                P *= 0.5
                done = ends.get(k)
                if done is not None:
                    end[active[done]] = P[done]
            for j, c in enumerate(active):
                i, s, ln = segs[c]
                out[i][s : s + ln] = G[:ln, j]
            # a segment's exact start is its predecessor's end
            new_start = start.copy()
            nf = np.nonzero(~first)[0]
            new_start[nf] = end[nf - 1]
            scale = np.abs(end).max(axis=(1, 2))
            moved = np.abs(new_start - start).max(axis=(1, 2)) > tol * np.maximum(scale, 1e-300)
            moved[first] = False
            start = new_start
            active = np.nonzero(moved)[0]
            if passes > C:  # cannot happen (one more segment is exact per pass)
                raise RuntimeError("kalman: covariance recursion did not converge")
    return out, passes
