"""Which detectors a log runs, and with which model (:func:`~ursafe.detection.engine.detect_log`).

The labels of a thresholds file to run and its dual detectors, checked; an observer
per label (the Eq. 38 baseline has none); the model with the detection's payload;
and the warnings when the file was made with another model.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from ursafe.detection.baseline import BASELINE_NAME
from ursafe.detection.estimates import model_sha256
from ursafe.detection.settings import DetectionSettings
from ursafe.detection.thresholds.bounds import Thresholds
from ursafe.errors import InputError
from ursafe.model.payload import Payload, log_payload
from ursafe.observers import Observer, make_observer
from ursafe.observers.dynamics import DynamicsModel

if TYPE_CHECKING:
    from ursafe.experiment.log import Log
    from ursafe.observers.dynamics import DynamicsModel

__all__ = [
    "Selection",
    "baseline_label",
    "carries_payload",
    "make_observers",
    "model_warnings",
    "payload_model",
    "select_detectors",
]


@dataclass
class Selection:
    """The detectors :func:`detect_log` runs: the dual detectors (``combos``, lists of
    labels, duplicates dropped) and the chosen labels (``chosen``, the combos'
    members included)."""

    combos: list[list[str]]
    chosen: list[str]


def select_detectors(
    dets: Mapping[str, Thresholds],
    where: str,
    labels: Sequence[str] | None,
    given: Sequence[Sequence[str]],
) -> Selection:
    """The labels to run and the dual detectors, checked against the file's detectors.

    Raises
    ------
    InputError
        A dual detector of fewer than two of the file's detectors, or a label the file
        has no thresholds for.
    """
    combos = [list(c) for c in dict.fromkeys(tuple(c) for c in given)]
    if labels:
        labels = list(dict.fromkeys([*labels, *(lab for c in combos for lab in c)]))
    for c in combos:
        bad = [lab for lab in c if lab not in dets]
        if bad or len(c) < 2:
            raise InputError(
                f"{where}: dual detector {'+'.join(c)!r} needs two detectors of the file "
                f"(missing {', '.join(map(repr, bad)) or 'a second one'}; "
                f"it has {', '.join(map(repr, dets))})"
            )
    if labels:
        missing = [lab for lab in labels if lab not in dets]
        if missing:
            raise InputError(
                f"{where}: no thresholds for {', '.join(map(repr, missing))} "
                f"(it has {', '.join(map(repr, dets))}); run `ursafe thresholds --observer ...`"
            )
        chosen = list(labels)
    else:
        chosen = [lab for lab, th in dets.items() if th.params.get("observer") != BASELINE_NAME]
    return Selection(combos, chosen)


def model_warnings(
    model: DynamicsModel,
    gains: np.ndarray,
    pi: np.ndarray | None,
    thresholds: Mapping[str, Any],
    where: str,
) -> list[str]:
    """Warnings when the thresholds were made with another model or friction smoothing."""
    warnings: list[str] = []
    if pi is not None and thresholds.get("model_sha256") not in (None, model_sha256(pi, gains)):
        warnings.append(f"{where} was made with a different model ({thresholds.get('model')})")
    fe = thresholds.get("friction_eps")
    if fe != getattr(model, "friction_eps", None):
        warnings.append(
            f"{where} was made with friction_eps={fe}, "
            f"detection uses {getattr(model, 'friction_eps', None)}"
        )
    return warnings


def make_observers(
    chosen: Sequence[str],
    dets: Mapping[str, Thresholds],
    model: DynamicsModel,
    has_target: bool,
    log_name: str,
    where: str,
) -> dict[str, Observer | None]:
    """label -> the observer of each chosen detector (None: the Eq. 38 baseline).

    Raises
    ------
    InputError
        The baseline without target currents, or bounds for another number of joints.
    """
    observers: dict[str, Observer | None] = {}
    for lab in chosen:
        th = dets[lab]
        name = th.params.get("observer")
        if name == BASELINE_NAME:
            if not has_target:
                raise InputError(f"{log_name}: no target current for the baseline {lab!r}")
            observers[lab] = None
        else:
            # the observer name of a thresholds document (make_observer checks it)
            obs = make_observer(cast(str, name), model, **th.params.get("params", {}))
            observers[lab] = obs
            if obs.n != th.n:
                raise InputError(
                    f"{where}: detector {lab!r} has {th.n} bounds for {model.n} joints"
                )
    return observers


def baseline_label(dets: Mapping[str, Thresholds]) -> str | None:
    """The label of the file's Eq. 38 baseline detector, if it has one."""
    return next(
        (lab for lab, th in dets.items() if th.params.get("observer") == BASELINE_NAME), None
    )


def payload_model(
    model: DynamicsModel,
    log: Log,
    thresholds: Mapping[str, Any],
    st: DetectionSettings,
    log_name: str,
    where: str,
    warnings: list[str],
) -> tuple[Any, Payload]:
    """The model with the payload of the detection, and that payload.

    The payload is the configured one (``[detection] payload_*``, ``--payload-*``)
    if set, else the log's own declaration (:func:`~ursafe.model.payload.log_payload`).
    Warnings: a configured payload unlike the log's; thresholds fitted with another
    payload (the detection still uses the model with this one, the thresholds' size
    was fitted on the other); thresholds fitted with a payload next to a log with no
    payload information.
    """
    declared = log_payload(log, log_name)
    payload = declared if st.payload is None else st.payload
    if st.payload is not None and not declared.is_none and not st.payload.same_as(declared):
        warnings.append(
            f"{log_name} declares {declared.describe()}; detection uses the configured "
            f"payload {st.payload.describe()}"
        )
    fitted = Payload.from_dict(thresholds.get("payload"), "thresholds")
    if payload.is_none and not fitted.is_none:
        warnings.append(
            f"{log_name} has no payload information, but {where} was fitted with "
            f"{fitted.describe()}: detection assumes no payload"
        )
    elif not payload.same_as(fitted):
        warnings.append(
            f"{where} was fitted with {fitted.describe()}; detection uses the model with "
            f"{payload.describe()} ({payload.source})"
        )
    if not payload.is_none:
        if not hasattr(model, "with_payload"):
            raise InputError(
                f"{log_name}: this model cannot carry a payload ({payload.describe()})"
            )
        model = model.with_payload(payload)
    return model, payload


def carries_payload(log: Log, st: DetectionSettings, name: str) -> bool:
    """Whether the detection of ``log`` uses a model with a payload."""
    payload = st.payload if st.payload is not None else log_payload(log, name)
    return not payload.is_none
