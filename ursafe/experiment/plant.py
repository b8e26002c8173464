"""The closed-loop integration of the simulator's truth plant (paper Eq. 1 with the
friction of Eq. 3), used by :func:`ursafe.experiment.simulate.simulate`.

The decentralised PID with nominal feed-forward drives the plant at the integration
rate (zero-order hold); the plant is integrated by the semi-implicit Euler step (the
stiff friction linearised implicitly) or by classical RK4, sub-stepped when the
friction stiffness requires it (:func:`_rk4_substeps`); external forces act through
the Jacobian of their point, held over a step.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np
from scipy.linalg.lapack import dposv

from ursafe.errors import InputError
from ursafe.experiment.collisions import Collision
from ursafe.progress import eta

if TYPE_CHECKING:
    from ursafe.experiment.simulate import SimulationSettings
    from ursafe.model.robot import Robot

N = 6


def _rk4_substeps(robot: Robot, s: SimulationSettings, pi_true: np.ndarray, q_r: np.ndarray) -> int:
    """Sub-steps per control step keeping RK4 inside its stability region.

    The stiffest mode of joint i is about ``(kd + fv + fc / eps) / M_ii``;
    RK4 is stable for ``|lambda| dt < 2.78`` (2.5 used).
    """
    sample = q_r[:: max(1, len(q_r) // 200)]
    diag = np.diagonal(robot.mass_matrix(sample, pi_true), axis1=1, axis2=2).min(axis=0)
    lam = (
        np.asarray(s.kd)
        + np.asarray(s.viscous)
        + (np.asarray(s.coulomb) + np.asarray(s.stribeck_fs)) / s.friction_eps
    ) / diag
    return max(1, int(math.ceil(lam.max() / s.integration_rate / 2.5)))


#: the external forces' Jacobians at a step: (collision, J_p(q)^T) of each active one
_Jacobians = list[tuple[Collision, np.ndarray]]


class _TruthPlant:
    """The truth robot's dynamics (``pi_true``, the truth friction) and the external
    forces of ``collisions``, with one integration step of each integrator."""

    def __init__(
        self,
        robot: Robot,
        s: SimulationSettings,
        pi_true: np.ndarray,
        collisions: Sequence[Collision],
        dt: float,
    ) -> None:
        self.robot = robot
        self.collisions = collisions
        self.dt = dt
        self.sc = robot.scalar
        self.P = robot.params_tuple(pi_true)
        scale = np.asarray(s.friction_scale)
        fv, fc, f0 = (np.asarray(v) for v in (s.viscous, s.coulomb, s.offset))
        self.fv, self.fc, self.f0 = fv * scale, fc * scale, f0
        self.eps = s.friction_eps
        self.strib = s.friction == "stribeck"
        self.fs, self.vs = np.asarray(s.stribeck_fs) * scale, s.stribeck_vs
        self.zero = np.zeros(N)

    def solve(self, A: np.ndarray, b: np.ndarray, tk: float) -> np.ndarray:
        """``A^-1 b`` for the symmetric positive definite mass matrix (LAPACK dposv);
        InputError naming the step's time ``tk`` when it is not."""
        _, x, info = dposv(A, b)
        if info != 0:
            raise InputError(
                f"simulation diverged near t = {tk:.4f} s: the mass matrix is not "
                "positive definite (check the [simulation] gains and rates)"
            )
        return x

    def jacobians(self, qk: np.ndarray, tk: float) -> _Jacobians:
        """The Jacobians of the forces acting at (or next to) ``tk``."""
        dt = self.dt
        return [
            (c, self.robot.point_jacobian(qk, c.link, np.asarray(c.point)).T)
            for c in self.collisions
            if c.t - dt <= tk <= c.t_end + dt
        ]

    def ext_torque(self, jac: _Jacobians, tt: float) -> np.ndarray:
        """The joint torque of the forces at time ``tt`` through the Jacobians ``jac``."""
        out = self.zero
        for c, JT in jac:
            out = out + JT @ c.force_vector(tt)
        return out

    def accel(self, qq: np.ndarray, vv: np.ndarray, tau_in: np.ndarray, tk: float) -> np.ndarray:
        """The plant's acceleration at ``(qq, vv)`` under the joint torque ``tau_in``."""
        sc, P = self.sc, self.P
        ql = qq.tolist()
        M = sc.mass_matrix(ql, P)
        h = sc.coriolis(ql, vv.tolist(), P)
        g = sc.gravity(ql, P)
        e = np.exp(-((vv / self.vs) ** 2)) if self.strib else 0.0
        fr = self.fv * vv + (self.fc + self.fs * e) * np.tanh(vv / self.eps) + self.f0
        return self.solve(M, tau_in - h - g - fr, tk)

    def semi_implicit_step(
        self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, jac: _Jacobians, tk: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """One symplectic Euler step with the friction linearised implicitly."""
        sc, P, dt, eps = self.sc, self.P, self.dt, self.eps
        fv, fc, f0, fs, vs = self.fv, self.fc, self.f0, self.fs, self.vs
        ql = q.tolist()
        M = sc.mass_matrix(ql, P)
        h = sc.coriolis(ql, qd.tolist(), P)
        g = sc.gravity(ql, P)
        th = np.tanh(qd / eps)
        if self.strib:
            ex = np.exp(-((qd / vs) ** 2))
            lev = fc + fs * ex
            fr = fv * qd + lev * th + f0
            D = fv + (lev / eps) * (1.0 - th * th) - 2.0 * fs * ex * qd / vs**2 * th
            D = np.maximum(D, fv)  # the falling branch is treated explicitly
        else:
            fr = fv * qd + fc * th + f0
            D = fv + (fc / eps) * (1.0 - th * th)  # dF/dqd, treated implicitly
        rhs = tau - h - g - fr
        if jac:
            rhs = rhs + self.ext_torque(jac, tk)
        M[np.diag_indices(N)] += dt * D
        qd = qd + self.solve(M, dt * rhs, tk)
        q = q + dt * qd
        return q, qd

    def rk4_step(
        self,
        q: np.ndarray,
        qd: np.ndarray,
        tau: np.ndarray,
        jac: _Jacobians,
        tk: float,
        n_sub: int,
    ) -> tuple[np.ndarray, np.ndarray]:
        """One control step of ``n_sub`` classical Runge-Kutta sub-steps."""
        h_sub = self.dt / n_sub
        zero = self.zero
        for j in range(n_sub):
            t0 = tk + j * h_sub
            te0 = self.ext_torque(jac, t0) if jac else zero
            tem = self.ext_torque(jac, t0 + 0.5 * h_sub) if jac else zero
            te1 = self.ext_torque(jac, t0 + h_sub) if jac else zero
            a1 = self.accel(q, qd, tau + te0, tk)
            v2 = qd + 0.5 * h_sub * a1
            a2 = self.accel(q + 0.5 * h_sub * qd, v2, tau + tem, tk)
            v3 = qd + 0.5 * h_sub * a2
            a3 = self.accel(q + 0.5 * h_sub * v2, v3, tau + tem, tk)
            v4 = qd + h_sub * a3
            a4 = self.accel(q + h_sub * v3, v4, tau + te1, tk)
            q = q + (h_sub / 6.0) * (qd + 2 * v2 + 2 * v3 + v4)
            qd = qd + (h_sub / 6.0) * (a1 + 2 * a2 + 2 * a3 + a4)
        return q, qd


def _active_steps(t_grid: np.ndarray, collisions: Sequence[Collision], dt: float) -> np.ndarray:
    """The steps during which some external force acts (t_k in or next to a window)."""
    active = np.zeros(t_grid.size, dtype=bool)
    for c in collisions:
        active |= (t_grid >= c.t - dt) & (t_grid <= c.t_end + dt)
    return active


def _integrate(
    robot: Robot,
    s: SimulationSettings,
    pi_true: np.ndarray,
    t_grid: np.ndarray,
    q_r: np.ndarray,
    qd_r: np.ndarray,
    tau_ff: np.ndarray,
    collisions: Sequence[Collision],
    progress: Callable[[str], None] | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closed-loop integration; returns the plant state and motor torque at every step.

    ``progress`` gets a line about every 10 % of runs of 5 s or more.
    """
    n_steps = len(t_grid) - 1
    dt = 1.0 / s.integration_rate
    plant = _TruthPlant(robot, s, pi_true, collisions, dt)
    kp, kd, ki = (np.asarray(v) for v in (s.kp, s.kd, s.ki))
    Q = np.empty((n_steps + 1, N))
    QD = np.empty((n_steps + 1, N))
    TAU = np.empty((n_steps + 1, N))
    q = q_r[0].copy()
    qd = qd_r[0].copy()
    integ = np.zeros(N)
    active = _active_steps(t_grid, collisions, dt)
    rk4 = s.integrator == "rk4"
    n_sub = _rk4_substeps(robot, s, pi_true, q_r) if rk4 else 1
    report_every = max(1, n_steps // 10) if progress and n_steps * dt >= 5.0 else 0
    wall0 = time.perf_counter()
    for k in range(n_steps + 1):
        e = q_r[k] - q
        tau = tau_ff[k] + kp * e + kd * (qd_r[k] - qd) + ki * integ
        integ = integ + e * dt
        Q[k], QD[k], TAU[k] = q, qd, tau
        if k == n_steps:
            break
        tk = t_grid[k]
        jac = plant.jacobians(q, tk) if active[k] else []
        if not rk4:
            q, qd = plant.semi_implicit_step(q, qd, tau, jac, tk)
        else:
            q, qd = plant.rk4_step(q, qd, tau, jac, tk, n_sub)
        if k % 64 == 0 and not math.isfinite(q.sum() + qd.sum()):
            raise InputError(
                f"simulation diverged at t = {tk:.4f} s (check the [simulation] gains and rates)"
            )
        if report_every and (k + 1) % report_every == 0:
            assert progress is not None
            done = float(t_grid[k + 1] - t_grid[0])
            total = float(t_grid[-1] - t_grid[0])
            progress(
                f"simulate: {t_grid[k + 1]:.1f} / {t_grid[-1]:.1f} s simulated"
                f" ({eta(done, total, time.perf_counter() - wall0)})"
            )
    if not (np.all(np.isfinite(Q)) and np.all(np.isfinite(QD))):
        raise InputError("simulation diverged (check the [simulation] gains and rates)")
    return Q, QD, TAU
