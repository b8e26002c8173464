"""The drift removed from one detector's estimate of a whole log (:func:`adapt_log`)
and the drift of the calibration runs (:func:`calibrate_drift`)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from ursafe.detection.drift.columns import disturbance_rate, drift_regressor, filtered_columns
from ursafe.detection.drift.report import DriftReport
from ursafe.detection.drift.settings import DriftSettings
from ursafe.detection.drift.tracker import DriftTracker, adapt_estimate

if TYPE_CHECKING:
    from ursafe.experiment.log import Log
    from ursafe.observers.dynamics import RobotDynamics

__all__ = ["adapt_log", "calibrate_drift", "median_rate"]


def median_rate(t: np.ndarray) -> float:
    """The log's sample rate [Hz] from its median step."""
    dt = float(np.median(np.diff(np.asarray(t, dtype=float)))) if len(t) > 1 else 0.002
    return 1.0 / dt if dt > 0 else 500.0


def adapt_log(
    t: np.ndarray,
    q: np.ndarray,
    qd: np.ndarray,
    estimate: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    model: RobotDynamics,
    observer: Any,
    settings: DriftSettings,
    *,
    warmup: float,
    detector: str = "detector",
    cache: dict[str, Any] | None = None,
    theta0: Any = None,
    spread0: Any = None,
    half: Any = None,
    rate_hz: float | None = None,
) -> tuple[np.ndarray, DriftReport]:
    """:func:`adapt_estimate` of one detector on one log, from its samples.

    ``cache`` (a dict kept by the caller for one log) holds the drift columns between
    detectors of the same log. ``half``: (n,) half-widths of the detector's static
    bounds (default: the median half-width of ``lower``, ``upper``). ``rate_hz``: the
    sample rate of the observer's disturbance rate (:func:`disturbance_rate`; default
    the log's median rate; ``detect`` and the monitor give the calibration's).
    """
    cache = {} if cache is None else cache
    shape = np.shape(estimate)
    lower = np.broadcast_to(np.asarray(lower, dtype=float), shape)
    upper = np.broadcast_to(np.asarray(upper, dtype=float), shape)
    if "phi" not in cache:
        cache["phi"] = drift_regressor(model, q, qd, payload=settings.payload)
    phi, mom, names = cache["phi"]
    key = f"rate:{id(observer)}"
    if key not in cache:
        hz = median_rate(t) if rate_hz is None else float(rate_hz)
        cache[key] = disturbance_rate(observer, model, hz, q0=q[0])
    if cache[key] is None:  # a band-pass observer: nothing slow reaches its estimate
        return np.asarray(estimate, dtype=float), DriftReport(
            detector=detector, note="not adapted: the estimate holds no constant part"
        )
    phif = filtered_columns(phi, mom, np.asarray(t, dtype=float), cache[key])
    if half is None:
        half = np.median(0.5 * (upper - lower), axis=0)
    tracker = DriftTracker(names, half, settings, warmup, theta0, spread0, detector)
    return adapt_estimate(t, estimate, phif, lower, upper, tracker)


def calibrate_drift(
    logs: list[tuple[Log, np.ndarray]],
    lower: np.ndarray,
    upper: np.ndarray,
    model: RobotDynamics,
    observer: Any,
    settings: DriftSettings,
    *,
    warmup: float,
) -> tuple[list[np.ndarray], list[float] | None, list[float] | None]:
    """The drift of the calibration runs themselves, for the thresholds.

    Each collision-free ``(log, estimate)`` is adapted from zero; the mean of their
    final estimates is the calibration's drift ``theta_cal`` (the structured error the
    model has on this robot as calibrated); each log is then adapted again starting
    from ``theta_cal``. Returns the adapted estimates (what the bounds are fitted on)
    ``theta_cal`` and how far the estimate wandered from it on these runs (the
    thresholds file's ``drift`` ``theta`` and ``spread``).
    """
    finals = []
    for log, est in logs:
        _, rep = adapt_log(
            log.t, log.q, log.qd, est, lower, upper, model, observer, settings, warmup=warmup
        )
        if rep.note:  # not adapted (a band-pass observer)
            return [est for _, est in logs], None, None
        finals.append(np.asarray(rep.theta))
    theta_cal = np.mean(finals, axis=0)
    out = []
    spread = np.zeros_like(theta_cal)
    for log, est in logs:
        a, rep = adapt_log(
            log.t, log.q, log.qd, est, lower, upper, model, observer, settings,
            warmup=warmup, theta0=theta_cal,
        )  # fmt: skip
        out.append(a)
        spread = np.maximum(spread, rep.spread)
    return out, theta_cal.tolist(), spread.tolist()
