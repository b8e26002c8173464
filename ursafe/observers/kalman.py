"""Kalman-filter momentum observer (Hu and Xiong 2017; paper §2.2.2, Eq. 26-28, §3.1.4).

The momentum dynamics :math:`\\dot p = u + \\tau_d` (Eq. 26, :math:`u = \\tau + C^T\\dot q
- g - F`) extended by a disturbance model :math:`\\dot\\omega = G\\omega`,
:math:`\\tau_d = F\\omega` (Eq. 27) with :math:`G = 0`, :math:`F = I` -- the disturbance
as a **random walk** -- gives the linear system (Eq. 28)

.. math::
    \\dot\\zeta = \\begin{bmatrix} 0 & I \\\\ 0 & 0\\end{bmatrix}\\zeta
    + \\begin{bmatrix} I \\\\ 0\\end{bmatrix} u + w, \\qquad
    y = [I\\; 0]\\zeta + v, \\qquad \\zeta = [p^T\\; \\tau_d^T]^T,

with white process noise of intensity :math:`Q = \\mathrm{diag}(Q_p, Q_\\tau)` and a
measurement (the momentum :math:`M\\dot q` computed from measured velocities) of
covariance :math:`R_p = \\hat M R_{\\dot q}\\hat M^T` (§3.3.2), time-varying with ``q``.

Discretisation (§3.1.4)
-----------------------
The time stamps jitter, so the discrete model is recomputed every step from the
matrix exponential (Van Loan's method for the noise). Because :math:`A^2 = 0` the
exponential series ends after the linear term and is exact:

.. math::
    \\Phi = e^{A\\Delta t} = \\begin{bmatrix} I & \\Delta t I \\\\ 0 & I\\end{bmatrix},\\quad
    Q_d = \\begin{bmatrix} Q_p\\Delta t + Q_\\tau\\Delta t^3/3 & Q_\\tau\\Delta t^2/2 \\\\
                          Q_\\tau\\Delta t^2/2 & Q_\\tau\\Delta t \\end{bmatrix},

and the input enters with a first-order hold, :math:`\\int_0^{\\Delta t} e^{As}B\\,u\\,ds
= [\\tfrac{\\Delta t}{2}(u_{k-1} + u_k);\\, 0]` (also exact here). Initialisation:
:math:`\\hat\\zeta_0 = [p(0); 0]`, :math:`P_0 = \\mathrm{diag}(R_p(0), P_{0,\\tau})`.

Batch replay: the covariance recursion (Riccati) does not depend on the measurements;
it runs for whole logs at once, cut into segments advanced together
(:func:`~ursafe.observers.riccati.kalman_gains`), storing the gains; the state then
follows the linear recurrence
:math:`\\hat\\zeta_k = (I - K_kH)(\\Phi_k\\hat\\zeta_{k-1} + \\Gamma_k\\bar u_k) + K_k y_k`,
solved in chunks by :func:`kalman_states`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ursafe.observers._recurrence import _time_major, spd_solve
from ursafe.observers.base import LogTerms, Observer, vector_param
from ursafe.observers.dynamics import DynamicsModel
from ursafe.observers.riccati import kalman_gains

__all__ = [
    "KalmanObserver",
    "kalman_discretise",
    "kalman_replay",
    "kalman_replay_many",
    "kalman_states",
    "kalman_step",
]


def kalman_discretise(
    dt: float | np.ndarray, Q_p: np.ndarray, Q_tau: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Exact discretisation of Eq. (28) with a random-walk disturbance.

    Parameters
    ----------
    dt : float or (N,) time steps [s]. Q_p, Q_tau : (n,) noise intensities.

    Returns
    -------
    Phi, Qd : (2n, 2n) or (N, 2n, 2n) transition and process-noise covariance.
    """
    n = Q_p.shape[0]
    d = np.atleast_1d(np.asarray(dt, dtype=float))
    N = d.shape[0]
    i = np.arange(n)
    Phi = np.zeros((N, 2 * n, 2 * n))
    Phi[:, np.arange(2 * n), np.arange(2 * n)] = 1.0
    Phi[:, i, n + i] = d[:, None]
    Qd = np.zeros((N, 2 * n, 2 * n))
    dd = d[:, None]
    Qd[:, i, i] = Q_p * dd + Q_tau * dd**3 / 3.0
    Qd[:, i, n + i] = Qd[:, n + i, i] = Q_tau * dd**2 / 2.0
    Qd[:, n + i, n + i] = Q_tau * dd
    if np.ndim(dt) == 0:
        return Phi[0], Qd[0]
    return Phi, Qd


def kalman_step(
    x: np.ndarray,
    P: np.ndarray,
    u_bar: np.ndarray,
    y: np.ndarray,
    R: np.ndarray,
    Phi: np.ndarray,
    Qd: np.ndarray,
    dt: float,
) -> tuple[np.ndarray, np.ndarray]:
    """One predict/update step of the discrete Kalman filter of Eq. (28).

    Parameters
    ----------
    x : (2n,) state :math:`[\\hat p; \\hat\\tau_d]`. P : (2n, 2n) covariance.
    u_bar : (n,) mean input over the step. y : (n,) measured momentum.
    R : (n, n) measurement covariance. Phi, Qd : discrete model. dt : step [s].

    Returns
    -------
    x, P : the updated state and covariance.
    """
    n = y.shape[0]
    Pp = np.dot(np.dot(Phi, P), Phi.T)
    Pp += Qd
    S = Pp[:n, :n] + R
    Kt = spd_solve(S, Pp[:n])  # K^T = S^-1 P[:n, :]  (n, 2n)
    P = Pp - np.dot(Kt.T, Pp[:n])
    P += P.T  # keep P symmetric: the conventional update is unstable in its asymmetric part
    P *= 0.5
    xp = np.dot(Phi, x)
    xp[:n] += dt * u_bar
    x = xp + np.dot(Kt.T, y - xp[:n])
    return x, P


def kalman_replay(
    t: np.ndarray,
    M: np.ndarray,
    p: np.ndarray,
    u: np.ndarray,
    Q_p: np.ndarray,
    Q_tau: np.ndarray,
    R_qd: np.ndarray,
    P0_tau: np.ndarray,
) -> np.ndarray:
    """Batch Kalman observer over a log: :math:`\\hat\\tau_d`, (N, n), row 0 = 0."""
    return kalman_replay_many([t], [M], [p], [u], Q_p, Q_tau, R_qd, P0_tau)[0]


def kalman_replay_many(
    ts: Sequence[np.ndarray],
    Ms: Sequence[np.ndarray],
    ps: Sequence[np.ndarray],
    us: Sequence[np.ndarray],
    Q_p: np.ndarray,
    Q_tau: np.ndarray,
    R_qd: np.ndarray,
    P0_tau: np.ndarray,
    segment: int | None = None,
) -> list[np.ndarray]:
    """:func:`kalman_replay` of several logs at once (one covariance recursion for all).

    The covariance recursions of all logs run together, cut into segments
    (:func:`~ursafe.observers.riccati.kalman_gains`); the state of each log then
    follows its linear recurrence (:func:`kalman_states`).

    Returns
    -------
    list of (N_i, n) estimates, row 0 = 0.
    """
    n = Q_p.shape[0]
    m = 2 * n
    Rs, P0s, dts = [], [], []
    for t, M in zip(ts, Ms, strict=True):
        R = (M * R_qd) @ M.transpose(0, 2, 1)  # M diag(R_qd) M^T
        P0 = np.zeros((m, m))
        P0[:n, :n] = R[0]
        P0[n:, n:] = np.diag(P0_tau)
        Rs.append(R[1:])
        P0s.append(P0)
        dts.append(np.diff(t))
    gains, _ = kalman_gains(dts, Rs, P0s, Q_p, Q_tau, segment=segment)
    outs = []
    for dt, G, p, u in zip(dts, gains, ps, us, strict=True):
        x0 = np.zeros(m)
        x0[:n] = p[0]
        hu = 0.5 * (u[1:] + u[:-1]) * dt[:, None]  # the first-order hold of u, times dt
        outs.append(kalman_states(G, dt, hu, p[1:], x0))
    return outs


#: Steps of one block of :func:`kalman_states` (bounds its memory, about 1.5 kB a step).
STATE_BLOCK = 1 << 14


def kalman_states(
    G: np.ndarray, dt: np.ndarray, hu: np.ndarray, y: np.ndarray, x0: np.ndarray
) -> np.ndarray:
    """The state of the Kalman observer over a log, its gains known: :math:`\\hat\\tau_d`.

    The update of :func:`kalman_step`, :math:`\\hat\\zeta_k = (I - K_kH)(\\Phi_k
    \\hat\\zeta_{k-1} + \\Gamma_k\\bar u_k) + K_k y_k`, is the linear recurrence
    :math:`\\hat\\zeta_k = F_k\\hat\\zeta_{k-1} + b_k` with :math:`F_k = (I - K_kH)\\Phi_k`
    and :math:`b_k = [\\Delta t_k\\bar u_k; 0] + K_k(y_k - \\Delta t_k\\bar u_k)`. It
    is solved in chunks as :func:`~ursafe.observers._recurrence.linear_recurrence`
    does (all chunks at once from zero with their transition products, then the chunk
    starts in sequence), with the structure of :math:`F_k`: :math:`\\Phi_k X` adds
    :math:`\\Delta t_k` times the lower block rows of ``X`` to the upper ones and
    :math:`(I - K_kH)X = X - K_kX_{1:n}`, one product of (2n, n) by (n, 2n+1) per step,
    the local solution riding along as the last column of the transition product.

    Parameters
    ----------
    G : (K, n, 2n) gains :math:`K_k^T` of the steps 1..K. dt : (K,) time steps [s].
    hu : (K, n) :math:`\\Delta t_k\\bar u_k`. y : (K, n) measured momenta of samples
    1..K. x0 : (2n,) initial state :math:`[p(0); 0]`.

    Returns
    -------
    (K + 1, n) :math:`\\hat\\tau_d`, row 0 from ``x0``.
    """
    K, n, m = G.shape
    out = np.empty((K + 1, n))
    x = np.asarray(x0, dtype=float).copy()
    out[0] = x[n:]
    if K == 0:
        return out
    b = np.matmul((y - hu)[:, None, :], G)[:, 0, :]  # K_k (y_k - dt u_k)
    b[:, :n] += hu
    for k0 in range(0, K, STATE_BLOCK):
        k1 = min(K, k0 + STATE_BLOCK)
        x = _state_block(G[k0:k1], dt[k0:k1], b[k0:k1], x, out[k0 + 1 : k1 + 1])
    return out


def _state_block(
    G: np.ndarray, dt: np.ndarray, b: np.ndarray, x0: np.ndarray, out: np.ndarray
) -> np.ndarray:
    """:func:`kalman_states` over ``steps`` steps from ``x0``: :math:`\\hat\\tau_d` of the
    steps into ``out`` (steps, n); returns the last state."""
    steps, n, m = G.shape
    L = max(8, int(np.sqrt(steps)))
    C = -(-steps // L)
    # padded steps (dt = 0, G = 0, b = 0) leave the state as it is
    Gt = _time_major(G, C, L, 0.0)  # (L, C, n, m): K_k^T
    H = _time_major(dt, C, L, 0.0)[..., None, None]
    Bv = _time_major(b, C, L, 0.0)
    # per chunk [transition product | local solution from zero], (C, m, m + 1)
    X = np.zeros((C, m, m + 1))
    X[:, np.arange(m), np.arange(m)] = 1.0
    top, bot, last = X[:, :n], X[:, n:], X[:, :, m]
    rows, KX = np.empty((C, n, m + 1)), np.empty((C, m, m + 1))
    low = np.empty((L, C, n, m + 1))  # the lower rows (tau_d) at every step
    add, mul = np.add, np.multiply
    for k in range(L):
        mul(bot, H[k], out=rows)  # Phi X
        add(top, rows, out=top)
        np.matmul(Gt[k].transpose(0, 2, 1), top, out=KX)  # (I - K H) Phi X
        np.subtract(X, KX, out=X)
        add(last, Bv[k], out=last)
        low[k] = bot
    # the chunk starts in sequence
    xs = np.empty((C, m))
    x = np.asarray(x0, dtype=float)
    for c in range(C):
        xs[c] = x
        x = X[c, :, :m] @ x + X[c, :, m]
    tau = np.matmul(low[..., :m], xs[None, :, :, None])[..., 0]
    tau += low[..., m]
    out[:] = tau.transpose(1, 0, 2).reshape(C * L, n)[:steps]
    return x


class KalmanObserver(Observer):
    """Kalman-filter momentum observer, Eq. (26-28), random-walk disturbance.

    Parameters
    ----------
    model : DynamicsModel
        The identified model.
    Q_p : float or array_like (n,)
        Process-noise intensity of the momentum [(N m)^2 s]: the unmodelled
        dynamics :math:`Q_{\\tau_{um}}` (§3.3.2).
    Q_tau : float or array_like (n,)
        Intensity of the disturbance random walk [(N m)^2 / s]: the one tuning knob
        (larger = faster and noisier).
    R_qd : float or array_like (n,)
        Variance of the velocity measurement [(rad/s)^2]; :math:`R_p = MR_{\\dot q}M^T`.
    P0_tau : float or array_like (n,)
        Initial variance of the disturbance estimate [(N m)^2].

    Attributes
    ----------
    x : (2n,) state :math:`[\\hat p; \\hat\\tau_d]`. P : (2n, 2n) covariance.
    u : last input (for the first-order hold). tau_d_hat : last estimate.
    """

    name = "kalman"
    positive = frozenset({"Q_p", "Q_tau", "R_qd", "P0_tau"})
    equations = "Eq. 26-28"
    terms_used = ("M", "p", "u")

    def __init__(
        self,
        model: DynamicsModel,
        Q_p: Any = 0.01,
        Q_tau: Any = 100.0,
        R_qd: Any = 1e-4,
        P0_tau: Any = 1.0,
    ) -> None:
        super().__init__(model)
        n = self.n
        self.Q_p = vector_param(Q_p, n, "kalman.Q_p", nonneg=True)
        self.Q_tau = vector_param(Q_tau, n, "kalman.Q_tau", positive=True)
        self.R_qd = vector_param(R_qd, n, "kalman.R_qd", positive=True)
        self.P0_tau = vector_param(P0_tau, n, "kalman.P0_tau", nonneg=True)
        self.x = np.zeros(2 * n)
        self.P = np.zeros((2 * n, 2 * n))
        self.u = np.zeros(n)

    @property
    def params(self) -> dict[str, Any]:
        return {
            "Q_p": self.Q_p.tolist(),
            "Q_tau": self.Q_tau.tolist(),
            "R_qd": self.R_qd.tolist(),
            "P0_tau": self.P0_tau.tolist(),
        }

    @property
    def tau_d_hat(self) -> np.ndarray:
        return self.x[self.n :]

    def _R(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        M = np.asarray(self.model.mass_matrix_1(q), dtype=float)
        return (M * self.R_qd) @ M.T, M

    def _init(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        n = self.n
        R, M = self._R(q)
        self.x = np.zeros(2 * n)
        self.x[:n] = M @ qd
        self.P = np.zeros((2 * n, 2 * n))
        self.P[:n, :n] = R
        self.P[n:, n:] = np.diag(self.P0_tau)
        self.u = self._u1(q, qd, tau)
        return self.x[n:]

    def _step(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, dt: float) -> np.ndarray:
        R, M = self._R(q)
        u = self._u1(q, qd, tau)
        Phi, Qd = kalman_discretise(dt, self.Q_p, self.Q_tau)
        self.x, self.P = kalman_step(self.x, self.P, 0.5 * (self.u + u), M @ qd, R, Phi, Qd, dt)
        self.u = u
        return self.x[self.n :]

    def _replay(self, t: np.ndarray, terms: LogTerms) -> np.ndarray:
        return kalman_replay(
            t, terms.M, terms.p, terms.u, self.Q_p, self.Q_tau, self.R_qd, self.P0_tau
        )

    def _replay_many(self, ts: list[np.ndarray], terms: list[LogTerms]) -> list[np.ndarray]:
        return kalman_replay_many(
            ts,
            [tm.M for tm in terms],
            [tm.p for tm in terms],
            [tm.u for tm in terms],
            self.Q_p,
            self.Q_tau,
            self.R_qd,
            self.P0_tau,
        )
