"""The ``[observers.kalman]`` TOML block of a Kalman tuning (paper §3.3.2).

:func:`kalman_toml` writes the covariances :func:`~ursafe.observers.tuning.kalman.
tune_kalman` identified as a config block (usable as a ``-c`` config of every command),
with the diagnostics as comments; ``ursafe tune kalman -o`` writes it.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from ursafe.errors import InputError
from ursafe.observers.tuning.kalman import KalmanTuning

__all__ = ["kalman_toml"]


def _toml_float(x: float) -> str:
    return repr(float(f"{float(x):.6g}"))


def _toml_list(a: Any) -> str:
    return "[" + ", ".join(_toml_float(v) for v in np.asarray(a, dtype=float)) + "]"


def kalman_toml(
    result: KalmanTuning,
    *,
    q_tau: Any = None,
    model: str | os.PathLike[str] | None = None,
) -> str:
    """The ``[observers.kalman]`` TOML block of a tuning (for ``-c`` configs).

    ``q_tau`` (scalar or per joint) is written when given; otherwise the config's
    ``Q_tau`` stays in force (the one parameter the data do not identify).
    """
    sd = np.sqrt(result.tau_um_var)
    lines = [
        "# Kalman observer covariances identified from single-joint logs by `ursafe tune kalman`",
        "# (paper §3.3.2; docs/observer-tuning.md). Use as `-c` config or paste into one.",
    ]
    if model is not None:
        lines.append(f"# model: {model}")
    for d in result.logs:
        lines.append(
            f"# joint {d.joint + 1}: {d.name} ({d.used} samples of tau_um; "
            f"{d.segments} constant-velocity segment(s) of any joint in this log)"
        )
    lines += [
        f"# std(tau_um) [N m]        = {_toml_list(sd)}",
        f"# Q_p = var(tau_um) * dt, dt = {result.dt:.4g} s (median sample time)",
        f"# constant-velocity segments per joint = {result.R_qd_segments.tolist()}"
        + (
            ""
            if all(x == "segments" for x in result.R_qd_source)
            else f" (R_qd from: {', '.join(result.R_qd_source)})"
        ),
        f"# std(qd) [rad/s]          = {_toml_list(np.sqrt(result.R_qd))}",
        "# R_p = M R_qd M^T is formed by the observer at every sample.",
        "[observers.kalman]",
        f"Q_p = {_toml_list(result.Q_p)}",
        f"R_qd = {_toml_list(result.R_qd)}",
    ]
    note = "# external-torque random walk [(N m)^2/s]: the one parameter left to tune"
    if q_tau is None:
        lines.append(f"{note}; the config's Q_tau applies")
    else:
        arr = np.asarray(q_tau, dtype=float)
        if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
            raise InputError(f"tune kalman: Q_tau must be > 0, got {q_tau!r}")
        val = _toml_float(float(arr)) if arr.ndim == 0 else _toml_list(arr)
        lines.append(note)
        lines.append(f"Q_tau = {val}")
    return "\n".join(lines) + "\n"
