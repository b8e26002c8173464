"""Fitting a thresholds file from collision-free logs: every detector's bounds
(paper §3.4; static, dynamic or for a stated false-alarm rate)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ursafe.detection.baseline import BASELINE_NAME
from ursafe.detection.bounds import Thresholds
from ursafe.detection.dynamic import compute_dynamic_thresholds
from ursafe.detection.estimates import (
    estimates_for_log,
    log_terms,
    make_detector,
    model_sha256,
)
from ursafe.detection.isolation import decoupled_estimate, decoupled_statistics
from ursafe.detection.settings import DetectionSettings
from ursafe.detection.specs import THRESHOLD_KINDS, DetectorSpec
from ursafe.detection.thresholds import compute_thresholds
from ursafe.detection.thresholds_file import THRESHOLDS_SCHEMA
from ursafe.errors import InputError
from ursafe.observers import Observer

__all__ = ["build_thresholds"]


def build_thresholds(
    model: Any,
    gains: np.ndarray,
    logs: Sequence[tuple[str, Any]],
    specs: Sequence[DetectorSpec],
    settings: DetectionSettings | None = None,
    *,
    config: dict[str, Any] | None = None,
    model_path: str = "",
    pi: np.ndarray | None = None,
    dual: Sequence[Sequence[str]] = (),
) -> dict[str, Any]:
    """Thresholds document from collision-free logs
    (:mod:`~ursafe.detection.thresholds_file`).

    Parameters
    ----------
    model : DynamicsModel. gains : (n,) drive gains.
    logs : ``(name, Log)`` pairs of collision-free runs.
    specs : detectors.
    settings : margins, warm-up (``margin``, ``abs_margin``, ``threshold_warmup``:
        :func:`~ursafe.detection.thresholds.compute_thresholds`), the threshold kind of
        the specs without an ``@kind`` suffix (``threshold_kind``: static, or dynamic
        with ``qdd_cutoff``, :mod:`ursafe.detection.dynamic`), the outlier check
        (``outlier_ratio``, :func:`~ursafe.detection.thresholds.check_outliers`) and,
        with a ``false_alarm_rate``, static bounds from an extreme-value fit of block
        maxima (:func:`~ursafe.detection.false_alarm.calibrate_bounds`, with ``block``,
        ``min_samples`` (the detection debounce), ``false_alarm_bootstrap``,
        ``false_alarm_seed`` and ``false_alarm_phases``). Default
        :class:`~ursafe.detection.settings.DetectionSettings`.
    config : loaded config for observer defaults. model_path, pi : recorded.
    dual : ``(FAST, SLOW)`` label pairs recorded for ``detect``; both must be among
        ``specs``.
    """
    cfg_s = settings if settings is not None else DetectionSettings()
    margin, abs_margin, warmup = cfg_s.margin, cfg_s.abs_margin, cfg_s.threshold_warmup
    kind, qdd_cutoff, outlier_ratio = cfg_s.threshold_kind, cfg_s.qdd_cutoff, cfg_s.outlier_ratio
    false_alarm_rate = cfg_s.false_alarm_per_hour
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
    detectors: dict[str, Observer | None] = {}
    for s in specs:
        detectors[s.label] = None if s.name == BASELINE_NAME else make_detector(s, model, config)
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
                obs, model, log.t, log.q, est[lab], cfg_s.isolation.rate,
                M=terms.M if obs is not None and obs.coupled else None,
            )  # fmt: skip
            if rho is not None:
                decoupled.setdefault(lab, []).append(rho)
        times.append(np.asarray(log.t, dtype=float))
    doc: dict[str, Any] = {
        "schema": THRESHOLDS_SCHEMA,
        "model": model_path,
        "model_sha256": model_sha256(pi, gains) if pi is not None else None,
        "friction_eps": getattr(model, "friction_eps", None),
        "logs": [name for name, _ in logs],
        "margin": margin,
        "abs_margin": abs_margin,
        "warmup": warmup,
        "threshold_kind": kind,
        "detectors": {},
    }
    if false_alarm_rate is not None:
        doc["false_alarm_rate"] = float(false_alarm_rate)
    if dual:
        doc["dual"] = [list(pair) for pair in dual]
    for s in specs:
        th: Thresholds
        if (s.kind or kind) == "dynamic":
            th = compute_dynamic_thresholds(
                series[s.label],
                [np.asarray(log.qd, dtype=float) for _, log in logs],
                times,
                margin,
                abs_margin,
                warmup=warmup,
                qdd_cutoff=qdd_cutoff,
            )
            if false_alarm_rate is not None:
                raise InputError(
                    f"thresholds: {s.label!r}: a false-alarm rate is for static bounds only"
                )
        else:
            th = compute_thresholds(
                series[s.label],
                margin,
                abs_margin,
                times=times,
                warmup=warmup,
                names=[f"{name} ({s.label})" for name, _ in logs],
                outlier_ratio=outlier_ratio,
            )
            if false_alarm_rate is not None:
                from ursafe.detection.false_alarm import calibrate_bounds

                fit = calibrate_bounds(
                    series[s.label], times, false_alarm_rate, cfg_s.block or None, warmup,
                    cfg_s.min_samples, cfg_s.false_alarm_bootstrap, cfg_s.false_alarm_seed,
                    phases=cfg_s.false_alarm_phases, method=cfg_s.false_alarm_method,
                )  # fmt: skip
                th.lower, th.upper = fit.lower, fit.upper  # still static bounds
                th.false_alarm = fit.to_dict()
        if th.noise_std is None:  # residual noise for the isolation test
            kept = [x[t >= t[0] + warmup] for x, t in zip(series[s.label], times, strict=True)]
            data = np.concatenate(kept, axis=0)
            th.noise_mean, th.noise_std = data.mean(axis=0), data.std(axis=0)
        if s.label in decoupled:
            kept = [x[t >= t[0] + warmup] for x, t in zip(decoupled[s.label], times, strict=True)]
            th.isolation = decoupled_statistics(np.concatenate(kept, axis=0), cfg_s.isolation.rate)
        obs = detectors[s.label]
        th.params = {
            "observer": s.name,
            "params": {} if obs is None else obs.params,
        }
        doc["detectors"][s.label] = th.to_dict()
    return doc
