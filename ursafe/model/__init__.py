"""Dynamic model: URDF -> symbolic regressor -> generated NumPy code -> base parameters.

Public API: :func:`load_robot`, :class:`Robot`, :func:`payload_params`,
:func:`stack_torque`; base parameters in :mod:`ursafe.model.base`; the nonlinear joint
friction that can replace the linear one of Eq. (3) in :mod:`ursafe.model.friction`.
"""

from ursafe.model.payload import Payload, log_payload, payload_params, with_payload
from ursafe.model.robot import Robot, load_robot, load_robot_config, stack_torque

__all__ = [
    "Payload",
    "Robot",
    "load_robot",
    "load_robot_config",
    "log_payload",
    "payload_params",
    "stack_torque",
    "with_payload",
]
