"""`ursafe identify`: the seven identification steps end to end from one config (paper §2.1).

1. model and base parameters      -> base.json
2. (derivation is the generated code; the base parameters come from it)
3. trajectory (load or optimise)  -> trajectory.json
4. experiment (simulate, or the config's log files) -> raw/*.h5
5. processing                      -> processed/*.h5
6. drive gains and estimation      -> gains.json, model.json (+ model-ols.json)
7. validation                      -> validation.json, validation.png
and a Markdown summary ``report.md``.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ursafe.config import TRAJECTORY_DIR
from ursafe.config import get as cfg_get
from ursafe.errors import InputError
from ursafe.io import staged, write_json, write_text
from ursafe.progress import Steps

PAPER_RMS = [2.81, 4.16, 1.90, 0.70, 0.65, 0.46]
PAPER_GAINS = [10.0, 10.6956, 8.4566, 9.0029, 9.48, 10.1232]


@dataclass
class IdentifyResult:
    outdir: Path
    model_path: Path
    rms: dict[str, list[float]]
    gains: list[float]
    timings: dict[str, float] = field(default_factory=dict)
    truth: dict[str, Any] = field(default_factory=dict)
    #: validation RMS in current units (A), the torque RMS over each model's drive gains;
    #: with simulated data also the true model's ("truth"): the noise floor
    rms_current: dict[str, list[float]] = field(default_factory=dict)


def truth_model(robot, settings):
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


def _truth_current_rms(robot, settings, sv) -> list[float]:
    """RMS current error of the simulator's own truth model on the processed validation
    signals, predicted exactly as an identified model is: the floor it is compared with."""
    from ursafe.validation.validate import validate

    return validate(robot, truth_model(robot, settings), sv).rms_current.tolist()


def _resolve(path: str, base_dir: Path | None = None) -> Path:
    p = Path(os.path.expandvars(os.path.expanduser(path)))
    if not p.is_absolute() and not p.exists():
        for d in (base_dir, TRAJECTORY_DIR):
            if d is not None and (d / p).exists():
                return d / p
    return p


def _log_from(path: Path, payload_mass: float):
    from ursafe.experiment.importers import load_any_log

    if not path.exists():
        raise InputError(f"{path}: log file not found (check [identify] or URSAFE_DATA)")
    return load_any_log(path, payload_mass)[0]


def _row_window(log, path: Path, spec: Any, name: str):
    """The part of ``log`` in a 1-based inclusive row window (see :mod:`ursafe.experiment.rows`)."""
    from ursafe.experiment.rows import row_window

    return row_window(log, path, spec, f"[identify.rows] {name}")


def check_robot_limits(traj: Any, chain: Any, where: Any, dt: float = 0.01) -> None:
    """The trajectory stays within the URDF position and velocity limits of ``chain``.

    Raises
    ------
    InputError
        Naming the trajectory file, the joint and the limit exceeded (optimise a
        trajectory for this robot: ``ursafe trajectory optimize --robot ARM``).
    """
    t = np.arange(0.0, traj.period, dt)
    q, qd, _ = traj.evaluate(t)
    lo = np.array([j.lower for j in chain.joints])
    hi = np.array([j.upper for j in chain.joints])
    vmax = np.array([j.velocity for j in chain.joints])
    for j in range(chain.n):
        name = chain.joints[j].name
        if q[:, j].min() < lo[j] or q[:, j].max() > hi[j]:
            raise InputError(
                f"{where}: joint {j + 1} ({name}) leaves {chain.name}'s position limits"
                f" [{lo[j]:.3f}, {hi[j]:.3f}] rad; optimise a trajectory for this robot"
            )
        if np.abs(qd[:, j]).max() > vmax[j]:
            raise InputError(
                f"{where}: joint {j + 1} ({name}) exceeds {chain.name}'s velocity limit"
                f" {vmax[j]:.3f} rad/s ({np.abs(qd[:, j]).max():.3f}); optimise a trajectory"
                " for this robot"
            )


def _asdict(pcfg) -> dict[str, Any]:
    from dataclasses import asdict

    return asdict(pcfg)


@staged
def run_identify(
    cfg: dict[str, Any], outdir: Path, progress: Callable[[str], None] = print
) -> IdentifyResult:
    """Run the identification road described by ``cfg`` and write every artefact to ``outdir``."""
    from ursafe.estimation.drive_gains import estimate_drive_gains
    from ursafe.estimation.estimate import estimate, urdf_mass_bounds
    from ursafe.experiment.log import write_log
    from ursafe.model import load_robot_config
    from ursafe.processing.filtering import ProcessingConfig, process, signals
    from ursafe.validation.validate import plot_validation, validate

    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    ident = cfg.get("identify", {})
    timings: dict[str, float] = {}
    t0 = time.perf_counter()

    def tick(name: str) -> None:
        nonlocal t0
        timings[name] = round(time.perf_counter() - t0, 3)
        t0 = time.perf_counter()

    source = ident.get("source", "simulate")
    jointwise = ident.get("jointwise", []) if source != "simulate" else []
    arm = str((cfg.get("model") or {}).get("robot") or "ur10e")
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
    steps = Steps(stages, progress, "identify ")
    # 1-2: model and base parameters
    steps.next(stages[0])
    robot = load_robot_config(cfg)
    mc = cfg.get("model", {})
    base = robot.base(mc.get("base_seed", 0), mc.get("base_samples", 50))
    write_json(outdir / "base.json", base.to_dict())
    tick("model")
    payload = cfg_get(ident, "payload_mass", float, 2.805, "identify")
    logs: dict[str, Any] = {}
    log_paths: dict[str, Path] = {}
    truth: dict[str, Any] = {}
    data_dir = Path(os.path.expandvars(ident.get("data_dir", "$URSAFE_DATA")))
    if source == "simulate":
        from ursafe.experiment.simulate import SimulationSettings, simulate, truth_params
        from ursafe.trajectory import load_trajectory

        steps.next("trajectory (step 3)")
        traj_path = _resolve(ident.get("trajectory", "default.json"))
        val_path = _resolve(ident.get("validation_trajectory", "validation.json"))
        traj = load_trajectory(traj_path)
        vtraj = load_trajectory(val_path)
        write_text(outdir / "trajectory.json", traj_path.read_text())
        for tr, tp in ((traj, traj_path), (vtraj, val_path)):
            check_robot_limits(tr, robot.chain, tp)
        tick("trajectory")
        steps.next(f"experiments on the simulated {arm} (step 4)", "(3 runs)")
        settings = SimulationSettings.from_config(cfg.get("simulation", {}))
        periods = cfg_get(ident, "periods", int, 1, "identify")
        runs = {
            "identification": (traj, 0.0, 0),
            "loaded": (traj, payload, 1),
            "validation": (vtraj, 0.0, 2),
        }
        for name, (tr, pm, k) in runs.items():
            s = settings.replace(seed=settings.seed + k)
            log_paths[name] = outdir / "raw" / f"{name}.h5"
            log = simulate(
                tr.evaluate,
                tr.period * periods,
                s,
                payload_mass=pm,
                robot=robot,
                progress=progress,
                source=f"simulated {name} run",
            )
            write_log(outdir / "raw" / f"{name}.h5", log)
            logs[name] = log
        pi_true = truth_params(robot, settings)
        truth = {
            "drive_gains": list(settings.drive_gains),
            "pi_b": base.to_base(pi_true).tolist(),
            "pi": pi_true.tolist(),
            "friction_eps": settings.friction_eps,
        }
        logs["unloaded"] = logs["identification"]
        tick("experiment")
    else:
        steps.next("loading the recorded logs (steps 3-4)")
        rows = ident.get("rows", {})
        for name in ("identification", "unloaded", "loaded", "validation"):
            if name not in ident:
                raise InputError(f"[identify] config: log {name!r} not given")
            entries = ident[name] if isinstance(ident[name], list) else [ident[name]]
            if not entries:
                raise InputError(f"[identify] config: {name} = [] names no log")
            for k, entry in enumerate(entries):
                key = name if len(entries) == 1 else f"{name}-{k + 1}"
                path = _resolve(entry, data_dir)
                log = _log_from(path, payload if name == "loaded" else 0.0)
                if name in rows and len(entries) == 1:  # 1-based inclusive row window
                    log = _row_window(log, path, rows[name], name)
                logs[key] = log
                log_paths[key] = path
                write_log(outdir / "raw" / f"{key}.h5", logs[key])
        tick("experiment")
    steps.next("processing (step 5)")
    pcfg = ProcessingConfig.from_dict(cfg.get("processing"))
    sig = {}
    for name, log in logs.items():
        plog = process(log, pcfg, where=name)
        if name != "unloaded" or logs["unloaded"] is not logs.get("identification"):
            write_log(outdir / "processed" / f"{name}.h5", plog)
        sig[name] = signals(plog, name)
    tick("processing")
    steps.next("drive gains and parameter estimation (step 6)")
    from ursafe.estimation.drive_gains import parse_fixed_gains
    from ursafe.estimation.payload_pair import check_pair, parse_com
    from ursafe.estimation.settings import early_transition, gain_prior, transition_mode
    from ursafe.estimation.transition import select_transition

    ec = cfg.get("estimation", {})
    mass_bounds = urdf_mass_bounds(robot, ec.get("mass_bounds", 0.0))
    id_names = [k for k in sig if k == "identification" or k.startswith("identification-")]
    id_sigs = [sig[k] for k in id_names]
    com_cfg = ident.get("payload_com") or None
    com = check_pair(
        logs["unloaded"],
        logs["loaded"],
        log_paths.get("unloaded", "unloaded run"),
        log_paths.get("loaded", "loaded run"),
        payload,
        parse_com(",".join(map(str, com_cfg)), "[identify] payload_com") if com_cfg else None,
    )
    prior = gain_prior(ec, robot.n)
    mode, eps = transition_mode(ec)
    progress("  Coulomb transitions for the drive-gain problem")
    early = early_transition(base, [sig["unloaded"]], ec, prior)
    dg = estimate_drive_gains(
        robot,
        base,
        sig["unloaded"],
        sig["loaded"],
        payload,
        ec.get("drive_gain_method", "sdp"),
        None,
        robot.pi_urdf,
        mass_bounds=mass_bounds,
        fixed=parse_fixed_gains(
            ec.get("fixed_drive_gains", {}), "[estimation] fixed_drive_gains", robot.n
        ),
        payload_com=com,
        transition=early,
        prior=prior,
    )
    for w in dg.warnings:
        progress(f"  warning: {w}")
    gd = dg.to_dict()
    gd["payload_com"] = com
    write_json(outdir / "gains.json", gd)
    tick("drive_gains")
    if mode == "auto":
        progress(f"  Coulomb transitions of {len(id_sigs)} identification run(s)")
        from ursafe.estimation.estimate import measured_torque

        trans: Any = select_transition(
            base, id_sigs, [measured_torque(x, dg.gains) for x in id_sigs]
        )
    else:
        trans = None
    tick("transition")
    models = {}
    for m in ("ols", "wls", "pc"):
        models[m] = estimate(
            robot,
            id_sigs,
            dg.gains,
            m,
            base.seed,
            base.n_samples,
            eps,
            ec.get("consistency", "physical"),
            ec.get("regularization", 1e-3),
            mass_bounds=mass_bounds,
            where="identification",
            provenance={"pipeline": "ursafe identify", "processing": _asdict(pcfg)},
            transition=trans,
        )
        models[m].extra["drive_gains_source"] = list(dg.source)
        status = str(models[m].extra.get("sdp_status", ""))
        if "inaccurate" in status or "failed" in status:
            progress(f"  warning: {m}: SDP status {status}{_sdp_status_note(status)}")
        tick(f"estimate_{m}")
    for mod in models.values():
        mod.drive_gains_std = np.asarray(dg.std)
    main = ec.get("method", "pc")
    models[main].save(outdir / "model.json")
    for m, mod in models.items():
        if m != main:
            mod.save(outdir / f"model-{m}.json")
    if jointwise:
        from ursafe.estimation.friction import fit_friction

        steps.next("nonlinear friction (step 6)", f"from {len(jointwise)} single-joint run(s)")
        jsigs = []
        for f in jointwise:
            jl = _log_from(_resolve(f, data_dir), 0.0)
            jsigs.append(signals(process(jl, pcfg, where=str(f)), str(f)))
        fit = fit_friction(robot, models[main], jsigs, names=[str(f) for f in jointwise])
        models[f"{main}+nl-friction"] = models[main].with_friction_model(fit.model)
        models[f"{main}+nl-friction"].save(outdir / "model-nl-friction.json")
        write_json(outdir / "friction.json", fit.table())
        tick("friction")
    steps.next("validation (step 7)")
    rms, rre, rms_a = {}, {}, {}
    for m, mod in models.items():
        v = validate(robot, mod, sig["validation"])
        rms[m], rre[m], rms_a[m] = v.rms.tolist(), v.rre.tolist(), v.rms_current.tolist()
        if m == main:
            plot_validation(v, outdir / "validation.png", f"validation ({m})")
        elif m.endswith("nl-friction"):
            plot_validation(v, outdir / "validation-nl-friction.png", f"validation ({m})")
    if truth:  # the true model on the same validation run: the noise floor
        truth["validation_rms_current"] = _truth_current_rms(robot, settings, sig["validation"])
        rms_a["truth"] = truth["validation_rms_current"]
    write_json(
        outdir / "validation.json",
        {"rms": rms, "rms_current": rms_a, "rre": rre, "truth": truth or None},
    )
    tick("validation")
    res = IdentifyResult(outdir, outdir / "model.json", rms, dg.gains.tolist(), timings, truth)
    res.rms_current = rms_a
    write_text(outdir / "report.md", identify_report(res, models, dg, base, source))
    return res


def _sdp_status_note(status: str) -> str:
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


def _row(cells) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def identify_report(res: IdentifyResult, models, dg, base, source: str) -> str:
    """Markdown summary of an identification run (tables computed from the artefacts)."""
    n = len(res.gains)
    lines = [
        "# ursafe identify — summary",
        "",
        f"Data: **{source}**. Base parameters: {base.n_base} ({base.n_base_rigid} rigid body +"
        f" rotor, {base.n_base - base.n_base_rigid} friction; paper: 40 + friction).",
        f"cond(W_b) of the identification run: {models['pc'].cond:.2f}"
        " (the paper's trajectory: 93.27).",
        "",
        "## Drive gains (N·m/A)",
        "",
        _row(
            ["joint", "K", "std", "source", "OLS", "TLS", "signal ratio", "paper"]
            + (["truth"] if res.truth else [])
        ),
        _row(["---"] * (8 + bool(res.truth))),
    ]
    for j in range(n):
        cells = [
            j + 1,
            f"{dg.gains[j]:.3f}",
            f"{dg.std[j]:.3f}",
            dg.source[j] if dg.source else "data",
            f"{dg.methods['ols'][j]:.3f}",
            f"{dg.methods['tls'][j]:.3f}",
            f"{dg.signal_ratio[j]:.2f}",
            f"{PAPER_GAINS[j]:.3f}",
        ]
        if res.truth:
            cells.append(f"{res.truth['drive_gains'][j]:.3f}")
        lines.append(_row(cells))
    lines += [
        "",
        "K: the SDP estimate combined with the prior (source `data`), the prior (source"
        " `prior`: the payload does not determine this gain) or the user's value (`fixed`);"
        " std: posterior standard deviation (data: cluster-robust, 1 s blocks). Signal"
        " ratio: RMS of the payload's known torque (mass and, when stated, centre of mass)"
        " over the RMS residual of the loaded run; below the prior's min_signal_ratio"
        " the gain comes from the prior.",
    ]
    lines += [f"- **warning**: {w}" for w in dg.warnings]
    lines += [
        "",
        "Torques in N·m scale with the drive gains: where a gain differs from the"
        " paper's, the RMS below is not a like-for-like comparison.",
        "",
        "## Validation RMS of torque prediction (N·m)",
        "",
        _row(["joint", *res.rms.keys(), "paper (real UR10e)"]),
        _row(["---"] * (2 + len(res.rms))),
    ]
    for j in range(n):
        lines.append(_row([j + 1, *[f"{v[j]:.3f}" for v in res.rms.values()], PAPER_RMS[j]]))
    floor = res.truth.get("validation_rms_current") if res.truth else None
    lines += [
        "",
        "## Validation RMS of current prediction (A)",
        "",
        "Measured current against the model's torque over its drive gain: a gain error"
        " cannot flatter the model here."
        + (" Ratio: over the simulator's true model on the same samples." if floor else ""),
        "",
        _row(["joint", *res.rms_current.keys(), *(["truth", "ratio (main)"] if floor else [])]),
        _row(["---"] * (1 + len(res.rms_current) + (2 if floor else 0))),
    ]
    main_m = next(iter(res.rms_current)) if res.rms_current else None
    for j in range(n):
        cells = [j + 1, *[f"{v[j]:.4f}" for v in res.rms_current.values()]]
        if floor and main_m:
            main_v = res.rms_current.get("pc", res.rms_current[main_m])[j]
            cells += [f"{floor[j]:.4f}", f"{main_v / floor[j]:.3f}"]
        lines.append(_row(cells))
    trans = models["pc"].extra.get("friction_transition")
    if trans:
        lines += ["", "## Coulomb transition (identified, cross-validated)", ""]
        lines += [f"- joint {d['joint']}: {d['label']}" for d in trans["joints"]]
    pc = models["pc"]
    lines += [
        "",
        "## Identified parameters (physically consistent estimate)",
        "",
        _row(["joint", "K (N·m/A)", "J (kg·m²)", "fv (N·m·s/rad)", "fc (N·m)", "f0 (N·m)"]),
        _row(["---"] * 6),
    ]
    for j in range(n):
        b = 14 * j
        lines.append(
            _row([j + 1, f"{dg.gains[j]:.3f}", *[f"{pc.pi[b + k]:.4f}" for k in (10, 11, 12, 13)]])
        )
    if res.truth:
        true_b = np.asarray(res.truth["pi_b"])
        err = np.abs(np.asarray(pc.pi_b) - true_b)
        k = int(np.argmax(err))
        rel = err / np.maximum(np.abs(true_b), 1e-9)
        lines += [
            "",
            "Base parameters against the simulator's truth (pc estimate): largest absolute"
            f" error {err[k]:.4g} on pi_b[{k}] = {base.names[k]} (true {true_b[k]:.4g}; units"
            " of that combination: kg·m², kg·m, kg, N·m·s/rad or N·m); median relative error"
            f" {100 * float(np.median(rel)):.1f} %.",
        ]
    lines += [
        "",
        "![validation](validation.png)",
        "",
        "Timings (s): " + ", ".join(f"{k} {v:.2f}" for k, v in res.timings.items()),
        "",
    ]
    return "\n".join(lines)


# --------------------------------------------------------------------------- detection stage


@dataclass
class DetectionResult:
    """Summary of the simulated detection stage of ``ursafe run``."""

    outdir: Path
    thresholds_path: Path
    reports: dict[str, dict[str, Any]]
    summary: list[dict[str, Any]]


def run_detection(
    cfg: dict[str, Any],
    outdir: Path,
    model_path: Path,
    progress: Callable[[str], None] = print,
) -> DetectionResult:
    """Thresholds on simulated collision-free runs, then detection on simulated collisions.

    Config ``[run]``: ``task_trajectory`` (the robot's task), ``free_runs`` (seeds of the
    collision-free runs the thresholds come from), ``check_seed`` (one more
    collision-free run, for false positives), ``collisions`` (one simulated run per
    SPEC string, see ``ursafe simulate --help``). Detectors: ``[detection] observers``
    and the Eq. (38) baseline.
    """
    from ursafe.detection.engine import detect_log, event_objects
    from ursafe.detection.plots import plot_estimates
    from ursafe.detection.settings import DetectionSettings
    from ursafe.detection.specs import parse_spec
    from ursafe.detection.thresholds_file import read_thresholds
    from ursafe.detection.thresholds_fit import build_thresholds
    from ursafe.experiment.collisions import parse_collision
    from ursafe.experiment.log import write_log
    from ursafe.experiment.simulate import SimulationSettings, simulate
    from ursafe.model import load_robot_config
    from ursafe.trajectory import load_trajectory

    outdir = Path(outdir)
    rc = cfg.get("run", {})
    dc = cfg.get("detection", {})
    tc = cfg.get("thresholds", {})
    from ursafe.estimation.model_file import load_model, resolve_friction_eps

    mf = load_model(model_path)
    eps = resolve_friction_eps(mf, cfg)
    model, gains = mf.dynamics(eps), mf.drive_gains
    robot = load_robot_config(cfg)
    traj = load_trajectory(_resolve(rc.get("task_trajectory", "validation.json")))
    duration = cfg_get(rc, "duration", float, traj.period, "run")
    settings = SimulationSettings.from_config(cfg.get("simulation", {}))
    seeds = list(rc.get("free_runs", [10]))
    progress(f"[detect] simulating {len(seeds)} collision-free run(s) of the task")
    free = []
    for s in seeds:
        log = simulate(
            traj.evaluate,
            duration,
            settings.replace(seed=int(s)),
            robot=robot,
            source="simulated collision-free task",
        )
        path = outdir / "detect" / f"free-{s}.h5"
        write_log(path, log)
        free.append((path.name, log))
    specs = [parse_spec(x) for x in dc.get("observers", ["ndob", "ndob:beta=5"])]
    if dc.get("baseline", True):
        specs.append(parse_spec("ur"))
    progress(f"[detect] thresholds for {', '.join(s.label for s in specs)}")
    doc = build_thresholds(
        model,
        gains,
        free,
        specs,
        DetectionSettings(
            margin=tc.get("margin", 0.1),
            abs_margin=tc.get("abs_margin", 0.0),
            threshold_warmup=tc.get("warmup", 1.0),
        ),
        config=cfg,
        model_path=str(model_path),
        pi=mf.pi,
    )
    th_path = outdir / "detect" / "thresholds.json"
    write_json(th_path, doc)
    th = read_thresholds(th_path)
    runs: dict[str, Any] = {}
    check_seed = cfg_get(rc, "check_seed", int, 99, "run")
    runs["free-check"] = simulate(
        traj.evaluate,
        duration,
        settings.replace(seed=check_seed),
        robot=robot,
        source="simulated collision-free check run",
    )
    for k, spec in enumerate(rc.get("collisions", [])):
        col = parse_collision(spec)
        runs[f"collision-{k + 1}-{col.kind}"] = simulate(
            traj.evaluate,
            duration,
            settings.replace(seed=check_seed + 1 + k),
            robot=robot,
            collisions=[col],
            source=f"simulated collision {spec}",
        )
    reports: dict[str, dict[str, Any]] = {}
    summary: list[dict[str, Any]] = []
    for name, log in runs.items():
        progress(f"[detect] replaying {name}")
        write_log(outdir / "detect" / f"{name}.h5", log)
        rep, est = detect_log(
            model,
            gains,
            log,
            th,
            DetectionSettings(
                merge_gap=dc.get("merge_gap", 0.2),
                warmup=dc.get("warmup", 1.0),
                tolerance=dc.get("tolerance", 0.5),
                min_samples=dc.get("min_samples", 3),
            ),
            log_name=name,
            pi=mf.pi,
        )
        rep = rep.to_dict()
        reports[name] = rep
        write_json(outdir / "detect" / f"{name}-events.json", rep)
        if name != "free-check":
            gt0 = rep.get("ground_truth") or {}
            plot_estimates(
                outdir / "detect" / f"{name}.png",
                log.t,
                est,
                thresholds={
                    lab: (th["detectors"][lab].lower, th["detectors"][lab].upper)
                    for lab in est
                    if lab in th["detectors"]
                },
                events=event_objects(rep["events"]),
                collisions=[(c["t_on"], c["t_off"]) for c in gt0.get("collisions", [])],
                tau_ext=log.tau_ext,
                title=name,
            )
        gt = rep.get("ground_truth") or {}
        for lab, ev in (gt.get("per_detector") or {}).items():
            summary.append({"run": name, "detector": lab, **_short_eval(ev)})
        if gt.get("combined"):
            summary.append({"run": name, "detector": "combined", **_short_eval(gt["combined"])})
    write_json(outdir / "detect" / "summary.json", summary)
    return DetectionResult(outdir, th_path, reports, summary)


def _short_eval(ev: dict[str, Any]) -> dict[str, Any]:
    delays = [r["delay"] for r in ev.get("collisions", []) if r.get("detected")]
    return {
        "collisions": ev.get("n_collisions", 0),
        "detected": ev.get("n_detected", 0),
        "missed": ev.get("missed", 0),
        "false_positives": ev.get("false_positives", 0),
        "delay_ms": [round(1000 * d, 1) for d in delays],
    }


def _check_run_specs(cfg: dict[str, Any]) -> None:
    """Parse the collision and detector specs of ``[run]`` / ``[detection]`` up front."""
    from ursafe.detection.specs import parse_spec
    from ursafe.experiment.collisions import parse_collision

    for key, section, parse in (
        ("collisions", "run", parse_collision),
        ("observers", "detection", parse_spec),
    ):
        for spec in cfg.get(section, {}).get(key, []):
            try:
                parse(spec)
            except InputError as exc:
                raise InputError(f"config [{section}] {key}: {exc}") from None


@staged
def run_all(cfg: dict[str, Any], outdir: Path, progress: Callable[[str], None] = print):
    """`ursafe run`: identification, then thresholds and detection on simulated collisions."""
    outdir = Path(outdir)
    _check_run_specs(cfg)  # before minutes of identification, not after
    ident = run_identify(cfg, outdir / "identify", progress)
    det = run_detection(cfg, outdir, ident.model_path, progress)
    write_text(outdir / "report.md", run_report(ident, det))
    return ident, det


def run_report(ident: IdentifyResult, det: DetectionResult) -> str:
    """Markdown summary of ``ursafe run`` (identification summary + detection table)."""
    ident_md = (ident.outdir / "report.md").read_text(encoding="utf-8")
    ident_md = ident_md.replace("](validation.png)", "](identify/validation.png)")
    lines = [
        ident_md.replace("# ursafe identify — summary", "# ursafe run — summary"),
        "## Collision detection on simulated collisions",
        "",
        f"Thresholds from the collision-free run(s): `{det.thresholds_path.name}`;"
        " delays from the start of the ground-truth contact.",
        "",
        _row(["run", "detector", "collisions", "detected", "missed", "false pos.", "delay (ms)"]),
        _row(["---"] * 7),
    ]
    for r in det.summary:
        lines.append(
            _row(
                [
                    r["run"],
                    r["detector"],
                    r["collisions"],
                    r["detected"],
                    r["missed"],
                    r["false_positives"],
                    ", ".join(f"{d:.0f}" for d in r["delay_ms"]) or "–",
                ]
            )
        )
    free = det.reports.get("free-check", {})
    n_free = len(free.get("combined", []))
    lines += [
        "",
        f"Collision-free check run (another noise seed): {n_free} event(s) (false positives).",
        "",
    ]
    for name in det.reports:
        if name != "free-check":
            lines.append(f"![{name}](detect/{name}.png)")
    lines.append("")
    return "\n".join(lines)
