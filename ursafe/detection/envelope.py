"""What the calibration covered, and how a log's conditions differ from it.

A thresholds file is fitted on collision-free runs of the robot *as calibrated*: one
payload, a range of postures and velocities, one sample rate. This module records
that envelope in the file (:func:`calibration_envelope`) and, at detection, says
where and how far a log leaves it (:func:`envelope_warnings`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from ursafe.experiment.log import Log
    from ursafe.observers.dynamics import DynamicsModel

__all__ = ["calibration_envelope", "envelope_warnings"]

#: A log is outside the envelope beyond these: position [rad], velocity (relative).
POSITION_SLACK = 0.05
VELOCITY_SLACK = 0.10
#: A sample rate differing by more than this (relative) is reported.
RATE_SLACK = 0.05


def _rate(t: np.ndarray) -> float:
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    return 1.0 / dt if dt > 0 else 0.0


def calibration_envelope(
    logs: Sequence[Log], model: DynamicsModel, payload: Mapping[str, Any] | None
) -> dict[str, Any]:
    """The envelope of the collision-free ``logs`` (the thresholds file's ``envelope``).

    Keys: ``q_min``, ``q_max``, ``qd_max`` (per joint, [rad], [rad/s]), ``rate`` [Hz],
    ``duration`` [s] (total), ``payload`` (as fitted), ``friction`` (the model's
    friction kind and ``friction_eps``) and ``robot`` (its URDF name, if known).
    """
    q = np.concatenate([np.asarray(lg.q, dtype=float) for lg in logs], axis=0)
    qd = np.concatenate([np.asarray(lg.qd, dtype=float) for lg in logs], axis=0)
    rates = [_rate(np.asarray(lg.t, dtype=float)) for lg in logs]
    fm = getattr(model, "friction_model", None)
    chain = getattr(getattr(model, "robot", None), "chain", None)
    return {
        "q_min": q.min(axis=0).tolist(),
        "q_max": q.max(axis=0).tolist(),
        "qd_max": np.abs(qd).max(axis=0).tolist(),
        "rate": float(np.median(rates)),
        "duration": float(sum(float(lg.t[-1] - lg.t[0]) for lg in logs)),
        "payload": dict(payload) if payload else None,
        "friction": {
            "model": type(fm).__name__ if fm is not None else "linear (Eq. 3)",
            "friction_eps": getattr(model, "friction_eps", None),
        },
        "robot": getattr(chain, "name", None),
    }


def envelope_warnings(env: Mapping[str, Any] | None, log: Log, where: str) -> list[str]:
    """One line per way ``log`` leaves the calibration envelope ``env`` (none if
    ``env`` is None: a file fitted before the envelope was recorded)."""
    if not env:
        return []
    out = []
    t = np.asarray(log.t, dtype=float)
    q = np.asarray(log.q, dtype=float)
    qd = np.abs(np.asarray(log.qd, dtype=float))
    qmin, qmax = np.asarray(env["q_min"]), np.asarray(env["q_max"])
    vmax = np.asarray(env["qd_max"])
    for j in range(min(q.shape[1], qmin.size)):
        below = q[:, j] < qmin[j] - POSITION_SLACK
        above = q[:, j] > qmax[j] + POSITION_SLACK
        if below.any() or above.any():
            k = int(np.flatnonzero(below | above)[0])
            far = max(float(qmin[j] - q[:, j].min()), float(q[:, j].max() - qmax[j]))
            out.append(
                f"{where}: joint {j + 1} leaves the calibrated positions "
                f"[{qmin[j]:.3f}, {qmax[j]:.3f}] rad by up to {far:.3f} rad from t = {t[k]:.3f} s"
            )
        fast = qd[:, j] > vmax[j] * (1 + VELOCITY_SLACK)
        if fast.any():
            k = int(np.flatnonzero(fast)[0])
            out.append(
                f"{where}: joint {j + 1} moves at up to {qd[:, j].max():.3f} rad/s, "
                f"{qd[:, j].max() / max(vmax[j], 1e-9):.2f}x the calibrated "
                f"{vmax[j]:.3f} rad/s, from t = {t[k]:.3f} s"
            )
    rate, cal = _rate(t), float(env.get("rate") or 0.0)
    if cal > 0 and rate > 0 and abs(rate / cal - 1) > RATE_SLACK:
        out.append(f"{where}: sampled at {rate:.4g} Hz, the calibration at {cal:.4g} Hz")
    return out
