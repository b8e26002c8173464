"""Payload on the flange as inertial parameters added to the last link."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ursafe.model.urdf import Inertial


def payload_params(
    mass: float,
    com: ArrayLike = (0.0, 0.0, 0.0),
    inertia_com: np.ndarray | None = None,
    tool_R: np.ndarray | None = None,
    tool_p: np.ndarray | None = None,
) -> np.ndarray:
    """Ten inertial parameters of a payload, in the last link's frame (paper Eq. 3 order).

    Parameters
    ----------
    mass : kg
    com : centre of mass in the tool frame (m)
    inertia_com : 3x3 inertia about the centre of mass, tool-frame axes (default: a point mass)
    tool_R, tool_p : the tool frame in the last link frame (default: identity, as for the
        UR10e's tool0 in wrist_3_link)

    Returns
    -------
    (10,) [Ixx Ixy Ixz Iyy Iyz Izz hx hy hz m] to add to the last link's parameters.
    """
    if not np.isfinite(mass) or mass < 0:
        raise ValueError(f"payload mass must be finite and >= 0, got {mass}")
    R = np.eye(3) if tool_R is None else np.asarray(tool_R, dtype=float)
    p = np.zeros(3) if tool_p is None else np.asarray(tool_p, dtype=float)
    inertia = np.zeros((3, 3)) if inertia_com is None else np.asarray(inertia_com, dtype=float)
    body = Inertial(float(mass), np.asarray(com, dtype=float), inertia)
    return body.transformed(R, p).params()
