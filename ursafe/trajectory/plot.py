"""Plot a trajectory's q, qd, qdd per joint against its limits (matplotlib, no display)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ursafe.io import atomic_path
from ursafe.trajectory.fourier import N_JOINTS, Trajectory, time_grid
from ursafe.trajectory.limits import Limits, check_trajectory


def plot_trajectory(
    traj: Trajectory,
    path: str | os.PathLike[str],
    limits: Limits | None = None,
    cond: float | None = None,
    dt: float = 0.01,
    title: str | None = None,
) -> Path:
    """Write a 3 × 6 figure (q, qd, qdd for each joint) with the limits dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = time_grid(traj.period, dt)
    q, qd, qdd = traj.evaluate(t)
    fig, axes = plt.subplots(3, N_JOINTS, figsize=(18, 8), sharex=True, constrained_layout=True)
    rows = (("q [rad]", q), ("qd [rad/s]", qd), ("qdd [rad/s²]", qdd))
    rep = check_trajectory(traj, limits) if limits is not None else None
    for r, (label, data) in enumerate(rows):
        for j in range(N_JOINTS):
            ax = axes[r, j]
            ax.plot(t, data[:, j], lw=1.0, color="C0")
            if limits is not None:
                if r == 0:
                    bounds = (limits.q_min[j], limits.q_max[j])
                elif r == 1:
                    bounds = (-limits.qd_max[j], limits.qd_max[j])
                else:
                    bounds = (-limits.qdd_max[j], limits.qdd_max[j])
                for b in bounds:
                    ax.axhline(b, color="C3", ls="--", lw=0.8)
            if r == 0:
                ax.set_title(f"joint {j + 1}")
            if j == 0:
                ax.set_ylabel(label)
            if r == 2:
                ax.set_xlabel("t [s]")
            ax.grid(alpha=0.3)
    head = title or f"N = {traj.harmonics}, T = {traj.period:g} s"
    if cond is not None:
        head += f", cond(W_b) = {cond:.2f}"
    if rep is not None:
        head += ", within limits" if rep.within_limits else ", LIMITS VIOLATED"
        head += (
            f" (max |qd|/limit {np.max(rep.qd_ratio):.3f}, max |qdd|/limit "
            f"{np.max(rep.qdd_ratio):.3f})"
        )
    fig.suptitle(head)
    if limits is not None:
        from matplotlib.lines import Line2D

        fig.legend(
            handles=[
                Line2D([], [], color="C0", lw=1.0, label="trajectory (Eq. 4)"),
                Line2D([], [], color="C3", ls="--", lw=0.8, label="limit (dashed)"),
            ],
            loc="upper right",
            ncol=2,
            fontsize=8,
            frameon=False,
        )
    out = Path(path)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, dpi=110, format=out.suffix.lstrip(".") or "png")
    plt.close(fig)
    return out
