"""Replaying a log through detectors: the disturbance estimates of every observer
(and of the Eq. 38 baseline), the shared first stage of ``thresholds`` and ``detect``."""

from __future__ import annotations

import hashlib
from typing import TYPE_CHECKING, Any

import numpy as np

from ursafe.detection.baseline import ur_baseline
from ursafe.detection.specs import DetectorSpec
from ursafe.errors import InputError
from ursafe.observers import LogTerms, Observer, make_observer, observer_defaults

if TYPE_CHECKING:
    from ursafe.experiment.log import Log
    from ursafe.observers.dynamics import DynamicsModel
    from ursafe.settings import Settings

__all__ = ["estimates_for_log", "log_terms", "make_detector", "model_sha256"]


def _torque(log: Log, gains: np.ndarray, where: str) -> np.ndarray:
    cur = np.asarray(log.current, dtype=float)
    if cur.ndim != 2 or cur.shape[1] != gains.size:
        raise InputError(f"{where}: current has shape {cur.shape}, expected (N, {gains.size})")
    return cur * gains  # tau = diag(K) i (paper Eq. 9)


def model_sha256(pi: np.ndarray, gains: np.ndarray) -> str:
    """Fingerprint of a model's parameters (to warn about mismatched thresholds)."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(pi, dtype=float).tobytes())
    h.update(np.ascontiguousarray(gains, dtype=float).tobytes())
    return h.hexdigest()


def make_detector(
    spec: DetectorSpec,
    model: DynamicsModel,
    settings: Settings | None = None,
    *,
    config_defaults: bool = True,
) -> Observer:
    """The observer of ``spec``: the ``[observers.NAME]`` defaults of ``settings`` (None:
    the built-in config's), then the spec's overrides.

    ``config_defaults=False``: the observer class's own defaults instead of the config's
    (no ``[observers.NAME]`` table, no ``[trajectory]`` limits), for a model that is not
    the configured robot (e.g. the tests' two-link arm).
    """
    params: dict[str, Any] = {}
    if config_defaults:
        params = observer_defaults(spec.name, settings)
    params.update(spec.overrides)
    return make_observer(spec.name, model, **params)


def log_terms(log: Log, model: DynamicsModel, gains: np.ndarray, where: str = "log") -> LogTerms:
    """The model terms of a log (torque = diag(K) current, Eq. 9), computed once and
    shared by every detector (and by the isolation's decoupled estimate)."""
    return LogTerms(model, log.q, log.qd, _torque(log, gains, where), log.t)


def estimates_for_log(
    log: Log,
    model: DynamicsModel,
    gains: np.ndarray,
    detectors: dict[str, Observer | None],
    where: str = "log",
    terms: LogTerms | None = None,
) -> dict[str, np.ndarray]:
    """Replay a log through every detector (``None`` = the Eq. 38 baseline); ``terms``:
    its :func:`log_terms`, when the caller keeps them."""
    if terms is None:
        terms = log_terms(log, model, gains, where)
    out: dict[str, np.ndarray] = {}
    for label, obs in detectors.items():
        if obs is None:
            if getattr(log, "current_target", None) is None:
                raise InputError(f"{where}: no target current, so no Eq. 38 baseline ({label!r})")
            out[label] = ur_baseline(log.current_target, log.current, gains)
        else:
            out[label] = obs.replay(log.t, terms=terms)
    return out
