"""Leave-one-run-out cross-validation of the identification against a reference model.

With R identification runs, fold k fits the model on the R - 1 other runs with the
identification's own steps (the Coulomb transitions chosen on those runs,
:func:`ursafe.estimation.transition.select_transition`; the physically consistent
estimate of Eq. 8, :func:`ursafe.estimation.estimate.estimate`; optionally the
nonlinear friction of the single-joint runs, :func:`ursafe.estimation.friction.fit_friction`)
and evaluates it on run k, which it has not seen, and on the validation runs. The drive
gains (Eq. 9-10) come from the unloaded / loaded pair, which is no identification run:
they are identified once (:func:`pair_drive_gains`) and shared by every fold.

Every evaluation is the current prediction error (measured current against
``tau_hat / K``, in amperes: a gain error cannot flatter a model there) of
:func:`ursafe.validation.validate.validate`, for each identified model and for the
reference model (the published one, :mod:`ursafe.validation.published`) on the
**same processed samples**. Per fold, run and joint: both RMS, their ratio (identified
over reference), and where the ratio exceeds the target a one-line reason computed
from the data (:mod:`ursafe.validation.crossval.reasons`). Pooled over all held-out
runs (each predicted by the fold that did not see it) and over the validation runs of
every fold: the RMS of the union of the samples, not the mean of the RMS.

This package's modules beside the folds (this module):
:mod:`~ursafe.validation.crossval.config`, the cross-validation of an identification
config (``ursafe crossval``); :mod:`~ursafe.validation.crossval.reasons`, the reason a
joint misses the target; :mod:`~ursafe.validation.crossval.report` and
:mod:`~ursafe.validation.crossval.plot`, its tables and figure.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ursafe.errors import InputError
from ursafe.progress import eta
from ursafe.settings.pipeline import EstimationSection, ProcessingSection

if TYPE_CHECKING:
    from ursafe.estimation.drive_gains import DriveGainResult
    from ursafe.estimation.model_file import IdentifiedModel
    from ursafe.experiment.log import Log
    from ursafe.model.base import BaseModel
    from ursafe.model.robot import Robot
    from ursafe.processing.filtering import Signals
    from ursafe.settings import Settings

#: label of the reference model in the tables
REFERENCE = "published"


@dataclass
class CrossValSettings:
    """Settings of the cross-validation (the identification's own config tables).

    Attributes
    ----------
    processing : the ``[processing]`` section (filters, trimming)
    estimation : the ``[estimation]`` section (transition mode, consistency, bounds)
    base_seed, base_samples : the base-parameter QR of ``[model]``
    target : the ratio (identified / reference current RMS) a joint should reach
    still_speed : |qd| [rad/s] below which a joint counts as standing still
    """

    processing: ProcessingSection = field(default_factory=ProcessingSection)
    estimation: EstimationSection = field(default_factory=EstimationSection)
    base_seed: int = 0
    base_samples: int = 50
    target: float = 0.8
    still_speed: float = 0.01

    @classmethod
    def from_config(cls, settings: Settings, target: float = 0.8) -> CrossValSettings:
        """From the settings (``[processing]``, ``[estimation]``, ``[model]``)."""
        if not 0 < target:
            raise InputError(f"cross-validation target must be > 0, got {target}")
        return cls(
            processing=settings.processing,
            estimation=settings.estimation,
            base_seed=settings.model.base_seed,
            base_samples=settings.model.base_samples,
            target=float(target),
        )


@dataclass
class Evaluation:
    """One evaluated run of one fold: every model's current RMS per joint on it.

    ``rms`` maps a model label (the identified ones and :data:`REFERENCE`) to the
    per-joint current RMS [A]; ``ratio`` maps each identified label to its RMS over the
    reference's; ``reasons`` maps an identified label to ``{joint (1-based): line}``
    for every joint whose ratio exceeds the target.
    """

    run: str
    kind: str  # "held-out" or "validation"
    samples: int
    t_span: tuple[float, float]
    rms: dict[str, list[float]]
    ratio: dict[str, list[float]]
    reasons: dict[str, dict[int, str]] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "run": self.run,
            "kind": self.kind,
            "samples": self.samples,
            "t_span": list(self.t_span),
            "rms_current": self.rms,
            "ratio": self.ratio,
            "reasons": {m: {str(j): r for j, r in d.items()} for m, d in self.reasons.items()},
        }


@dataclass
class Fold:
    """One fold: the run held out, the runs fitted on, and the evaluations."""

    held_out: str
    train: list[str]
    evaluations: list[Evaluation]
    #: the fitted models' Coulomb transitions (labels per joint), when identified
    transition: list[str] = field(default_factory=list)
    #: the friction terms the fold's training runs chose (labels per joint), if any
    terms: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {
            "held_out": self.held_out,
            "train": self.train,
            "transition": self.transition,
            "friction_terms": self.terms,
            "evaluations": [e.to_dict() for e in self.evaluations],
        }


@dataclass
class CrossValidation:
    """Result of :func:`leave_one_run_out` (units: amperes; ratios identified/reference)."""

    runs: list[str]
    validation: list[str]
    models: list[str]
    reference: str
    drive_gains: list[float]
    reference_gains: list[float]
    target: float
    folds: list[Fold]
    #: "held-out" and "validation": {label: per-joint RMS of the pooled samples}
    pooled: dict[str, dict[str, list[float]]] = field(default_factory=dict)
    #: the same over the reference: {"held-out": {label: ratios}, ...}
    pooled_ratio: dict[str, dict[str, list[float]]] = field(default_factory=dict)

    def evaluations(self) -> Iterator[tuple[Fold, Evaluation]]:
        """Every (fold, evaluation) pair, in order."""
        for f in self.folds:
            for e in f.evaluations:
                yield f, e

    def worst(self, model: str) -> tuple[float, str, str, int]:
        """(ratio, held-out run of the fold, evaluated run, joint 1-based) of the worst case."""
        best = (-np.inf, "", "", 0)
        for f, e in self.evaluations():
            r = np.asarray(e.ratio[model])
            j = int(np.nanargmax(r))
            if r[j] > best[0]:
                best = (float(r[j]), f.held_out, e.run, j + 1)
        return best

    def met(self, model: str) -> bool:
        """Every joint of every evaluation at or below the target."""
        return all(np.all(np.asarray(e.ratio[model]) <= self.target) for _, e in self.evaluations())

    def misses(self, model: str) -> list[tuple[str, str, int, float, str]]:
        """(held-out run, evaluated run, joint, ratio, reason) of every joint over the target."""
        out = []
        for f, e in self.evaluations():
            for j, line in sorted(e.reasons.get(model, {}).items()):
                out.append((f.held_out, e.run, j, float(e.ratio[model][j - 1]), line))
        return out

    def _worst_dict(self, model: str) -> dict[str, Any]:
        ratio, fold, run, joint = self.worst(model)
        return {"ratio": ratio, "fold": fold, "run": run, "joint": joint}

    def to_dict(self) -> dict[str, Any]:
        return {
            "schema": "ursafe-crossval/1",
            "runs": self.runs,
            "validation": self.validation,
            "models": self.models,
            "reference": self.reference,
            "drive_gains": self.drive_gains,
            "reference_gains": self.reference_gains,
            "target": self.target,
            "met": {m: self.met(m) for m in self.models},
            "worst": {m: self._worst_dict(m) for m in self.models},
            "pooled_rms_current": self.pooled,
            "pooled_ratio": self.pooled_ratio,
            "folds": [f.to_dict() for f in self.folds],
        }


#: a fit: (robot, base, training signals, drive gains, settings, names) -> {label: model}
FitFunction = Callable[
    [Any, Any, list[Any], np.ndarray, CrossValSettings, list[str]], dict[str, Any]
]


def pair_drive_gains(
    robot: Robot,
    base: BaseModel,
    unloaded: Log,
    loaded: Log,
    payload_mass: float,
    settings: CrossValSettings,
    names: tuple[str, str] = ("unloaded run", "loaded run"),
    payload_com: list[float] | None = None,
    progress: Callable[[str], None] | None = None,
) -> DriveGainResult:
    """Drive gains from an unloaded / loaded pair of raw logs (paper Eq. 9-10).

    The steps of ``ursafe identify`` (step 6a): the pair checked, the Coulomb
    transitions for the drive-gain problem chosen with the prior's gains, the SDP
    estimate combined with the ``[estimation.drive_gain_prior]``.
    Returns the :class:`~ursafe.estimation.drive_gains.DriveGainResult`.
    """
    from ursafe.estimation.drive_gains import drive_gains_from_config
    from ursafe.estimation.payload_pair import check_pair

    com = check_pair(unloaded, loaded, names[0], names[1], payload_mass, payload_com)
    su, sl = process_logs({names[0]: unloaded, names[1]: loaded}, settings).values()
    return drive_gains_from_config(
        robot, base, su, sl, payload_mass, settings.estimation, com, progress
    )


def process_logs(logs: Mapping[str, Log], settings: CrossValSettings) -> dict[str, Any]:
    """Processed :class:`~ursafe.processing.filtering.Signals` of raw logs (step 5)."""
    from ursafe.processing.filtering import ProcessingConfig, process, signals

    pcfg = ProcessingConfig.from_section(settings.processing)
    return {k: signals(process(log, pcfg, where=k), k) for k, log in logs.items()}


def identification_fit(jointwise: Mapping[str, Any] | None = None) -> FitFunction:
    """The identification's own fit (step 6b): the pc model, and with single-joint runs
    (processed signals by name) also the pc model with their nonlinear friction."""

    def fit(
        robot: Robot,
        base: BaseModel,
        sigs: list[Signals],
        gains: np.ndarray,
        settings: CrossValSettings,
        names: list[str],
    ) -> dict[str, Any]:
        from ursafe.estimation.estimate import estimate, measured_torque, urdf_mass_bounds
        from ursafe.estimation.friction_terms import (
            estimate_with_terms,
            friction_terms_mode,
            select_terms,
        )
        from ursafe.estimation.settings import transition_mode
        from ursafe.estimation.transition import fixed_choice, select_transition

        ec = settings.estimation
        mode, eps = transition_mode(ec)
        taus = [measured_torque(s, gains) for s in sigs]
        trans = None
        if mode == "auto":
            trans = select_transition(base, sigs, taus)
        proc = settings.processing
        kw: dict[str, Any] = {
            "base_seed": base.seed,
            "base_samples": base.n_samples,
            "friction_eps": eps,
            "consistency": ec.consistency,
            "regularization": ec.regularization,
            "mass_bounds": urdf_mass_bounds(robot, ec.mass_bounds),
            "where": " + ".join(names),
            "provenance": {
                "pipeline": "ursafe crossval",
                "processing": proc.to_mapping(),
            },
        }
        if friction_terms_mode(ec) == "auto":
            # nested: this fold's terms are chosen on its own training runs only (their
            # leave-one-run-out), never on the held-out run or the validation runs
            ch = trans if trans is not None else fixed_choice(robot.n, eps)
            terms = select_terms(base, sigs, taus, ch, names)
            pc = estimate_with_terms(robot, sigs, gains, "pc", ch, terms, **kw)
        else:
            pc = estimate(robot, sigs, gains, "pc", transition=trans, **kw)
        models = {"pc": pc}
        if jointwise:
            from ursafe.estimation.friction import fit_friction

            fr = fit_friction(robot, pc, list(jointwise.values()), names=list(jointwise))
            models["pc+nl-friction"] = pc.with_friction_model(fr.model)
        return models

    return fit


def leave_one_run_out(
    robot: Robot,
    runs: Mapping[str, Any],
    validation_logs: Mapping[str, Any],
    drive_gains: Sequence[float] | np.ndarray,
    reference: tuple[Any, Any],
    settings: CrossValSettings | None = None,
    fit: FitFunction | None = None,
    reference_label: str = REFERENCE,
    progress: Callable[[str], None] | None = None,
) -> CrossValidation:
    """Leave one identification run out: fit on the others, evaluate on it and on validation.

    Parameters
    ----------
    robot : the :class:`ursafe.model.Robot` the identified models are fitted in
    runs : raw identification logs by name (at least 2; row windows already applied)
    validation_logs : raw validation logs by name, evaluated in every fold
    drive_gains : K [N·m/A] of the identified models (:func:`pair_drive_gains`)
    reference : (robot, model) of the reference (:func:`ursafe.validation.published.load_published`
        gives ``(pm.robot, pm.model)``), predicted with its own robot and gains
    fit : the fit of one fold (default :func:`identification_fit` without single-joint runs)
    progress : told one line per fold

    Returns
    -------
    CrossValidation
    """
    from ursafe.validation.crossval.reasons import diagnose, noise_floor

    s = settings or CrossValSettings()
    if len(runs) < 2:
        raise InputError(f"leave-one-run-out needs at least 2 identification runs, got {len(runs)}")
    if set(runs) & set(validation_logs):
        raise InputError("a run is both an identification and a validation run")
    fit = fit or identification_fit()
    say = progress or (lambda m: None)
    gains = np.asarray(drive_gains, dtype=float)
    if gains.shape != (robot.n,) or np.any(gains <= 0):
        raise InputError(f"drive gains: expected {robot.n} positive values, got {gains.tolist()}")
    base = robot.base(s.base_seed, s.base_samples)
    sig = process_logs({**runs, **validation_logs}, s)
    floors = {k: noise_floor(log, s) for k, log in {**runs, **validation_logs}.items()}
    ref_robot, ref_model = reference
    names = list(runs)
    folds: list[Fold] = []
    models_seen: list[str] = []
    pool: dict[str, dict[str, list[np.ndarray]]] = {"held-out": {}, "validation": {}}
    t0 = time.perf_counter()
    for k, out in enumerate(names):
        train = [n for n in names if n != out]
        when = f" ({eta(k, len(names), time.perf_counter() - t0)})" if k else ""
        say(f"  fold {k + 1}/{len(names)}: fit on {', '.join(train)}; {out} held out{when}")
        models = fit(robot, base, [sig[n] for n in train], gains, s, train)
        if not models:
            raise InputError("the fit of a fold returned no model")
        models_seen = models_seen or list(models)
        if list(models) != models_seen:
            raise InputError("the folds' fits returned different models")
        evals = []
        for name, kind in [(out, "held-out")] + [(v, "validation") for v in validation_logs]:
            ev, errs = _evaluate(
                robot, models, ref_robot, ref_model, sig[name], name, kind, reference_label
            )
            train_speed = np.max([np.abs(sig[n].qd).max(axis=0) for n in train], axis=0)
            for m in models:
                over = {
                    j + 1: diagnose(
                        j,
                        sig[name],
                        errs[m],
                        errs[reference_label],
                        floors[name][j],
                        train_speed[j],
                        s,
                    )
                    for j in range(robot.n)
                    if ev.ratio[m][j] > s.target
                }
                ev.reasons[m] = over
            for label, e in errs.items():
                pool[kind].setdefault(label, []).append(e)
            evals.append(ev)
        folds.append(Fold(out, train, evals, _transition_labels(models), _term_labels(models)))
    pooled = {
        kind: {label: _rms(np.concatenate(es)).tolist() for label, es in d.items()}
        for kind, d in pool.items()
        if d
    }
    pooled_ratio = {
        kind: {m: (np.asarray(d[m]) / np.asarray(d[reference_label])).tolist() for m in models_seen}
        for kind, d in pooled.items()
    }
    return CrossValidation(
        runs=names,
        validation=list(validation_logs),
        models=models_seen,
        reference=reference_label,
        drive_gains=gains.tolist(),
        reference_gains=np.asarray(ref_model.drive_gains, dtype=float).tolist(),
        target=s.target,
        folds=folds,
        pooled=pooled,
        pooled_ratio=pooled_ratio,
    )


def _rms(e: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(np.asarray(e) ** 2, axis=0))


def _evaluate(
    robot: Robot,
    models: Mapping[str, IdentifiedModel],
    ref_robot: Robot,
    ref_model: IdentifiedModel,
    sig: Signals,
    name: str,
    kind: str,
    ref_label: str,
) -> tuple[Evaluation, dict[str, np.ndarray]]:
    """Every model's current error on ``sig`` (the same samples for all): (Evaluation, errors)."""
    from ursafe.validation.validate import validate

    errs: dict[str, np.ndarray] = {}
    for label, m in models.items():
        v = validate(robot, m, sig)
        errs[label] = (v.tau - v.tau_hat) / np.asarray(m.drive_gains, dtype=float)
    v = validate(ref_robot, ref_model, sig)
    errs[ref_label] = (v.tau - v.tau_hat) / np.asarray(ref_model.drive_gains, dtype=float)
    sizes = {e.shape for e in errs.values()}
    if len(sizes) != 1:  # a guard: every model is scored on the same samples
        raise InputError(f"{name}: the models were evaluated on different samples {sizes}")
    rms = {label: _rms(e).tolist() for label, e in errs.items()}
    ref = np.asarray(rms[ref_label])
    ratio = {label: (np.asarray(rms[label]) / np.maximum(ref, 1e-12)).tolist() for label in models}
    t = np.asarray(sig.t)
    return Evaluation(name, kind, int(t.size), (float(t[0]), float(t[-1])), rms, ratio), errs


def _term_labels(models: Mapping[str, IdentifiedModel]) -> list[str]:
    """The first model's friction terms chosen per joint (one label each), if any."""
    first = next(iter(models.values()))
    ft = (getattr(first, "extra", {}) or {}).get("friction_terms") or {}
    return [str(d.get("label", "")) for d in ft.get("joints", [])]


def _transition_labels(models: Mapping[str, IdentifiedModel]) -> list[str]:
    """The first model's identified Coulomb transitions (one label per joint), if any."""
    first = next(iter(models.values()))
    tr = (getattr(first, "extra", {}) or {}).get("friction_transition") or {}
    return [str(d.get("label", "")) for d in tr.get("joints", [])]
