"""Step 7 of the identification: validation on a different trajectory (paper §2.1, Fig. 2).

Measured torque = drive gain x current; predicted torque = Y(q, qd, qdd) pi (Eq. 2).
Per joint the RMS of the prediction error in N*m and in amperes (the current the
model predicts, ``tau_hat / K``, against the measured one: a gain error cannot
flatter the model there), and the relative error ``100 ||tau - tau_hat|| / ||tau||``
(%). Several runs: per run and pooled over all samples.

When the processed log records the current's low-pass, the friction is evaluated at
the velocity of the current's bandwidth and the prediction is passed through the same
filter (parallel filtering, as the measured current was).

A raw log (no ``qdd``) is processed first with the model's own processing settings
(``provenance.processing`` of model.json, written by ``ursafe estimate`` and
``ursafe identify``), so that a user can validate on a recording as it comes.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from ursafe.errors import InputError
from ursafe.estimation.estimate import measured_torque
from ursafe.estimation.model_file import IdentifiedModel
from ursafe.model.friction import predict_torque
from ursafe.processing.filtering import Signals

if TYPE_CHECKING:
    import os

    from ursafe.experiment.log import Log
    from ursafe.model.robot import Robot


@dataclass
class ValidationResult:
    """Per-joint validation errors and the signals to plot.

    ``rms`` in N*m, ``rms_current`` in A (``(tau - tau_hat) / K``), ``rre`` in %.
    """

    rms: np.ndarray
    rre: np.ndarray
    t: np.ndarray
    tau: np.ndarray
    tau_hat: np.ndarray
    rms_current: np.ndarray = field(default_factory=lambda: np.zeros(0))
    name: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {
            **({"log": self.name} if self.name else {}),
            "rms": self.rms.tolist(),
            "rms_current": self.rms_current.tolist(),
            "rre": self.rre.tolist(),
            "max_abs_error": np.max(np.abs(self.tau - self.tau_hat), axis=0).tolist(),
            "samples": int(self.t.size),
        }


def validate(robot: Robot, model: IdentifiedModel, sig: Signals) -> ValidationResult:
    """Torque prediction of ``model`` on the processed validation signals ``sig``."""
    tau = measured_torque(sig, model.drive_gains)
    # the model's friction: linear (pi, friction_eps), or its nonlinear friction_model block
    # the friction at the velocity of the current's bandwidth (as it was identified)
    vf = sig.coulomb_velocity() if sig.current_filter is not None else None
    tau_hat = predict_torque(robot, model, sig.t, sig.q, sig.qd, sig.qdd, qd_friction=vf)
    # the prediction through the measured current's own low-pass (parallel filtering):
    # both sides then have the same bandwidth, and a sharp friction transition is
    # compared with the smeared one the filtered current shows
    tau_hat = sig.filtered_like_current(tau_hat)
    return _result(tau, tau_hat, np.asarray(model.drive_gains, dtype=float), np.asarray(sig.t))


def _result(
    tau: np.ndarray, tau_hat: np.ndarray, gains: np.ndarray, t: np.ndarray, name: str = ""
) -> ValidationResult:
    err = tau - tau_hat
    rms = np.sqrt(np.mean(err**2, axis=0))
    rre = 100.0 * np.linalg.norm(err, axis=0) / np.maximum(np.linalg.norm(tau, axis=0), 1e-12)
    rms_a = np.sqrt(np.mean((err / gains) ** 2, axis=0))
    return ValidationResult(rms, rre, t, tau, tau_hat, rms_a, name)


def pooled(results: list[ValidationResult], gains: np.ndarray) -> ValidationResult:
    """The errors of several runs (of one model, drive gains ``gains``) pooled over all
    their samples: the RMS of the union, not the mean of the RMS."""
    if not results:
        raise InputError("validation: no run to pool")
    tau = np.concatenate([r.tau for r in results])
    hat = np.concatenate([r.tau_hat for r in results])
    t = np.concatenate([r.t for r in results])
    return _result(tau, hat, np.asarray(gains, dtype=float), t, "pooled")


def model_processing(model: IdentifiedModel) -> dict[str, Any] | None:
    """The processing settings the model was identified with (None when not recorded)."""
    pr = (model.provenance or {}).get("processing")
    return dict(pr) if isinstance(pr, dict) else None


def validation_signals(model: IdentifiedModel, log: Log, where: str) -> Signals:
    """Signals of a processed log, or of a raw one processed like the model's data."""
    from ursafe.processing.filtering import ProcessingConfig, process, signals

    if "qdd" in log.extras:
        return signals(log, where)
    pr = model_processing(model)
    if pr is None:
        raise InputError(
            f"{where}: a raw log, and the model records no processing settings"
            " (re-estimate it with this version, or run `ursafe process` first)"
        )
    known = set(ProcessingConfig.__dataclass_fields__)
    cfg = ProcessingConfig.from_dict({k: v for k, v in pr.items() if k in known})
    return signals(process(log, cfg, where=where), where)


def validate_logs(
    robot: Robot,
    model: IdentifiedModel,
    logs: list[tuple[str, Log]],
    say: Callable[[str], None] | None = None,
) -> tuple[list[ValidationResult], ValidationResult]:
    """Validate on several logs (processed or raw); returns (per-run results, pooled).

    ``say`` (optional) is told, in one line per log, when a raw log is processed here
    with the model's own processing settings.
    """
    out = []
    for name, log in logs:
        if say is not None and "qdd" not in getattr(log, "extras", {}):
            say(
                f"{name}: a raw log, processed here with the [processing] settings the model "
                "was identified with (as `ursafe process` would)"
            )
        r = validate(robot, model, validation_signals(model, log, name))
        r.name = name
        out.append(r)
    return out, pooled(out, model.drive_gains)


def plot_validation(
    result: ValidationResult, path: str | os.PathLike[str], title: str = ""
) -> None:
    """A figure like the paper's Figure 2: measured and predicted torque per joint."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ursafe.io import atomic_path

    n = result.tau.shape[1]
    fig, ax_grid = plt.subplots(n, 1, figsize=(9, 1.6 * n + 1), sharex=True)
    axes = np.atleast_1d(cast(Any, ax_grid))  # one Axes, not an array, when n == 1
    t = result.t - result.t[0]
    for j, ax in enumerate(axes):
        ax.plot(t, result.tau[:, j], lw=0.8, label=r"$\tau_i$ = K I (measured)")
        ax.plot(t, result.tau_hat[:, j], lw=0.8, ls="--", label=r"$\hat\tau_i$ (model)")
        ax.set_ylabel(f"joint {j + 1}\nN·m")
        ax.text(
            0.99,
            0.85,
            f"RMS {result.rms[j]:.2f} N·m",
            transform=ax.transAxes,
            ha="right",
            fontsize=8,
        )
    axes[0].legend(loc="upper left", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fmt = (Path(path).suffix.lstrip(".") or "png").lower()
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=110, format=fmt)
    finally:
        plt.close(fig)
