"""The objective and constraints of the excitation-trajectory design
(:func:`ursafe.trajectory.optimize.optimize_trajectory`): ``W_b`` and its condition
number on a time grid, ``log cond(W_b)`` or ``-log det`` with its gradient, and the
joint limits as linear inequalities on the Fourier coefficients."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from ursafe.trajectory.fourier import N_JOINTS, Trajectory, basis, midpoint_grid
from ursafe.trajectory.limits import LimitReport, Limits

#: A base regressor: (q, qd, qdd) each (n, 6) -> (n, 6, p).
Regressor = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]
#: Default spacing of the grid on which cond(W_b) is evaluated [s].
COND_DT = 0.1
_CHUNK = 16384
_H_Q = 1e-5
_H_QD = 1e-4
_H_QDD = 1.0


# --------------------------------------------------------------- W and cond
def _regress(regressor: Regressor, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
    n = q.shape[0]
    if n <= _CHUNK:
        return np.asarray(regressor(q, qd, qdd))
    parts = [regressor(q[i : i + _CHUNK], qd[i : i + _CHUNK], qdd[i : i + _CHUNK])
             for i in range(0, n, _CHUNK)]  # fmt: skip
    return np.concatenate(parts, axis=0)


def observation_matrix(regressor: Regressor, traj: Trajectory, t: np.ndarray) -> np.ndarray:
    """``W_b`` of Eq. (5): the base regressor at times ``t`` stacked (6 n, p), rows by sample."""
    q, qd, qdd = traj.evaluate(t)
    y = _regress(regressor, q, qd, qdd)
    return y.reshape(-1, y.shape[-1])


def condition_number(
    regressor: Regressor, traj: Trajectory, dt: float = COND_DT, t: np.ndarray | None = None
) -> float:
    """cond(W_b) of ``traj`` on the midpoint grid of spacing ``dt`` (or on times ``t``)."""
    tt = midpoint_grid(traj.period, dt) if t is None else np.asarray(t, dtype=float)
    return float(np.linalg.cond(observation_matrix(regressor, traj, tt)))


# ----------------------------------------------------------------- objective
#: one evaluation of the objective: (value, regressor, eigenvalues, eigenvectors of
#: W^T W, the states (q, qd, qdd), cond)
_Evaluation = tuple[
    float, np.ndarray, np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray, np.ndarray], float
]


class _Objective:
    """log cond(W_b) or -log det(W_bᵀW_b/rows) of x, with its gradient; caches the last x."""

    def __init__(self, regressor: Regressor, q0: np.ndarray, harmonics: int, period: float,
                 t: np.ndarray, kind: str) -> None:  # fmt: skip
        self.regressor = regressor
        self.q0 = np.asarray(q0, dtype=float)
        self.n2 = 2 * harmonics
        self.h = [basis(t, harmonics, period, m) for m in range(3)]  # (n, 2N) each
        self.nt = t.size
        self.kind = kind
        self._x: np.ndarray | None = None
        self._val: _Evaluation | None = None
        self._gx: np.ndarray | None = None
        self.n_eval = 0
        self.n_grad = 0

    def _states(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        xm = x.reshape(N_JOINTS, self.n2)
        return (self.q0 + self.h[0] @ xm.T, self.h[1] @ xm.T, self.h[2] @ xm.T)

    def _evaluate(self, x: np.ndarray) -> _Evaluation:
        if self._x is not None and np.array_equal(x, self._x):
            return self._val  # type: ignore[return-value]
        q, qd, qdd = self._states(x)
        y = _regress(self.regressor, q, qd, qdd)
        w = y.reshape(-1, y.shape[-1])
        m = w.T @ w
        lam, vec = np.linalg.eigh(m)
        lmax = lam[-1]
        lmin = max(lam[0], lmax * 1e-30, 1e-300)
        if self.kind == "cond":
            f = 0.5 * (math.log(lmax) - math.log(lmin))
        else:
            lam_c = np.maximum(lam, lmax * 1e-30) / w.shape[0]
            f = -float(np.sum(np.log(lam_c)))
        self.n_eval += 1
        self._x = x.copy()
        self._val = (f, y, lam, vec, (q, qd, qdd), math.sqrt(lmax / lmin))
        self._gx = None
        return self._val

    def value(self, x: np.ndarray) -> float:
        return self._evaluate(x)[0]

    def cond(self, x: np.ndarray) -> float:
        return self._evaluate(x)[5]

    def grad(self, x: np.ndarray) -> np.ndarray:
        f, y, lam, vec, (q, qd, qdd), _ = self._evaluate(x)
        if self._gx is not None:
            return self._gx
        n = self.nt
        # 31 perturbed copies of every sample: base, q±h (12), qd+σh, qd+2σh (12), qdd+h (6).
        sig = np.where(qd >= 0, 1.0, -1.0)
        qs, qds, qdds = [q], [qd], [qdd]
        eye = np.eye(N_JOINTS)
        for i in range(N_JOINTS):
            for s in (1.0, -1.0):
                qs.append(q + s * _H_Q * eye[i])
                qds.append(qd)
                qdds.append(qdd)
        for i in range(N_JOINTS):
            for s in (1.0, 2.0):
                qs.append(q)
                qds.append(qd + s * _H_QD * sig[:, i : i + 1] * eye[i])
                qdds.append(qdd)
        for i in range(N_JOINTS):
            qs.append(q)
            qds.append(qd)
            qdds.append(qdd + _H_QDD * eye[i])
        yp = _regress(self.regressor, np.vstack(qs[1:]), np.vstack(qds[1:]), np.vstack(qdds[1:]))
        k = len(qs) - 1
        if self.kind == "cond":
            v2 = vec[:, [0, -1]]  # (p, 2)
            lmin = max(lam[0], lam[-1] * 1e-30, 1e-300)
            u = y @ v2  # (n, 6, 2)
            c = np.einsum("knrv,nrv->knv", (yp @ v2).reshape(k, n, N_JOINTS, 2), u)
            c0 = np.einsum("nrv,nrv->nv", u, u)
            wgt = np.array([-0.5 / lmin, 0.5 / lam[-1]]) * 2.0  # dλ = 2 uᵀ dY v
            c = c @ wgt  # (k, n)
            c0 = c0 @ wgt
        else:
            lam_c = np.maximum(lam, lam[-1] * 1e-30)
            minv = (vec / lam_c) @ vec.T
            z = y @ minv  # (n, 6, p)
            c = -2.0 * np.einsum("knrp,nrp->kn", yp.reshape(k, n, N_JOINTS, -1), z)
            c0 = -2.0 * np.einsum("nrp,nrp->n", y, z)
        g = np.empty((3, n, N_JOINTS))
        for i in range(N_JOINTS):
            g[0, :, i] = (c[2 * i] - c[2 * i + 1]) / (2 * _H_Q)
            j = 12 + 2 * i
            g[1, :, i] = (-3.0 * c0 + 4.0 * c[j] - c[j + 1]) / (2 * _H_QD) * sig[:, i]
            g[2, :, i] = (c[24 + i] - c0) / _H_QDD
        gx = g[0].T @ self.h[0] + g[1].T @ self.h[1] + g[2].T @ self.h[2]  # (6, 2N)
        self.n_grad += 1
        self._gx = gx.reshape(-1)
        return self._gx


# --------------------------------------------------------------- constraints
class _Constraints:
    """Linear inequality constraints ``G x <= c`` on a set of times (block diagonal)."""

    def __init__(self, q0: np.ndarray, limits: Limits, harmonics: int, period: float,
                 t: np.ndarray) -> None:  # fmt: skip
        self.q0, self.limits, self.n, self.period = q0, limits, harmonics, period
        self.set_times(t)

    def set_times(self, t: np.ndarray) -> None:
        self.t = np.unique(np.asarray(t, dtype=float))
        h = [basis(self.t, self.n, self.period, m) for m in range(3)]
        blk = np.vstack([h[0], -h[0], h[1], -h[1], h[2], -h[2]])  # (6 nc, 2N)
        nc, n2 = self.t.size, 2 * self.n
        lim = self.limits
        g = np.zeros((N_JOINTS, 6 * nc, N_JOINTS, n2))
        c = np.empty((N_JOINTS, 6 * nc))
        for i in range(N_JOINTS):
            g[i, :, i, :] = blk
            c[i] = np.repeat(
                [lim.q_max[i] - self.q0[i], self.q0[i] - lim.q_min[i],
                 lim.qd_max[i], lim.qd_max[i], lim.qdd_max[i], lim.qdd_max[i]], nc,
            )  # fmt: skip
        self.g = g.reshape(N_JOINTS * 6 * nc, N_JOINTS * n2)
        self.c = c.reshape(-1)

    def scipy(self) -> dict[str, Any]:
        g, c = self.g, self.c
        return {"type": "ineq", "fun": lambda x: c - g @ x, "jac": lambda x: -g}

    def fill_ratio(self, x: np.ndarray) -> float:
        """max over constraints of (G x)/c: the factor by which x must shrink to be feasible."""
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.where(self.c > 0, (self.g @ x) / self.c, np.where(self.g @ x > 0, np.inf, 0))
        return float(np.max(r))


def _exact_scale(report: LimitReport, q0: np.ndarray) -> float:
    """Largest factor s <= 1 with the scaled trajectory q0 + s (q - q0) inside the limits."""
    lim = report.limits
    r = [np.max(report.qd_ratio), np.max(report.qdd_ratio)]
    with np.errstate(divide="ignore", invalid="ignore"):
        up = np.where(report.q_hi > q0, (report.q_hi - q0) / (lim.q_max - q0), 0.0)
        lo = np.where(report.q_lo < q0, (q0 - report.q_lo) / (q0 - lim.q_min), 0.0)
    r += [
        float(np.max(np.nan_to_num(up, nan=np.inf))),
        float(np.max(np.nan_to_num(lo, nan=np.inf))),
    ]
    worst = max(r)
    return 1.0 if worst <= 1.0 else 1.0 / worst


def _random_start(rng: np.random.Generator, harmonics: int, cons: _Constraints,
                  fill: float) -> np.ndarray:  # fmt: skip
    k = np.arange(1, harmonics + 1)
    x = rng.standard_normal((N_JOINTS, 2, harmonics)) / np.sqrt(k)
    x = x.reshape(-1)
    ratio = cons.fill_ratio(x)
    return x * (fill / ratio)
