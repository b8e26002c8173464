"""Observers + thresholds + events on logs: the library behind ``ursafe thresholds``
and ``ursafe detect``.

Detector specifications
-----------------------
A detector is an observer with a tuning, written ``NAME`` or
``NAME:key=value,key=value`` (e.g. ``ndob:beta=5``; list values in brackets,
``momentum:gain=[90,50,50,90,90,40]``). The spec string is the detector's label in
the thresholds file and in reports, so a fast and a slow tuning of the same
observer can run side by side (the paper's §3.4 suggestion). Parameters not given
come from the ``[observers.NAME]`` config table. The baseline of Eq. (38) is the
detector ``ur`` (needs ``current_target`` in every log). A suffix ``@dynamic`` (or
``@static``) chooses the detector's threshold kind (``momentum@dynamic``: bounds
growing with |qd| and |qdd|, :mod:`ursafe.detection.dynamic`); without it the
kind of the thresholds file (``--threshold-kind``) applies.

Dual detectors
--------------
A fast and a slow detector together (the paper's §3.4 suggestion; Haddadin et al.
2008, Li et al. 2019: a band-pass and a low-pass signal) are written
``FAST,SLOW`` (:func:`parse_dual`); each keeps its own thresholds and the dual
detector ``FAST+SLOW`` fires at the first detection of either
(:func:`~ursafe.detection.events.combine_events`). The thresholds file lists them
under ``dual``; :func:`detect_log` reports them under ``combos``.

Thresholds file (``ursafe-thresholds/1``, JSON)
-----------------------------------------------
``{"schema", "model", "model_sha256", "friction_eps", "logs", "margin",
"abs_margin", "warmup", "detectors": {label: {"observer", "params", "lower",
"upper", "min", "max", "margin", "abs_margin", "n_samples"}}}`` -- ``params`` are
the observer's resolved parameters (e.g. the NDOB's computed xi and sigma2), so
``detect`` rebuilds exactly the observer the bounds were made with. Optional:
``"threshold_kind"``, ``"dual": [[FAST, SLOW], ...]``, and per detector
``"kind": "dynamic"`` with ``"dynamic": {"coef_upper", "coef_lower", "qdd_cutoff"}``
(its ``lower`` / ``upper`` are then the static bounds of the same data).
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ursafe.detection.baseline import BASELINE_NAME, ur_baseline
from ursafe.detection.coverage import (
    DEFAULT_MAX_GAP_SAMPLES,
    DEFAULT_MIN_COVERAGE,
    log_coverage,
    require_coverage,
)
from ursafe.detection.events import (
    Event,
    collision_intervals,
    combine_events,
    detect_events,
    evaluate,
)
from ursafe.detection.thresholds import OUTLIER_RATIO, Thresholds, compute_thresholds
from ursafe.errors import InputError, UrsafeError
from ursafe.io import read_json
from ursafe.observers import OBSERVERS, LogTerms, Observer, make_observer, observer_defaults
from ursafe.observers.batch import GROUP, LogInput, log_input, replay_logs

__all__ = [
    "THRESHOLDS_SCHEMA",
    "DetectorSpec",
    "build_thresholds",
    "detect_log",
    "detect_logs",
    "load_any_log",
    "parse_dual",
    "parse_spec",
    "read_thresholds",
]

THRESHOLDS_SCHEMA = "ursafe-thresholds/1"
THRESHOLD_KINDS = ("static", "dynamic")


@dataclass
class DetectorSpec:
    """A parsed detector spec: ``label`` (the spec string), observer ``name``,
    explicit parameter ``overrides``, threshold ``kind`` (None = the file's default)."""

    label: str
    name: str
    overrides: dict[str, Any]
    kind: str | None = None


def _split_top(s: str) -> list[str]:
    parts, depth, cur = [], 0, []
    for ch in s:
        if ch in "[(":
            depth += 1
        elif ch in "])":
            depth -= 1
        if ch == "," and depth == 0:
            parts.append("".join(cur))
            cur = []
        else:
            cur.append(ch)
    parts.append("".join(cur))
    return [p for p in (x.strip() for x in parts) if p]


def parse_spec(spec: str) -> DetectorSpec:
    """Parse ``NAME`` or ``NAME:key=value,...`` (values: JSON numbers/lists, else strings),
    optionally followed by ``@static`` or ``@dynamic`` (the threshold kind)."""
    spec = spec.strip()
    body, at, kind_text = spec.rpartition("@")
    kind: str | None = None
    if at:
        kind = kind_text.strip().lower()
        if kind not in THRESHOLD_KINDS:
            raise InputError(
                f"detector {spec!r}: unknown threshold kind {kind_text!r} after '@' "
                f"(choose {' or '.join(THRESHOLD_KINDS)})"
            )
    else:
        body = spec
    name, _, rest = body.partition(":")
    name = name.strip()
    if name != BASELINE_NAME and name not in OBSERVERS:
        raise InputError(
            f"unknown observer {name!r} in {spec!r}; choose one of: "
            f"{', '.join([*OBSERVERS, BASELINE_NAME])}"
        )
    overrides: dict[str, Any] = {}
    for item in _split_top(rest):
        key, eq, value = item.partition("=")
        if not eq or not key.strip():
            raise InputError(f"observer spec {spec!r}: expected key=value, got {item!r}")
        try:
            overrides[key.strip()] = json.loads(value)
        except json.JSONDecodeError:
            overrides[key.strip()] = value.strip()
    if name == BASELINE_NAME and overrides:
        raise InputError(f"the baseline detector {BASELINE_NAME!r} takes no parameters")
    return DetectorSpec(label=spec, name=name, overrides=overrides, kind=kind)


def parse_dual(text: str) -> list[str]:
    """Split a dual detector ``FAST,SLOW`` into its two detector specs.

    Commas inside brackets and commas followed by a ``key=value`` of the previous
    spec do not split: ``momentum:gain=[90,50,50,90,90,40],ndob:beta=5`` and
    ``bandpass:low=1,high=40,ndob:beta=5`` are two detectors each.
    """
    specs: list[str] = []
    for piece in _split_top(text):
        key = piece.split("=", 1)[0]
        if "=" in piece and ":" not in key and specs:
            specs[-1] += "," + piece  # a key=value of the previous spec
        else:
            specs.append(piece)
    if len(specs) != 2:
        raise InputError(
            f"dual detector {text!r}: expected FAST,SLOW (two detector specs), got {len(specs)}"
        )
    for sp in specs:
        parse_spec(sp)
    if specs[0] == specs[1]:
        raise InputError(f"dual detector {text!r}: the two detectors are the same")
    return specs


def load_any_log(path: str | os.PathLike[str]) -> tuple[Any, list[str]]:
    """See :func:`ursafe.experiment.importers.load_any_log`."""
    from ursafe.experiment.importers import load_any_log as _load

    return _load(path)


def _torque(log: Any, gains: np.ndarray, where: str) -> np.ndarray:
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


def make_detector(spec: DetectorSpec, model: Any, config: dict[str, Any] | None = None) -> Observer:
    """The observer of ``spec`` (config defaults, then the spec's overrides)."""
    params = observer_defaults(spec.name, config)
    params.update(spec.overrides)
    return make_observer(spec.name, model, **params)


def estimates_for_log(
    log: Any,
    model: Any,
    gains: np.ndarray,
    detectors: dict[str, Observer | None],
    where: str = "log",
) -> dict[str, np.ndarray]:
    """Replay a log through every detector (``None`` = the Eq. 38 baseline)."""
    tau = _torque(log, gains, where)
    terms = LogTerms(model, log.q, log.qd, tau, log.t)
    out: dict[str, np.ndarray] = {}
    for label, obs in detectors.items():
        if obs is None:
            if getattr(log, "current_target", None) is None:
                raise InputError(f"{where}: no target current, so no Eq. 38 baseline ({label!r})")
            out[label] = ur_baseline(log.current_target, log.current, gains)
        else:
            out[label] = obs.replay(log.t, terms=terms)
    return out


def build_thresholds(
    model: Any,
    gains: np.ndarray,
    logs: Sequence[tuple[str, Any]],
    specs: Sequence[DetectorSpec],
    margin: float = 0.1,
    abs_margin: float = 0.0,
    warmup: float = 1.0,
    config: dict[str, Any] | None = None,
    model_path: str = "",
    pi: np.ndarray | None = None,
    kind: str = "static",
    qdd_cutoff: float = 30.0,
    dual: Sequence[Sequence[str]] = (),
    outlier_ratio: float | None = OUTLIER_RATIO,
    false_alarm_rate: float | None = None,
    block: float | None = None,
    min_samples: int = 1,
    bootstrap: int = 200,
    seed: int = 0,
    phases: int = 1,
) -> dict[str, Any]:
    """Thresholds document from collision-free logs (see the module docstring).

    Parameters
    ----------
    model : DynamicsModel. gains : (n,) drive gains.
    logs : ``(name, Log)`` pairs of collision-free runs.
    specs : detectors. margin, abs_margin, warmup : see
        :func:`~ursafe.detection.thresholds.compute_thresholds`.
    config : loaded config for observer defaults. model_path, pi : recorded.
    kind : threshold kind of the specs without an ``@kind`` suffix: ``"static"``
        or ``"dynamic"`` (:mod:`ursafe.detection.dynamic`, with ``qdd_cutoff``).
    dual : ``(FAST, SLOW)`` label pairs recorded for :func:`detect_log`; both must
        be among ``specs``.
    outlier_ratio : a run whose extreme exceeds this many times its 99.9 % band is
        refused (:func:`~ursafe.detection.thresholds.check_outliers`); ``None``: no check.
    false_alarm_rate : alarms per hour per detector; None = the margin rule. Static
        bounds from an extreme-value fit of block maxima
        (:func:`~ursafe.detection.false_alarm.calibrate_bounds`, with ``block``,
        ``min_samples`` (the detection debounce), ``bootstrap``, ``seed`` and
        ``phases``).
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
    detectors: dict[str, Observer | None] = {}
    for s in specs:
        detectors[s.label] = None if s.name == BASELINE_NAME else make_detector(s, model, config)
    series: dict[str, list[np.ndarray]] = {lab: [] for lab in labels}
    times = []
    for name, log in logs:
        est = estimates_for_log(log, model, gains, detectors, where=name)
        for lab in labels:
            series[lab].append(est[lab])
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
        if (s.kind or kind) == "dynamic":
            from ursafe.detection.dynamic import compute_dynamic_thresholds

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
                    series[s.label], times, false_alarm_rate, block, warmup, min_samples,
                    bootstrap, seed, phases=phases,
                )  # fmt: skip
                th.lower, th.upper = fit.lower, fit.upper
                th.false_alarm = fit.to_dict()
        if th.noise_std is None:  # residual noise for the isolation test
            kept = [x[t >= t[0] + warmup] for x, t in zip(series[s.label], times, strict=True)]
            data = np.concatenate(kept, axis=0)
            th.noise_mean, th.noise_std = data.mean(axis=0), data.std(axis=0)
        obs = detectors[s.label]
        th.params = {
            "observer": s.name,
            "params": {} if obs is None else obs.params,
        }
        doc["detectors"][s.label] = th.to_dict()
    return doc


#: The largest plausible threshold [N m] (UR arms' joint torques are below ~1000 N m):
#: a bound beyond it is a corrupt file, not a tuning.
MAX_BOUND = 1e4


def read_thresholds(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read and check a thresholds file; returns the document with
    ``detectors[label]`` replaced by :class:`Thresholds` objects."""
    p = Path(path)
    d = read_json(p, "thresholds file")
    if not isinstance(d, dict) or d.get("schema") != THRESHOLDS_SCHEMA:
        raise InputError(f"{p}: not a thresholds file (schema {THRESHOLDS_SCHEMA!r} expected)")
    dets = d.get("detectors")
    if not isinstance(dets, dict) or not dets:
        raise InputError(f"{p}: no detectors in the thresholds file")
    fe = d.get("friction_eps")
    if fe is not None and (
        isinstance(fe, bool) or not isinstance(fe, int | float) or not np.isfinite(fe) or fe < 0
    ):
        raise InputError(f"{p}: 'friction_eps' must be a number >= 0 or null, got {fe!r}")
    parsed = {}
    for label, entry in dets.items():
        if not isinstance(entry, dict):
            raise InputError(f"{p}: detector {label!r} is not an object")
        th = Thresholds.from_dict(entry, where=f"{p}: detector {label!r}")
        lo, hi = np.asarray(th.lower, dtype=float), np.asarray(th.upper, dtype=float)
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise InputError(f"{p}: detector {label!r} has non-finite bounds")
        if np.any(np.abs(np.concatenate([lo, hi])) > MAX_BOUND):
            raise InputError(
                f"{p}: detector {label!r} has a bound beyond +-{MAX_BOUND:g} N m "
                f"(lower {lo.tolist()}, upper {hi.tolist()}): no estimate could cross it"
            )
        if np.any(lo >= hi):
            j = int(np.argmax(lo >= hi))
            raise InputError(
                f"{p}: detector {label!r} joint {j + 1}: lower bound {lo[j]:g} >= upper {hi[j]:g}"
            )
        name = entry.get("observer")
        if name != BASELINE_NAME and name not in OBSERVERS:
            raise InputError(f"{p}: detector {label!r} has unknown observer {name!r}")
        if not isinstance(entry.get("params", {}), dict):
            raise InputError(f"{p}: detector {label!r}: 'params' must be an object")
        parsed[label] = th
    dual = d.get("dual", [])
    if not isinstance(dual, list) or any(
        not isinstance(pair, list) or len(pair) != 2 or any(lab not in parsed for lab in pair)
        for pair in dual
    ):
        raise InputError(f"{p}: 'dual' must be a list of [FAST, SLOW] detector labels of the file")
    out = dict(d)
    out["detectors"] = parsed
    out["_path"] = str(p)
    return out


def detect_log(
    model: Any,
    gains: np.ndarray,
    log: Any,
    thresholds: dict[str, Any],
    labels: Sequence[str] | None = None,
    merge_gap: float = 0.2,
    warmup: float = 1.0,
    tolerance: float = 0.5,
    min_samples: int = 1,
    log_name: str = "log",
    pi: np.ndarray | None = None,
    combos: Sequence[Sequence[str]] | None = None,
    min_coverage: float = DEFAULT_MIN_COVERAGE,
    max_gap_samples: int = DEFAULT_MAX_GAP_SAMPLES,
    require_covered: bool = True,
    robot: Any = None,
    isolation: Any = None,
    *,
    estimates: Mapping[str, np.ndarray] | None = None,
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Replay one log through the thresholded detectors and report collision events.

    Parameters
    ----------
    model, gains : the identified model and drive gains.
    log : the :class:`~ursafe.experiment.log.Log`.
    thresholds : :func:`read_thresholds` result.
    labels : detectors to run (default: every observer of the file; the ``ur``
        baseline is added whenever the log has ``current_target``).
    merge_gap, warmup, min_samples : see :func:`~ursafe.detection.events.detect_events`.
    tolerance : see :func:`~ursafe.detection.events.evaluate`.
    combos : dual (or larger) detectors, as lists of labels: each fires at the first
        detection of its members (report ``combos``, ground truth ``combos``). Default:
        the file's ``dual`` list. Their members are run even if not in ``labels``.
    min_coverage, max_gap_samples : what must be evaluated for a result to be stated
        (:mod:`ursafe.detection.coverage`); the report's ``coverage`` says what was.
    require_covered : raise :class:`~ursafe.errors.CoverageError` (exit 3) when the
        log could not be evaluated well enough (default); ``False`` only reports it.
    estimates : label -> (N, n) estimates already computed for this log (as
        :func:`detect_logs` does for many logs at once); the detectors missing from
        it are replayed here.
    robot, isolation : kinematics (default :func:`ursafe.model.load_robot`) and
        :class:`~ursafe.detection.isolation.IsolationSettings` of the per-event
        ``isolation`` (contact link) and ``force`` (contact force) fields.

    Returns
    -------
    report : dict (JSON-able), estimates : label -> (N, n) array.

    Raises
    ------
    CoverageError
        Nothing evaluated after the warm-up, or coverage below ``min_coverage``.
    """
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
            observers[lab] = make_observer(name, model, **th.params.get("params", {}))
            if observers[lab].n != th.n:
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
    cov = log_coverage(log, {lab: est[lab] for lab in observers}, warmup, max_gap_samples)
    if require_covered:
        require_coverage(cov, log_name, min_coverage)
    warnings.extend(cov.warnings(log_name))
    t = np.asarray(log.t, dtype=float)
    per: dict[str, list[Event]] = {}
    for lab in observers:
        th = dets[lab]
        lower, upper = th.bounds(t, log.qd)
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
    from ursafe.detection.isolation import annotate_events

    if robot is None:
        from ursafe.model import load_robot

        robot = load_robot()
    for evs in (ours_events, combined, *combo_events.values()):
        annotate_events(evs, t, log.q, est, dets, robot, isolation)
    report: dict[str, Any] = {
        "log": log_name,
        "thresholds": where,
        "t_first": float(t[0]),
        "t_last": float(t[-1]),
        "n_samples": int(t.size),
        "coverage": cov.to_dict(),
        "detectors": {
            lab: {
                "observer": dets[lab].params.get("observer"),
                "params": dets[lab].params.get("params", {}),
                "threshold_kind": dets[lab].kind,
                "n_events": len(per[lab]),
                "first_detection": per[lab][0].t_start if per[lab] else None,
            }
            for lab in ours
        },
        "events": [e.to_dict() for e in ours_events],
        "combined": [e.to_dict() for e in combined],
        "first_detection": combined[0].t_start if combined else None,
        "combos": {
            lab: {
                "detectors": list(c),
                "events": [e.to_dict() for e in combo_events[lab]],
                "first_detection": combo_events[lab][0].t_start if combo_events[lab] else None,
            }
            for lab, c in zip(combo_events, combos, strict=True)
        },
        "baseline": None,
        "ground_truth": None,
        "warnings": warnings,
    }
    if has_target:
        b = baseline_label if baseline_label in per else None
        report["baseline"] = {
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
        report["ground_truth"] = gt
    return report, est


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
    labels: Sequence[str] | None = None,
    merge_gap: float = 0.2,
    warmup: float = 1.0,
    tolerance: float = 0.5,
    min_samples: int = 1,
    log_names: Sequence[str] | None = None,
    pi: np.ndarray | None = None,
    combos: Sequence[Sequence[str]] | None = None,
    min_coverage: float = DEFAULT_MIN_COVERAGE,
    max_gap_samples: int = DEFAULT_MAX_GAP_SAMPLES,
    robot: Any = None,
    isolation: Any = None,
    *,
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
    model, gains, thresholds, labels, merge_gap, warmup, tolerance, min_samples, pi,
    combos, min_coverage, max_gap_samples, robot, isolation : as for :func:`detect_log`
    (the same for
    every log); a log that cannot be evaluated raises (or, with ``errors="report"``,
    is reported with exit code 3).
    logs : the :class:`~ursafe.experiment.log.Log` objects.
    log_names : one name per log (default ``log 1``, ``log 2``, ...).
    workers : threads for the model terms (the result does not depend on it).
    group : logs replayed together (bounds the memory).
    errors : ``"raise"`` (the first failing log raises) or ``"report"``: a log that
        cannot be replayed or reported gets ``{"log", "error", "exit_code"}`` instead
        of a report (the exit code of :mod:`ursafe.errors`), the others go on.
    with_estimates : return ``(report, estimates)`` pairs instead of reports.

    Returns
    -------
    list of report dicts (or of ``(report, estimates)`` pairs), one per log.
    """
    if errors not in ("raise", "report"):
        raise InputError(f"errors must be 'raise' or 'report', got {errors!r}")
    names = [f"log {k + 1}" for k in range(len(logs))] if log_names is None else list(log_names)
    if len(names) != len(logs):
        raise InputError(f"{len(logs)} logs but {len(names)} names")
    dets: dict[str, Thresholds] = thresholds["detectors"]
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
                inputs.append(log_input(log, gains))
            except UrsafeError as exc:
                if errors == "raise":
                    raise type(exc)(f"{name}: {exc}") from None
                failed[k] = exc
                inputs.append(None)
        good = [k for k, x in enumerate(inputs) if x is not None]
        try:
            est = replay_logs(observers, [inputs[k] for k in good], workers=workers, group=group)
        except UrsafeError:  # find the culprit(s): each good log on its own
            est = []
            for k in good:
                try:
                    est += replay_logs(observers, [inputs[k]])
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
                    labels=labels,
                    merge_gap=merge_gap,
                    warmup=warmup,
                    tolerance=tolerance,
                    min_samples=min_samples,
                    log_name=name,
                    pi=pi,
                    combos=combos,
                    min_coverage=min_coverage,
                    max_gap_samples=max_gap_samples,
                    robot=robot,
                    isolation=isolation,
                    estimates=est_of.get(k, {}),
                )
            except UrsafeError as exc:
                if errors == "raise":
                    raise
                msg = str(exc) if str(exc).startswith(name) else f"{name}: {exc}"
                report, e = {"log": name, "error": msg, "exit_code": exc.exit_code}, {}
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
