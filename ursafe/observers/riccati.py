"""The Kalman observer's covariance recursion for whole logs, segments in parallel.

The Riccati recursion of the Kalman observer (paper Eq. 28, §3.1.4) does not depend
on the measurements, only on the time steps and on :math:`R_k = \\hat M_k R_{\\dot q}
\\hat M_k^T`. Run sample by sample it costs a dozen NumPy calls per sample. Here the
steps of one or many logs are cut into ``C`` segments of about ``L`` steps, and all
segments advance together, one batched NumPy call per operation and step (a leading
batch axis over segments of every log):

1. **pass 1 with a warm-up**: a log's first segment starts from its exact :math:`P_0`;
   every other segment starts ``W`` steps (:data:`WARMUP`) before its first step from
   a guess -- the steady state of a time-invariant filter with the warm-up's first
   :math:`R` and mean time step, where the math gives one (:func:`_steady_guesses`;
   else its log's :math:`P_0`) -- and keeps only the gains of its own steps. The
   recursion is contractive -- a stable filter forgets its initial covariance
   exponentially -- so after the warm-up the guess is forgotten;
2. **the exact check**: a segment's covariance at its first step must equal the last
   covariance of its predecessor (up to ``tol``, a few rounding errors). Then, by
   induction from a log's first segment, every segment computed the sequential
   recursion (to rounding, ~1e-15), whatever the tuning;
3. **later passes** (only where the warm-up was too short for the check): a segment
   whose start differs restarts from the end of its predecessor, without warm-up; a
   segment run again stops early when, at one of its checkpoints (every :data:`CHECK`
   steps), its covariance meets that of its previous computation: from there on the
   earlier gains stand. It stops when no start changes; after pass ``j`` at least the
   first ``j`` segments of each log are exact, so it always ends.

The cost is ``W + L`` Python-level steps (one log) instead of ``N``, and ``W`` steps of
each segment computed twice. A log's first segment is ``W`` steps longer than the
others, so that it works while the others warm up. By default the segments are at
least :data:`SEGMENT` steps long and at most about :data:`MAX_SEGMENTS` many.

The prediction uses the block structure of Eq. (28): with
:math:`\\Phi = [[I, \\Delta t I], [0, I]]`, :math:`\\Phi P` adds :math:`\\Delta t` times
the lower block rows of :math:`P` to its upper ones, and :math:`\\Phi P\\Phi^T =
\\Phi(\\Phi P)^T` for a symmetric :math:`P` (no matrix product); with
:math:`H = [I\\; 0]`,

.. math::
    P^- = \\Phi P \\Phi^T + Q_d, \\qquad S = P^-_{11} + R, \\qquad
    K^T = S^{-1}P^-_{1:n,:}, \\qquad P = P^- - K P^-_{1:n,:}

followed by :math:`P \\leftarrow (P + P^T)/2`, as in the streaming step: without it the
conventional update amplifies its own rounding errors in the asymmetric part of
:math:`P` (two solutions differing by 1e-14 part by O(1) within 200 samples of a
UR10e log), and neither segments nor two implementations could agree.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.lib.stride_tricks import as_strided

from ursafe.errors import InputError

__all__ = ["kalman_gains"]

#: Shortest default segment [steps]: short enough for few Python-level steps per pass
#: on one log, long enough to amortise the warm-up.
SEGMENT = 256
#: About this many segments at most by default (longer segments for many steps: the
#: cost of a step is then in the batched arithmetic, not in Python).
MAX_SEGMENTS = 256
#: Default warm-up [steps] of a segment in pass 1 (rounded up to whole :data:`CHECK`
#: intervals), from the steady state of its own time step and measurement covariance
#: (:func:`_steady_guesses`, a guess within about 1 %). A UR10e log at 100 Hz with the
#: paper's tuning forgets that to 1e-14 in 170-210 steps (an O(1) error, the log's
#: :math:`P_0`, in about 250); a filter with a longer memory in steps (a higher
#: sampling rate, a smaller :math:`Q_\\tau`) costs a second pass over the first steps
#: of the segments, not a wrong result.
WARMUP = 208
#: Steps between the checkpoints at which a segment run again stops early, when it
#: has joined its previous computation.
CHECK = 16
#: Steps x segments of one window of precomputed inputs and gains (bounds the memory:
#: about 1 kB each).
WINDOW = 1 << 15

_Step = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray], None]


def _qd_parts(dt: np.ndarray, Q_p: np.ndarray, Q_tau: np.ndarray) -> tuple[np.ndarray, ...]:
    """:math:`Q_d` (module :mod:`~ursafe.observers.kalman`, §3.1.4) as
    :math:`\\Phi\\,\\mathrm{diag}(0, c)\\,\\Phi^T + \\mathrm{diag}(a, c)` with
    :math:`c = Q_\\tau\\Delta t/2`, :math:`a = Q_p\\Delta t - Q_\\tau\\Delta t^3/6`
    (the same matrix: two diagonal additions instead of three). ``dt`` (K,); returns
    ``c`` (K, n) and the diagonal ``[a, c]`` (K, 2n)."""
    n = Q_p.shape[0]
    d = dt[:, None]
    diag = np.empty((dt.shape[0], 2 * n))
    np.multiply(Q_tau / 2.0, d, out=diag[:, n:])
    np.subtract(Q_p * d, Q_tau / 6.0 * (d * d * d), out=diag[:, :n])
    return diag[:, n:], diag


#: Doubling steps of :func:`_steady_guesses` (the covariance after 2^8 time steps).
DOUBLINGS = 8


def _steady_guesses(
    dt: np.ndarray, R: np.ndarray, Q_p: np.ndarray, Q_tau: np.ndarray
) -> np.ndarray:
    """Steady-state filtered covariances of time-invariant filters, a batch: time step
    ``dt`` (C,), measurement covariance ``R`` (C, n, n) -- the start guesses of the
    warm-ups (pass 1 checks the result, so only their accuracy depends on them).

    The predicted covariance solves :math:`X = Q_d + \\Phi X(I + GX)^{-1}\\Phi^T`,
    :math:`G = H^TR^{-1}H`, a discrete algebraic Riccati equation; the structure-
    preserving doubling algorithm (Chu, Fan and Lin 2005) with :math:`A_0 = \\Phi^T`,
    :math:`G_0 = G`, :math:`H_0 = Q_d` and :math:`W = I + G_kH_k`,

    .. math::
        A_{k+1} = A_kW^{-1}A_k, \\quad G_{k+1} = G_k + A_kW^{-1}G_kA_k^T, \\quad
        H_{k+1} = H_k + A_k^TH_kW^{-1}A_k,

    gives :math:`H_k` = the covariance after :math:`2^k` steps from zero (:data:`DOUBLINGS`
    of them); then the measurement update of Eq. (28).
    """
    C, n = R.shape[0], R.shape[1]
    m = 2 * n
    i = np.arange(n)
    eye = np.eye(m)
    A = np.broadcast_to(eye, (C, m, m)).copy()
    A[:, n + i, i] = dt[:, None]  # Phi^T
    c, diag = _qd_parts(dt, Q_p, Q_tau)
    H = np.zeros((C, m, m))  # Q_d = Phi diag(0, c) Phi^T + diag(a, c)
    H[:, i, i] = dt[:, None] ** 2 * c
    H[:, i, n + i] = H[:, n + i, i] = dt[:, None] * c
    H[:, n + i, n + i] = c
    H[:, np.arange(m), np.arange(m)] += diag
    G = np.zeros((C, m, m))
    G[:, :n, :n] = np.linalg.inv(R)
    for _ in range(DOUBLINGS):
        YZ = np.linalg.solve(eye + G @ H, np.concatenate([A, G], axis=2))
        Y, Z = YZ[..., :m], YZ[..., m:]
        G = G + A @ Z @ A.transpose(0, 2, 1)
        H = H + A.transpose(0, 2, 1) @ H @ Y
        A = A @ Y
    P = H - H[:, :, :n] @ np.linalg.solve(H[:, :n, :n] + R, H[:, :n])
    return 0.5 * (P + P.transpose(0, 2, 1))


def _inverter() -> Callable[[np.ndarray, np.ndarray], None]:
    """``inv(S, out)``: batched :math:`S^{-1}` into ``out``; call it inside
    :func:`_singular_raises`.

    NumPy's inverse gufunc called directly (``numpy.linalg.inv`` adds some 10 us of
    Python per call, a large part of a step here); the public function when the gufunc
    is not where NumPy 2 keeps it. The inverse and one product cost less than the
    solve gufunc with 2n right-hand sides for these 6 x 6 systems.
    """
    try:
        from numpy.linalg import _umath_linalg

        gufunc = _umath_linalg.inv
    except (ImportError, AttributeError):  # pragma: no cover - other NumPy layouts
        gufunc = None

    def inv(S: np.ndarray, out: np.ndarray) -> None:
        if gufunc is None:  # pragma: no cover
            out[...] = np.linalg.inv(S)
        else:
            gufunc(S, out=out, signature="d->d")

    return inv


def _raise_singular(kind: str, flag: int) -> None:
    raise np.linalg.LinAlgError("singular matrix")


def _singular_raises() -> Any:
    """The floating-point state under which the inverse gufunc raises on a singular
    matrix (as :func:`numpy.linalg.inv` sets it)."""
    return np.errstate(
        call=_raise_singular, invalid="call", over="ignore", divide="ignore", under="ignore"
    )


def _stepper(P: np.ndarray, n: int) -> _Step:
    """One covariance step of Eq. (28) for a batch ``P`` (C, 2n, 2n), in place.

    ``step(h, c, qdiag, R, Kt)``: ``h`` (C, 1, 1) time steps, ``c`` (C, n) and
    ``qdiag`` (C, 2n) the parts of :math:`Q_d` (:func:`_qd_parts`), ``R`` (C, n, n);
    writes the gains :math:`K^T` (C, n, 2n) into ``Kt``. ``P`` must be symmetric (it
    is after every step): :math:`\\Phi P\\Phi^T = \\Phi(\\Phi P)^T`, two additions
    of block rows (contiguous) around one transposing copy, instead of block columns.
    The views and work arrays are made once per batch (the loop calls it once per step).
    """
    C, m = P.shape[0], 2 * n
    Pp = np.empty_like(P)
    top, bot, p_top, p_bot = P[:, :n], P[:, n:], Pp[:, :n], Pp[:, n:]
    d_low = P.reshape(C, m * m)[:, n * m + n :: m + 1]  # the diagonal of the lower block
    p_diag = Pp.reshape(C, m * m)[:, :: m + 1]
    p_A = Pp[:, :n, :n]
    Pt = P.transpose(0, 2, 1)
    rows = np.empty((C, n, m))
    S, Si, T = np.empty((C, n, n)), np.empty((C, n, n)), np.empty((C, m, m))
    Tt = T.transpose(0, 2, 1)
    inv = _inverter()
    add, mul, matmul = np.add, np.multiply, np.matmul

    def step(
        h: np.ndarray, c: np.ndarray, qdiag: np.ndarray, R: np.ndarray, Kt: np.ndarray
    ) -> None:
        add(d_low, c, out=d_low)  # P + diag(0, c)
        mul(bot, h, out=rows)  # Phi P: upper rows += dt lower rows
        add(top, rows, out=top)
        np.copyto(Pp, Pt)  # (Phi P)^T = P Phi^T
        mul(p_bot, h, out=rows)  # Phi P Phi^T
        add(p_top, rows, out=p_top)
        add(p_diag, qdiag, out=p_diag)  # + diag(a, c): P^- complete
        add(p_A, R, out=S)
        inv(S, Si)
        matmul(Si, p_top, out=Kt)  # K^T = S^-1 P^-[:n, :]
        matmul(Kt.transpose(0, 2, 1), p_top, out=T)
        np.subtract(Pp, T, out=T)
        add(T, Tt, out=P)
        mul(P, 0.5, out=P)

    return step


class _Segments:
    """The segments of all logs and what the passes know of them.

    ``log``, ``s`` (first step in its log), ``length``, ``lead`` (pass 1 warm-up),
    ``g`` (global index of the first step); ``used``: the covariance each started its
    own steps from in its latest computation; ``end``: its last covariance;
    ``checks``: its covariance every :data:`CHECK` steps, ``checked`` where recorded.
    """

    def __init__(self, segs: list[tuple[int, int, int, int]], offs: np.ndarray, m: int) -> None:
        self.log, self.s, self.length, self.lead = (
            np.array(x, dtype=np.intp) for x in zip(*segs, strict=True)
        )
        self.g = offs[self.log] + self.s
        self.first = self.s == 0
        C = len(segs)
        nchk = int(self.length.max()) // CHECK + 1
        self.used = np.empty((C, m, m))
        self.end = np.empty((C, m, m))
        self.checks = np.empty((C, nchk, m, m))
        self.checked = np.zeros((C, nchk), dtype=bool)


def kalman_gains(
    dts: Sequence[np.ndarray],
    Rs: Sequence[np.ndarray],
    P0s: Sequence[np.ndarray],
    Q_p: np.ndarray,
    Q_tau: np.ndarray,
    segment: int | None = None,
    tol: float = 1e-14,
    warmup: int | None = None,
) -> tuple[list[np.ndarray], int]:
    """Kalman gains of the observer of Eq. (28) for one or many logs.

    Parameters
    ----------
    dts : sequence of (K_i,) time steps of log ``i`` [s] (``K_i = N_i - 1``).
    Rs : sequence of (K_i, n, n) measurement covariances of the steps (samples 1..N-1).
    P0s : sequence of (2n, 2n) initial covariances.
    Q_p, Q_tau : (n,) noise intensities.
    segment : steps per segment (default: :data:`SEGMENT`, longer for many steps so
        that there are about :data:`MAX_SEGMENTS` at most).
    tol : a segment is run again when its start differs from its predecessor's end by
        more than ``tol * max|P|`` (0: any change; the default is a few rounding
        errors).
    warmup : steps of the warm-up of a segment in pass 1 (default :data:`WARMUP`;
        0: none, each segment then starts from the guess and the later passes do
        the work).

    Returns
    -------
    gains : list of (K_i, n, 2n) arrays :math:`K_k^T` per log.
    passes : the number of passes made.

    Raises
    ------
    InputError
        The innovation covariance of some step is singular, or a negative segment
        length or warm-up.
    """
    Q_p = np.asarray(Q_p, dtype=float)
    Q_tau = np.asarray(Q_tau, dtype=float)
    n = int(Q_p.shape[0])
    m = 2 * n
    lens_log = [int(np.shape(dt)[0]) for dt in dts]
    total = sum(lens_log)
    L = max(SEGMENT, -(-total // MAX_SEGMENTS)) if segment is None else int(segment)
    if L < 1:
        raise InputError(f"kalman: segment length must be >= 1, got {L}")
    W = WARMUP if warmup is None else int(warmup)
    if W < 0:
        raise InputError(f"kalman: warm-up must be >= 0 steps, got {W}")
    W = -(-W // CHECK) * CHECK
    offs = np.cumsum([0, *lens_log])
    segs: list[tuple[int, int, int, int]] = []
    for i, k in enumerate(lens_log):
        if k:
            head = min(k, L + W)
            segs.append((i, 0, head, 0))
            segs += [(i, s, min(L, k - s), W) for s in range(head, k, L)]
    if not segs:
        return [np.empty((0, n, m)) for _ in lens_log], 0
    sg = _Segments(segs, offs, m)
    # all steps of all logs in one array, then dummy steps (dt = 0, R = I): at least one,
    # and as many as pass 1 of one log runs past its end (see _run)
    pad = max(1, int((sg.g - sg.lead).max() + (sg.lead + sg.length).max()) - total + 1)
    DT = np.concatenate([*(np.asarray(dt, dtype=float) for dt in dts), np.zeros(pad)])
    R = np.concatenate(
        [*(np.asarray(r, dtype=float) for r in Rs), np.broadcast_to(np.eye(n), (pad, n, n))]
    )
    QD = _qd_parts(DT, Q_p, Q_tau)
    # the gains of all steps of all logs, and the padding rows for what is not kept
    gall = np.empty((total + pad, n, m))
    out = [gall[offs[i] : offs[i + 1]] for i in range(len(lens_log))]
    C = len(segs)
    act = np.arange(C)
    start = np.stack([np.asarray(P0s[i], dtype=float) for i in sg.log])
    warm = np.flatnonzero(sg.lead > 0)
    if warm.size:
        # a warm-up starts from the steady state of its first step's R and of its mean dt
        w0 = sg.g[warm] - sg.lead[warm]
        cs = np.concatenate([[0.0], np.cumsum(DT)])
        h = (cs[sg.g[warm]] - cs[w0]) / sg.lead[warm]
        with np.errstate(all="ignore"):
            try:
                guess = _steady_guesses(h, R[w0], Q_p, Q_tau)
                ok = np.isfinite(guess).all(axis=(1, 2))
                guess[~ok] = 0.0
                ok &= np.linalg.eigvalsh(guess)[:, 0] >= 0.0  # a covariance
            except np.linalg.LinAlgError:  # no steady state: the log's P0
                ok = np.zeros(warm.size, dtype=bool)
        start[warm[ok]] = guess[ok]
    lead = sg.lead
    passes = 0
    nf = np.flatnonzero(~sg.first)
    with _singular_raises():
        while act.size:
            passes += 1
            if passes > C:  # cannot happen (one more segment is exact per pass)
                raise RuntimeError("kalman: covariance recursion did not converge")
            try:
                _run(sg, act, start, lead, passes > 1, DT, R, QD, gall, tol)
            except np.linalg.LinAlgError:
                raise InputError(
                    "kalman: innovation covariance singular (a step of the covariance recursion)"
                ) from None
            # a segment's exact start is its predecessor's end
            target = sg.end[nf - 1]
            scale = np.maximum(np.abs(target).max(axis=(1, 2)), 1e-300)
            moved = np.abs(target - sg.used[nf]).max(axis=(1, 2)) > tol * scale
            act = nf[moved]
            start = target[moved]
            lead = np.zeros(act.size, dtype=np.intp)
    return out, passes


def _run(
    sg: _Segments,
    act: np.ndarray,
    P_start: np.ndarray,
    lead: np.ndarray,
    compare: bool,
    DT: np.ndarray,
    R: np.ndarray,
    QD: tuple[np.ndarray, ...],
    gall: np.ndarray,
    tol: float,
) -> None:
    """One pass: the segments ``act`` from the covariances ``P_start``, each ``lead``
    steps before its first one; their gains into ``gall``, their records into ``sg``.

    With ``compare`` (passes after the first), a segment stops at a checkpoint where
    its covariance equals (to ``tol``) that of its previous computation.
    """
    n = R.shape[1]
    m = 2 * n
    dummy = DT.shape[0] - 1
    span = lead + sg.length[act]  # steps computed by each
    first_step = sg.g[act] - lead  # global index of its first computed step
    Lw = int(span.max())
    # events by step: the start of a segment's own steps, its last step
    at_use: dict[int, list[int]] = {}
    at_end: dict[int, list[int]] = {}
    for j in range(act.size):
        at_use.setdefault(int(lead[j]), []).append(j)
        at_end.setdefault(int(span[j]) - 1, []).append(j)
    P = np.ascontiguousarray(P_start, dtype=float).copy()
    cols = np.arange(act.size)  # the batch's segments (positions in act), still running
    step = _stepper(P, n)

    def where(js: list[int]) -> tuple[np.ndarray, np.ndarray]:
        """Batch positions and act positions of the segments ``js`` still running."""
        a = np.asarray(js)
        pos = np.searchsorted(cols, a)
        ok = (pos < cols.size) & (cols[np.minimum(pos, cols.size - 1)] == a)
        return pos[ok], a[ok]

    # pass 1 of one log: the segments' steps are equally spaced, so every input and gain
    # of a step is a strided view (a gain of a warm-up step lands on a row that the
    # segment before writes later in the pass; the rows after the log are padding)
    stride = int(first_step[1] - first_step[0]) if act.size > 1 else 0
    uniform = (
        not compare
        and np.unique(sg.log[act]).size == 1
        and int(first_step[-1]) + Lw <= dummy
        and bool(np.all(first_step == first_step[0] + stride * np.arange(act.size)))
    )
    oidx: np.ndarray | None = None
    kk = 0
    while kk < Lw and cols.size:
        if uniform:
            k1 = Lw
            h, cq, qdiag, Rw, Gw = (
                _steps_view(a, int(first_step[0]), Lw, act.size, stride)
                for a in (DT[:, None, None], QD[0], QD[1], R, gall)
            )
        else:
            win = max(CHECK, WINDOW // cols.size // CHECK * CHECK)
            k1 = min(Lw, kk + win)
            ks = np.arange(kk, k1)[:, None]
            gidx = first_step[cols] + ks
            live = ks < span[cols]
            gidx = np.where(live, gidx, dummy)
            pos_own = ks - lead[cols]  # position among the segment's own steps
            oidx = np.where(live & (pos_own >= 0), sg.g[act[cols]] + pos_own, dummy)
            h = DT[gidx][..., None, None]
            cq, qdiag = QD[0][gidx], QD[1][gidx]
            Rw = R[gidx]
            Gw = np.empty((k1 - kk, cols.size, n, m))
        j0 = 0  # first row of the window not yet written to gall
        for j in range(k1 - kk):
            k = kk + j
            if compare and k and k % CHECK == 0:
                # a segment that meets its previous computation's covariance here goes on
                # as it did then: its remaining gains and its end stand
                b = k // CHECK  # lead is 0 after pass 1
                running = k < span[cols]
                seg = act[cols]
                prev = sg.checks[seg, b]
                err = np.abs(P - prev).max(axis=(1, 2))
                same = (err <= tol * np.maximum(np.abs(prev).max(axis=(1, 2)), 1e-300)) & (
                    sg.checked[seg, b] & running
                )
                keep = running & ~same
                sg.checks[seg[keep], b] = P[keep]
                sg.checked[seg[keep], b] = True
                if not keep.all():
                    assert oidx is not None  # later passes gather their windows
                    gall[oidx[j0:j]] = Gw[j0:j]
                    cols = cols[keep]
                    if cols.size == 0:
                        return
                    P = P[keep]
                    step = _stepper(P, n)
                    h, cq, qdiag, Rw = h[:, keep], cq[:, keep], qdiag[:, keep], Rw[:, keep]
                    oidx = oidx[:, keep]
                    Gw = Gw[:, keep]
                    j0 = j
            elif not compare and k % CHECK == 0:
                own = k - lead[cols]
                rec = (own > 0) & (k < span[cols])
                seg = act[cols[rec]]
                sg.checks[seg, own[rec] // CHECK] = P[rec]
                sg.checked[seg, own[rec] // CHECK] = True
            if k in at_use:
                pos, js = where(at_use[k])
                sg.used[act[js]] = P[pos]
            step(h[j], cq[j], qdiag[j], Rw[j], Gw[j])
            if k in at_end:
                pos, js = where(at_end[k])
                sg.end[act[js]] = P[pos]
        if oidx is not None:
            gall[oidx[j0:]] = Gw[j0:]
        kk = k1


def _steps_view(a: np.ndarray, first: int, steps: int, C: int, stride: int) -> np.ndarray:
    """``a[first + k + c * stride]`` as a (steps, C, ...) view (no copy)."""
    a = a[first:]
    return as_strided(
        a,
        shape=(steps, C) + a.shape[1:],
        strides=(a.strides[0], stride * a.strides[0]) + a.strides[1:],
    )
