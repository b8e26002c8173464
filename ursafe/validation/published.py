"""The paper authors' published UR10e model as an ursafe model (a reference to compare with).

The authors published, with their MATLAB code, their identified parameters in
``dynamic_calibration_parameters.txt`` (lines ``name = [numbers]``) and the URDF
whose link frames those parameters are expressed in
(``dynamic_calibration_ur10e.urdf``, the frames of the paper's Table 1):

* ``pi_rgd`` (60): the rigid-body parameters per link in the paper's order, Eq. (3):
  ``Ixx Ixy Ixz Iyy Iyz Izz hx hy hz m``;
* ``pi_drvs`` (6): the reflected rotor inertia J of each drive (added to the diagonal
  of M, Eq. 3);
* ``pi_frcn`` (18): the friction ``fv fc f0`` of each joint, ``fv qd + fc sign(qd) + f0``
  (Eq. 3, the sign friction of the paper, no smooth transition);
* ``drvGains`` (6): the drive gains K [N·m/A] of Eq. (9), Table 2, identified by the
  authors from the ``drive_gains/ur-20_02_19_14harm50sec`` pair (2.805 kg).

:func:`load_published` returns a :class:`PublishedModel`: the robot built from the
authors' URDF (its model is generated on first use, see :func:`ursafe.model.load_robot`)
and an :class:`~ursafe.estimation.model_file.IdentifiedModel` with those 84
parameters and the authors' drive gains. It predicts torque, and current
``tau_hat / K`` with the authors' K, on an ursafe log exactly like an identified
model (:func:`ursafe.validation.validate.validate`: the friction at the current's
bandwidth, the prediction through the current's own low-pass). The joint-angle
convention of the authors' URDF is the robot's own, so the logs need no conversion.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ursafe.errors import InputError

if TYPE_CHECKING:
    from ursafe.processing.filtering import Signals
    from ursafe.validation.validate import ValidationResult

#: file names in the reference folder (``../shared/reference/ur10e``)
PARAMETERS_FILE = "dynamic_calibration_parameters.txt"
URDF_FILE = "dynamic_calibration_ur10e.urdf"
#: the arrays of the parameter file and their sizes for a 6-joint arm
SIZES = {"pi_rgd": 60, "pi_drvs": 6, "pi_frcn": 18, "drvGains": 6}

_LINE = re.compile(r"^\s*(\w+)\s*=\s*\[([^\]]*)\]", re.M)


@dataclass
class PublishedParameters:
    """The arrays of the authors' parameter file (see the module docstring)."""

    pi_rgd: np.ndarray
    pi_drvs: np.ndarray
    pi_frcn: np.ndarray
    drive_gains: np.ndarray
    path: Path

    def pi(self) -> np.ndarray:
        """The 84 standard parameters of ursafe (Eq. 3 order per link: 10 rigid, J, fv fc f0)."""
        P = np.zeros((6, 14))
        P[:, :10] = self.pi_rgd.reshape(6, 10)
        P[:, 10] = self.pi_drvs
        P[:, 11:14] = self.pi_frcn.reshape(6, 3)
        return P.ravel()


@dataclass
class PublishedModel:
    """The published model: its robot (the authors' URDF) and its parameters.

    Attributes
    ----------
    robot : :class:`ursafe.model.Robot` of the authors' URDF
    model : :class:`ursafe.estimation.model_file.IdentifiedModel` (method ``published``,
        the authors' drive gains, ``friction_eps`` None: sign friction)
    parameters : the arrays read from the file
    """

    robot: Any
    model: Any
    parameters: PublishedParameters

    def validate(self, sig: Signals) -> ValidationResult:
        """RMS of torque (N·m) and current (A) prediction on processed signals ``sig``."""
        from ursafe.validation.validate import validate

        return validate(self.robot, self.model, sig)


def read_parameters(path: str | os.PathLike[str]) -> PublishedParameters:
    """Read the authors' ``dynamic_calibration_parameters.txt``.

    Raises
    ------
    InputError
        The file is missing, an array is absent, has the wrong size or a non-number.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: published parameter file not found")
    try:
        text = p.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise InputError(f"{p}: cannot read the published parameters ({exc})") from None
    found: dict[str, np.ndarray] = {}
    for m in _LINE.finditer(text):
        try:
            vals = np.array([float(v) for v in m.group(2).replace(",", " ").split()])
        except ValueError:
            raise InputError(f"{p}: {m.group(1)} holds a value that is not a number") from None
        found[m.group(1)] = vals
    for name, size in SIZES.items():
        if name not in found:
            raise InputError(f"{p}: no '{name} = [...]' line (expected {size} numbers)")
        if found[name].size != size:
            raise InputError(f"{p}: {name} has {found[name].size} numbers, expected {size}")
        if not np.all(np.isfinite(found[name])):
            raise InputError(f"{p}: {name} holds a non-finite value")
    if np.any(found["drvGains"] <= 0):
        raise InputError(f"{p}: drvGains must be positive, got {found['drvGains'].tolist()}")
    return PublishedParameters(
        found["pi_rgd"], found["pi_drvs"], found["pi_frcn"], found["drvGains"], p
    )


def load_published(reference_dir: str | os.PathLike[str]) -> PublishedModel:
    """The published model from the folder holding the authors' two files.

    Parameters
    ----------
    reference_dir : folder with ``dynamic_calibration_parameters.txt`` and
        ``dynamic_calibration_ur10e.urdf`` (``../shared/reference/ur10e``)

    Raises
    ------
    InputError
        A file is missing or malformed, or the URDF is not a 6-joint arm.
    """
    from ursafe.estimation.model_file import IdentifiedModel
    from ursafe.model import load_robot

    d = Path(reference_dir)
    if not d.is_dir():
        raise InputError(f"{d}: reference folder of the published model not found")
    par = read_parameters(d / PARAMETERS_FILE)
    urdf = d / URDF_FILE
    if not urdf.is_file():
        raise InputError(f"{urdf}: the published model's URDF not found")
    robot = load_robot(urdf)
    if robot.n != 6:
        raise InputError(f"{urdf}: expected a 6-joint arm, found {robot.n} joints")
    model = IdentifiedModel(
        pi=par.pi(),
        drive_gains=par.drive_gains.copy(),
        method="published",
        friction_eps=None,
        urdf=str(urdf),
        robot_type=robot.chain.name,
        provenance={"source": str(par.path)},
    )
    return PublishedModel(robot, model, par)
