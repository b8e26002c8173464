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
from typing import TYPE_CHECKING, Any

import numpy as np

from ursafe.detection.baseline import BASELINE_NAME, ur_baseline
from ursafe.detection.coverage import Coverage, log_coverage, require_coverage
from ursafe.detection.envelope import envelope_warnings
from ursafe.detection.events import Event
from ursafe.detection.log_events import NOISE_SLACK as NOISE_SLACK
from ursafe.detection.log_events import (
    Combined,
    DetectorEvents,
    baseline_entry,
    combined_events,
    detector_events,
    ground_truth,
    log_estimates,
)
from ursafe.detection.log_events import noise_factor as noise_factor
from ursafe.detection.report import DetectionReport
from ursafe.detection.selection import (
    Selection,
    baseline_label,
    carries_payload,
    make_observers,
    model_warnings,
    payload_model,
    select_detectors,
)
from ursafe.detection.settings import DetectionSettings
from ursafe.detection.thresholds.bounds import Thresholds
from ursafe.errors import InputError, UrsafeError
from ursafe.model.payload import Payload
from ursafe.observers import make_observer
from ursafe.observers.batch import GROUP, LogInput, log_input, replay_logs

if TYPE_CHECKING:
    from ursafe.experiment.log import Log
    from ursafe.model.robot import Robot
    from ursafe.observers.dynamics import DynamicsModel

__all__ = ["detect_log", "detect_logs", "event_objects"]


def detect_log(
    model: DynamicsModel,
    gains: np.ndarray,
    log: Log,
    thresholds: dict[str, Any],
    settings: DetectionSettings | None = None,
    *,
    labels: Sequence[str] | None = None,
    combos: Sequence[Sequence[str]] | None = None,
    log_name: str = "log",
    pi: np.ndarray | None = None,
    robot: Robot | None = None,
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
    dets: dict[str, Thresholds] = thresholds["detectors"]
    where = thresholds.get("_path", "thresholds")
    sel = select_detectors(
        dets, where, labels, thresholds.get("dual", []) if combos is None else combos
    )
    warnings = model_warnings(model, gains, pi, thresholds, where)
    model, payload = payload_model(model, log, thresholds, st, log_name, where, warnings)
    warnings.extend(envelope_warnings(thresholds.get("envelope"), log, log_name))
    has_target = getattr(log, "current_target", None) is not None
    observers = make_observers(sel.chosen, dets, model, has_target, log_name, where)
    base_label = baseline_label(dets)
    if has_target and base_label is not None and base_label not in observers:
        observers[base_label] = None
    est = log_estimates(log, model, gains, observers, estimates, log_name)
    if has_target and BASELINE_NAME not in est and base_label is None:
        est[BASELINE_NAME] = ur_baseline(log.current_target, log.current, gains)
    not_run = {  # coverage: the file's detectors that cannot run on this log, and why
        lab: "the Eq. 38 baseline needs target currents (current_target); the log has none"
        for lab, th in dets.items()
        if lab not in observers and th.params.get("observer") == BASELINE_NAME and not has_target
    }
    cov = log_coverage(
        log, {lab: est[lab] for lab in observers}, st.warmup, st.max_gap_samples, not_run
    )
    if require_covered:
        require_coverage(cov, log_name, st.min_coverage)
    warnings.extend(cov.warnings(log_name))
    t = np.asarray(log.t, dtype=float)
    found = detector_events(log, t, est, observers, dets, thresholds, model, st, log_name, warnings)
    ev = combined_events(found.per, observers, sel.combos, st.merge_gap, log_name)
    from ursafe.detection.isolation import annotate_events, model_kinematics

    if robot is None:  # the model's own kinematics (a UR5e model's force on a UR5e)
        robot = model_kinematics(model)
    for evs in (ev.ours_events, ev.combined, *ev.combo_events.values()):
        annotate_events(evs, t, log.q, est, dets, robot, st.isolation, observers, model)
    report = _report(log_name, where, t, cov, dets, found, ev, sel, warnings, payload, thresholds)
    if has_target:
        report.baseline = baseline_entry(found.per, base_label, where, warnings)
    collision = getattr(log, "collision", None)
    if collision is not None:
        report.ground_truth = ground_truth(
            t, collision, getattr(log, "tau_ext", None), found.per, ev, st.tolerance
        )
    return report, est


def _report(
    log_name: str,
    where: str,
    t: np.ndarray,
    cov: Coverage,
    dets: Mapping[str, Thresholds],
    found: DetectorEvents,
    ev: Combined,
    sel: Selection,
    warnings: list[str],
    payload: Payload,
    thresholds: Mapping[str, Any],
) -> DetectionReport:
    """The :class:`~ursafe.detection.report.DetectionReport` of one log's events (its
    ``baseline`` and ``ground_truth`` added after; ``warnings`` is the report's own list)."""
    return DetectionReport(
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
                "n_events": len(found.per[lab]),
                "first_detection": found.per[lab][0].t_start if found.per[lab] else None,
            }
            for lab in ev.ours
        },
        events=ev.ours_events,
        combined=ev.combined,
        combos={lab: list(c) for lab, c in zip(ev.combo_events, sel.combos, strict=True)},
        combo_events=ev.combo_events,
        warnings=warnings,
        drift=[d.to_dict() for d in found.drift],
        payload=payload.to_dict(),
        model_sha256=thresholds.get("model_sha256"),
    )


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
    model: DynamicsModel,
    gains: np.ndarray,
    logs: Sequence[Log],
    thresholds: dict[str, Any],
    settings: DetectionSettings | None = None,
    *,
    labels: Sequence[str] | None = None,
    log_names: Sequence[str] | None = None,
    pi: np.ndarray | None = None,
    combos: Sequence[Sequence[str]] | None = None,
    robot: Robot | None = None,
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
                if carries_payload(log, st, name):  # its own model: detect_log replays it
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
