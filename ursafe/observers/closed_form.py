"""Closed-form models for tests and benchmarks: :class:`Pendulum1DoF` and
:class:`TwoLinkPlanar`, implementations of
:class:`~ursafe.observers.dynamics.DynamicsModel`."""

from __future__ import annotations

import numpy as np

from ursafe.errors import InputError
from ursafe.observers.dynamics import SingleFromBatch, as_batch

__all__ = ["Pendulum1DoF", "TwoLinkPlanar"]


class Pendulum1DoF:
    """A rigid pendulum on one revolute joint, in closed form.

    ``q = 0`` hangs straight down. With the centre of mass at distance ``l`` from the
    axis, mass ``m`` and inertia ``I`` about the centre of mass:

    .. math:: M = I + m l^2, \\quad C = 0, \\quad g(q) = m\\,g\\,l \\sin q,
              \\quad F(\\dot q) = f_v \\dot q.

    Parameters
    ----------
    m, l, I, g, fv : float
        Mass [kg], axis-to-COM distance [m], inertia about the COM [kg m^2],
        gravity [m/s^2], viscous friction [N m s/rad].
    """

    n = 1

    def __init__(
        self, m: float = 2.0, l: float = 0.5, I: float = 0.05, g: float = 9.81, fv: float = 0.1
    ) -> None:
        self.m, self.l, self.I, self.g, self.fv = map(float, (m, l, I, g, fv))
        if self.I + self.m * self.l**2 <= 0:
            raise InputError("Pendulum1DoF: the inertia I + m l^2 must be > 0")
        self.inertia = self.I + self.m * self.l**2

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, dtype=float).reshape(-1, 1)
        return np.full((q.shape[0], 1, 1), self.inertia)

    def momentum(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return self.inertia * np.asarray(qd, dtype=float).reshape(-1, 1)

    def coriolis(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return np.zeros((np.asarray(q).reshape(-1, 1).shape[0], 1))

    def coriolis_transpose(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return np.zeros((np.asarray(q).reshape(-1, 1).shape[0], 1))

    def gravity(self, q: np.ndarray) -> np.ndarray:
        return self.m * self.g * self.l * np.sin(np.asarray(q, dtype=float).reshape(-1, 1))

    def friction(self, qd: np.ndarray) -> np.ndarray:
        return self.fv * np.asarray(qd, dtype=float).reshape(-1, 1)

    def mass_matrix_1(self, q: np.ndarray) -> np.ndarray:
        return np.array([[self.inertia]])

    def momentum_1(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return self.inertia * np.asarray(qd, dtype=float).reshape(1)

    def coriolis_1(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return np.zeros(1)

    def coriolis_transpose_1(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return np.zeros(1)

    def gravity_1(self, q: np.ndarray) -> np.ndarray:
        return self.m * self.g * self.l * np.sin(np.asarray(q, dtype=float).reshape(1))

    def friction_1(self, qd: np.ndarray) -> np.ndarray:
        return self.fv * np.asarray(qd, dtype=float).reshape(1)

    def inverse_dynamics(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """Rigid-body torque :math:`M\\ddot q + g(q)` (no friction), shape like ``q``."""
        q = np.asarray(q, dtype=float)
        return self.inertia * np.asarray(qdd) + self.m * self.g * self.l * np.sin(q)

    def forward_dynamics(self, q: float, qd: float, tau: float, tau_ext: float = 0.0) -> float:
        """Acceleration from Eq. (1) with an external torque: :math:`\\ddot q`."""
        return (tau + tau_ext - self.m * self.g * self.l * np.sin(q) - self.fv * qd) / self.inertia


class TwoLinkPlanar(SingleFromBatch):
    """A planar two-link arm in a vertical plane, in closed form (tests of Eq. 37).

    Joint angles from the horizontal x axis, gravity along -y. Link ``i`` has mass
    ``m[i]``, length ``l[i]``, centre of mass at ``lc[i]`` along the link and
    inertia ``I[i]`` about it. With :math:`h = -m_2 l_1 l_{c2} \\sin q_2`:

    .. math::
        M = \\begin{bmatrix} a + 2b\\cos q_2 & c + b\\cos q_2 \\\\ c + b\\cos q_2 & c
            \\end{bmatrix},\\;
        C\\dot q = \\begin{bmatrix} h(2\\dot q_1\\dot q_2 + \\dot q_2^2) \\\\ -h\\dot q_1^2
            \\end{bmatrix},\\;
        C^T\\dot q = \\begin{bmatrix} 0 \\\\ h\\dot q_1(\\dot q_1 + \\dot q_2) \\end{bmatrix}

    with :math:`a = I_1 + I_2 + m_1 l_{c1}^2 + m_2(l_1^2 + l_{c2}^2)`,
    :math:`b = m_2 l_1 l_{c2}`, :math:`c = I_2 + m_2 l_{c2}^2`; viscous friction
    :math:`F = f_v\\dot q`.
    """

    n = 2

    def __init__(
        self,
        m: tuple[float, float] = (3.0, 2.0),
        l: tuple[float, float] = (0.6, 0.5),
        lc: tuple[float, float] = (0.3, 0.25),
        I: tuple[float, float] = (0.09, 0.04),
        g: float = 9.81,
        fv: tuple[float, float] = (0.2, 0.1),
    ) -> None:
        self.m = np.asarray(m, dtype=float)
        self.l = np.asarray(l, dtype=float)
        self.lc = np.asarray(lc, dtype=float)
        self.I = np.asarray(I, dtype=float)
        self.g = float(g)
        self.fv = np.asarray(fv, dtype=float)
        m1, m2 = self.m
        self._a = self.I.sum() + m1 * self.lc[0] ** 2 + m2 * (self.l[0] ** 2 + self.lc[1] ** 2)
        self._b = m2 * self.l[0] * self.lc[1]
        self._c = self.I[1] + m2 * self.lc[1] ** 2

    # batch ---------------------------------------------------------------------------
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        q = as_batch(q, 2, "q")
        c2 = np.cos(q[:, 1])
        M = np.empty((q.shape[0], 2, 2))
        M[:, 0, 0] = self._a + 2 * self._b * c2
        M[:, 0, 1] = M[:, 1, 0] = self._c + self._b * c2
        M[:, 1, 1] = self._c
        return M

    def _h(self, q: np.ndarray) -> np.ndarray:
        return -self._b * np.sin(q[:, 1])

    def coriolis(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        q, qd = as_batch(q, 2, "q"), as_batch(qd, 2, "qd")
        h = self._h(q)
        return np.stack([h * (2 * qd[:, 0] * qd[:, 1] + qd[:, 1] ** 2), -h * qd[:, 0] ** 2], axis=1)

    def coriolis_transpose(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        q, qd = as_batch(q, 2, "q"), as_batch(qd, 2, "qd")
        h = self._h(q)
        return np.stack([np.zeros_like(h), h * qd[:, 0] * (qd[:, 0] + qd[:, 1])], axis=1)

    def gravity(self, q: np.ndarray) -> np.ndarray:
        q = as_batch(q, 2, "q")
        m1, m2 = self.m
        c1, c12 = np.cos(q[:, 0]), np.cos(q[:, 0] + q[:, 1])
        g2 = m2 * self.lc[1] * self.g * c12
        g1 = (m1 * self.lc[0] + m2 * self.l[0]) * self.g * c1 + g2
        return np.stack([g1, g2], axis=1)

    def friction(self, qd: np.ndarray) -> np.ndarray:
        return as_batch(qd, 2, "qd") * self.fv

    # inverse / forward dynamics ------------------------------------------------------
    def inverse_dynamics(
        self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, gravity: bool = True
    ) -> np.ndarray:
        """Rigid-body torque :math:`M\\ddot q + C\\dot q (+ g)`, no friction.

        Accepts one sample (2,) or a batch (N, 2); returns the same shape.
        """
        single = np.ndim(q) == 1
        q, qd, qdd = (as_batch(x, 2, nm) for x, nm in ((q, "q"), (qd, "qd"), (qdd, "qdd")))
        tau = np.einsum("nij,nj->ni", self.mass_matrix(q), qdd) + self.coriolis(q, qd)
        if gravity:
            tau = tau + self.gravity(q)
        return tau[0] if single else tau

    def forward_dynamics(
        self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, tau_ext: np.ndarray | None = None
    ) -> np.ndarray:
        """:math:`\\ddot q = M^{-1}(\\tau + \\tau_{ext} - C\\dot q - g - F)` of one sample."""
        rhs = np.asarray(tau, dtype=float) - self.coriolis_1(q, qd) - self.gravity_1(q)
        rhs = rhs - self.friction_1(qd)
        if tau_ext is not None:
            rhs = rhs + tau_ext
        return np.linalg.solve(self.mass_matrix_1(q), rhs)
