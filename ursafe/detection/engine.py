"""The detection engine behind ``ursafe detect``: observers + thresholds + events on
logs (paper §3.4).

:func:`detect_log` replays one log through the thresholded detectors of a thresholds
file (:func:`~ursafe.detection.thresholds.file.read_thresholds`) and reports its
collision events as a :class:`~ursafe.detection.report.DetectionReport`;
:func:`detect_logs` does the same for many logs at once (the observers vectorised
across logs). Dual detectors ``FAST,SLOW`` (:mod:`ursafe.detection.specs`) fire at the
first detection of either member (:func:`~ursafe.detection.events.combine_events`):
reported under ``combos``. Every setting comes from
:class:`~ursafe.detection.settings.DetectionSettings`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, cast

import numpy as np

from ursafe.detection.baseline import BASELINE_NAME, ur_baseline
from ursafe.detection.coverage import log_coverage, require_coverage
from ursafe.detection.drift import DriftReport, adapt_log, supports_drift
from ursafe.detection.envelope import envelope_warnings
from ursafe.detection.estimates import estimates_for_log, model_sha256
from ursafe.detection.events import (
    Event,
    collision_intervals,
    combine_events,
    detect_events,
    evaluate,
)
from ursafe.detection.report import DetectionReport
from ursafe.detection.settings import DetectionSettings
from ursafe.detection.thresholds.bounds import Thresholds
from ursafe.errors import InputError, UrsafeError
from ursafe.model.payload import Payload, log_payload
from ursafe.observers import Observer, make_observer
from ursafe.observers.batch import GROUP, LogInput, log_input, replay_logs

__all__ = ["detect_log", "detect_logs", "event_objects"]


def detect_log(
    model: Any,
    gains: np.ndarray,
    log: Any,
    thresholds: dict[str, Any],
    settings: DetectionSettings | None = None,
    *,
    labels: Sequence[str] | None = None,
    combos: Sequence[Sequence[str]] | None = None,
    log_name: str = "log",
    pi: np.ndarray | None = None,
    robot: Any = None,
    require_covered: bool = True,
    estimates: Mapping[str, np.ndarray] | None = None,
) -> tuple[DetectionReport, dict[str, np.ndarray]]:
    """Replay one log through the thresholded detectors and report collision events.

    Parameters
    ----------
    model, gains : the identified model and drive gains.
    log : the :class:`~ursafe.experiment.log.Log`.
    thresholds : :func:`read_thresholds` result.
    labels : detectors to run (default: every observer of the file; the ``ur``
        baseline is added whenever the log has ``current_target``).
    settings : :class:`~ursafe.detection.settings.DetectionSettings` (default: its
        defaults): ``merge_gap``, ``warmup``, ``min_samples`` of
        :func:`~ursafe.detection.events.detect_events`, ``tolerance`` of
        :func:`~ursafe.detection.events.evaluate`, ``min_coverage`` and
        ``max_gap_samples`` (what must be evaluated for a result to be stated,
        :mod:`ursafe.detection.coverage`; the report's ``coverage`` says what was) and
        ``isolation`` (:class:`~ursafe.detection.isolation.IsolationSettings` of the
        per-event ``isolation`` (contact link) and ``force`` (contact force) fields).
    combos : dual (or larger) detectors, as lists of labels: each fires at the first
        detection of its members (report ``combos``, ground truth ``combos``). Default:
        the file's ``dual`` list. Their members are run even if not in ``labels``.
    require_covered : raise :class:`~ursafe.errors.CoverageError` (exit 3) when the
        log could not be evaluated well enough (default); ``False`` only reports it.
    estimates : label -> (N, n) estimates already computed for this log (as
        :func:`detect_logs` does for many logs at once); the detectors missing from
        it are replayed here.
    robot : kinematics of the isolation and force (default: the model's own,
        :func:`~ursafe.detection.isolation.model_kinematics`).

    Returns
    -------
    report : :class:`~ursafe.detection.report.DetectionReport`,
    estimates : label -> (N, n) array.

    Raises
    ------
    CoverageError
        No detector of the file can run on the log, nothing evaluated after the
        warm-up, or window coverage below ``min_coverage``. (A labelled collision in a
        span not evaluated is no error: the report's ``exit_code`` is 3.)
    """
    st = settings if settings is not None else DetectionSettings()
    merge_gap, warmup, tolerance = st.merge_gap, st.warmup, st.tolerance
    min_samples = st.min_samples
    dets: dict[str, Thresholds] = thresholds["detectors"]
    where = thresholds.get("_path", "thresholds")
    given = thresholds.get("dual", []) if combos is None else combos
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
    warnings: list[str] = []
    if pi is not None and thresholds.get("model_sha256") not in (None, model_sha256(pi, gains)):
        warnings.append(f"{where} was made with a different model ({thresholds.get('model')})")
    fe = thresholds.get("friction_eps")
    if fe != getattr(model, "friction_eps", None):
        warnings.append(
            f"{where} was made with friction_eps={fe}, "
            f"detection uses {getattr(model, 'friction_eps', None)}"
        )
    model, payload = _payload_model(model, log, thresholds, st, log_name, where, warnings)
    warnings.extend(envelope_warnings(thresholds.get("envelope"), log, log_name))
    has_target = getattr(log, "current_target", None) is not None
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
    baseline_label = next(
        (lab for lab, th in dets.items() if th.params.get("observer") == BASELINE_NAME), None
    )
    if has_target and baseline_label is not None and baseline_label not in observers:
        observers[baseline_label] = None
    if estimates is None:
        est = estimates_for_log(log, model, gains, observers, where=log_name)
    else:  # precomputed (detect_logs): replay only what is missing, keep the order
        rest = {lab: o for lab, o in observers.items() if lab not in estimates}
        more = estimates_for_log(log, model, gains, rest, where=log_name) if rest else {}
        est = {lab: more[lab] if lab in more else estimates[lab] for lab in observers}
    if has_target and BASELINE_NAME not in est and baseline_label is None:
        est[BASELINE_NAME] = ur_baseline(log.current_target, log.current, gains)
    not_run = {  # coverage: the file's detectors that cannot run on this log, and why
        lab: "the Eq. 38 baseline needs target currents (current_target); the log has none"
        for lab, th in dets.items()
        if lab not in observers and th.params.get("observer") == BASELINE_NAME and not has_target
    }
    cov = log_coverage(
        log, {lab: est[lab] for lab in observers}, warmup, st.max_gap_samples, not_run
    )
    if require_covered:
        require_coverage(cov, log_name, st.min_coverage)
    warnings.extend(cov.warnings(log_name))
    t = np.asarray(log.t, dtype=float)
    per: dict[str, list[Event]] = {}
    drift_reports: list[DriftReport] = []
    cache: dict[str, Any] = {}
    adapt = st.drift.enabled and supports_drift(model)
    for lab in observers:
        th = dets[lab]
        lower, upper = th.bounds(t, log.qd)
        ob = observers[lab]
        if ob is not None and adapt:  # remove the slow model error first
            cal = th.params.get("drift") or {}
            est[lab], drep = adapt_log(
                t, log.q, log.qd, est[lab], lower, upper, model, ob, st.drift,
                warmup=warmup, detector=lab, cache=cache, theta0=cal.get("theta"),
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
            merge_gap=merge_gap,
            warmup=warmup,
            min_samples=min_samples,
        )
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
    from ursafe.detection.isolation import annotate_events, model_kinematics

    if robot is None:  # the model's own kinematics (a UR5e model's force on a UR5e)
        robot = model_kinematics(model)
    for evs in (ours_events, combined, *combo_events.values()):
        annotate_events(evs, t, log.q, est, dets, robot, st.isolation, observers, model)
    report = DetectionReport(
        log=log_name,
        thresholds=where,
        t_first=float(t[0]),
        t_last=float(t[-1]),
        n_samples=int(t.size),
        coverage=cov,
        detectors={
            lab: {
                "observer": dets[lab].params.get("observer"),
                "params": dets[lab].params.get("params", {}),
                "threshold_kind": dets[lab].kind,
                "n_events": len(per[lab]),
                "first_detection": per[lab][0].t_start if per[lab] else None,
            }
            for lab in ours
        },
        events=ours_events,
        combined=combined,
        combos={lab: list(c) for lab, c in zip(combo_events, combos, strict=True)},
        combo_events=combo_events,
        warnings=warnings,
        drift=[d.to_dict() for d in drift_reports],
        payload=payload.to_dict(),
        model_sha256=thresholds.get("model_sha256"),
    )
    if has_target:
        b = baseline_label if baseline_label in per else None
        report.baseline = {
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
    collision = getattr(log, "collision", None)
    if collision is not None:
        tau_ext = getattr(log, "tau_ext", None)
        gt: dict[str, Any] = {
            "collisions": [{"t_on": a, "t_off": b} for a, b in collision_intervals(t, collision)],
            "per_detector": {
                lab: evaluate(per[lab], t, collision, tolerance, tau_ext) for lab in per
            },
            "combined": evaluate(combined, t, collision, tolerance, tau_ext),
            "combos": {
                lab: evaluate(ev, t, collision, tolerance, tau_ext)
                for lab, ev in combo_events.items()
            },
            "tolerance": tolerance,
        }
        report.ground_truth = gt
    return report, est


def _payload_model(
    model: Any,
    log: Any,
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


def _carries_payload(log: Any, st: DetectionSettings, name: str) -> bool:
    """Whether the detection of ``log`` uses a model with a payload."""
    payload = st.payload if st.payload is not None else log_payload(log, name)
    return not payload.is_none


def _batched_labels(
    thresholds: dict[str, Any],
    labels: Sequence[str] | None,
    combos: Sequence[Sequence[str]] | None,
) -> list[str]:
    """The observer detectors :func:`detect_log` will run (baseline excluded)."""
    dets: dict[str, Thresholds] = thresholds["detectors"]
    given = thresholds.get("dual", []) if combos is None else combos
    if labels:
        chosen = list(dict.fromkeys([*labels, *(lab for c in given for lab in c)]))
    else:
        chosen = list(dets)
    return [
        lab
        for lab in chosen
        if lab in dets and dets[lab].params.get("observer") not in (None, BASELINE_NAME)
    ]


def detect_logs(
    model: Any,
    gains: np.ndarray,
    logs: Sequence[Any],
    thresholds: dict[str, Any],
    settings: DetectionSettings | None = None,
    *,
    labels: Sequence[str] | None = None,
    log_names: Sequence[str] | None = None,
    pi: np.ndarray | None = None,
    combos: Sequence[Sequence[str]] | None = None,
    robot: Any = None,
    workers: int = 1,
    group: int = GROUP,
    errors: str = "raise",
    with_estimates: bool = False,
) -> list[Any]:
    """:func:`detect_log` for many logs at once: one report per log, in order.

    The observers replay the logs together (:func:`ursafe.observers.batch.replay_logs`:
    a leading batch axis over logs, the per-step Python cost paid once for all), then
    each log's report is made exactly as :func:`detect_log` makes it; the estimates
    equal single-log replay to rounding (~1e-12 relative), so the reports are the same.

    Parameters
    ----------
    model, gains, thresholds, settings, labels, pi, combos, robot : as for
    :func:`detect_log` (the same for every log); a log that cannot be evaluated raises
    (or, with ``errors="report"``, is reported with exit code 3).
    logs : the :class:`~ursafe.experiment.log.Log` objects.
    log_names : one name per log (default ``log 1``, ``log 2``, ...).
    workers : threads for the model terms (the result does not depend on it).
    group : logs replayed together (bounds the memory).
    errors : ``"raise"`` (the first failing log raises) or ``"report"``: a log that
        cannot be replayed or reported gets a failed report
        (:meth:`~ursafe.detection.report.DetectionReport.failed`: its ``to_dict`` is
        ``{"log", "error", "exit_code"}``, the exit code of :mod:`ursafe.errors`), the
        others go on.
    with_estimates : return ``(report, estimates)`` pairs instead of reports.

    Returns
    -------
    list of :class:`~ursafe.detection.report.DetectionReport` (or of
    ``(report, estimates)`` pairs), one per log.
    """
    if errors not in ("raise", "report"):
        raise InputError(f"errors must be 'raise' or 'report', got {errors!r}")
    names = [f"log {k + 1}" for k in range(len(logs))] if log_names is None else list(log_names)
    if len(names) != len(logs):
        raise InputError(f"{len(logs)} logs but {len(names)} names")
    dets: dict[str, Thresholds] = thresholds["detectors"]
    st = settings if settings is not None else DetectionSettings()
    batched = _batched_labels(thresholds, labels, combos)
    observers = {
        lab: make_observer(
            dets[lab].params["observer"], model, **dets[lab].params.get("params", {})
        )
        for lab in batched
    }
    results: list[Any] = []
    for start in range(0, len(logs), group):
        chunk = list(logs[start : start + group])
        cnames = names[start : start + len(chunk)]
        inputs: list[LogInput | None] = []
        failed: dict[int, UrsafeError] = {}
        for k, (log, name) in enumerate(zip(chunk, cnames, strict=True)):
            try:
                if _carries_payload(log, st, name):  # its own model: detect_log replays it
                    inputs.append(None)
                    continue
                inputs.append(log_input(log, gains))
            except UrsafeError as exc:
                if errors == "raise":
                    raise type(exc)(f"{name}: {exc}") from None
                failed[k] = exc
                inputs.append(None)
        good_inputs = {k: x for k, x in enumerate(inputs) if x is not None}
        good = list(good_inputs)
        try:
            est = replay_logs(observers, list(good_inputs.values()), workers=workers, group=group)
        except UrsafeError:  # find the culprit(s): each good log on its own
            est = []
            for k in good:
                try:
                    est += replay_logs(observers, [good_inputs[k]])
                except UrsafeError as exc:
                    if errors == "raise":
                        raise type(exc)(f"{cnames[k]}: {exc}") from None
                    failed[k] = exc
                    est.append({})
        est_of = dict(zip(good, est, strict=True))
        for k, (log, name) in enumerate(zip(chunk, cnames, strict=True)):
            try:
                if k in failed:
                    raise failed[k]
                report, e = detect_log(
                    model,
                    gains,
                    log,
                    thresholds,
                    settings,
                    labels=labels,
                    log_name=name,
                    pi=pi,
                    combos=combos,
                    robot=robot,
                    estimates=est_of.get(k, {}),
                )
            except UrsafeError as exc:
                if errors == "raise":
                    raise
                msg = str(exc) if str(exc).startswith(name) else f"{name}: {exc}"
                report, e = DetectionReport.failed(name, msg, exc.exit_code), {}
            results.append((report, e) if with_estimates else report)
    return results


def event_objects(report_events: Sequence[dict[str, Any]]) -> list[Event]:
    """Events of a report back as :class:`Event` objects (for plotting)."""
    out = []
    for e in report_events:
        out.append(
            Event(
                t_start=e["t_start"],
                t_end=e["t_end"],
                joints=list(e["joints"]),
                observer=e["observer"],
                peak=e["peak"],
                peak_joint=e["peak_joint"],
                joint_t_start={int(k): v for k, v in e.get("joint_t_start", {}).items()},
            )
        )
    return out
