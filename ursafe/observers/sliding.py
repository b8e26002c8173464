"""Sliding-mode momentum observer (Garofalo et al. 2019; paper §2.2.3, Eq. 29-30, §3.1.3).

Super-twisting observer of the momentum with optional linear terms:

.. math::
    \\dot{\\hat p} &= u - T_1|\\hat p - p|^{1/2}\\,\\mathrm{sgn}(\\hat p - p)
                   - T_2(\\hat p - p) + \\sigma \\\\
    \\dot\\sigma &= -S_1\\,\\mathrm{sgn}(\\hat p - p) - S_2(\\hat p - p)   \\qquad (30)

with :math:`u = \\tau + C^T\\dot q - g - F` and diagonal gains; :math:`T_2 = S_2 = 0`
is Eq. (29). The disturbance estimate is :math:`\\hat\\tau_d = \\sigma`. Default
tuning follows the paper's advice (§3.3.3): choose :math:`S_1`, then
:math:`T_1 = 1.5\\sqrt{S_1}`.

Discretisation (§3.1.3)
-----------------------
:math:`\\mathrm{sgn}(e)` is replaced by :math:`\\tanh(e/\\epsilon)` (no chattering) and
the system is integrated by explicit Euler over :math:`[t_{k-1}, t_k]` with the state
and inputs at :math:`t_{k-1}`; :math:`\\hat p(0) = p(0)`, :math:`\\sigma(0) = 0`. The
estimate at sample ``k`` therefore uses the measurements up to ``k-1`` (one sample of
lag, inherent to explicit Euler). The joints are decoupled once ``p`` and ``u`` are
known, so the batch replay runs one scalar recurrence per joint.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np

from ursafe.observers.base import LogTerms, Observer, scalar_param, vector_param
from ursafe.observers.dynamics import DynamicsModel

__all__ = [
    "SlidingModeObserver",
    "sliding_replay",
    "sliding_replay_many",
    "sliding_step",
]


def sliding_step(
    p_hat: np.ndarray,
    sigma: np.ndarray,
    p: np.ndarray,
    u: np.ndarray,
    dt: float,
    T1: np.ndarray,
    S1: np.ndarray,
    T2: np.ndarray,
    S2: np.ndarray,
    eps: float,
) -> tuple[np.ndarray, np.ndarray]:
    """One explicit-Euler step of Eq. (30) from the state and inputs at :math:`t_{k-1}`.

    Parameters
    ----------
    p_hat, sigma : (n,) state at :math:`t_{k-1}`.
    p, u : (n,) momentum and input at :math:`t_{k-1}`.
    dt : float, :math:`t_k - t_{k-1}`. T1, S1, T2, S2 : (n,) gains.
    eps : width of :math:`\\tanh(e/\\epsilon)` replacing sgn(e) [N m s].

    Returns
    -------
    p_hat, sigma : (n,) state at :math:`t_k`.
    """
    e = p_hat - p
    s = np.tanh(e * (1.0 / eps))
    p_hat_new = p_hat + dt * (u - T1 * np.sqrt(np.abs(e)) * s - T2 * e + sigma)
    sigma_new = sigma - dt * (S1 * s + S2 * e)
    return p_hat_new, sigma_new


def sliding_replay(
    t: np.ndarray,
    p: np.ndarray,
    u: np.ndarray,
    T1: np.ndarray,
    S1: np.ndarray,
    T2: np.ndarray,
    S2: np.ndarray,
    eps: float,
) -> np.ndarray:
    """Batch form of :func:`sliding_step` over a log: :math:`\\sigma_k`, (N, n).

    The recurrence is nonlinear (and not contractive enough to be solved in chunks to
    rounding), but the joints are independent once ``p`` and ``u`` are known: each
    joint runs a tight loop on Python floats (:func:`_sliding_joint`), with the part
    of the update that does not depend on the state computed for all samples at once.
    """
    N, n = p.shape
    out = np.zeros((N, n))
    if N == 1:
        return out
    h = np.diff(t)
    # the error e = p_hat - p moves by c_k = dt u_k + p_k - p_{k+1} besides its feedback
    c = h[:, None] * u[:-1] + (p[:-1] - p[1:])
    hs = h.tolist()
    for j in range(n):
        gains = float(T1[j]), float(S1[j]), float(T2[j]), float(S2[j])
        out[1:, j] = np.fromiter(
            _sliding_joint(hs, c[:, j].tolist(), *gains, 1.0 / eps), float, N - 1
        )
    return out


def _sliding_joint(
    hs: list[float],
    cs: list[float],
    t1: float,
    s1: float,
    t2: float,
    s2: float,
    inv: float,
) -> Iterator[float]:
    """:math:`\\sigma_k`, k = 1..N-1, of one joint: Eq. (30) by explicit Euler in the
    error :math:`e = \\hat p - p` (zero at the start),

    .. math::
        e_{k+1} = e_k + c_k + \\Delta t_k(\\sigma_k - T_2e_k - T_1|e_k|^{1/2}s_k), \\quad
        \\sigma_{k+1} = \\sigma_k - \\Delta t_k(S_1s_k + S_2e_k), \\quad
        s_k = \\tanh(e_k/\\epsilon),

    with :math:`c_k = \\Delta t_k u_k + p_k - p_{k+1}`: the update of
    :func:`sliding_step` (:math:`\\hat p_{k+1} - p_{k+1}`), to rounding.
    """
    tanh, sqrt = math.tanh, math.sqrt
    e = sg = 0.0
    if t2 == 0.0 and s2 == 0.0:  # Eq. (29)
        for h, c in zip(hs, cs, strict=True):
            s = tanh(e * inv)
            e += c + h * (sg - t1 * sqrt(abs(e)) * s)
            sg -= h * (s1 * s)
            yield sg
    else:
        for h, c in zip(hs, cs, strict=True):
            s = tanh(e * inv)
            z = sg - t2 * e - t1 * sqrt(abs(e)) * s
            sg -= h * (s1 * s + s2 * e)
            e += c + h * z
            yield sg


#: Below this many joint-log columns the batch of logs runs as scalar loops, one log
#: after the other (a NumPy call per operation and step costs more than a few floats).
MIN_BATCH_COLUMNS = 48


def sliding_replay_many(
    ts: list[np.ndarray],
    ps: list[np.ndarray],
    us: list[np.ndarray],
    T1: np.ndarray,
    S1: np.ndarray,
    T2: np.ndarray,
    S2: np.ndarray,
    eps: float,
) -> list[np.ndarray]:
    """:func:`sliding_replay` of several logs at once: one (N_i, n) array per log.

    The logs are stacked on a leading batch axis, (N_max, logs, n), the shorter ones
    padded with ``dt = 0`` (which leaves the state unchanged), and every operation of
    the Euler step of Eq. (30) is one NumPy call for all logs and joints. With fewer
    than :data:`MIN_BATCH_COLUMNS` columns the logs run one after the other.
    """
    B = len(ts)
    if B == 0:
        return []
    n = ps[0].shape[1]
    if B * n < MIN_BATCH_COLUMNS:
        return [
            sliding_replay(t, p, u, T1, S1, T2, S2, eps) for t, p, u in zip(ts, ps, us, strict=True)
        ]
    lens = [int(t.shape[0]) for t in ts]
    Nmax = max(lens)
    DT = np.zeros((Nmax, B, 1))
    P = np.zeros((Nmax, B, n))
    U = np.zeros((Nmax, B, n))
    for i, (t, p, u) in enumerate(zip(ts, ps, us, strict=True)):
        DT[: lens[i] - 1, i, 0] = np.diff(t)
        P[: lens[i], i] = p
        U[: lens[i], i] = u
    out = np.zeros((Nmax, B, n))
    ph = P[0].copy()
    sg = np.zeros((B, n))
    e, s, r, w = (np.empty((B, n)) for _ in range(4))
    inv = 1.0 / eps
    linear = bool(np.any(T2 != 0.0) or np.any(S2 != 0.0))
    sub, mul = np.subtract, np.multiply
    for k in range(Nmax - 1):
        # the operations (and their order) of sliding_step on floats
        h = DT[k]
        sub(ph, P[k], out=e)
        mul(e, inv, out=s)
        np.tanh(s, out=s)
        np.abs(e, out=r)
        np.sqrt(r, out=r)
        mul(r, T1, out=r)
        mul(r, s, out=r)
        sub(U[k], r, out=r)
        if linear:
            r -= T2 * e
        r += sg
        r *= h
        ph += r
        mul(s, S1, out=w)
        if linear:
            w += S2 * e
        w *= h
        sg -= w
        out[k + 1] = sg
    return [out[: lens[i], i].copy() for i in range(B)]


class SlidingModeObserver(Observer):
    """Sliding-mode momentum observer, Eq. (29-30): super-twisting, tanh, explicit Euler.

    Parameters
    ----------
    model : DynamicsModel
        The identified model.
    S1 : float or array_like (n,)
        Gain of the discontinuous integral term [N m / s].
    T1 : float or array_like (n,), optional
        Gain of the square-root term; default :math:`1.5\\sqrt{S_1}` (§3.3.3).
    S2, T2 : float or array_like (n,)
        Linear terms of Eq. (30) (default 0: Eq. 29).
    eps : float
        Width of the tanh replacing sgn [N m s] (momentum units).

    Attributes
    ----------
    p_hat : momentum estimate. sigma : disturbance estimate (:math:`\\hat\\tau_d`).
    p, u : momentum and input of the last sample (used by the next Euler step).
    """

    name = "sliding"
    positive = frozenset({"S1", "T1", "eps"})
    nonnegative = frozenset({"S2", "T2"})
    equations = "Eq. 29-30"

    def __init__(
        self,
        model: DynamicsModel,
        S1: Any = 30.0,
        T1: Any = None,
        S2: Any = 0.0,
        T2: Any = 0.0,
        eps: float = 0.02,
    ) -> None:
        super().__init__(model)
        n = self.n
        self.S1 = vector_param(S1, n, "sliding.S1", positive=True)
        self.T1 = (
            1.5 * np.sqrt(self.S1) if T1 is None else vector_param(T1, n, "sliding.T1", nonneg=True)
        )
        self.S2 = vector_param(S2, n, "sliding.S2", nonneg=True)
        self.T2 = vector_param(T2, n, "sliding.T2", nonneg=True)
        self.eps = scalar_param(eps, "sliding.eps", positive=True)
        z = np.zeros(n)
        self.p_hat, self.sigma, self.p, self.u = z, z, z, z

    @property
    def params(self) -> dict[str, Any]:
        return {
            "S1": self.S1.tolist(),
            "T1": self.T1.tolist(),
            "S2": self.S2.tolist(),
            "T2": self.T2.tolist(),
            "eps": self.eps,
        }

    @property
    def tau_d_hat(self) -> np.ndarray:
        return self.sigma

    def _init(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        self.p = self._p1(q, qd)
        self.u = self._u1(q, qd, tau)
        self.p_hat = self.p.copy()
        self.sigma = np.zeros(self.n)
        return self.sigma

    def _step(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, dt: float) -> np.ndarray:
        self.p_hat, self.sigma = sliding_step(
            self.p_hat,
            self.sigma,
            self.p,
            self.u,
            dt,
            self.T1,
            self.S1,
            self.T2,
            self.S2,
            self.eps,
        )
        self.p = self._p1(q, qd)
        self.u = self._u1(q, qd, tau)
        return self.sigma

    def _replay(self, t: np.ndarray, terms: LogTerms) -> np.ndarray:
        return sliding_replay(t, terms.p, terms.u, self.T1, self.S1, self.T2, self.S2, self.eps)

    def _replay_many(self, ts: list[np.ndarray], terms: list[LogTerms]) -> list[np.ndarray]:
        return sliding_replay_many(
            ts,
            [tm.p for tm in terms],
            [tm.u for tm in terms],
            self.T1,
            self.S1,
            self.T2,
            self.S2,
            self.eps,
        )
