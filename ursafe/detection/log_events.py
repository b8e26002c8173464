"""The events of one log's detectors (:func:`~ursafe.detection.engine.detect_log`).

Each detector's estimate (replayed or given), the drift removed, its bounds widened
where the log is noisier than the calibration (:func:`noise_factor`), its events;
the events together and per dual detector; the report's ``baseline`` and
``ground_truth`` parts.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from ursafe.detection.baseline import BASELINE_NAME
from ursafe.detection.drift import DriftReport, adapt_log, supports_drift
from ursafe.detection.estimates import estimates_for_log
from ursafe.detection.events import (
    Event,
    collision_intervals,
    combine_events,
    detect_events,
    evaluate,
)
from ursafe.detection.settings import DetectionSettings
from ursafe.detection.thresholds.bounds import Thresholds
from ursafe.errors import InputError
from ursafe.observers import Observer
from ursafe.observers.dynamics import DynamicsModel

if TYPE_CHECKING:
    from ursafe.experiment.log import Log
    from ursafe.observers.dynamics import RobotDynamics

__all__ = [
    "NOISE_SLACK",
    "Combined",
    "DetectorEvents",
    "baseline_entry",
    "combined_events",
    "detector_events",
    "ground_truth",
    "log_estimates",
    "noise_factor",
]


def log_estimates(
    log: Log,
    model: DynamicsModel,
    gains: np.ndarray,
    observers: dict[str, Observer | None],
    estimates: Mapping[str, np.ndarray] | None,
    log_name: str,
) -> dict[str, np.ndarray]:
    """label -> (N, n) estimate of every detector, in the order of ``observers``: those
    of ``estimates`` kept, the others replayed."""
    if estimates is None:
        return estimates_for_log(log, model, gains, observers, where=log_name)
    # precomputed (detect_logs): replay only what is missing, keep the order
    rest = {lab: o for lab, o in observers.items() if lab not in estimates}
    more = estimates_for_log(log, model, gains, rest, where=log_name) if rest else {}
    return {lab: more[lab] if lab in more else estimates[lab] for lab in observers}


@dataclass
class DetectorEvents:
    """Each detector's events (``per``, label -> events) and the drift reports of the
    adapted ones (``drift``)."""

    per: dict[str, list[Event]]
    drift: list[DriftReport]


def detector_events(
    log: Log,
    t: np.ndarray,
    est: dict[str, np.ndarray],
    observers: Mapping[str, Observer | None],
    dets: Mapping[str, Thresholds],
    thresholds: Mapping[str, Any],
    model: DynamicsModel,
    st: DetectionSettings,
    log_name: str,
    warnings: list[str],
) -> DetectorEvents:
    """The events of every detector against its bounds: the drift removed first
    (``est`` holds the adapted estimates after), the bounds widened where the log is
    noisier than the calibration (a warning each)."""
    per: dict[str, list[Event]] = {}
    drift_reports: list[DriftReport] = []
    cache: dict[str, Any] = {}
    warmup = st.warmup
    adapt = st.drift.enabled and supports_drift(model)
    for lab in observers:
        th = dets[lab]
        lower, upper = th.bounds(t, log.qd)
        ob = observers[lab]
        if ob is not None and adapt:  # remove the slow model error first
            cal = th.params.get("drift") or {}
            # adapt: supports_drift found the Eq. 3 friction in the model's pi, which
            # only the robot model (RobotDynamics) has
            est[lab], drep = adapt_log(
                t, log.q, log.qd, est[lab], lower, upper, cast("RobotDynamics", model), ob,
                st.drift, warmup=warmup, detector=lab, cache=cache, theta0=cal.get("theta"),
                spread0=cal.get("spread"), half=0.5 * (th.upper - th.lower),
                rate_hz=(thresholds.get("envelope") or {}).get("rate"),
            )  # fmt: skip
            drift_reports.append(drep)
        if ob is not None and th.noise_hf_warmup is not None:  # noisier than calibrated
            lower, upper = _noise_widened(
                lab, est[lab], t, lower, upper, th.noise_hf_warmup, warmup, log_name, warnings
            )
        per[lab] = detect_events(
            t,
            est[lab],
            lower,
            upper,
            observer=lab,
            merge_gap=st.merge_gap,
            warmup=warmup,
            min_samples=st.min_samples,
        )
    return DetectorEvents(per, drift_reports)


#: Bounds widen only for an estimate noisier than the calibration's by this factor.
NOISE_SLACK = 1.15


def _noise_widened(
    lab: str,
    est: np.ndarray,
    t: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    noise_hf: np.ndarray,
    warmup: float,
    log_name: str,
    warnings: list[str],
) -> tuple[np.ndarray, np.ndarray]:
    """The bounds after the warm-up scaled by the ratio of the log's high-frequency
    estimate noise in the warm-up to the calibration's in its warm-up, per joint, where
    it exceeds :data:`NOISE_SLACK` (a heavier tool, another speed: the noise passes
    through :math:`M(q)` and the velocity). Causal, as the monitor does it
    (:func:`noise_factor`). Reported as a warning."""
    factor = noise_factor(est, t, noise_hf, warmup)
    if np.all(factor == 1.0):
        return lower, upper
    joints = ", ".join(f"{j + 1}: {f:.2f}x" for j, f in enumerate(factor) if f > 1.0)
    warnings.append(
        f"{log_name}: {lab}'s estimate is noisier than at calibration (joint {joints}): "
        "its bounds are widened by that factor"
    )
    after = (t >= t[0] + warmup)[:, None]
    return np.where(after, lower * factor, lower), np.where(after, upper * factor, upper)


def noise_factor(est: np.ndarray, t: np.ndarray, noise_hf: Any, warmup: float) -> np.ndarray:
    """Per-joint factor (>= 1) on the bounds: the robust high-frequency noise of the
    estimate over the warm-up (:func:`~ursafe.detection.thresholds.fit.hf_noise_std`,
    not raised by a contact's few samples) over the calibration's over its warm-up,
    where the ratio exceeds :data:`NOISE_SLACK`; 1 elsewhere."""
    from ursafe.detection.thresholds.fit import hf_noise_std

    level = hf_noise_std([np.asarray(est, dtype=float)], [np.asarray(t, dtype=float)], 0.0, warmup)
    ratio = level / np.maximum(np.asarray(noise_hf, dtype=float), 1e-12)
    return np.where(ratio > NOISE_SLACK, ratio, 1.0)


@dataclass
class Combined:
    """The observers' labels (``ours``, the baseline left out), their events by start
    (``ours_events``), merged into collisions (``combined``) and per dual detector
    (``combo_events``, joined label -> events)."""

    ours: list[str]
    ours_events: list[Event]
    combined: list[Event]
    combo_events: dict[str, list[Event]]


def combined_events(
    per: Mapping[str, list[Event]],
    observers: Mapping[str, Observer | None],
    combos: Sequence[Sequence[str]],
    merge_gap: float,
    log_name: str,
) -> Combined:
    """The observers' events together and per dual detector.

    Raises
    ------
    InputError
        A dual detector whose members cannot run on this log.
    """
    ours = [lab for lab in observers if observers[lab] is not None]
    ours_events = sorted((e for lab in ours for e in per[lab]), key=lambda e: e.t_start)
    combined = combine_events(ours_events, merge_gap=merge_gap, label="+".join(ours))
    for c in combos:
        absent = [lab for lab in c if lab not in per]
        if absent:
            raise InputError(f"{log_name}: dual detector member(s) {absent} cannot run on this log")
    combo_events = {
        "+".join(c): combine_events(
            sorted((e for lab in c for e in per[lab]), key=lambda e: e.t_start),
            merge_gap=merge_gap,
            label="+".join(c),
        )
        for c in combos
    }
    return Combined(ours, ours_events, combined, combo_events)


def baseline_entry(
    per: Mapping[str, list[Event]], baseline_label: str | None, where: str, warnings: list[str]
) -> dict[str, Any]:
    """The report's ``baseline`` (the Eq. 38 estimate of a log with target currents);
    a warning when the file has no thresholds for it."""
    b = baseline_label if baseline_label in per else None
    entry = {
        "label": baseline_label or BASELINE_NAME,
        "equation": "Eq. 38: diag(K) (I_target - I_real)",
        "thresholded": b is not None,
        "events": [e.to_dict() for e in per[b]] if b else [],
        "first_detection": per[b][0].t_start if b and per[b] else None,
    }
    if b is None:
        warnings.append(
            f"{where} has no thresholds for the baseline {BASELINE_NAME!r}: its estimate is "
            "computed but not thresholded"
        )
    return entry


def ground_truth(
    t: np.ndarray,
    collision: np.ndarray,
    tau_ext: np.ndarray | None,
    per: Mapping[str, list[Event]],
    ev: Combined,
    tolerance: float,
) -> dict[str, Any]:
    """The report's ``ground_truth``: the labelled collisions and how each detector,
    the combined events and each dual detector found them."""
    return {
        "collisions": [{"t_on": a, "t_off": b} for a, b in collision_intervals(t, collision)],
        "per_detector": {lab: evaluate(per[lab], t, collision, tolerance, tau_ext) for lab in per},
        "combined": evaluate(ev.combined, t, collision, tolerance, tau_ext),
        "combos": {
            lab: evaluate(evs, t, collision, tolerance, tau_ext)
            for lab, evs in ev.combo_events.items()
        },
        "tolerance": tolerance,
    }
