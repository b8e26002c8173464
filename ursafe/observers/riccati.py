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

A segment run again stops early when, at one of its checkpoints (every
:data:`CHECK` steps), its covariance meets that of its previous computation: from
there on the earlier gains stand. By default the segments are at least
:data:`SEGMENT` steps long and at most :data:`MAX_SEGMENTS` many.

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

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ursafe.errors import InputError

__all__ = ["kalman_gains"]

#: Shortest default segment [steps]: short enough for few Python-level steps per pass
#: on one log, long enough to amortise the warm-up.
SEGMENT = 256
#: At most this many segments by default (longer segments for many steps: the cost of
#: a step is then in the batched arithmetic, not in Python).
MAX_SEGMENTS = 64
#: Steps between the checkpoints at which a segment run again stops early, when it
#: has joined its previous computation.
CHECK = 16


def _qd_blocks(dt: np.ndarray, Q_p: np.ndarray, Q_tau: np.ndarray) -> tuple[np.ndarray, ...]:
    d = dt[:, None]
    return Q_p * d + Q_tau * d**3 / 3.0, Q_tau * d**2 / 2.0, Q_tau * d


def _solver() -> Callable[[np.ndarray, np.ndarray, np.ndarray], None]:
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
    segment : steps per segment (default: :data:`SEGMENT`, longer for many steps so
        that there are at most :data:`MAX_SEGMENTS`).
    tol : a segment is run again when its start moved by more than
        ``tol * max|P|`` (0: any change; the default is a few rounding errors).

    Returns
    -------
    gains : list of (K_i, n, 2n) arrays :math:`K_k^T` per log.
    passes : the number of passes made.

    Raises
    ------
    InputError
        The innovation covariance of some step is singular.
    """
    n = int(np.asarray(Q_p).shape[0])
    m = 2 * n
    lens_log = [int(dt.shape[0]) for dt in dts]
    total = sum(lens_log)
    if segment is None:
        L = max(SEGMENT, -(-total // MAX_SEGMENTS))
    else:
        L = int(segment)
    if L < 1:
        raise InputError(f"kalman: segment length must be >= 1, got {L}")
    out = [np.empty((k, n, m)) for k in lens_log]
    # all steps of all logs in one array, and a dummy step (dt = 0, R = I) for padding
    offs = np.cumsum([0, *lens_log])
    DTall = np.concatenate([*(np.asarray(dt, dtype=float) for dt in dts), [0.0]])
    Rall = np.concatenate([*(np.asarray(r, dtype=float) for r in Rs), np.eye(n)[None]])
    dummy = total
    # the segments: (log, first step, length)
    segs: list[tuple[int, int, int]] = []
    for i, k in enumerate(lens_log):
        segs += [(i, s, min(L, k - s)) for s in range(0, k, L)]
    C = len(segs)
    if C == 0:
        return out, 0
    seg_log = np.array([i for i, _, _ in segs])
    seg_s = np.array([s for _, s, _ in segs])
    lens = np.array([ln for _, _, ln in segs])
    first = seg_s == 0
    start = np.stack([np.asarray(P0s[i], dtype=float) for i in seg_log])
    end = np.empty_like(start)
    # the covariance every CHECK steps of each segment's latest computation
    checkpoints = np.empty((C, -(-int(lens.max()) // CHECK) + 1, m, m))
    active = np.arange(C)
    passes = 0
    solve = _solver()
    with _singular_raises():
        while active.size:
            passes += 1
            rows = lens[active]
            Lw = int(rows.max())
            kw = np.arange(Lw)[:, None]
            idx = offs[seg_log[active]] + seg_s[active] + kw  # (Lw, Ca) global steps
            idx = np.where(kw < rows, idx, dummy)
            dt_a = DTall[idx][..., None, None]
            dt2_a = dt_a * dt_a
            R_a = Rall[idx]
            q11, q12, q22 = (
                x.reshape(Lw, active.size, n) for x in _qd_blocks(DTall[idx].ravel(), Q_p, Q_tau)
            )
            qd_a = np.concatenate([q11, q22], axis=2)  # the diagonal of Q_d
            marks: dict[int, list[int]] = {}
            for j in range(active.size):
                marks.setdefault(int(rows[j]) - 1, []).append(j)
            P = start[active]
            G = np.empty((Lw, active.size, n, m))
            cols = np.arange(active.size)  # the segments still running in this pass
            stop = rows.copy()  # where each segment's new gains end (early: joined pass 1)
            for kk in range(Lw):
                if kk and kk % CHECK == 0:
                    # a segment that meets its previous computation's covariance here
                    # goes on as it did then: its remaining gains and its end stand
                    b = kk // CHECK
                    live = kk < rows[cols]
                    if passes > 1:
                        prev = checkpoints[active[cols], b]
                        err = np.abs(P - prev).max(axis=(1, 2))
                        same = err <= tol * np.maximum(np.abs(prev).max(axis=(1, 2)), 1e-300)
                        stop[cols[same & live]] = kk
                        live &= ~same
                    checkpoints[active[cols[live]], b] = P[live]
                    if not live.all():
                        cols, P = cols[live], P[live]
                    if cols.size == 0:
                        break
                sub = None if cols.size == active.size else cols
                d = dt_a[kk] if sub is None else dt_a[kk, sub]
                d2 = dt2_a[kk] if sub is None else dt2_a[kk, sub]
                A, B, Cl, D = P[:, :n, :n], P[:, :n, n:], P[:, n:, :n], P[:, n:, n:]
                Pp = np.empty_like(P)
                dD = d * D
                Pp[:, :n, :n] = A + d * (B + Cl) + d2 * D
                Pp[:, :n, n:] = B + dD
                Pp[:, n:, :n] = Cl + dD
                Pp[:, n:, n:] = D
                flat = Pp.reshape(-1, m * m)  # the diagonals of Pp and its blocks, as views
                q12k = q12[kk] if sub is None else q12[kk, sub]
                flat[:, :: m + 1] += qd_a[kk] if sub is None else qd_a[kk, sub]
                flat[:, n : n * m : m + 1] += q12k
                flat[:, n * m :: m + 1] += q12k
                top = Pp[:, :n]
                Kt = G[kk] if sub is None else np.empty((cols.size, n, m))
                S = top[:, :, :n] + (R_a[kk] if sub is None else R_a[kk, sub])
                try:
                    solve(S, top, Kt)
                except np.linalg.LinAlgError:
                    raise InputError(
                        f"kalman: innovation covariance singular near step {kk} of a segment"
                    ) from None
                if sub is not None:
                    G[kk, sub] = Kt
                P = Pp - np.matmul(Kt.transpose(0, 2, 1), top)
                P += P.transpose(0, 2, 1)
                P *= 0.5
                for j in marks.get(kk, ()):
                    pos = np.searchsorted(cols, j)
                    if pos < cols.size and cols[pos] == j:
                        end[active[j]] = P[pos]
            for j, c in enumerate(active):
                i, s0, _ = segs[c]
                ln = int(stop[j])  # after an early stop, the earlier gains stand
                out[i][s0 : s0 + ln] = G[:ln, j]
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
