"""`ursafe identify`: the seven identification steps end to end from one config (paper §2.1).

1. model and base parameters      -> base.json
2. (derivation is the generated code; the base parameters come from it)
3. trajectory (load or optimise)  -> trajectory.json
4. experiment (simulate, or the config's log files) -> raw/*.h5
5. processing                      -> processed/*.h5
6. drive gains and estimation      -> gains.json, model.json (+ model-ols.json)
7. validation                      -> validation.json, validation.png
and a Markdown summary ``report.md`` (:mod:`ursafe.workflows.identify_report`).

Recorded logs (``[identify] source = "logs"``) with relative names are looked up in
the ``data_dir`` argument (see :mod:`ursafe.workflows.common`).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ursafe.io import staged, write_json, write_text
from ursafe.progress import Steps
from ursafe.settings import Settings, as_settings
from ursafe.workflows.common import load_log, resolve_path
from ursafe.workflows.identify_experiment import (
    SLOW_RUN_NAME,
    _Experiment,
    _recorded_experiment,
    _simulate_experiment,
    _Timer,
    _truth_current_rms,
)
from ursafe.workflows.identify_report import identify_report

if TYPE_CHECKING:
    from ursafe.estimation.drive_gains import DriveGainResult
    from ursafe.estimation.model_file import IdentifiedModel
    from ursafe.experiment.log import Log
    from ursafe.model.base import BaseModel
    from ursafe.model.robot import Robot
    from ursafe.processing.filtering import ProcessingConfig, Signals
    from ursafe.settings.pipeline import EstimationSection, IdentifySection


@dataclass
class IdentifyResult:
    """What :func:`run_identify` wrote: the folder, the main model file, the validation
    RMS per model (N m), the drive gains, stage timings (s) and, on simulated data, the
    simulator's truth."""

    outdir: Path
    model_path: Path
    rms: dict[str, list[float]]
    gains: list[float]
    timings: dict[str, float] = field(default_factory=dict)
    truth: dict[str, Any] = field(default_factory=dict)
    #: validation RMS in current units (A), the torque RMS over each model's drive gains;
    #: with simulated data also the true model's ("truth"): the noise floor
    rms_current: dict[str, list[float]] = field(default_factory=dict)
    #: every model validated (the main one, ``model.json``, and the alternatives of the
    #: report, such as ``pc+linear`` and ``pc+nl-friction``), in memory: only the main
    #: model and the other estimators' are written
    models: dict[str, IdentifiedModel] = field(default_factory=dict, repr=False)


def _stages(source: str, jointwise: Sequence[str], settings: Settings) -> list[str]:
    """The stages the progress lines count: the simulated or recorded experiment, the
    nonlinear friction with single-joint runs."""
    arm = settings.model.robot
    arm = arm[:2].upper() + arm[2:] if arm.lower().startswith("ur") else arm
    stages = ["model and base parameters (steps 1-2)"]
    if source == "simulate":
        stages += ["trajectory (step 3)", f"experiments on the simulated {arm} (step 4)"]
    else:
        stages += ["loading the recorded logs (steps 3-4)"]
    stages += ["processing (step 5)", "drive gains and parameter estimation (step 6)"]
    if jointwise:
        stages += ["nonlinear friction (step 6)"]
    stages += ["validation (step 7)"]
    return stages


def _process_runs(logs: dict[str, Log], pcfg: ProcessingConfig, outdir: Path) -> dict[str, Signals]:
    """Step 5: every run processed (written to processed/, the unloaded run once when
    it is the identification run)."""
    from ursafe.experiment.log import write_log
    from ursafe.processing.filtering import process, signals

    sig = {}
    for name, log in logs.items():
        plog = process(log, pcfg, where=name)
        if name != "unloaded" or logs["unloaded"] is not logs.get("identification"):
            write_log(outdir / "processed" / f"{name}.h5", plog)
        sig[name] = signals(plog, name)
    return sig


def _payload_com(exp: _Experiment, payload: float, ident: IdentifySection) -> list[float] | None:
    """The unloaded / loaded pair checked
    (:func:`~ursafe.estimation.payload_pair.check_pair`): the payload's centre of mass
    (``[identify] payload_com``, else the loaded log's record, else None)."""
    from ursafe.estimation.payload_pair import check_pair, parse_com

    com_cfg = ident.payload_com or None
    return check_pair(
        exp.logs["unloaded"],
        exp.logs["loaded"],
        exp.log_paths.get("unloaded", "unloaded run"),
        exp.log_paths.get("loaded", "loaded run"),
        payload,
        parse_com(",".join(map(str, com_cfg)), "[identify] payload_com") if com_cfg else None,
    )


def _drive_gains(
    robot: Robot,
    base: BaseModel,
    sig: dict[str, Signals],
    payload: float,
    com: list[float] | None,
    ec: EstimationSection,
    progress: Callable[[str], None],
    outdir: Path,
) -> DriveGainResult:
    """Step 6a: the drive gains of the unloaded / loaded pair, written to ``gains.json``
    (with the payload's centre of mass ``com``)."""
    from ursafe.estimation.drive_gains import drive_gains_from_config

    progress("  Coulomb transitions for the drive-gain problem")
    dg = drive_gains_from_config(
        robot,
        base,
        sig["unloaded"],
        sig["loaded"],
        payload,
        ec,
        com,
        progress,
        [sig["unloaded"], *([sig[SLOW_RUN_NAME]] if SLOW_RUN_NAME in sig else [])],
    )  # the slow run's reversals resolve the transitions; recorded logs: as `drive-gains`
    gd = dg.to_dict()
    gd["payload_com"] = com
    write_json(outdir / "gains.json", gd)
    return dg


def _estimates(
    robot: Robot,
    base: BaseModel,
    id_sigs: list[Signals],
    dg: DriveGainResult,
    ec: EstimationSection,
    transition: tuple[str | None, float | None],
    mass_bounds: list[tuple[float, float]] | None,
    pcfg: ProcessingConfig,
    progress: Callable[[str], None],
    timer: _Timer,
) -> dict[str, IdentifiedModel]:
    """Step 6b: the Coulomb transitions (``transition``, as
    :func:`~ursafe.estimation.settings.transition_mode` returns it; ``auto``: chosen
    on the identification runs), then the OLS, WLS and physically consistent estimates
    (mass bounds ``mass_bounds``)."""
    from ursafe.estimation.estimate import estimate, measured_torque
    from ursafe.estimation.transition import TransitionChoice, select_transition

    mode, eps = transition
    trans: TransitionChoice | None = None
    if mode == "auto":
        progress(f"  Coulomb transitions of {len(id_sigs)} identification run(s)")
        trans = select_transition(
            base,
            id_sigs,
            [measured_torque(x, dg.gains) for x in id_sigs],
            progress=progress,
            label="Coulomb transitions",
        )
    timer.tick("transition")
    models = {}
    methods = ("ols", "wls", "pc")
    for k, m in enumerate(methods, 1):
        t_m = time.perf_counter()
        progress(f"  {m.upper()} estimate ({k} of {len(methods)})")
        models[m] = estimate(
            robot,
            id_sigs,
            dg.gains,
            m,
            base.seed,
            base.n_samples,
            eps,
            ec.consistency,
            ec.regularization,
            mass_bounds=mass_bounds,
            where="identification",
            provenance={"pipeline": "ursafe identify", "processing": asdict(pcfg)},
            transition=trans,
        )
        models[m].extra["drive_gains_source"] = list(dg.source)
        status = str(models[m].extra.get("sdp_status", ""))
        if "inaccurate" in status or "failed" in status:
            progress(f"  warning: {m}: SDP status {status}{sdp_status_note(status)}")
        progress(f"  {m.upper()} estimate: {time.perf_counter() - t_m:.1f} s")
        timer.tick(f"estimate_{m}")
    for mod in models.values():
        mod.drive_gains_std = np.asarray(dg.std)
    return models


def _with_terms(
    robot: Robot,
    base: BaseModel,
    id_sigs: list[Signals],
    dg: DriveGainResult,
    linear: IdentifiedModel,
    mass_bounds: list[tuple[float, float]] | None,
    progress: Callable[[str], None],
) -> IdentifiedModel:
    """The main estimate again with the friction terms chosen per joint by the
    identification runs' held-out error (:mod:`ursafe.estimation.friction_terms`;
    one run: its contiguous pieces held out in turn), with the same transitions,
    estimator and settings as ``linear``."""
    from ursafe.estimation.estimate import measured_torque
    from ursafe.estimation.friction_terms import estimate_with_terms, select_terms
    from ursafe.estimation.transition import TransitionChoice, fixed_choice

    tr = linear.extra.get("friction_transition")
    if tr:
        ch = TransitionChoice.from_dict(tr)  # with each joint's uncertainty record
    else:
        ch = fixed_choice(robot.n, linear.friction_eps)
    progress(f"  friction terms chosen on {len(id_sigs)} identification run(s) by held-out error")
    taus = [measured_torque(x, dg.gains) for x in id_sigs]
    terms = select_terms(base, id_sigs, taus, ch, progress=progress)
    prov = linear.provenance
    cons = prov.get("consistency") or "physical"
    reg = prov.get("regularization")
    model = estimate_with_terms(
        robot,
        id_sigs,
        dg.gains,
        linear.method,
        ch,
        terms,
        base_seed=base.seed,
        base_samples=base.n_samples,
        friction_eps=linear.friction_eps,
        consistency=cons,
        regularization=1e-3 if reg is None else float(reg),
        mass_bounds=mass_bounds,
        where="identification",
        provenance={k: v for k, v in prov.items() if k in ("pipeline", "processing")},
    )
    for k in ("drive_gains_source",):
        if k in linear.extra:
            model.extra[k] = linear.extra[k]
    model.drive_gains_std = linear.drive_gains_std
    progress("  friction terms: " + "; ".join(
        f"joint {j + 1} {terms.label(j)}" for j in range(robot.n)
    ))  # fmt: skip
    return model


def _nonlinear_friction(
    robot: Robot,
    model: IdentifiedModel,
    jointwise: Sequence[str],
    logs_dir: Path | None,
    pcfg: ProcessingConfig,
    outdir: Path,
    progress: Callable[[str], None],
) -> IdentifiedModel:
    """The nonlinear friction of every joint from the single-joint runs: ``model``
    with it (the table as ``friction.json``; the model is ``model.json`` with
    ``[estimation] friction_terms = "nonlinear"``, otherwise an alternative of the
    report)."""
    from ursafe.estimation.friction import fit_friction
    from ursafe.processing.filtering import process, signals

    jsigs = []
    for k, f in enumerate(jointwise, 1):
        progress(f"  single-joint run {k} of {len(jointwise)}: {Path(str(f)).name}")
        jl = load_log(resolve_path(f, logs_dir), 0.0)
        jsigs.append(signals(process(jl, pcfg, where=str(f)), str(f)))
    progress(f"  fitting the friction of {robot.n} joints")
    fit = fit_friction(robot, model, jsigs, names=[str(f) for f in jointwise])
    nl = model.with_friction_model(fit.model)
    write_json(outdir / "friction.json", fit.table())
    return nl


def _validate_models(
    robot: Robot,
    models: dict[str, IdentifiedModel],
    main: str,
    exp: _Experiment,
    sv: Signals,
    outdir: Path,
) -> tuple[dict[str, list[float]], dict[str, list[float]]]:
    """Step 7: every model on the validation run (plots of the main and the nonlinear
    friction model), with simulated data the truth's current RMS as the noise floor;
    written to ``validation.json``. Returns the torque and the current RMS per model."""
    from ursafe.validation.validate import plot_validation, validate

    rms, rre, rms_a = {}, {}, {}
    for m, mod in models.items():
        v = validate(robot, mod, sv)
        rms[m], rre[m], rms_a[m] = v.rms.tolist(), v.rre.tolist(), v.rms_current.tolist()
        if m == main:
            plot_validation(v, outdir / "validation.png", f"validation ({m})")
        elif m.endswith("nl-friction"):
            plot_validation(v, outdir / "validation-nl-friction.png", f"validation ({m})")
    truth = exp.truth
    if truth:  # the true model on the same validation run: the noise floor
        assert exp.settings is not None  # simulated data
        truth["validation_rms_current"] = _truth_current_rms(robot, exp.settings, sv)
        rms_a["truth"] = truth["validation_rms_current"]
    write_json(
        outdir / "validation.json",
        {"rms": rms, "rms_current": rms_a, "rre": rre, "truth": truth or None},
    )
    return rms, rms_a


@staged
def run_identify(
    cfg: Settings | Mapping[str, Any] | None,
    outdir: Path,
    progress: Callable[[str], None] = print,
    data_dir: str | Path | None = None,
) -> IdentifyResult:
    """Run the identification road described by ``cfg`` and write every artefact to ``outdir``.

    Parameters
    ----------
    cfg : the settings (``[model]``, ``[identify]``, ``[simulation]``, ``[processing]``,
        ``[estimation]``); a merged config mapping is converted once
        (:func:`~ursafe.settings.as_settings`).
    outdir : the output folder, replaced as a whole on success (:func:`ursafe.io.staged`).
    progress : receives one line per stage.
    data_dir : folder of the recorded logs the config's relative log names refer to
        (default: the config's ``[identify] data_dir``, see
        :func:`~ursafe.workflows.common.data_folder`); unused for simulated data.
    """
    from ursafe.estimation.estimate import urdf_mass_bounds
    from ursafe.estimation.friction_terms import friction_terms_mode
    from ursafe.estimation.settings import transition_mode
    from ursafe.model import load_robot_config
    from ursafe.processing.filtering import ProcessingConfig

    settings = as_settings(cfg)
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    ident = settings.identify
    timer = _Timer()
    source = ident.source
    jointwise = ident.jointwise if source != "simulate" else ()
    stages = _stages(source, jointwise, settings)
    steps = Steps(stages, progress, "identify ")
    # 1-2: model and base parameters
    steps.next(stages[0])
    robot = load_robot_config(settings)
    base = robot.base(settings.model.base_seed, settings.model.base_samples)
    write_json(outdir / "base.json", base.to_dict())
    timer.tick("model")
    payload = ident.payload_mass
    if source == "simulate":
        exp = _simulate_experiment(settings, robot, base, payload, outdir, steps, progress, timer)
    else:
        exp = _recorded_experiment(ident, data_dir, payload, outdir, steps, timer)
    steps.next("processing (step 5)")
    pcfg = ProcessingConfig.from_section(settings.processing)
    sig = _process_runs(exp.logs, pcfg, outdir)
    timer.tick("processing")
    steps.next("drive gains and parameter estimation (step 6)")
    ec = settings.estimation
    mass_bounds = urdf_mass_bounds(robot, ec.mass_bounds)
    id_names = [k for k in sig if k == "identification" or k.startswith("identification-")]
    id_sigs = [sig[k] for k in id_names]
    com = _payload_com(exp, payload, ident)
    transition = transition_mode(ec)
    dg = _drive_gains(robot, base, sig, payload, com, ec, progress, outdir)
    timer.tick("drive_gains")
    models = _estimates(
        robot, base, id_sigs, dg, ec, transition, mass_bounds, pcfg, progress, timer
    )
    main = ec.method
    fmode = friction_terms_mode(ec)
    if fmode == "auto":  # the friction terms each joint's held-out runs choose
        models[f"{main}+linear"] = models[main]
        models[main] = _with_terms(robot, base, id_sigs, dg, models[main], mass_bounds, progress)
        timer.tick("friction_terms")
    if jointwise:
        steps.next("nonlinear friction (step 6)", f"from {len(jointwise)} single-joint run(s)")
        lin = models.get(f"{main}+linear", models[main])
        nl = _nonlinear_friction(robot, lin, jointwise, exp.logs_dir, pcfg, outdir, progress)
        if fmode == "nonlinear":  # the single-joint runs' friction is the model
            models[f"{main}+linear"], models[main] = models[main], nl
        else:  # an alternative of the report, no model file
            models[f"{main}+nl-friction"] = nl
        timer.tick("friction")
    # ONE model file of the chosen friction; the other estimators' files as before
    models[main].save(outdir / "model.json")
    for m, mod in models.items():
        if m in ("ols", "wls") and m != main:
            mod.save(outdir / f"model-{m}.json")
    steps.next("validation (step 7)", f"({len(models)} models)")
    rms, rms_a = _validate_models(robot, models, main, exp, sig["validation"], outdir)
    timer.tick("validation")
    truth = exp.truth
    res = IdentifyResult(
        outdir, outdir / "model.json", rms, dg.gains.tolist(), timer.timings, truth
    )
    res.rms_current = rms_a
    res.models = dict(models)
    write_text(outdir / "report.md", identify_report(res, models, dg, base, source))
    return res


def sdp_status_note(status: str) -> str:
    """What an SDP status warning means for the user (see :mod:`ursafe.estimation.sdp`)."""
    first, _, second = status.partition("; second stage ")
    if "inaccurate" in first or "failed" in first:
        return (
            " (the fit itself reached only reduced accuracy: check the validation RMS and the"
            " consistency block of the model file)"
        )
    if second:
        return (
            " (the fit is optimal; only the second stage, which moves the parameters the data"
            " cannot identify towards the URDF values, stopped at reduced accuracy: the"
            " torque prediction is unaffected)"
        )
    return ""
