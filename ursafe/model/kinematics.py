"""Forward kinematics of a serial chain and the linear-velocity Jacobian of a point
(:meth:`ursafe.model.robot.Robot.fk`, :meth:`~ursafe.model.robot.Robot.point_jacobian`)."""

from __future__ import annotations

import numpy as np

from ursafe.model.urdf import Chain


def _axis_rot(axis: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Rotations (N, 3, 3) by the angles ``q`` (N,) about the unit ``axis`` (Rodrigues)."""
    k = np.asarray(axis, dtype=float)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    c = np.cos(q)[:, None, None]
    s = np.sin(q)[:, None, None]
    return c * np.eye(3) + s * kx + (1 - c) * np.outer(k, k)


def link_frames(chain: Chain, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Link frames in the base at the joint angles ``q`` (N, n): R (N, n+1, 3, 3),
    p (N, n+1, 3); the last is the tool frame."""
    N, n = q.shape
    Rs = np.zeros((N, n + 1, 3, 3))
    ps = np.zeros((N, n + 1, 3))
    R = np.broadcast_to(np.eye(3), (N, 3, 3)).copy()
    p = np.zeros((N, 3))
    for i, j in enumerate(chain.joints):
        p = p + R @ j.p
        R = R @ j.R @ _axis_rot(j.axis, q[:, i])
        Rs[:, i], ps[:, i] = R, p
    Rs[:, -1] = R @ chain.tool_R
    ps[:, -1] = p + R @ chain.tool_p
    return Rs, ps


def point_jacobian(
    chain: Chain, Rs: np.ndarray, ps: np.ndarray, link: int, point: np.ndarray
) -> np.ndarray:
    """Linear-velocity Jacobian (N, 3, n) of ``point`` fixed in ``link`` (1-based, n+1 =
    the tool frame; the point in that link's frame), from the frames of
    :func:`link_frames`."""
    n = len(chain.joints)
    x = ps[:, link - 1] + Rs[:, link - 1] @ np.asarray(point, dtype=float)
    J = np.zeros((x.shape[0], 3, n))
    n_moving = min(link, n)
    for i in range(n_moving):
        z = Rs[:, i] @ chain.joints[i].axis
        J[:, :, i] = np.cross(z, x - ps[:, i])
    return J
