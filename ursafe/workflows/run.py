"""`ursafe run`: identification, then thresholds and detection on simulated collisions.

The detection stage (:func:`run_detection`) simulates collision-free runs of the
task, fits thresholds on them (:func:`ursafe.detection.thresholds.fit.build_thresholds`,
paper Eqs. 35-36) and replays simulated collisions through the detectors
(:func:`ursafe.detection.engine.detect_log`); the report is
:mod:`ursafe.workflows.run_report`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ursafe.errors import InputError
from ursafe.io import staged, write_json, write_text
from ursafe.settings import Settings, as_settings
from ursafe.workflows.common import resolve_path
from ursafe.workflows.identify import IdentifyResult, run_identify
from ursafe.workflows.run_report import run_report

if TYPE_CHECKING:
    from ursafe.detection.settings import DetectionSettings
    from ursafe.estimation.model_file import IdentifiedModel
    from ursafe.experiment.log import Log
    from ursafe.experiment.simulate import SimulationSettings
    from ursafe.model.robot import Robot
    from ursafe.observers import RobotDynamics
    from ursafe.settings.runs import RunSection
    from ursafe.trajectory import Trajectory


@dataclass
class DetectionResult:
    """Summary of the simulated detection stage of ``ursafe run``."""

    outdir: Path
    thresholds_path: Path
    reports: dict[str, dict[str, Any]]
    summary: list[dict[str, Any]]


@dataclass
class _Task:
    """What the detection stage simulates: the task trajectory and its duration, the
    simulation settings and the robot."""

    traj: Trajectory
    duration: float
    settings: SimulationSettings
    robot: Robot


def _task(settings: Settings) -> _Task:
    """The task of ``[run]`` (``task_trajectory``, ``duration``: 0 = the trajectory's
    period) with ``[simulation]``."""
    from ursafe.experiment.simulate import SimulationSettings
    from ursafe.model import load_robot_config
    from ursafe.trajectory import load_trajectory

    rc = settings.run
    robot = load_robot_config(settings)
    traj = load_trajectory(resolve_path(rc.task_trajectory))
    duration = rc.duration or float(traj.period)
    sim = SimulationSettings.from_config(settings.simulation)
    return _Task(traj, duration, sim, robot)


def _free_runs(
    task: _Task, seeds: list[Any], outdir: Path, progress: Callable[[str], None]
) -> list[tuple[str, Log]]:
    """The collision-free runs of the task (one per seed), written to detect/:
    ``[(file name, log)]``."""
    from ursafe.experiment.log import write_log
    from ursafe.experiment.simulate import simulate

    progress(f"[detect] simulating {len(seeds)} collision-free run(s) of the task")
    free = []
    for k, s in enumerate(seeds, 1):
        progress(f"[detect] collision-free run {k} of {len(seeds)} (seed {s}, {task.duration:g} s)")
        log = simulate(
            task.traj.evaluate,
            task.duration,
            task.settings.replace(seed=int(s)),
            robot=task.robot,
            source="simulated collision-free task",
        )
        path = outdir / "detect" / f"free-{s}.h5"
        write_log(path, log)
        free.append((path.name, log))
    return free


def _thresholds(
    settings: Settings,
    ds: DetectionSettings,
    mf: IdentifiedModel,
    model: RobotDynamics,
    model_path: Path,
    free: list[tuple[str, Log]],
    outdir: Path,
    progress: Callable[[str], None],
) -> tuple[Path, dict[str, Any]]:
    """The thresholds of the configured detectors (and the baseline) fitted on the
    collision-free runs, written to ``detect/thresholds.json``: its path and content
    (as :func:`~ursafe.detection.thresholds.file.read_thresholds` reads it)."""
    from ursafe.detection.specs import parse_spec
    from ursafe.detection.thresholds.file import read_thresholds
    from ursafe.detection.thresholds.fit import build_thresholds

    specs = [parse_spec(x) for x in ds.observers]
    if ds.baseline:
        specs.append(ds.baseline_spec())
    progress(f"[detect] thresholds for {', '.join(s.label for s in specs)}")
    doc = build_thresholds(
        model,
        mf.drive_gains,
        free,
        specs,
        ds,
        config=settings,
        model_path=str(model_path),
        pi=mf.pi,
    )
    th_path = outdir / "detect" / "thresholds.json"
    write_json(th_path, doc)
    th = read_thresholds(th_path)
    th["_path"] = "detect/thresholds.json"  # as the finished run names it (not its staging)
    return th_path, th


def _replayed_runs(
    task: _Task, rc: RunSection, model_path: Path, progress: Callable[[str], None]
) -> dict[str, Log]:
    """The runs replayed through the detectors: the collision-free check run, one run
    per ``[run] collisions`` spec and, when there, the identification's payload run."""
    from ursafe.experiment.collisions import parse_collision
    from ursafe.experiment.simulate import simulate

    traj, duration, settings, robot = task.traj, task.duration, task.settings, task.robot
    runs: dict[str, Log] = {}
    check_seed = rc.check_seed
    n_sim = 1 + len(rc.collisions)
    progress(f"[detect] simulating the check run (1 of {n_sim}, seed {check_seed})")
    runs["free-check"] = simulate(
        traj.evaluate,
        duration,
        settings.replace(seed=check_seed),
        robot=robot,
        source="simulated collision-free check run",
    )
    for k, spec in enumerate(rc.collisions):
        col = parse_collision(spec)
        progress(f"[detect] simulating collision run {k + 2} of {n_sim}: {spec}")
        runs[f"collision-{k + 1}-{col.kind}"] = simulate(
            traj.evaluate,
            duration,
            settings.replace(seed=check_seed + 1 + k),
            robot=robot,
            collisions=[col],
            source=f"simulated collision {spec}",
        )
    loaded = Path(model_path).parent / "raw" / "loaded.h5"
    if loaded.exists():  # the identification's payload run: another task, with a payload
        from ursafe.experiment.log import read_log

        runs["identify-loaded"] = read_log(loaded)
    return runs


def _plot_run(
    path: Path, name: str, log: Log, est: dict[str, Any], th: dict[str, Any], rep: dict[str, Any]
) -> None:
    """The detectors' estimates of a collision run with thresholds, events and the true
    collisions and external torque."""
    from ursafe.detection.engine import event_objects
    from ursafe.detection.plots import plot_estimates

    gt0 = rep.get("ground_truth") or {}
    plot_estimates(
        path,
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


def _summary_rows(name: str, rep: dict[str, Any]) -> list[dict[str, Any]]:
    """The summary rows of a run's report: one per detector, and the combined one."""
    rows = []
    gt = rep.get("ground_truth") or {}
    for lab, ev in (gt.get("per_detector") or {}).items():
        rows.append({"run": name, "detector": lab, **_short_eval(ev)})
    if gt.get("combined"):
        rows.append({"run": name, "detector": "combined", **_short_eval(gt["combined"])})
    return rows


def run_detection(
    settings: Settings | Mapping[str, Any] | None,
    outdir: Path,
    model_path: Path,
    progress: Callable[[str], None] = print,
) -> DetectionResult:
    """Thresholds on simulated collision-free runs, then detection on simulated collisions.

    Config ``[run]``: ``task_trajectory`` (the robot's task), ``free_runs`` (seeds of the
    collision-free runs the thresholds come from), ``check_seed`` (one more
    collision-free run, for false positives), ``collisions`` (one simulated run per
    SPEC string, see ``ursafe simulate --help``). Detectors: ``[detection] observers``
    and the Eq. (38) baseline. The identification's payload run (``raw/loaded.h5``
    beside the model, when there) is replayed too, as ``identify-loaded``: a declared
    payload on another motion must give no event.

    ``settings``: the typed config; a merged config mapping (or None: the built-in
    config) is converted at once (:func:`~ursafe.settings.as_settings`).
    """
    from ursafe.detection.engine import detect_log
    from ursafe.detection.settings import DetectionSettings
    from ursafe.estimation.model_file import load_model, resolve_friction_eps
    from ursafe.experiment.log import write_log

    settings = as_settings(settings)
    outdir = Path(outdir)
    rc = settings.run
    # one settings object for the thresholds and the detection; the run fits the paper's
    # static margin rule whatever [thresholds] kind / false_alarm_rate say
    ds = DetectionSettings.from_config(settings).margin_rule()
    mf = load_model(model_path)
    eps = resolve_friction_eps(mf, settings)
    model, gains = mf.dynamics(eps), mf.drive_gains
    task = _task(settings)
    free = _free_runs(task, list(rc.free_runs), outdir, progress)
    th_path, th = _thresholds(settings, ds, mf, model, model_path, free, outdir, progress)
    runs = _replayed_runs(task, rc, model_path, progress)
    reports: dict[str, dict[str, Any]] = {}
    summary: list[dict[str, Any]] = []
    for name, log in runs.items():
        progress(f"[detect] replaying {name}")
        write_log(outdir / "detect" / f"{name}.h5", log)
        report, est = detect_log(
            model,
            gains,
            log,
            th,
            ds,
            log_name=name,
            pi=mf.pi,
        )
        rep = report.to_dict()
        reports[name] = rep
        write_json(outdir / "detect" / f"{name}-events.json", rep)
        if name not in ("free-check", "identify-loaded"):
            _plot_run(outdir / "detect" / f"{name}.png", name, log, est, th, rep)
        summary += _summary_rows(name, rep)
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


def check_run_specs(settings: Settings) -> None:
    """Parse the collision and detector specs of ``[run]`` / ``[detection]`` up front."""
    from ursafe.detection.specs import parse_spec
    from ursafe.experiment.collisions import parse_collision

    specs: tuple[tuple[str, str, tuple[str, ...], Callable[[str], Any]], ...] = (
        ("collisions", "run", settings.run.collisions, parse_collision),
        ("observers", "detection", settings.detection.observers, parse_spec),
    )
    for key, section, texts, parse in specs:
        for spec in texts:
            try:
                parse(spec)
            except InputError as exc:
                raise InputError(f"config [{section}] {key}: {exc}") from None


@staged
def run_all(
    settings: Settings | Mapping[str, Any] | None,
    outdir: Path,
    progress: Callable[[str], None] = print,
    data_dir: str | Path | None = None,
) -> tuple[IdentifyResult, DetectionResult]:
    """`ursafe run`: identification, then thresholds and detection on simulated collisions.

    ``data_dir``: the recorded logs' folder when ``[identify]`` names logs
    (:func:`~ursafe.workflows.identify.run_identify`). Returns
    ``(IdentifyResult, DetectionResult)``. ``settings``: the typed config; a merged
    config mapping (or None: the built-in config) is converted at once
    (:func:`~ursafe.settings.as_settings`).
    """
    settings = as_settings(settings)
    outdir = Path(outdir)
    check_run_specs(settings)  # before minutes of identification, not after
    ident = run_identify(settings, outdir / "identify", progress, data_dir=data_dir)
    det = run_detection(settings, outdir, ident.model_path, progress)
    write_text(outdir / "report.md", run_report(ident, det))
    return ident, det
