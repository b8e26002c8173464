"""Fitting a thresholds file from collision-free logs: every detector's bounds
(paper §3.4; static, dynamic or for a stated false-alarm rate)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from ursafe.detection.baseline import BASELINE_NAME
from ursafe.detection.drift import (
    adapt_log,
    calibrate_drift,
    drift_regressor_names,
    supports_drift,
)
from ursafe.detection.envelope import calibration_envelope
from ursafe.detection.estimates import (
    estimates_for_log,
    log_terms,
    make_detector,
    model_sha256,
)
from ursafe.detection.isolation import decoupled_estimate, decoupled_statistics
from ursafe.detection.settings import DetectionSettings
from ursafe.detection.specs import THRESHOLD_KINDS, DetectorSpec
from ursafe.detection.thresholds.bounds import Thresholds
from ursafe.detection.thresholds.dynamic import compute_dynamic_thresholds
from ursafe.detection.thresholds.file import THRESHOLDS_SCHEMA
from ursafe.detection.thresholds.static import compute_thresholds
from ursafe.errors import InputError
from ursafe.model.payload import Payload, log_payload
from ursafe.observers import Observer
from ursafe.observers.dynamics import DynamicsModel
from ursafe.settings import Settings, as_settings

if TYPE_CHECKING:
    from ursafe.experiment.log import Log
    from ursafe.observers.dynamics import RobotDynamics

__all__ = ["build_thresholds", "hf_noise_std"]

#: Window of the centred moving average whose residual is the estimate's
#: high-frequency noise (:func:`hf_noise_std`) [s].
HF_WINDOW = 0.05


def hf_noise_std(
    series: Sequence[np.ndarray],
    times: Sequence[np.ndarray],
    warmup: float,
    until: float | None = None,
) -> np.ndarray:
    """Per-joint robust standard deviation (1.4826 x MAD) of the estimates'
    high-frequency part: the residual of a centred moving average over
    :data:`HF_WINDOW` seconds, after the warm-up (or, with ``until``, of the samples
    from ``warmup`` to ``until`` seconds after each log's start), over all logs. It sets the noise
    margin of static bounds (the extremes of an unseen run of the same task differ
    from the fitted run's by a fraction of it) and, at detection, the noise ratio of a
    log to its calibration."""
    parts = []
    for x, t in zip(series, times, strict=True):
        keep = np.asarray(t) >= t[0] + warmup
        if until is not None:
            keep &= np.asarray(t) < t[0] + until
        x = np.asarray(x, dtype=float)[keep]
        if x.shape[0] < 3:
            continue
        dt = float(np.median(np.diff(t)))
        k = max(3, int(round(HF_WINDOW / dt)) | 1)
        if x.shape[0] <= 2 * k:
            continue
        c = np.cumsum(np.vstack([np.zeros((1, x.shape[1])), x]), axis=0)
        smooth = (c[k:] - c[:-k]) / k  # (N - k + 1, n), centred at index i + k // 2
        parts.append(x[k // 2 : k // 2 + smooth.shape[0]] - smooth)
    if not parts:
        return np.zeros(series[0].shape[1])
    r = np.concatenate(parts, axis=0)
    # robust: 1.4826 x the median absolute deviation (a contact's samples do not count)
    return 1.4826 * np.median(np.abs(r - np.median(r, axis=0)), axis=0)


def _calibration_payload(logs: Sequence[tuple[str, Log]], st: DetectionSettings) -> Payload:
    """The one payload of the collision-free logs (the configured one if set)."""
    if st.payload is not None:
        return st.payload
    found = [(name, log_payload(lg, name)) for name, lg in logs]
    first_name, first = found[0]
    for name, p in found[1:]:
        if not p.same_as(first):
            raise InputError(
                f"thresholds: {first_name} declares {first.describe()} but {name} declares "
                f"{p.describe()}: fit one thresholds file per payload"
            )
    return first


def build_thresholds(
    model: DynamicsModel,
    gains: np.ndarray,
    logs: Sequence[tuple[str, Log]],
    specs: Sequence[DetectorSpec],
    settings: DetectionSettings | None = None,
    *,
    config: Settings | Mapping[str, Any] | None = None,
    config_defaults: bool = True,
    model_path: str = "",
    pi: np.ndarray | None = None,
    dual: Sequence[Sequence[str]] = (),
) -> dict[str, Any]:
    """Thresholds document from collision-free logs
    (:mod:`~ursafe.detection.thresholds.file`).

    Parameters
    ----------
    model : DynamicsModel. gains : (n,) drive gains.
    logs : ``(name, Log)`` pairs of collision-free runs.
    specs : detectors.
    settings : margins, warm-up (``margin``, ``abs_margin``, ``threshold_warmup``:
        :func:`~ursafe.detection.thresholds.static.compute_thresholds`), the threshold kind of
        the specs without an ``@kind`` suffix (``threshold_kind``: static, or dynamic
        with ``qdd_cutoff``, :mod:`ursafe.detection.thresholds.dynamic`), the outlier check
        (``outlier_ratio``, :func:`~ursafe.detection.thresholds.static.check_outliers`) and,
        with a ``false_alarm_rate``, static bounds from an extreme-value fit of block
        maxima (:func:`~ursafe.detection.thresholds.false_alarm.calibrate_bounds`, with ``block``,
        ``min_samples`` (the detection debounce), ``false_alarm_bootstrap``,
        ``false_alarm_seed`` and ``false_alarm_phases``). Default
        :class:`~ursafe.detection.settings.DetectionSettings`.
    config : the settings (or a merged config mapping, converted at once; None: the
        built-in config) of the observers' defaults (``[observers.NAME]``).
    config_defaults : False: the observer classes' own defaults instead of the config's
        (:func:`~ursafe.detection.estimates.make_detector`).
    model_path, pi : recorded.
    dual : ``(FAST, SLOW)`` label pairs recorded for ``detect``; both must be among
        ``specs``.
    """
    config = as_settings(config)
    cfg_s = settings if settings is not None else DetectionSettings()
    labels = _check_detectors(logs, specs, cfg_s.threshold_kind, dual)
    payload = _calibration_payload(logs, cfg_s)
    if not payload.is_none:  # the observers see the model with the calibration's payload
        # a payload is added to the robot model's inertial parameters: a RobotDynamics
        # (another model raises AttributeError here, as it always did)
        model = cast("RobotDynamics", model).with_payload(payload)
    detectors: dict[str, Observer | None] = {}
    for s in specs:
        detectors[s.label] = (
            None
            if s.name == BASELINE_NAME
            else make_detector(s, model, config, config_defaults=config_defaults)
        )
    cal = _calibration_estimates(logs, model, gains, labels, detectors, cfg_s.isolation.rate)
    doc: dict[str, Any] = {
        "schema": THRESHOLDS_SCHEMA,
        "model": model_path,
        "model_sha256": model_sha256(pi, gains) if pi is not None else None,
        "friction_eps": getattr(model, "friction_eps", None),
        "logs": [name for name, _ in logs],
        "margin": cfg_s.margin,
        "abs_margin": cfg_s.abs_margin,
        "warmup": cfg_s.threshold_warmup,
        "threshold_kind": cfg_s.threshold_kind,
        "noise_margin": cfg_s.noise_margin,
        "payload": payload.to_dict(),
        "envelope": calibration_envelope([lg for _, lg in logs], model, payload.to_dict()),
        "drift": cfg_s.drift.to_dict(),
        "detectors": {},
    }
    if cfg_s.false_alarm_per_hour is not None:
        doc["false_alarm_rate"] = float(cfg_s.false_alarm_per_hour)
    if dual:
        doc["dual"] = [list(pair) for pair in dual]
    drift_on = cfg_s.drift.enabled and supports_drift(model)
    # used only when drift_on: supports_drift found the Eq. 3 friction in the model's pi,
    # which only the robot model (RobotDynamics) has
    dmodel = cast("RobotDynamics", model)
    for s in specs:
        obs = detectors[s.label]
        raw_series = cal.series[s.label]
        drift_theta = None
        if drift_on and obs is not None:  # bounds of the drift-adapted estimate
            cal.series[s.label], drift_theta = _drift_adapted(
                raw_series, logs, cal.times, dmodel, obs, cfg_s
            )
        th = _bounds(s, cal.series[s.label], logs, cal.times, cfg_s)
        _noise_statistics(th, cal.series[s.label], cal.decoupled.get(s.label), cal.times, cfg_s)
        th.params = {
            "observer": s.name,
            "params": {} if obs is None else obs.params,
        }
        if drift_theta is not None:  # how far it wanders on these runs, with these bounds
            assert obs is not None
            th.params["drift"] = _drift_params(
                th, logs, raw_series, drift_theta, dmodel, obs, cfg_s
            )
        doc["detectors"][s.label] = th.to_dict()
    return doc


def _check_detectors(
    logs: Sequence[tuple[str, Log]],
    specs: Sequence[DetectorSpec],
    kind: str,
    dual: Sequence[Sequence[str]],
) -> list[str]:
    """The detectors' labels, once there are logs and detectors, no label twice, a
    known threshold kind and dual detectors of given labels.

    Raises
    ------
    InputError
        Otherwise.
    """
    if not logs:
        raise InputError("thresholds: no collision-free log given")
    if not specs:
        raise InputError("thresholds: no detector given")
    labels = [s.label for s in specs]
    if len(set(labels)) != len(labels):
        raise InputError(f"thresholds: duplicate detector in {labels}")
    if kind not in THRESHOLD_KINDS:
        raise InputError(f"thresholds: kind must be static or dynamic, got {kind!r}")
    for pair in dual:
        missing = [lab for lab in pair if lab not in labels]
        if missing:
            raise InputError(f"thresholds: dual detector member(s) {missing} not among {labels}")
    return labels


@dataclass
class _CalibrationEstimates:
    """The detectors' estimates on the collision-free logs (``series``: label -> one
    (N, n) array per log), the decoupled isolation signal where it differs from the
    estimate (``decoupled``, the same layout) and the logs' times (``times``)."""

    series: dict[str, list[np.ndarray]]
    decoupled: dict[str, list[np.ndarray]]
    times: list[np.ndarray]


def _calibration_estimates(
    logs: Sequence[tuple[str, Log]],
    model: DynamicsModel,
    gains: np.ndarray,
    labels: Sequence[str],
    detectors: dict[str, Observer | None],
    isolation_rate: float,
) -> _CalibrationEstimates:
    """Replay every log through every detector (the model terms computed once per log)."""
    series: dict[str, list[np.ndarray]] = {lab: [] for lab in labels}
    decoupled: dict[str, list[np.ndarray]] = {}  # the isolation signal, where it differs
    times = []
    for name, log in logs:
        terms = log_terms(log, model, gains, where=name)  # M(q) once for both uses
        est = estimates_for_log(log, model, gains, detectors, where=name, terms=terms)
        for lab in labels:
            series[lab].append(est[lab])
            obs = detectors[lab]
            rho = decoupled_estimate(
                obs, model, log.t, log.q, est[lab], isolation_rate,
                M=terms.M if obs is not None and obs.coupled else None,
            )  # fmt: skip
            if rho is not None:
                decoupled.setdefault(lab, []).append(rho)
        times.append(np.asarray(log.t, dtype=float))
    return _CalibrationEstimates(series, decoupled, times)


def _drift_adapted(
    series: list[np.ndarray],
    logs: Sequence[tuple[str, Log]],
    times: list[np.ndarray],
    model: RobotDynamics,
    obs: Observer,
    cfg_s: DetectionSettings,
) -> tuple[list[np.ndarray], list[float] | None]:
    """The estimates with the calibration's drift removed (within margin-rule bounds of
    the raw ones) and that drift (:func:`~ursafe.detection.drift.calibrate_drift`)."""
    raw = compute_thresholds(series, cfg_s.margin, cfg_s.abs_margin, times=times,
                             warmup=cfg_s.threshold_warmup, outlier_ratio=None)  # fmt: skip
    adapted, theta, _ = calibrate_drift(
        [(lg, e) for (_, lg), e in zip(logs, series, strict=True)],
        raw.lower, raw.upper, model, obs, cfg_s.drift, warmup=cfg_s.warmup,
    )  # fmt: skip
    return adapted, theta


def _bounds(
    s: DetectorSpec,
    series: list[np.ndarray],
    logs: Sequence[tuple[str, Log]],
    times: list[np.ndarray],
    cfg_s: DetectionSettings,
) -> Thresholds:
    """One detector's bounds: dynamic, or static (by the margin rule widened by the
    noise margin, or for the false-alarm rate) with their noise levels.

    Raises
    ------
    InputError
        A false-alarm rate for dynamic bounds.
    """
    margin, abs_margin, warmup = cfg_s.margin, cfg_s.abs_margin, cfg_s.threshold_warmup
    false_alarm_rate = cfg_s.false_alarm_per_hour
    th: Thresholds
    if (s.kind or cfg_s.threshold_kind) == "dynamic":
        th = compute_dynamic_thresholds(
            series,
            [np.asarray(log.qd, dtype=float) for _, log in logs],
            times,
            margin,
            abs_margin,
            warmup=warmup,
            qdd_cutoff=cfg_s.qdd_cutoff,
        )
        if false_alarm_rate is not None:
            raise InputError(
                f"thresholds: {s.label!r}: a false-alarm rate is for static bounds only"
            )
        return th
    th = compute_thresholds(
        series,
        margin,
        abs_margin,
        times=times,
        warmup=warmup,
        names=[f"{name} ({s.label})" for name, _ in logs],
        outlier_ratio=cfg_s.outlier_ratio,
    )
    if false_alarm_rate is not None:
        from ursafe.detection.thresholds.false_alarm import calibrate_bounds

        fit = calibrate_bounds(
            series, times, false_alarm_rate, cfg_s.block or None, warmup,
            cfg_s.min_samples, cfg_s.false_alarm_bootstrap, cfg_s.false_alarm_seed,
            phases=cfg_s.false_alarm_phases, method=cfg_s.false_alarm_method,
        )  # fmt: skip
        th.lower, th.upper = fit.lower, fit.upper  # still static bounds
        th.false_alarm = fit.to_dict()
    hf = hf_noise_std(series, times, warmup)
    if false_alarm_rate is None:  # the next run's extremes: + noise_margin x HF std
        th.lower = th.lower - cfg_s.noise_margin * hf
        th.upper = th.upper + cfg_s.noise_margin * hf
    th.noise_hf = hf
    # the level of the warm-up window, which detection compares with its own (a
    # noisier robot than calibrated widens any static bounds, rate-stated too)
    th.noise_hf_warmup = hf_noise_std(series, times, 0.0, cfg_s.warmup)
    return th


def _noise_statistics(
    th: Thresholds,
    series: list[np.ndarray],
    decoupled: list[np.ndarray] | None,
    times: list[np.ndarray],
    cfg_s: DetectionSettings,
) -> None:
    """Set the residual noise of ``th`` for the isolation test (when its bounds did not)
    and the statistics of the decoupled isolation signal (when there is one)."""
    warmup = cfg_s.threshold_warmup
    if th.noise_std is None:  # residual noise for the isolation test
        kept = [x[t >= t[0] + warmup] for x, t in zip(series, times, strict=True)]
        data = np.concatenate(kept, axis=0)
        th.noise_mean, th.noise_std = data.mean(axis=0), data.std(axis=0)
    if decoupled is not None:
        kept = [x[t >= t[0] + warmup] for x, t in zip(decoupled, times, strict=True)]
        th.isolation = decoupled_statistics(np.concatenate(kept, axis=0), cfg_s.isolation.rate)


def _drift_params(
    th: Thresholds,
    logs: Sequence[tuple[str, Log]],
    raw_series: list[np.ndarray],
    drift_theta: list[float],
    model: RobotDynamics,
    obs: Observer,
    cfg_s: DetectionSettings,
) -> dict[str, Any]:
    """The detector's ``drift`` parameters: the columns, the calibration's drift and how
    far the estimate wanders from it on these runs with the final bounds."""
    drift_spread = np.zeros(len(drift_theta))
    for (_, lg), e in zip(logs, raw_series, strict=True):
        lo, up = th.bounds(np.asarray(lg.t, dtype=float), lg.qd)
        _, rep = adapt_log(
            lg.t, lg.q, lg.qd, e, lo, up, model, obs, cfg_s.drift,
            warmup=cfg_s.warmup, theta0=drift_theta, half=0.5 * (th.upper - th.lower),
        )  # fmt: skip
        drift_spread = np.maximum(drift_spread, rep.spread)
    return {
        "names": drift_regressor_names(model, cfg_s.drift.payload),
        "theta": drift_theta,
        "spread": drift_spread.tolist(),
    }
