"""The figures of the reproduction: observer estimates per tuning (paper Figures 3-6)
and thresholds with detection instants on a collision (Figures 7-8).

Figure 1 (the excitation trajectory) is :func:`ursafe.trajectory.plot.plot_trajectory`,
Figure 2 (validation) :func:`ursafe.validation.validate.plot_validation`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from ursafe.detection.events import Event
    from ursafe.experiment.log import Log


def plot_window(
    path: Path,
    log: Log,
    estimates: Mapping[str, np.ndarray],
    thresholds: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None,
    events: list[Event] | None = None,
    collisions: list[tuple[float, float]] | None = None,
    joints: Sequence[int] = (2, 4),
    title: str = "",
    window: tuple[float, float] | None = None,
) -> None:
    """Figure of estimates of ``joints``; ``window`` = (t0, t1) zooms on a time range
    (as the paper does)."""
    from ursafe.detection.plots import plot_estimates

    t = np.asarray(log.t)
    sel = np.ones(t.size, bool) if window is None else (t >= window[0]) & (t <= window[1])
    tau_ext = getattr(log, "tau_ext", None)
    plot_estimates(
        path,
        t[sel],
        {k: v[sel] for k, v in estimates.items()},
        thresholds=thresholds,
        events=events,
        joints=list(joints),
        collisions=collisions,
        tau_ext=None if tau_ext is None else np.asarray(tau_ext)[sel],
        title=title,
    )


def tuning_figure(
    path: Path,
    log: Log,
    estimates: Mapping[str, np.ndarray],
    title: str,
    collisions: list[tuple[float, float]] | None = None,
    window: tuple[float, float] | None = None,
) -> None:
    """One of Figures 3-6: the estimates of several tunings of an observer, joints 2 and 4."""
    plot_window(path, log, estimates, collisions=collisions, title=title, window=window)


def collision_figure(
    path: Path,
    log: Log,
    estimates: Mapping[str, np.ndarray],
    thresholds: Mapping[str, Any],
    crossings: Mapping[str, tuple[list[float | None], float | None]],
    collisions: list[tuple[float, float]] | None = None,
    title: str = "",
    window: tuple[float, float] | None = None,
) -> None:
    """Figures 7-8: the estimates with their static bands and each detector's first
    detection instant (on the joints that crossed), joints 1-4."""
    from ursafe.detection.events import Event

    events = [
        Event(v[1], v[1], [j + 1 for j, x in enumerate(v[0]) if x is not None], lab, 0.0, 1)
        for lab, v in crossings.items()
        if v[1] is not None and lab in estimates
    ]
    plot_window(
        path,
        log,
        estimates,
        thresholds={s: (thresholds[s].lower, thresholds[s].upper) for s in estimates},
        events=events,
        collisions=collisions,
        joints=(1, 2, 3, 4),
        title=title,
        window=window,
    )
