"""The paper's observer and detection study (§3.3-3.4) on a set of logs.

The detectors, tunings and figures of the study, and its analysis built on the
detection stage (:mod:`ursafe.detection`): estimates with
:func:`~ursafe.detection.estimates.estimates_for_log`, static thresholds (paper
Eqs. 35-36) with :func:`~ursafe.detection.thresholds.fit.build_thresholds`, events with
:func:`~ursafe.detection.events.detect_events` under the config's ``[detection]``
settings, and the first detection per joint that Tables 4-5 list.

A log is replayed once per detector, each with model terms of its own, rather than
all detectors on one shared :class:`~ursafe.observers.base.LogTerms`: shared terms
form the momentum as M qd or by the fused kernel depending on which observer asks
first, which moves the estimates by ~1e-13 relative; one by one, the numbers of the
reports do not depend on the order of the detectors.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ursafe.workflows.paper import PAPER_TABLE3

if TYPE_CHECKING:
    from ursafe.detection.events import Event
    from ursafe.experiment.log import Log
    from ursafe.observers.base import Observer
    from ursafe.observers.dynamics import DynamicsModel
    from ursafe.settings import Settings

#: The observer tunings of Figures 3-6 (paper §3.3), as detector specs. The file of each
#: figure is in :data:`FIGURE_FILES`; Figures 7-8 are the collision figures.
FIGURE_TUNINGS: dict[str, list[str]] = {
    "Figure 3 (NDOB, convergence rate beta)": ["ndob:beta=5", "ndob:beta=30", "ndob:beta=60"],
    "Figure 4 (momentum observer, gain L(4,4))": [
        "momentum:gain=[90,50,50,20,90,40]",
        "momentum:gain=[90,50,50,90,90,40]",
        "momentum:gain=[90,50,50,300,90,40]",
    ],
    "Figure 5 (Kalman observer, disturbance covariance)": [
        "kalman:Q_tau=100",
        "kalman:Q_tau=1000",
        "kalman:Q_tau=10000",
    ],
    "Figure 6 (filtered dynamics, cut-off omega)": [
        "filtered:cutoff=10",
        "filtered:cutoff=20",
        "filtered:cutoff=60",
    ],
    "Sliding-mode observer (S1 scale)": [
        "sliding:S1=[20,30,20,30,20,30]",
        "sliding:S1=[80,120,80,120,80,120]",
    ],
}
#: File name (stem) of each tuning figure: the paper's number, or a name for ours.
FIGURE_FILES: dict[str, str] = dict(
    zip(
        FIGURE_TUNINGS,
        ["figure-3", "figure-4", "figure-5", "figure-6", "figure-sliding"],
        strict=True,
    )
)
#: Figure numbers of the two collision figures (paper Figures 7-8).
COLLISION_FIGURES = {"hard": 7, "soft": 8}
#: The detectors of Tables 4-5 and Figures 7-8 (paper: beta = 30, beta = 5, UR).
TABLE_DETECTORS = ["ndob:beta=30", "ndob:beta=5", "momentum", "filtered:cutoff=20", "ur"]
#: The detectors shown in Figures 7-8 (the fast and slow NDOB and the Eq. 38 baseline).
COLLISION_FIGURE_DETECTORS = ("ndob:beta=30", "ndob:beta=5", "ur")
#: Every detector spec of the study (figures and tables), in a fixed order.
ALL_SPECS = sorted({s for v in FIGURE_TUNINGS.values() for s in v} | set(TABLE_DETECTORS))

#: Per joint, the first detection time (None: none) and the first event's start (overall).
Crossings = tuple[list[float | None], float | None]


def estimates(
    model: DynamicsModel,
    gains: np.ndarray,
    log: Log,
    specs: Sequence[str],
    settings: Settings,
    where: str,
) -> dict[str, np.ndarray]:
    """Estimates of the detectors ``specs`` on ``log``, label -> (N, n) array.

    Observers take their defaults from ``settings``
    (:func:`~ursafe.detection.estimates.make_detector`); the Eq. (38) baseline ``ur`` is
    left out of the result when the log has no target current. Each detector replays the
    log with model terms of its own (see the module docstring).
    """
    from ursafe.detection.baseline import BASELINE_NAME
    from ursafe.detection.estimates import estimates_for_log, make_detector
    from ursafe.detection.specs import parse_spec

    has_target = getattr(log, "current_target", None) is not None
    detectors: dict[str, Observer | None] = {}
    for text in specs:
        spec = parse_spec(text)
        if spec.name == BASELINE_NAME:
            if has_target:
                detectors[spec.label] = None
        else:
            detectors[spec.label] = make_detector(spec, model, settings)
    out: dict[str, np.ndarray] = {}
    for label, det in detectors.items():
        out.update(estimates_for_log(log, model, gains, {label: det}, where=where))
    return out


def static_thresholds(
    model: DynamicsModel,
    gains: np.ndarray,
    free_logs: Sequence[tuple[str, Log]],
    specs: Sequence[str],
    settings: Settings,
) -> dict[str, Any]:
    """Static thresholds per detector (label ->
    :class:`~ursafe.detection.thresholds.bounds.Thresholds`) from the collision-free
    ``(name, log)`` pairs that support it, ``[thresholds]`` settings.

    The observers use every log, the Eq. (38) baseline the logs with a target current;
    a detector no log supports is left out. Order: that of ``specs``.
    """
    from ursafe.detection.baseline import BASELINE_NAME
    from ursafe.detection.settings import DetectionSettings
    from ursafe.detection.specs import parse_spec
    from ursafe.detection.thresholds.bounds import Thresholds
    from ursafe.detection.thresholds.fit import build_thresholds

    ds = DetectionSettings.from_config(settings).margin_rule()
    found: dict[str, Any] = {}
    for text in specs:
        spec = parse_spec(text)
        logs = [
            (name, lg)
            for name, lg in free_logs
            if spec.name != BASELINE_NAME or getattr(lg, "current_target", None) is not None
        ]
        if not logs:
            continue
        doc = build_thresholds(  # one detector at a time (module docstring)
            model,
            gains,
            logs,
            [spec],
            ds,
            config=settings,
        )
        found[spec.label] = Thresholds.from_dict(
            doc["detectors"][spec.label], where=f"thresholds of {spec.label}"
        )
    return found


def thresholds_table(th: dict[str, Any]) -> dict[str, Any]:
    """The bounds of every detector as JSON (label -> bounds, extremes, margins, noise):
    the reproduction's ``thresholds*.json`` (not a ``ursafe detect`` thresholds file)."""
    out = {}
    for label, t in th.items():
        d = t.to_dict()
        for key in ("observer", "params"):
            d.pop(key, None)
        out[label] = d
    return out


def detector_events(t: np.ndarray, est: np.ndarray, th: Any, settings: Settings) -> list[Event]:
    """Detection events of one estimate in a log, with the ``[detection]`` settings."""
    from ursafe.detection.events import detect_events
    from ursafe.detection.settings import DetectionSettings

    ds = DetectionSettings.from_config(settings)
    return detect_events(
        t, est, th.lower, th.upper, merge_gap=ds.merge_gap, warmup=ds.warmup,
        min_samples=ds.min_samples,
    )  # fmt: skip


def first_crossings(
    t: np.ndarray, est: np.ndarray, th: Any, t_from: float, settings: Settings
) -> Crossings:
    """Detection time per joint (first declared crossing at or after ``t_from``) and overall."""
    ev = [e for e in detector_events(t, est, th, settings) if e.t_start >= t_from]
    n = est.shape[1]
    per: list[float | None] = [None] * n
    for e in ev:
        for j, tj in e.joint_t_start.items():
            if per[j - 1] is None:
                per[j - 1] = max(tj, e.t_start)
    overall = ev[0].t_start if ev else None
    return per, overall


def collision_detections(
    model: DynamicsModel,
    gains: np.ndarray,
    log: Log,
    th: dict[str, Any],
    settings: Settings,
    kind: str,
    t_from: float,
    fig_path: Path,
    title: str,
    collisions: list[tuple[float, float]] | None = None,
    window: tuple[float, float] | None = None,
) -> dict[str, Crossings]:
    """Tables 4-5 rows and Figures 7-8 for one collision log: the first detection per
    joint of every table detector that has thresholds, and the figure of the fast and
    slow NDOB and the Eq. 38 baseline with their bands and detection instants."""
    from ursafe.workflows.figures import collision_figure

    est_all = estimates(model, gains, log, [s for s in TABLE_DETECTORS if s in th], settings, kind)
    rows = {s: first_crossings(log.t, est, th[s], t_from, settings) for s, est in est_all.items()}
    show = [s for s in COLLISION_FIGURE_DETECTORS if s in est_all]
    collision_figure(
        fig_path, log, {s: est_all[s] for s in show}, {s: th[s] for s in show}, rows,
        collisions=collisions, title=title, window=window,
    )  # fmt: skip
    return rows


def step_times(
    model: DynamicsModel, gains: np.ndarray, log: Log, settings: Settings, n_steps: int = 1500
) -> dict[str, float]:
    """Mean streaming step time (ms) of each observer of Table 3 on the first samples of a log."""
    from ursafe.detection.estimates import make_detector
    from ursafe.detection.specs import parse_spec

    out = {}
    k = min(n_steps, log.t.size - 1)
    tau = log.current * gains
    dt = np.diff(log.t)
    for name in PAPER_TABLE3:
        obs = make_detector(parse_spec(name), model, settings)
        obs.reset()
        obs.step(log.q[0], log.qd[0], tau[0], float(dt[0]))
        t0 = time.perf_counter()
        for i in range(1, k):
            obs.step(log.q[i], log.qd[i], tau[i], float(dt[i - 1]))
        out[name] = (time.perf_counter() - t0) / (k - 1) * 1e3
    return out


def batch_times(
    model: DynamicsModel, gains: np.ndarray, log: Log, settings: Settings, repeats: int = 3
) -> dict[str, float]:
    """Batch replay time per sample (us) of each observer of Table 3, model terms
    included; best of ``repeats``."""
    from ursafe.detection.estimates import make_detector
    from ursafe.detection.specs import parse_spec

    out = {}
    for name in PAPER_TABLE3:
        obs = make_detector(parse_spec(name), model, settings)
        best = np.inf
        for _ in range(repeats):
            t0 = time.perf_counter()
            obs.replay(log.t, log.q, log.qd, log.current * gains)
            best = min(best, time.perf_counter() - t0)
        out[name] = best / log.t.size * 1e6
    return out
