"""Figures in the style of the paper's Figures 3-8 (matplotlib, Agg backend).

* :func:`plot_estimates`: disturbance estimates per joint for several observers or
  tunings (Figures 3-6), optionally with each detector's thresholds (dashed),
  detection instants (dotted vertical lines) and ground-truth collision intervals
  (shaded) (Figures 7-8).

Each figure is meant to be readable on its own: a legend above the panels (never on
the data) names every trace and explains the dashed, dotted and shaded marks;
overlapping traces are drawn roughest first, so a smoother estimate stays visible on
top of a noisier one; the ground-truth external torque is drawn over the estimates;
and a short event in a long window gets a zoomed panel beside the full view.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ursafe.errors import InputError
from ursafe.io import atomic_path

__all__ = ["plot_estimates", "zoom_window"]

#: Seconds after a contact excluded from the per-trace band (the estimates decay).
SETTLE = 0.5


def zoom_window(
    t: np.ndarray,
    collisions: Sequence[tuple[float, float]] | None = None,
    events: Sequence[Any] | None = None,
    before: float = 0.25,
    after: float = 0.6,
    ratio: float = 2.5,
) -> tuple[float, float] | None:
    """The time range worth a zoom: around the first contact, else the first detection.

    Returns ``None`` when there is nothing to zoom on, or when the window is already
    short (less than ``ratio`` times the zoom).

    Parameters
    ----------
    t : (N,) time [s].
    collisions : ground-truth ``(t_on, t_off)`` intervals.
    events : detection events (``t_start``, ``t_end``).
    before, after : seconds shown before the start and after the end of the event.
    ratio : smallest full-window / zoom ratio for which a zoom is drawn.
    """
    t = np.asarray(t, dtype=float)
    if t.size < 2:
        return None
    span = float(t[-1] - t[0])
    inside = [c for c in collisions or [] if t[0] <= c[0] <= t[-1]]
    if inside:
        on, off = min(inside)
    else:
        evs = [e for e in events or [] if t[0] <= e.t_start <= t[-1]]
        if not evs:
            return None
        first = min(evs, key=lambda e: e.t_start)
        on, off = first.t_start, max(first.t_start, getattr(first, "t_end", first.t_start))
    lo, hi = max(float(t[0]), on - before), min(float(t[-1]), off + after)
    if hi - lo <= 0 or span < ratio * (hi - lo):
        return None
    return lo, hi


def _roughness(x: np.ndarray) -> float:
    """Noise level of a trace: the standard deviation of its sample-to-sample change."""
    d = np.diff(np.asarray(x, dtype=float))
    return float(np.std(d)) if d.size else 0.0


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
    zoom: tuple[float, float] | str | None = "auto",
    notes: Sequence[tuple[float, str]] = (),
) -> None:
    """Write a figure of disturbance estimates, one panel per joint.

    Parameters
    ----------
    path : output image (PNG, PDF, SVG, ... by suffix); written atomically.
    t : (N,) time [s].
    estimates : label -> (N, n) estimates of the disturbance torque (Eq. 13) [N m].
    thresholds : label -> (lower, upper), drawn dashed in the label's colour; (n,)
        static or (N, n) time-varying bounds.
    events : objects with ``t_start``, ``joints`` and ``observer`` (e.g.
        :class:`~ursafe.detection.events.Event`): a dotted vertical line at each
        detection on the crossing joints' panels, in the observer's colour; without
        ground truth, each event's interval is shaded lightly.
    joints : 1-based joints to show (default: all).
    collisions : ground-truth ``(t_on, t_off)`` intervals, shaded grey.
    tau_ext : (N, n) ground-truth external torque, drawn in black over the estimates.
    title : figure title.
    time_origin : subtracted from every time on the axis (default ``t[0]``).
    zoom : ``(t0, t1)`` for a zoomed column beside the full view, ``"auto"`` (default:
        :func:`zoom_window`, a zoom only when the event is short against the window)
        or ``None`` (no zoom).
    notes : ``(time, text)`` written at the top of the first panel (e.g. the isolated
        link and estimated force of each event).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.artist import Artist
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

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
    win = zoom_window(t, collisions, events) if zoom == "auto" else zoom
    if win is not None and not isinstance(win, tuple | list):
        raise InputError(f"plot: zoom must be (t0, t1), 'auto' or None, got {zoom!r}")
    ncol = 2 if win is not None else 1
    fig, axes = plt.subplots(
        len(joints),
        ncol,
        sharex="col",
        squeeze=False,
        figsize=(8.0 + 3.5 * (ncol - 1), 1.9 * len(joints) + 1.3),
        gridspec_kw={"width_ratios": [2.2, 1.0]} if ncol == 2 else None,
    )
    quiet = np.ones(t.size, bool)  # away from the contacts (and the estimates' decay after)
    for on, off in collisions or []:
        quiet &= (t < on) | (t > off + SETTLE)
    for row, j in enumerate(joints):
        # per panel, roughest trace first, so a smoother one stays visible on top of it
        order = sorted(estimates, key=lambda lab: -_roughness(np.asarray(estimates[lab])[:, j - 1]))
        lw = {lab: 1.4 - 0.6 * k / max(1, len(order) - 1) for k, lab in enumerate(order)}
        for col in range(ncol):
            ax = axes[row, col]
            for on, off in collisions or []:
                ax.axvspan(on - t0, off - t0, color="0.82", lw=0, zorder=0)
            if not collisions:
                for e in events or []:
                    if j in e.joints:
                        t_end = getattr(e, "t_end", e.t_start)
                        ax.axvspan(e.t_start - t0, max(t_end, e.t_start + 0.02) - t0,
                                   color=colors.get(e.observer, "0.5"), alpha=0.12, lw=0,
                                   zorder=0)  # fmt: skip
            for k, lab in enumerate(order):
                ax.plot(tt, np.asarray(estimates[lab])[:, j - 1], color=colors[lab],
                        lw=lw[lab], alpha=0.9, zorder=2 + k)  # fmt: skip
            if tau_ext is not None:
                ax.plot(tt, np.asarray(tau_ext)[:, j - 1], color="k", lw=1.1, zorder=3 + len(order))
            for lab, (lo, hi) in (thresholds or {}).items():
                c = colors.get(lab, "0.4")
                for b in (np.asarray(lo), np.asarray(hi)):
                    if b.ndim == 2:  # time-varying bounds (N, n)
                        ax.plot(tt, b[:, j - 1], color=c, ls="--", lw=0.9, zorder=1)
                    else:
                        ax.axhline(float(b[j - 1]), color=c, ls="--", lw=0.9, zorder=1)
            for e in events or []:
                if j in e.joints:
                    tj = (e.joint_t_start.get(j, e.t_start) if hasattr(e, "joint_t_start")
                          else e.t_start)  # fmt: skip
                    ax.axvline(tj - t0, color=colors.get(e.observer, "0.3"), ls=":", lw=1.3,
                               zorder=20)  # fmt: skip
            ax.grid(True, lw=0.3)
            if col == 1 and win is not None:  # the zoom column (ncol == 2: win is set)
                sel = (t >= win[0]) & (t <= win[1])
                ax.set_xlim(win[0] - t0, win[1] - t0)
                ys = [np.asarray(estimates[lab])[sel, j - 1] for lab in order]
                if tau_ext is not None:
                    ys.append(np.asarray(tau_ext)[sel, j - 1])
                ys = [y[np.isfinite(y)] for y in ys if y.size]
                if ys and any(y.size for y in ys):
                    lo_y = min(float(y.min()) for y in ys if y.size)
                    hi_y = max(float(y.max()) for y in ys if y.size)
                    pad = 0.08 * (hi_y - lo_y) + 1e-9
                    ax.set_ylim(lo_y - pad, hi_y + pad)
            else:
                ax.set_ylabel(f"$\\hat\\tau_{{d,{j}}}$ [N m]")
                if len(estimates) > 1 and quiet.any():  # the bands differ: say by how much
                    peak = {
                        lab: float(np.nanmax(np.abs(np.asarray(v)[quiet, j - 1])))
                        for lab, v in estimates.items()
                    }
                    band = [
                        Line2D([], [], color=colors[lab], lw=1.3, label=f"±{peak[lab]:.2g}")
                        for lab in estimates
                    ]
                    ax.legend(handles=band, loc="center left", bbox_to_anchor=(1.0, 0.5),
                              fontsize=6.5, frameon=False, handlelength=1.2,
                              title="max |est|\naway from\ncontact" if collisions else "max |est|",
                              title_fontsize=6.5)  # fmt: skip
                if win is not None:
                    ax.axvspan(win[0] - t0, win[1] - t0, facecolor="none", edgecolor="0.7",
                               ls="-", lw=0.6, zorder=0)  # fmt: skip
    handles: list[Artist] = [
        Line2D([], [], color=colors[lab], lw=1.3, label=lab) for lab in estimates
    ]
    if tau_ext is not None:
        handles.append(Line2D([], [], color="k", lw=1.1, label="$\\tau_{ext}$ (ground truth)"))
    if thresholds:
        handles.append(Line2D([], [], color="0.3", ls="--", lw=0.9,
                              label="threshold (dashed, detector's colour)"))  # fmt: skip
    if events:
        handles.append(Line2D([], [], color="0.3", ls=":", lw=1.3,
                              label="detection instant (dotted)"))  # fmt: skip
    if collisions:
        handles.append(Patch(color="0.82", label="contact (ground truth)"))
    elif events:
        handles.append(Patch(color="0.5", alpha=0.2, label="detected event"))
    if win is not None:
        handles.append(Patch(facecolor="none", edgecolor="0.7", lw=0.6, label="zoomed range"))
    for tn, text in notes:  # the isolated link and force of each event
        axes[0, 0].annotate(
            text,
            (tn - t0, 1.0),
            xycoords=("data", "axes fraction"),
            fontsize=6,
            rotation=90,
            va="top",
            ha="right",
        )
    axes[-1, 0].set_xlabel(f"time [s] (from {t0:.3f} s)")
    if win is not None:  # ncol == 2
        axes[0, 1].set_title(f"zoom: {win[0] - t0:.2f} .. {win[1] - t0:.2f} s", fontsize=9)
        axes[-1, 1].set_xlabel("time [s]")
    height = fig.get_figheight()
    if title:
        import textwrap

        title = "\n".join(textwrap.wrap(title, int(9 * fig.get_figwidth())))
    title_in = 0.1 + 0.25 * title.count("\n") + 0.25 if title else 0.05
    longest = max(len(str(h.get_label())) for h in handles)
    ncol_leg = max(1, min(len(handles), 5, int(fig.get_figwidth() * 13 / (longest + 6))))
    rows = -(-len(handles) // ncol_leg)
    fig.legend(handles=handles, loc="upper center", ncol=ncol_leg, fontsize=7.5,
               frameon=False, bbox_to_anchor=(0.5, 1.0 - title_in / height))  # fmt: skip
    if title:
        fig.suptitle(title, y=1.0 - 0.06 / height, va="top")
    fig.tight_layout()
    fig.subplots_adjust(top=1.0 - (title_in + 0.2 * rows + 0.12) / height)
    suffix = os.path.splitext(os.fspath(path))[1] or ".png"
    with atomic_path(path, suffix=suffix) as tmp:
        fig.savefig(tmp, dpi=120, format=suffix.lstrip("."))
    plt.close(fig)
