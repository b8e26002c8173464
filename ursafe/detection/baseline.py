"""The controller's own disturbance estimate, the paper's baseline detector (Eq. 38).

.. math:: \\hat\\tau_{d,UR} = \\mathrm{diag}(K)(I_{target} - I_{real})        \\qquad (38)

with the identified drive gains ``K`` [N m/A]. The target current is what the
UR controller's model asks for, the real current what the motor draws; their
difference is the torque the model did not expect. Sign: with
:math:`\\tau = K I_{real}` and :math:`K I_{target}` the model torque, Eq. (13) gives
:math:`\\tau_d = K I_{target} - \\tau`, the same convention as the observers
(positive along the joint's positive direction).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ursafe.errors import InputError

__all__ = ["BASELINE_NAME", "ur_baseline"]

#: Detector label of the baseline in thresholds files and reports.
BASELINE_NAME = "ur"


def ur_baseline(current_target: Any, current: Any, drive_gains: Any) -> np.ndarray:
    """Eq. (38): :math:`\\mathrm{diag}(K)(I_{target} - I_{real})`, shape (N, n).

    Parameters
    ----------
    current_target, current : (N, n) target and measured currents [A].
    drive_gains : (n,) drive gains K [N m/A].
    """
    it = np.asarray(current_target, dtype=float)
    ir = np.asarray(current, dtype=float)
    K = np.asarray(drive_gains, dtype=float)
    if it.shape != ir.shape or it.ndim != 2:
        raise InputError(
            f"baseline: target current {it.shape} and current {ir.shape} must both be (N, n)"
        )
    if K.shape != (it.shape[1],):
        raise InputError(f"baseline: {it.shape[1]} drive gains expected, got shape {K.shape}")
    return (it - ir) * K
