"""Step 7 of the identification: validation on a different trajectory (paper §2.1, Fig. 2).

Measured torque = drive gain x current; predicted torque = Y(q, qd, qdd) pi.
Per joint the RMS of the prediction error (N*m) and the relative error
``100 ||tau - tau_hat|| / ||tau||`` (%).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ursafe.estimation.estimate import measured_torque
from ursafe.estimation.friction import predict_torque
from ursafe.estimation.model_file import IdentifiedModel
from ursafe.processing.filtering import Signals


@dataclass
class ValidationResult:
    """Per-joint validation errors and the signals to plot."""

    rms: np.ndarray
    rre: np.ndarray
    t: np.ndarray
    tau: np.ndarray
    tau_hat: np.ndarray

    def to_dict(self) -> dict:
        return {
            "rms": self.rms.tolist(),
            "rre": self.rre.tolist(),
            "max_abs_error": np.max(np.abs(self.tau - self.tau_hat), axis=0).tolist(),
            "samples": int(self.t.size),
        }


def validate(robot, model: IdentifiedModel, sig: Signals) -> ValidationResult:
    """Torque prediction of ``model`` on the processed validation signals ``sig``."""
    tau = measured_torque(sig, model.drive_gains)
    # the model's friction: linear (pi, friction_eps), or its nonlinear friction_model block
    tau_hat = predict_torque(robot, model, sig.t, sig.q, sig.qd, sig.qdd)
    err = tau - tau_hat
    rms = np.sqrt(np.mean(err**2, axis=0))
    rre = 100.0 * np.linalg.norm(err, axis=0) / np.maximum(np.linalg.norm(tau, axis=0), 1e-12)
    return ValidationResult(rms=rms, rre=rre, t=np.asarray(sig.t), tau=tau, tau_hat=tau_hat)


def plot_validation(result: ValidationResult, path, title: str = "") -> None:
    """A figure like the paper's Figure 2: measured and predicted torque per joint."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ursafe.io import atomic_path

    n = result.tau.shape[1]
    fig, axes = plt.subplots(n, 1, figsize=(9, 1.6 * n + 1), sharex=True)
    t = result.t - result.t[0]
    for j, ax in enumerate(np.atleast_1d(axes)):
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
