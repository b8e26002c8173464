"""Figures in the style of the paper's Figures 3-8 (matplotlib, Agg backend).

* :func:`plot_estimates`: disturbance estimates per joint for several observers or
  tunings (Figures 3-6), optionally with each detector's thresholds (dashed),
  detection instants (vertical lines) and ground-truth collision intervals
  (shaded) (Figures 7-8).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ursafe.errors import InputError
from ursafe.io import atomic_path

__all__ = ["plot_estimates"]


def plot_estimates(
    path: str | os.PathLike[str],
    t: np.ndarray,
    estimates: Mapping[str, np.ndarray],
    thresholds: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None,
    events: Sequence[Any] | None = None,
    joints: Sequence[int] | None = None,
    collisions: Sequence[tuple[float, float]] | None = None,
    tau_ext: np.ndarray | None = None,
    title: str | None = None,
    time_origin: float | None = None,
    notes: Sequence[tuple[float, str]] = (),
) -> None:
    """Write a figure of disturbance estimates, one panel per joint.

    Parameters
    ----------
    path : output image (PNG, PDF, SVG, ... by suffix); written atomically.
    t : (N,) time [s].
    estimates : label -> (N, n) estimates (one line per label).
    thresholds : label -> (lower, upper), drawn dashed in the label's colour; (n,)
        static or (N, n) time-varying bounds.
    events : objects with ``t_start``, ``joints`` and ``observer`` (e.g.
        :class:`~ursafe.detection.events.Event`): a vertical line at each detection
        on the crossing joints' panels, in the observer's colour.
    joints : 1-based joints to show (default: all).
    collisions : ground-truth ``(t_on, t_off)`` intervals, shaded.
    tau_ext : (N, n) ground-truth external torque, drawn in black.
    title : figure title.
    time_origin : subtracted from every time on the axis (default ``t[0]``).
    notes : ``(time, text)`` written at the top of the first panel (e.g. the isolated
        link and estimated force of each event).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not estimates:
        raise InputError("plot: no estimates to draw")
    t = np.asarray(t, dtype=float)
    n = next(iter(estimates.values())).shape[1]
    joints = list(joints) if joints else list(range(1, n + 1))
    if any(not 1 <= j <= n for j in joints):
        raise InputError(f"plot: joints must be in 1..{n}, got {joints}")
    t0 = float(t[0]) if time_origin is None else float(time_origin)
    tt = t - t0
    colors = {lab: f"C{i % 10}" for i, lab in enumerate(estimates)}
    if thresholds:
        for lab in thresholds:
            colors.setdefault(lab, f"C{len(colors) % 10}")
    fig, axes = plt.subplots(
        len(joints), 1, sharex=True, squeeze=False, figsize=(8.0, 1.9 * len(joints) + 0.8)
    )
    for ax, j in zip(axes[:, 0], joints, strict=True):
        for on, off in collisions or []:
            ax.axvspan(on - t0, off - t0, color="0.85", lw=0)
        if tau_ext is not None:
            ax.plot(tt, np.asarray(tau_ext)[:, j - 1], color="k", lw=0.8, label="tau_ext")
        for lab, est in estimates.items():
            ax.plot(tt, np.asarray(est)[:, j - 1], color=colors[lab], lw=0.9, label=lab)
        for lab, (lo, hi) in (thresholds or {}).items():
            c = colors.get(lab, "0.4")
            for b in (np.asarray(lo), np.asarray(hi)):
                if b.ndim == 2:  # time-varying bounds (N, n)
                    ax.plot(tt, b[:, j - 1], color=c, ls="--", lw=0.8)
                else:
                    ax.axhline(float(b[j - 1]), color=c, ls="--", lw=0.8)
        for e in events or []:
            if j in e.joints:
                tj = e.joint_t_start.get(j, e.t_start) if hasattr(e, "joint_t_start") else e.t_start
                ax.axvline(tj - t0, color=colors.get(e.observer, "0.3"), ls=":", lw=1.0)
        ax.set_ylabel(f"$\\hat\\tau_{{d,{j}}}$ [N m]")
        ax.grid(True, lw=0.3)
    for tn, text in notes:
        axes[0, 0].annotate(
            text,
            (tn - t0, 1.0),
            xycoords=("data", "axes fraction"),
            fontsize=6,
            rotation=90,
            va="top",
            ha="right",
        )
    axes[0, 0].legend(loc="upper right", fontsize=7, ncol=min(4, len(estimates) + 1))
    axes[-1, 0].set_xlabel(f"time [s] (from {t0:.3f} s)")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    suffix = os.path.splitext(os.fspath(path))[1] or ".png"
    with atomic_path(path, suffix=suffix) as tmp:
        fig.savefig(tmp, dpi=120, format=suffix.lstrip("."))
    plt.close(fig)
