"""Filtered-dynamics observer (Van Damme et al. 2011; paper §2.2.4, Eq. 31-35, §3.1.5).

Both sides of Eq. (13) filtered by :math:`F(s) = \\omega/(s + \\omega)` (Eq. 31)
remove the acceleration:

.. math::
    f * \\hat\\tau_d = \\dot f * p + \\omega p
    + f * \\{\\hat F(\\dot q) + \\hat g(q) - \\hat C^T\\dot q - \\tau\\}     \\qquad (35)

with :math:`\\dot f` the impulse response of :math:`F_2(s) = -\\omega^2/(s + \\omega)`
(Eq. 34). One parameter: the cut-off :math:`\\omega` [rad/s].

Discretisation
--------------
Both filters are first-order IIR filters :math:`y_i = k_1 y_{i-1} + k_2(x_i + x_{i-1})`
from the bilinear (Tustin) transform with :math:`a = \\omega\\Delta t/2` (recomputed
every step for jittering time stamps): :math:`k_1 = (1-a)/(1+a)`, and
:math:`k_2 = a/(1+a)` for :math:`F`, :math:`k_2 = -\\omega a/(1+a)` for :math:`F_2`.
Without pre-warping, the two discrete filters keep the identity
:math:`F_2 = sF - \\omega` of the continuous ones, and the observer is exactly the
recurrence :math:`\\hat\\tau_{d,k} = k_1\\hat\\tau_{d,k-1} + \\frac{\\omega}{1+a}
(p_k - p_{k-1} - \\tfrac{\\Delta t}{2}(u_k + u_{k-1}))` of the trapezoidal momentum
observer with :math:`L = \\omega` on every joint (the equivalence the paper cites);
the batch replay solves that recurrence.

Initialisation (§3.1.5): :math:`F` starts in steady state at
:math:`x_0 = \\hat g - \\hat C^T\\dot q - \\tau` (+ friction, as in Eq. 35) and
:math:`F_2` at :math:`p(0)`, so :math:`\\hat\\tau_d(0) = x_0`: the quasi-static
disturbance, exact when the robot starts at rest. (The momentum observer starts at 0
instead; the two differ by :math:`x_0\\prod k_1`, which decays like
:math:`e^{-\\omega t}`.)
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ursafe.observers._recurrence import linear_recurrence, linear_recurrence_many
from ursafe.observers.base import LogTerms, Observer, scalar_param
from ursafe.observers.dynamics import DynamicsModel

__all__ = ["FilteredDynamicsObserver", "bilinear_coefficients", "filtered_replay", "filtered_step"]


def bilinear_coefficients(
    omega: float | np.ndarray, dt: float | np.ndarray
) -> tuple[Any, Any, Any]:
    """Tustin coefficients of :math:`F` and :math:`F_2`: ``(k1, k2_F, k2_F2)``."""
    a = 0.5 * omega * dt
    k1 = (1.0 - a) / (1.0 + a)
    k2 = a / (1.0 + a)
    return k1, k2, -omega * k2


def filtered_step(
    x1: np.ndarray,
    y1: np.ndarray,
    x2: np.ndarray,
    y2: np.ndarray,
    x: np.ndarray,
    p: np.ndarray,
    omega: float | np.ndarray,
    dt: float,
) -> tuple[np.ndarray, np.ndarray]:
    """One step of Eq. (35): the two filters and the estimate.

    Parameters
    ----------
    x1, y1 : previous input and output of :math:`F` (input :math:`F + g - C^T\\dot q - \\tau`).
    x2, y2 : previous input (momentum) and output of :math:`F_2`.
    x, p : new filter inputs. omega : cut-off [rad/s]. dt : time step [s].

    Returns
    -------
    y1, y2 : new filter outputs (the new inputs become ``x1``, ``x2``).
    """
    k1, k2, k2f2 = bilinear_coefficients(omega, dt)
    y1 = k1 * y1 + k2 * (x + x1)
    y2 = k1 * y2 + k2f2 * (p + x2)
    return y1, y2


def filtered_coefficients(
    t: np.ndarray, p: np.ndarray, u: np.ndarray, omega: float | np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The linear recurrence :math:`x_k = a_k x_{k-1} + b_k` of :func:`filtered_replay`:
    ``a, b`` (N, n) (row 0 unused) and ``x0`` (n,); the estimate is ``x``."""
    N, n = p.shape
    dt = np.zeros((N, 1))
    dt[1:, 0] = np.diff(t)
    a = 0.5 * omega * dt
    k1 = np.broadcast_to((1.0 - a) / (1.0 + a), (N, n))
    w = np.zeros((N, n))
    w[1:] = (omega / (1.0 + a[1:])) * ((p[1:] - p[:-1]) - 0.5 * dt[1:] * (u[1:] + u[:-1]))
    return k1, w, -u[0]


def filtered_replay(
    t: np.ndarray, p: np.ndarray, u: np.ndarray, omega: float | np.ndarray
) -> np.ndarray:
    """Batch form of the filtered-dynamics observer (equivalent recurrence), (N, n)."""
    return linear_recurrence(*filtered_coefficients(t, p, u, omega))


class FilteredDynamicsObserver(Observer):
    """Filtered-dynamics observer, Eq. (35), bilinear first-order filters, one cut-off.

    Parameters
    ----------
    model : DynamicsModel
        The identified model.
    cutoff : float
        :math:`\\omega` [rad/s] of :math:`F(s) = \\omega/(s+\\omega)`.

    Attributes
    ----------
    omega : cut-off. x1, y1 : state of :math:`F`. x2, y2 : state of :math:`F_2`.
    tau_d_hat : last estimate.
    """

    name = "filtered"
    positive = frozenset({"cutoff"})
    equations = "Eq. 31-35"

    def __init__(self, model: DynamicsModel, cutoff: float = 20.0) -> None:
        super().__init__(model)
        self.omega = scalar_param(cutoff, "filtered.cutoff", positive=True)
        z = np.zeros(self.n)
        self.x1, self.y1, self.x2, self.y2, self.tau_d_hat = z, z, z, z, z

    @property
    def params(self) -> dict[str, Any]:
        return {"cutoff": self.omega}

    def _init(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        p = self._p1(q, qd)
        x = -self._u1(q, qd, tau)  # F + g - C^T qd - tau
        self.x1, self.y1 = x, x.copy()  # F in steady state
        self.x2, self.y2 = p, -self.omega * p  # F2 in steady state (DC gain -omega)
        self.tau_d_hat = self.y2 + self.omega * p + self.y1
        return self.tau_d_hat

    def _step(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, dt: float) -> np.ndarray:
        p = self._p1(q, qd)
        x = -self._u1(q, qd, tau)
        self.y1, self.y2 = filtered_step(self.x1, self.y1, self.x2, self.y2, x, p, self.omega, dt)
        self.x1, self.x2 = x, p
        self.tau_d_hat = self.y2 + self.omega * p + self.y1
        return self.tau_d_hat

    def _replay(self, t: np.ndarray, terms: LogTerms) -> np.ndarray:
        return filtered_replay(t, terms.p, terms.u, self.omega)

    def _replay_many(self, ts: list[np.ndarray], terms: list[LogTerms]) -> list[np.ndarray]:
        co = [
            filtered_coefficients(t, tm.p, tm.u, self.omega)
            for t, tm in zip(ts, terms, strict=True)
        ]
        return linear_recurrence_many(*map(list, zip(*co, strict=True)))
