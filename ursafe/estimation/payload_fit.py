"""The least-squares fit of the payload's ten parameters behind
:func:`ursafe.estimation.payload_check.check_payload`.

The residual torque of the unloaded model, :math:`\\tau_m - \\hat\\tau_0`, is regressed
on the last link's ten rigid-body columns (:func:`payload_system`), weighted per joint
and with cluster-robust covariances (:func:`fit_payload`); a motion that does not excite
the inertia gives a point mass. The conversions between the ten parameters and the
mass, centre of mass and inertia of the payload are here too.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ursafe.errors import ExcitationError, InputError
from ursafe.model.symbolic import PARAMS_PER_LINK

if TYPE_CHECKING:
    from ursafe.estimation.model_file import IdentifiedModel
    from ursafe.model.robot import Robot
    from ursafe.processing.filtering import Signals

# --------------------------------------------------------------------------- conversion


def _tool(robot: Robot) -> tuple[np.ndarray, np.ndarray]:
    """The tool flange's rotation and offset in the last link (identity without them)."""
    chain = getattr(robot, "chain", None)
    R = getattr(chain, "tool_R", None)
    p = getattr(chain, "tool_p", None)
    return (
        np.eye(3) if R is None else np.asarray(R, dtype=float),
        np.zeros(3) if p is None else np.asarray(p, dtype=float),
    )


def payload_from_params(
    x: np.ndarray, tool_R: np.ndarray | None = None, tool_p: np.ndarray | None = None
) -> tuple[float, np.ndarray, np.ndarray]:
    """Ten last-link parameters -> (mass, centre of mass in tool0, inertia about it in
    tool0 axes): the inverse of :func:`ursafe.model.payload_params` (mass > 0)."""
    x = np.asarray(x, dtype=float)
    R = np.eye(3) if tool_R is None else np.asarray(tool_R, dtype=float)
    p = np.zeros(3) if tool_p is None else np.asarray(tool_p, dtype=float)
    m = float(x[9])
    h = x[6:9]
    c_link = h / m
    Io = np.array([[x[0], x[1], x[2]], [x[1], x[3], x[4]], [x[2], x[4], x[5]]])
    Ic = Io - m * (c_link @ c_link * np.eye(3) - np.outer(c_link, c_link))
    return m, R.T @ (c_link - p), R.T @ Ic @ R


def _jacobian(f: Callable[[np.ndarray], np.ndarray], x: np.ndarray) -> np.ndarray:
    """Central-difference Jacobian of ``f`` at ``x``."""
    f0 = np.asarray(f(x))
    J = np.empty((f0.size, x.size))
    for k in range(x.size):
        step = 1e-6 * max(1.0, abs(x[k]))
        e = np.zeros_like(x)
        e[k] = step
        J[:, k] = (np.asarray(f(x + e)) - np.asarray(f(x - e))).ravel() / (2 * step)
    return J


# --------------------------------------------------------------------------- statistics


def _robust_cov(A: np.ndarray, res: np.ndarray, cid: np.ndarray) -> np.ndarray:
    """Cluster-robust (sandwich) covariance of the least-squares solution of ``A x = y``:
    :math:`(A^TA)^{-1}(\\sum_c A_c^T r_c r_c^T A_c)(A^TA)^{-1}` with the small-sample
    factor :math:`\\frac{G}{G-1}\\frac{m-1}{m-p}` (G clusters, m rows, p unknowns)."""
    m, k = A.shape
    G = int(cid.max()) + 1
    XtXi = np.linalg.pinv(A.T @ A)
    S = np.zeros((G, k))
    np.add.at(S, cid, A * res[:, None])
    meat = S.T @ S
    cov = XtXi @ meat @ XtXi * (G / max(G - 1, 1)) * ((m - 1) / max(m - k, 1))
    iid = XtXi * float(res @ res) / max(m - k, 1)
    # never below the iid estimate (a handful of clusters can understate it)
    d = np.sqrt(np.maximum(np.diag(iid), 0) / np.maximum(np.diag(cov), 1e-300))
    scale = np.maximum(d, 1.0)
    return cov * np.outer(scale, scale)


def _scaled_cond(A: np.ndarray) -> float:
    norms = np.linalg.norm(A, axis=0)
    if np.any(norms <= 0):
        return float("inf")
    s = np.linalg.svd(A / norms, compute_uv=False)
    return float(s[0] / s[-1]) if s[-1] > 0 else float("inf")


#: column-scaled condition number beyond which a set of columns counts as rank-deficient
MAX_COND = 1e6


# --------------------------------------------------------------------------- the fit


@dataclass
class PayloadSystem:
    """The regression of the payload's ten parameters on one processed log.

    ``r`` (N, n) is the residual torque of the unloaded model, ``A`` (n N, 10) the last
    link's filtered regressor columns and ``y`` (n N,) the residual, both rows
    joint-major; ``cid`` is every row's cluster (a time block of ``block`` s);
    ``cond`` and ``cond_mass_com`` are the column-scaled condition numbers of the ten
    columns and of the mass and first-moment columns.
    """

    r: np.ndarray
    A: np.ndarray
    y: np.ndarray
    cid: np.ndarray
    n: int
    N: int
    duration: float
    block: float
    cond: float
    cond_mass_com: float


def payload_system(
    model: IdentifiedModel,
    robot: Robot,
    sig: Signals,
    where: str,
    min_duration: float,
    block: float,
) -> PayloadSystem:
    """The regression of the payload's parameters on the processed log ``sig``.

    Parameters
    ----------
    model : the identified model of the unloaded robot
    robot : its robot
    sig : the processed log of the motion with the payload
    where : name of the log for messages
    min_duration : the shortest motion accepted [s]
    block : the cluster block [s] (at most a twentieth of the motion, at least 0.25 s)

    Returns
    -------
    PayloadSystem

    Raises
    ------
    InputError
        A motion shorter than ``min_duration``.
    ExcitationError
        A motion that does not determine the mass and centre of mass.
    """
    from ursafe.estimation.estimate import measured_torque
    from ursafe.model.friction import predict_torque

    t = np.asarray(sig.t, dtype=float)
    N = t.size
    duration = float(t[-1] - t[0]) if N else 0.0
    if duration < min_duration:
        raise InputError(
            f"{where}: {duration:.2f} s of motion after processing; the payload estimate needs "
            f"at least {min_duration:g} s"
        )
    n = int(robot.n)
    tau = measured_torque(sig, model.drive_gains)
    vf = sig.coulomb_velocity() if sig.current_filter is not None else None
    tau0 = sig.filtered_like_current(
        predict_torque(robot, model, sig.t, sig.q, sig.qd, sig.qdd, qd_friction=vf)
    )
    r = np.asarray(tau - tau0, dtype=float)  # (N, n): what the payload (and noise) explain
    b = PARAMS_PER_LINK * (n - 1)
    Yt = robot.regressor_T(sig.q, sig.qd, sig.qdd)[b : b + 10]  # (10, n, N)
    # the regressor through the current's low-pass, like the prediction (linear: exact)
    Y = np.stack([sig.filtered_like_current(Yt[k].T) for k in range(10)], axis=-1)  # (N, n, 10)
    A_all = Y.transpose(1, 0, 2).reshape(n * N, 10)  # rows joint-major
    y = r.T.ravel()
    block = min(block, max(0.25, duration / 20.0))
    ids = np.floor((t - t[0]) / block).astype(int)
    _, ids = np.unique(ids, return_inverse=True)
    cid = np.tile(ids, n)
    cond_all = _scaled_cond(A_all)
    cond_mh = _scaled_cond(A_all[:, 6:])
    if not np.isfinite(cond_mh) or cond_mh > MAX_COND:
        raise ExcitationError(
            f"{where}: the motion does not determine the payload's mass and centre of mass "
            f"(the last link's regressor is rank-deficient, cond {cond_mh:.3g}); use a motion "
            "of the shoulder and wrist joints (e.g. the validation trajectory)"
        )
    return PayloadSystem(r, A_all, y, cid, n, N, duration, block, cond_all, cond_mh)


def _weighted_solve(
    ps: PayloadSystem, A: np.ndarray, rhs: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least squares of ``A x = rhs`` (rows of ``ps``) weighted per joint by 1 / RMS
    residual of a first fit: ``(x, cluster-robust covariance, row weights)``."""
    n, N = ps.n, ps.N
    x1, *_ = np.linalg.lstsq(A, rhs, rcond=None)
    e1 = (rhs - A @ x1).reshape(n, N)
    sd = np.sqrt(np.mean(e1**2, axis=1))
    w = np.repeat(1.0 / np.maximum(sd, 1e-9 * max(float(sd.max()), 1e-300)), N)
    Aw, yw = A * w[:, None], rhs * w
    x, *_ = np.linalg.lstsq(Aw, yw, rcond=None)
    cov = _robust_cov(Aw, yw - Aw @ x, ps.cid)
    return x, cov, w


def _point_mass_fit(ps: PayloadSystem) -> tuple[np.ndarray, np.ndarray]:
    """The payload as a point mass (inertia about the centre of mass zero), its inertia
    about the link origin ``m S(c)^T S(c)`` moved to the known side and iterated:
    ``(x (10,), covariance (10, 10), zero for the inertia)``."""
    A_all, y = ps.A, ps.y
    xm = np.zeros(4)
    for _ in range(8):
        m_, h_ = xm[3], xm[:3]
        Io = (h_ @ h_ * np.eye(3) - np.outer(h_, h_)) / m_ if abs(m_) > 1e-6 else np.zeros((3, 3))
        io = np.array([Io[0, 0], Io[0, 1], Io[0, 2], Io[1, 1], Io[1, 2], Io[2, 2]])
        x4, cov4, _ = _weighted_solve(ps, A_all[:, 6:], y - A_all[:, :6] @ io)
        if np.allclose(x4, xm, rtol=1e-10, atol=1e-12):
            xm = x4
            break
        xm = x4
    x = np.concatenate([io, xm])
    cov = np.zeros((10, 10))
    cov[6:, 6:] = cov4
    return x, cov


@dataclass
class PayloadFit:
    """The ten parameters ``x``, their covariance, the kind of ``fit`` ("full" or
    "point mass") and the notes of the fit."""

    x: np.ndarray
    cov: np.ndarray
    fit: str
    notes: list[str]

    @property
    def std(self) -> np.ndarray:
        """The standard deviations of ``x``."""
        return np.sqrt(np.maximum(np.diag(self.cov), 0.0))


def fit_payload(ps: PayloadSystem) -> PayloadFit:
    """The ten parameters of ``ps``, a point mass when the ten columns are
    rank-deficient together (condition number above :data:`MAX_COND`)."""
    if ps.cond <= MAX_COND:
        x, cov, _ = _weighted_solve(ps, ps.A, ps.y)
        return PayloadFit(x, cov, "full", [])
    note = (
        f"the motion does not excite the payload's inertia (cond {ps.cond:.3g} of the ten"
        " columns): fitted as a point mass"
    )
    x, cov = _point_mass_fit(ps)
    return PayloadFit(x, cov, "point mass", [note])
