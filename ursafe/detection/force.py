"""Contact force from the external joint torque: :math:`\\tau_{ext} = J_c^T(q) F`.

For a force :math:`F` (base frame) at a point :math:`c` fixed in link ``k``, the
external joint torque is :math:`\\tau_{ext} = J_c^T F` (paper Eq. 1 with
:math:`\\tau_{ext}`; Haddadin et al. 2017, §"identification"), with :math:`J_c` the
linear-velocity Jacobian of the point (:meth:`ursafe.model.robot.Robot.point_jacobian`),
whose columns after ``k`` are zero. Given the observer's estimate
:math:`\\hat\\tau_d \\approx \\tau_{ext}` minus its collision-free mean, the force is
the least-squares solution over the first ``m = min(k, n)`` joints

.. math::
    \\hat F = \\arg\\min_F \\|W (J_{c,1..m}^T F - (\\hat\\tau_d - \\mu)_{1..m})\\|^2

solved by SVD, with :math:`W = I` by default (torques in N m: the long lever arms of
the proximal joints make them the most informative, and weighting by the residual
noise, :math:`W = \\mathrm{diag}(1/\\sigma_i)`, amplifies the wrist joints' model
error; ``std`` selects it); the condition number of :math:`W J^T` is reported:
near a singularity (or with ``m < 3`` joints, an under-determined problem) the
force along the badly observed direction is not trustworthy.

Assumptions: a single point contact at the given point, no contact moment, the
observer has converged (a first-order observer lags a hard contact of tens of ms,
so its peak force is underestimated), and the model error at the contact instant is
its collision-free mean.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ursafe.errors import InputError

if TYPE_CHECKING:
    from ursafe.model.robot import Robot

__all__ = ["ForceEstimate", "estimate_force"]


@dataclass
class ForceEstimate:
    """Force estimate along a window of samples.

    Attributes
    ----------
    t : (N,) times. force : (N, 3) [N], base frame. magnitude : (N,) [N].
    cond : (N,) condition number of the weighted :math:`J^T`.
    link, point : the contact link (n + 1 = tool frame) and point (link frame) [m].
    joints : number of joints used.
    """

    t: np.ndarray
    force: np.ndarray
    magnitude: np.ndarray
    cond: np.ndarray
    link: int
    point: tuple[float, float, float]
    joints: int

    def summary(self, smooth: float = 0.0) -> dict[str, Any]:
        """Peak magnitude, the vector and condition there, the window's worst condition.

        ``smooth`` [s]: the force is first averaged over a centred window of that length
        (the peak of a noisy magnitude is biased upwards by the noise).
        """
        if self.t.size == 0:
            return {"link": self.link, "point": list(self.point), "peak": None}
        F = self.force
        if smooth > 0 and self.t.size > 2:
            w = int(round(smooth / float(np.median(np.diff(self.t)))))
            w = max(1, min(w, self.t.size))
            if w > 1:
                ker = np.ones(w) / w
                F = np.stack([np.convolve(F[:, j], ker, mode="same") for j in range(3)], axis=1)
                # the edges of "same" see zeros beyond the window: renormalise
                F = F / np.convolve(np.ones(self.t.size), ker, mode="same")[:, None]
        mag = np.linalg.norm(F, axis=1)
        k = int(np.argmax(mag))
        return {
            "link": self.link,
            "point": list(self.point),
            "joints_used": self.joints,
            "peak": float(mag[k]),
            "t_peak": float(self.t[k]),
            "vector": [float(v) for v in F[k]],
            "smooth": float(smooth),
            "cond_at_peak": float(self.cond[k]),
            "cond_max": float(np.max(self.cond)),
        }


def estimate_force(
    robot: Robot,
    q: np.ndarray,
    tau_res: np.ndarray,
    link: int = 7,
    point: Sequence[float] = (0.0, 0.0, 0.0),
    std: np.ndarray | None = None,
    t: np.ndarray | None = None,
) -> ForceEstimate:
    """Least-squares contact force per sample (see the module docstring).

    Parameters
    ----------
    robot : Robot (``point_jacobian``, ``n``).
    q : (N, n) joint positions. tau_res : (N, n) external torque estimate [N m]
        (the observer's estimate minus its collision-free mean).
    link : contact link, 1..n (n + 1 = tool frame). point : contact point in that
        link's frame [m] (the tool centre point by default).
    std : (n,) residual noise per joint (weights 1/std); None = unweighted (default).
    t : (N,) time stamps stored in the result.

    Returns
    -------
    ForceEstimate
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    r = np.atleast_2d(np.asarray(tau_res, dtype=float))
    n = robot.n
    if q.shape != r.shape or q.shape[1] != n:
        raise InputError(f"force estimate: q {q.shape} and torque {r.shape} must be (N, {n})")
    if not 1 <= int(link) <= n + 1:
        raise InputError(f"force estimate: link must be 1..{n + 1}, got {link}")
    m = min(int(link), n)
    w = np.ones(n) if std is None else 1.0 / np.maximum(np.asarray(std, dtype=float), 1e-9)
    J = np.asarray(robot.point_jacobian(q, int(link), np.asarray(point, dtype=float)))
    A = np.swapaxes(J[:, :, :m], 1, 2) * w[None, :m, None]  # (N, m, 3) = W J^T
    b = r[:, :m] * w[None, :m]
    U, s, Vt = np.linalg.svd(A, full_matrices=False)  # (N,m,k), (N,k), (N,k,3)
    tol = s[:, :1] * 1e-12
    inv = np.where(s > tol, 1.0 / np.where(s > tol, s, 1.0), 0.0)
    coef = np.einsum("nik,ni->nk", U, b) * inv
    F = np.einsum("nkj,nk->nj", Vt, coef)
    rank3 = s.shape[1] == 3
    cond = s[:, 0] / s[:, -1] if rank3 else np.full(q.shape[0], np.inf)
    tt = np.arange(q.shape[0], dtype=float) if t is None else np.asarray(t, dtype=float)
    return ForceEstimate(
        t=tt,
        force=F,
        magnitude=np.linalg.norm(F, axis=1),
        cond=np.where(np.isfinite(cond), cond, np.inf),
        link=int(link),
        point=(float(point[0]), float(point[1]), float(point[2])),
        joints=m,
    )
