"""Parameter estimation (paper §2.1 steps 5-6, §3.3): drive gains, the Coulomb
transition, OLS / WLS / physically consistent (SDP) estimates, and ``model.json``.

The common path::

    from ursafe.estimation import estimate, estimate_drive_gains, load_model
    gains = estimate_drive_gains(robot, base, unloaded, loaded, payload_mass).gains
    model = estimate(robot, signals, gains, method="pc")     # an IdentifiedModel
    model.save("model.json"); load_model("model.json").dynamics()
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from ursafe.estimation.estimate import estimate, measured_torque
from ursafe.estimation.friction import FitSettings, FrictionFit, fit_friction
from ursafe.estimation.model_file import (
    IdentifiedModel,
    check_log_robot,
    load_model,
    resolve_friction_eps,
)
from ursafe.estimation.transition import TransitionChoice, select_transition

if TYPE_CHECKING:
    from ursafe.estimation.drive_gains import (
        DriveGainResult,
        estimate_drive_gains,
        read_gains_file,
    )

#: names imported on first use: the drive-gain estimate loads the SDP solver (cvxpy,
#: about 2 s), which reading a model file or replaying a log never needs
_LAZY = {
    "DriveGainResult": "ursafe.estimation.drive_gains",
    "estimate_drive_gains": "ursafe.estimation.drive_gains",
    "read_gains_file": "ursafe.estimation.drive_gains",
}

__all__ = [
    "DriveGainResult",
    "FitSettings",
    "FrictionFit",
    "IdentifiedModel",
    "TransitionChoice",
    "check_log_robot",
    "estimate",
    "estimate_drive_gains",
    "fit_friction",
    "load_model",
    "measured_torque",
    "read_gains_file",
    "resolve_friction_eps",
    "select_transition",
]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
