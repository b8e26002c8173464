"""The published UR10e model tests and benchmarks run against (no identification needed).

The URDF inertials of ``configs/ur10e.urdf`` with the paper's Table 2 rotor
inertia ``J`` and linear friction ``fv qd + fc sign(qd) + f0`` (Eq. 3), and its
drive gains ``K`` (Eq. 9): what the paper's authors identified on their robot, as
``pi`` (14 parameters per link, :mod:`ursafe.model.symbolic`) or as a
``model.json`` the commands read.

>>> from ursafe.testing.models import paper_pi, write_paper_model
>>> path = write_paper_model(tmp_path / "model.json")
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from ursafe.model.robot import Robot

#: Table 2: drive gains K [N m/A] (``tau = K i``, Eq. 9).
PAPER_DRIVE_GAINS = (10.0, 10.6956, 8.4566, 9.0029, 9.48, 10.1232)
#: Table 2: rotor inertia J [kg m^2] per joint.
PAPER_ROTOR_INERTIA = (0.0, 3.7434, 0.0, 0.0708, 0.2342, 0.4365)
#: Table 2: friction (fv [N m s/rad], fc [N m], f0 [N m]) per joint.
PAPER_FRICTION = (
    (21.256, 12.548, 0.196),
    (20.221, 13.266, -0.754),
    (10.378, 4.994, 0.198),
    (3.575, 1.998, 0.055),
    (2.491, 2.690, -0.0096),
    (3.026, 2.298, 0.0425),
)
#: The Coulomb smoothing ``tanh(qd/eps)`` [rad/s] the published model is used with.
PAPER_FRICTION_EPS = 0.01


def paper_pi(robot: Robot | None = None) -> np.ndarray:
    """``pi`` (14 per link): the URDF inertials with Table 2's ``J`` and friction.

    ``robot`` defaults to :func:`ursafe.model.load_robot` (the UR10e).
    """
    if robot is None:
        from ursafe.model import load_robot

        robot = load_robot()
    pi = np.array(robot.pi_urdf, dtype=float)
    for i, (j, fr) in enumerate(zip(PAPER_ROTOR_INERTIA, PAPER_FRICTION, strict=True)):
        pi[14 * i + 10] = j
        pi[14 * i + 11 : 14 * i + 14] = fr
    return pi


def paper_model_doc(robot: Robot | None = None) -> dict[str, Any]:
    """The ``model.json`` document of the published model (``urdf`` null: the project's)."""
    return {
        "schema": "ursafe-model/1",
        "robot": "ur10e",
        "urdf": None,
        "pi": paper_pi(robot).tolist(),
        "drive_gains": list(PAPER_DRIVE_GAINS),
        "friction_eps": PAPER_FRICTION_EPS,
    }


def write_paper_model(path: str | os.PathLike[str], robot: Robot | None = None) -> Path:
    """Write the published model as ``model.json`` at ``path``; returns the path."""
    from ursafe.io import write_json

    p = Path(path)
    write_json(p, paper_model_doc(robot))
    return p
