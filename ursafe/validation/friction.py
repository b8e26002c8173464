"""Comparing friction models on a processed log: where the joints move, and stand still.

The nonlinear friction (:mod:`ursafe.model.friction`, fitted by
:mod:`ursafe.estimation.friction`) replaces the linear ``fc sign(qd)`` of Eq. (3)
mainly to stop the chatter of the predicted torque while a joint stands still; this
module measures that: the RMS of each model's torque prediction over all samples,
while the joint is slow, in its stand-still phases and while it moves.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from ursafe.estimation.estimate import measured_torque
from ursafe.model.friction import predict_torque

if TYPE_CHECKING:
    from ursafe.estimation.model_file import IdentifiedModel
    from ursafe.model.robot import Robot
    from ursafe.processing.filtering import Signals


def stand_still(qd: np.ndarray, t: np.ndarray, speed: float, min_duration: float) -> np.ndarray:
    """Samples of stand-still phases: |qd| < ``speed`` for at least ``min_duration`` s (1-D)."""
    qd = np.asarray(qd, dtype=float)
    t = np.asarray(t, dtype=float)
    slow = np.abs(qd) < speed
    out = np.zeros_like(slow)
    k = 0
    n = slow.size
    while k < n:
        if not slow[k]:
            k += 1
            continue
        e = k
        while e + 1 < n and slow[e + 1]:
            e += 1
        if t[e] - t[k] >= min_duration:
            out[k : e + 1] = True
        k = e + 1
    return out


def compare_friction(
    robot: Robot,
    models: dict[str, IdentifiedModel],
    sig: Signals,
    rest_speed: float = 0.01,
    min_duration: float = 0.5,
) -> dict[str, Any]:
    """Per-joint RMS of the torque prediction of several models on one processed log.

    For each model (name -> IdentifiedModel): the RMS over all samples, over the
    samples where the joint is slow (|qd_j| < ``rest_speed``), over its stand-still
    phases (slow for at least ``min_duration`` s: where sign(qd) chatters), and while
    it moves. Fractions of the samples in each class are reported too.
    """
    t = np.asarray(sig.t, dtype=float)
    qd = np.asarray(sig.qd, dtype=float)
    n = qd.shape[1]
    slow = np.abs(qd) < rest_speed
    still = np.column_stack([stand_still(qd[:, j], t, rest_speed, min_duration) for j in range(n)])

    def rms(e: np.ndarray, mask: np.ndarray) -> list[float]:
        return [
            float(np.sqrt(np.mean(e[mask[:, j], j] ** 2))) if mask[:, j].any() else float("nan")
            for j in range(n)
        ]

    out: dict[str, Any] = {
        "samples": int(t.size),
        "rest_speed": rest_speed,
        "min_duration": min_duration,
        "fraction_slow": slow.mean(axis=0).tolist(),
        "fraction_stand_still": still.mean(axis=0).tolist(),
        "models": {},
    }
    for name, m in models.items():
        tau = measured_torque(sig, m.drive_gains)
        e = tau - predict_torque(robot, m, t, sig.q, qd, sig.qdd)
        out["models"][name] = {
            "rms": np.sqrt(np.mean(e**2, axis=0)).tolist(),
            "rms_slow": rms(e, slow),
            "rms_stand_still": rms(e, still),
            "rms_moving": rms(e, ~slow),
        }
    return out
