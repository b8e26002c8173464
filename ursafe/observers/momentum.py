"""Momentum observer (De Luca and Mattone 2003; paper §2.2.2, Eq. 22-25, §3.1.2).

.. math::
    \\hat\\tau_d = L\\left\\{p - \\int_0^t \\left(\\tau + \\hat C^T\\dot q - \\hat g - \\hat F
    + \\hat\\tau_d\\right)d\\xi - p(0)\\right\\}, \\qquad p = \\hat M(q)\\dot q   \\qquad (25)

with a diagonal gain :math:`L = \\mathrm{diag}(L_1..L_n)` [1/s]: each joint is a
first-order low-pass filter of the true disturbance, :math:`\\dot{\\hat\\tau}_d =
L(\\tau_d - \\hat\\tau_d)`, whose step response is :math:`1 - e^{-L_i t}`.

Discretisation
--------------
The integral is the trapezoidal rule, solved exactly for the implicit
:math:`\\hat\\tau_{d,k}` it contains (the paper's §3.1.2 recommends the trapezoid);
the integrator state starts at :math:`p(0)` as the paper suggests, so that
:math:`\\hat\\tau_d = L(p - \\text{integral})` and :math:`\\hat\\tau_d(0) = 0`. With
:math:`u = \\tau + C^T\\dot q - g - F`, :math:`h = \\Delta t/2`:

.. math::
    \\hat\\tau_{d,k} = \\frac{L\\left(p_k - I_{k-1} - h(u_k + u_{k-1} + \\hat\\tau_{d,k-1})\\right)}
    {1 + hL}, \\qquad
    I_k = I_{k-1} + h(u_k + \\hat\\tau_{d,k} + u_{k-1} + \\hat\\tau_{d,k-1}).

This is the bilinear (Tustin) discretisation of :math:`L/(s+L)\\,(s p - u)`, so the
batch replay is the linear recurrence :math:`s_k = a_k s_{k-1} + c_k w_k` on
:math:`s = p - I` with :math:`a = (1-hL)/(1+hL)`, :math:`c = 1/(1+hL)`,
:math:`w_k = p_k - p_{k-1} - h(u_k + u_{k-1})` (a time-varying first-order filter
for jittering time stamps, solved by :func:`~ursafe.observers._recurrence.linear_recurrence`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ursafe.observers._recurrence import linear_recurrence, linear_recurrence_many
from ursafe.observers.base import LogTerms, Observer, vector_param
from ursafe.observers.dynamics import DynamicsModel

__all__ = ["MomentumObserver", "momentum_replay", "momentum_step"]


def momentum_step(
    integral: np.ndarray,
    u_prev: np.ndarray,
    tau_d_prev: np.ndarray,
    p: np.ndarray,
    u: np.ndarray,
    dt: float,
    L: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """One trapezoidal step of Eq. (25).

    Parameters
    ----------
    integral : (n,) integrator state :math:`p(0) + \\int_0^{t_{k-1}}(u + \\hat\\tau_d)`.
    u_prev, tau_d_prev : (n,) input and estimate at the previous sample.
    p, u : (n,) momentum and input :math:`\\tau + C^T\\dot q - g - F` now.
    dt : float, time step [s]. L : (n,) gains [1/s].

    Returns
    -------
    integral, tau_d_hat : (n,) new integrator state and estimate.
    """
    h = 0.5 * dt
    tau_d = L * (p - integral - h * (u + u_prev + tau_d_prev)) / (1.0 + h * L)
    integral = integral + h * (u + tau_d + u_prev + tau_d_prev)
    return integral, tau_d


def momentum_coefficients(
    t: np.ndarray, p: np.ndarray, u: np.ndarray, L: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The linear recurrence :math:`s_k = a_k s_{k-1} + b_k` of :func:`momentum_replay`.

    Returns
    -------
    a, b : (N, n) coefficients (row 0 unused); s0 : (n,) zeros. The estimate is
    :math:`L s`.
    """
    N, n = p.shape
    h = np.zeros((N, 1))
    h[1:, 0] = 0.5 * np.diff(t)
    hl = h * L
    c = 1.0 / (1.0 + hl)
    a = (1.0 - hl) * c
    w = np.zeros((N, n))
    w[1:] = (p[1:] - p[:-1]) - h[1:] * (u[1:] + u[:-1])
    return a, c * w, np.zeros(n)


def momentum_replay(t: np.ndarray, p: np.ndarray, u: np.ndarray, L: np.ndarray) -> np.ndarray:
    """Batch form of :func:`momentum_step` over a log (exact linear recurrence).

    Parameters
    ----------
    t : (N,) time [s]; p, u : (N, n) momentum and input; L : (n,) gains.

    Returns
    -------
    (N, n) estimates, row 0 = 0.
    """
    return linear_recurrence(*momentum_coefficients(t, p, u, L)) * L


class MomentumObserver(Observer):
    """Classical momentum observer, Eq. (25), diagonal gain, trapezoidal integration.

    Parameters
    ----------
    model : DynamicsModel
        The identified model.
    gain : float or array_like (n,)
        Diagonal of :math:`L` [1/s]: the cut-off of each joint's first-order response.

    Attributes
    ----------
    L : (n,) gains. integral : (n,) integrator state (initialised with p(0)).
    u : (n,) last input :math:`\\tau + C^T\\dot q - g - F`. tau_d_hat : (n,) last estimate.
    """

    name = "momentum"
    positive = frozenset({"gain"})
    equations = "Eq. 22-25"

    def __init__(self, model: DynamicsModel, gain: Any = 50.0) -> None:
        super().__init__(model)
        self.L = vector_param(gain, self.n, "momentum.gain", positive=True)
        self.integral = np.zeros(self.n)
        self.u = np.zeros(self.n)
        self.tau_d_hat = np.zeros(self.n)

    @property
    def params(self) -> dict[str, Any]:
        return {"gain": self.L.tolist()}

    def _init(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        self.integral = self._p1(q, qd)  # p(0): the paper's §3.1.2
        self.u = self._u1(q, qd, tau)
        self.tau_d_hat = np.zeros(self.n)
        return self.tau_d_hat

    def _step(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, dt: float) -> np.ndarray:
        p = self._p1(q, qd)
        u = self._u1(q, qd, tau)
        self.integral, self.tau_d_hat = momentum_step(
            self.integral, self.u, self.tau_d_hat, p, u, dt, self.L
        )
        self.u = u
        return self.tau_d_hat

    def _replay(self, t: np.ndarray, terms: LogTerms) -> np.ndarray:
        return momentum_replay(t, terms.p, terms.u, self.L)

    def _replay_many(self, ts: list[np.ndarray], terms: list[LogTerms]) -> list[np.ndarray]:
        co = [momentum_coefficients(t, tm.p, tm.u, self.L) for t, tm in zip(ts, terms, strict=True)]
        return [s * self.L for s in linear_recurrence_many(*map(list, zip(*co, strict=True)))]
