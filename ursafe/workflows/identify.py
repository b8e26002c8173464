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

from ursafe.errors import InputError
from ursafe.io import staged, write_json, write_text
from ursafe.progress import Steps
from ursafe.settings import Settings, as_settings
from ursafe.trajectory.limits import require_robot_limits
from ursafe.workflows.common import data_folder, identify_row_window, load_log, resolve_path
from ursafe.workflows.identify_report import identify_report

if TYPE_CHECKING:
    from ursafe.estimation.drive_gains import DriveGainResult
    from ursafe.estimation.model_file import IdentifiedModel
    from ursafe.experiment.log import Log
    from ursafe.experiment.simulate import SimulationSettings
    from ursafe.model.base import BaseModel
    from ursafe.model.robot import Robot
    from ursafe.processing.filtering import ProcessingConfig, Signals
    from ursafe.settings.pipeline import EstimationSection, IdentifySection

#: ``[identify] slow_run``: the simulated experiment adds one period of the
#: identification trajectory this many times slower (0 = none). A Coulomb transition
#: of width eps is resolved by the current (low-passed at f_c) only where a reversal
#: lasts longer than the filter's time scale, i.e. where the joint's acceleration at
#: the zero crossing is below about 4 eps f_c: an excitation trajectory's reversals
#: (~1 rad/s^2) resolve nothing sharper than ~0.02 rad/s at 10 Hz, three times slower
#: (~0.1 rad/s^2) ~0.003 rad/s (docs/identification.md).
SLOW_RUN = 3.0
#: the slow run's name among the runs (raw/ and processed/ file names)
SLOW_RUN_NAME = "identification-slow"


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


def truth_model(robot: Robot, settings: SimulationSettings) -> IdentifiedModel:
    """The simulator's truth as an identified model (its parameters, gains and friction)."""
    from ursafe.estimation.model_file import IdentifiedModel
    from ursafe.experiment.simulate import truth_params
    from ursafe.model.friction import FrictionModel, JointFriction

    pi_t = truth_params(robot, settings)
    model = IdentifiedModel(
        pi=pi_t,
        drive_gains=np.asarray(settings.drive_gains, dtype=float),
        method="truth",
        friction_eps=settings.friction_eps,
    )
    if settings.friction == "stribeck":
        r = pi_t.reshape(robot.n, -1)
        joints = [
            JointFriction(
                fv=float(r[j, 11]),
                fc=float(r[j, 12]),
                f0=float(r[j, 13]),
                fs=float(settings.stribeck_fs[j]),
                vs=float(settings.stribeck_vs),
                eps=float(settings.friction_eps),
                transition="smooth",
            )  # fmt: skip
            for j in range(robot.n)
        ]
        model = model.with_friction_model(FrictionModel(joints, transition="smooth"))
    return model


def _truth_current_rms(robot: Robot, settings: SimulationSettings, sv: Signals) -> list[float]:
    """RMS current error of the simulator's own truth model on the processed validation
    signals, predicted exactly as an identified model is: the floor it is compared with."""
    from ursafe.validation.validate import validate

    return validate(robot, truth_model(robot, settings), sv).rms_current.tolist()


class _Timer:
    """Stage timings [s]: :meth:`tick` records the time since the previous tick."""

    def __init__(self) -> None:
        self.timings: dict[str, float] = {}
        self.t0 = time.perf_counter()

    def tick(self, name: str) -> None:
        """Record ``name``'s time (since the previous tick) and restart the clock."""
        self.timings[name] = round(time.perf_counter() - self.t0, 3)
        self.t0 = time.perf_counter()


@dataclass
class _Experiment:
    """The runs of step 4: every log by name (``unloaded`` too), the file each came
    from (raw/ for simulated runs), the simulator's truth and settings (simulated data
    only) and the folder of the recorded logs (recorded data only)."""

    logs: dict[str, Log]
    log_paths: dict[str, Path]
    truth: dict[str, Any] = field(default_factory=dict)
    settings: SimulationSettings | None = None
    logs_dir: Path | None = None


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


def _simulate_experiment(
    settings: Settings,
    robot: Robot,
    base: BaseModel,
    payload: float,
    outdir: Path,
    steps: Steps,
    progress: Callable[[str], None],
    timer: _Timer,
) -> _Experiment:
    """Steps 3-4 on simulated data: the trajectories (checked against the robot's
    limits, the identification one copied to ``trajectory.json``) and the
    identification, loaded, validation and slow runs, written to raw/."""
    from ursafe.experiment.log import write_log
    from ursafe.experiment.simulate import SimulationSettings, simulate, truth_params
    from ursafe.trajectory import load_trajectory

    ident = settings.identify
    steps.next("trajectory (step 3)")
    traj_path = resolve_path(ident.trajectory)
    val_path = resolve_path(ident.validation_trajectory)
    traj = load_trajectory(traj_path)
    vtraj = load_trajectory(val_path)
    write_text(outdir / "trajectory.json", traj_path.read_text())
    for tr, tp in ((traj, traj_path), (vtraj, val_path)):
        require_robot_limits(tr, robot.chain, tp)
    timer.tick("trajectory")
    sim = SimulationSettings.from_config(settings.simulation)
    periods = ident.periods
    slow_run = ident.slow_run
    experiments = steps.names[2]  # "experiments on the simulated ARM (step 4)", _stages
    steps.next(experiments, f"({4 if slow_run else 3} runs)")
    runs = {
        "identification": (traj, 0.0, 0, periods),
        "loaded": (traj, payload, 1, periods),
        "validation": (vtraj, 0.0, 2, periods),
    }
    if slow_run and not hasattr(traj, "slowed"):
        raise InputError(
            f"{traj_path}: [identify] slow_run needs a Fourier trajectory (set slow_run = 0)"
        )
    if slow_run:  # one period of the slowed copy: the slow reversals of the transition
        runs[SLOW_RUN_NAME] = (traj.slowed(slow_run), 0.0, 3, 1)
    logs: dict[str, Log] = {}
    log_paths: dict[str, Path] = {}
    for name, (tr, pm, k, n_per) in runs.items():
        s = sim.replace(seed=sim.seed + k)
        log_paths[name] = outdir / "raw" / f"{name}.h5"
        log = simulate(
            tr.evaluate,
            tr.period * n_per,
            s,
            payload_mass=pm,
            robot=robot,
            progress=progress,
            source=f"simulated {name} run",
        )
        write_log(outdir / "raw" / f"{name}.h5", log)
        logs[name] = log
    pi_true = truth_params(robot, sim)
    truth = {
        "drive_gains": list(sim.drive_gains),
        "pi_b": base.to_base(pi_true).tolist(),
        "pi": pi_true.tolist(),
        "friction_eps": sim.friction_eps,
    }
    logs["unloaded"] = logs["identification"]
    timer.tick("experiment")
    return _Experiment(logs, log_paths, truth, sim)


def _recorded_experiment(
    ident: IdentifySection,
    data_dir: str | Path | None,
    payload: float,
    outdir: Path,
    steps: Steps,
    timer: _Timer,
) -> _Experiment:
    """Steps 3-4 on recorded data: the config's logs (a list: one run each), in their
    row windows, copied to raw/."""
    from ursafe.experiment.log import write_log

    steps.next("loading the recorded logs (steps 3-4)")
    logs_dir = data_folder(ident, data_dir)
    rows = ident.rows
    logs: dict[str, Log] = {}
    log_paths: dict[str, Path] = {}
    for name in ("identification", "unloaded", "loaded", "validation"):
        given = getattr(ident, name)
        if given == "":
            raise InputError(f"[identify] config: log {name!r} not given")
        entries = list(given) if isinstance(given, tuple) else [given]
        if not entries:
            raise InputError(f"[identify] config: {name} = [] names no log")
        for k, entry in enumerate(entries):
            key = name if len(entries) == 1 else f"{name}-{k + 1}"
            path = resolve_path(entry, logs_dir)
            log = load_log(path, payload if name == "loaded" else 0.0)
            if name in rows and len(entries) == 1:  # 1-based inclusive row window
                log = identify_row_window(log, path, rows[name], name)
            logs[key] = log
            log_paths[key] = path
            write_log(outdir / "raw" / f"{key}.h5", logs[key])
    timer.tick("experiment")
    return _Experiment(logs, log_paths, logs_dir=logs_dir)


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
    from ursafe.estimation.transition import Candidate, TransitionChoice, fixed_choice

    tr = linear.extra.get("friction_transition")
    if tr:
        ch = TransitionChoice(
            [Candidate(d["kind"], float(d["width"]), d.get("vs")) for d in tr["joints"]],
            memoryless_eps=list(tr.get("memoryless_eps") or []),
        )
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
    pcfg = ProcessingConfig.from_dict(settings.processing.to_mapping())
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
