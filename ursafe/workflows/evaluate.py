"""Running an ``ursafe evaluate`` campaign: simulate the planned runs, fit the
thresholds on the collision-free ones, detect on the others and score every detector
(the design: :mod:`ursafe.detection.campaign_plan`)."""

from __future__ import annotations

import copy
import dataclasses
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ursafe.detection.campaign_plan import (
    CampaignSettings,
    PlannedRun,
    plan_campaign,
    trajectory_files,
)
from ursafe.errors import InputError
from ursafe.progress import eta
from ursafe.settings import Settings, as_settings
from ursafe.workflows.evaluate_report import CampaignResult, detector_stats, identification_stats

if TYPE_CHECKING:
    from ursafe.detection.events import Event
    from ursafe.detection.settings import DetectionSettings
    from ursafe.detection.specs import DetectorSpec
    from ursafe.estimation.model_file import IdentifiedModel
    from ursafe.experiment.collisions import Collision
    from ursafe.experiment.log import Log
    from ursafe.experiment.simulate import SimulationSettings
    from ursafe.model.robot import Robot
    from ursafe.observers import RobotDynamics
    from ursafe.observers.base import Observer
    from ursafe.trajectory import Trajectory

__all__ = ["run_campaign"]


def _late_or_fp(
    starts: Sequence[float], windows: list[tuple[float, float]], tolerance: float, recovery: float
) -> tuple[int, int]:
    """``(false positives, late events)`` among unmatched event start times."""
    fp = late = 0
    for s in starts:
        if any(off + tolerance < s <= off + tolerance + recovery for _, off in windows):
            late += 1
        else:
            fp += 1
    return fp, late


def _free_hours(
    t0: float, t1: float, windows: list[tuple[float, float]], tolerance: float, recovery: float
) -> float:
    """Collision-free time [h] of ``[t0, t1]`` outside ``[on, off + tolerance + recovery]``."""
    busy = 0.0
    for on, off in windows:
        a, b = max(on, t0), min(off + tolerance + recovery, t1)
        busy += max(0.0, b - a)
    return max(0.0, (t1 - t0) - busy) / 3600.0


def _identification(
    c: Collision,
    n: int,
    log: Log,
    evals: dict[str, Any],
    events: dict[str, list[dict[str, Any]]],
    sigma: dict[str, np.ndarray | None],
    labels: Sequence[str],
    j: int,
    z: float,
    force_check: Callable[[str, int, Collision], tuple[float | None, float | None]] | None = None,
) -> dict[str, Any]:
    """Per-collision isolation and force fields of a campaign row: the true contact link
    (tool0 = link n), the peak true external torque on its own joint, and per detector the
    isolated link, whether the collision is excluded from the isolation score (that torque
    below ``z`` sigma of the detector's residual noise), and the estimated peak force; with
    ``force_check``, also that force with the true contact point given
    (``force_estimate_true_point``) and the peak force the true external torque gives at
    the assumed point over the same window (``force_at_assumed_point``: what the point's
    error alone makes of the force)."""
    true_link = min(int(c.link), n)
    t = np.asarray(log.t, dtype=float)
    sel = c.active(t)
    tau = np.abs(np.asarray(log.tau_ext, dtype=float)[sel, true_link - 1])
    own = float(tau.max()) if tau.size else 0.0
    iso: dict[str, Any] = {}
    excl: dict[str, Any] = {}
    force: dict[str, Any] = {}
    force_tp: dict[str, Any] = {}
    floor: dict[str, Any] = {}
    for lab in labels:
        sd = sigma.get(lab)
        excl[lab] = None if sd is None else bool(own < z * float(sd[true_link - 1]))
        row = evals[lab]["collisions"][j]
        ev = events.get(lab, [])
        e = ev[row["event"]] if row["detected"] and row["event"] < len(ev) else None
        iso[lab] = None if e is None else (e.get("isolation") or {}).get("link")
        f = None if e is None else e.get("force")
        force[lab] = None if not f or f.get("peak") is None else round(float(f["peak"]), 3)
        force_tp[lab] = floor[lab] = None
        if e is not None and force_check is not None:
            a, b = force_check(lab, int(row["event"]), c)
            force_tp[lab] = None if a is None else round(float(a), 3)
            floor[lab] = None if b is None else round(float(b), 3)
    return {
        "true_link": true_link,
        "tau_own_joint": round(own, 4),
        "isolation_excluded": excl,
        "isolated_link": iso,
        "force_estimate": force,
        "force_estimate_true_point": force_tp,
        "force_at_assumed_point": floor,
    }


@dataclass
class _Campaign:
    """What every step of :func:`run_campaign` shares: the settings, the detectors,
    the model, the robot, the trajectories and the planned runs and collisions, and
    the time spent so far (``timings``, seconds per stage, from ``t_start``)."""

    settings: CampaignSettings
    config: Settings
    ds: DetectionSettings
    det: dict[str, Any]
    duals: list[list[str]]
    specs: list[DetectorSpec]
    labels: list[str]
    model_path: Path
    mf: IdentifiedModel
    model: RobotDynamics
    gains: np.ndarray
    observers: dict[str, Observer]
    robot: Robot
    sim: SimulationSettings
    trajs: dict[str, Trajectory]
    runs: list[PlannedRun]
    plan: list[Collision]
    say: Callable[[str], None]
    t_start: float
    timings: dict[str, float]


def _detection_settings(
    settings: CampaignSettings, config: Settings, detection: DetectionSettings | None
) -> tuple[DetectionSettings, dict[str, Any]]:
    """The detection settings with the campaign's false-alarm statement, block and seed,
    and the ``[detection]`` values used (``summary.json`` "detection").

    Raises
    ------
    InputError
        A campaign that starts inside the detection warm-up.
    """
    from ursafe.detection.settings import DetectionSettings

    ds = DetectionSettings.from_config(config) if detection is None else detection
    # the campaign's own false-alarm statement, block and seed
    ds = ds.replace(
        false_alarm_rate=settings.false_alarm_rate,
        block=settings.block,
        false_alarm_seed=settings.seed,
    )
    det: dict[str, Any] = {  # the [detection] values used (summary.json "detection")
        "merge_gap": ds.merge_gap,
        "warmup": ds.warmup,
        "tolerance": ds.tolerance,
        "min_samples": ds.min_samples,
        "margin": ds.margin,
        "abs_margin": ds.abs_margin,
        "threshold_warmup": ds.threshold_warmup,
        "threshold_kind": ds.threshold_kind,
        "qdd_cutoff": ds.qdd_cutoff,
    }
    if settings.start < det["warmup"]:
        raise InputError(
            f"[evaluate] start = {settings.start:g} s is inside the detection warm-up "
            f"({det['warmup']:g} s): collisions there would be ignored"
        )
    return ds, det


def _detectors(settings: CampaignSettings) -> tuple[list[list[str]], list[DetectorSpec], list[str]]:
    """The campaign's duals, the specs of its detectors (those of the duals included)
    and the labels of both (InputError for a label given twice)."""
    from ursafe.detection.specs import parse_dual, parse_spec

    duals = [parse_dual(d) for d in settings.dual]
    spec_text = list(dict.fromkeys([*settings.detectors, *(s for p in duals for s in p)]))
    specs = [parse_spec(s) for s in spec_text]
    labels = [s.label for s in specs] + ["+".join(p) for p in duals]
    if len(set(labels)) != len(labels):
        raise InputError(f"[evaluate] duplicate detector configuration in {labels}")
    return duals, specs, labels


def _prepare(
    model_path: str | Path,
    settings: CampaignSettings,
    config: Settings,
    detection: DetectionSettings | None,
    say: Callable[[str], None],
    t_start: float,
) -> _Campaign:
    """Check the settings, load the model, the robot and the trajectories (the
    detectors' tunings are checked now, not after the first simulations) and plan the
    runs; ``say`` gets a line of what the campaign runs."""
    from ursafe.detection.estimates import make_detector
    from ursafe.estimation.model_file import load_model, resolve_friction_eps
    from ursafe.experiment.simulate import SimulationSettings
    from ursafe.model import load_robot_config
    from ursafe.trajectory import load_trajectory

    ds, det = _detection_settings(settings, config, detection)
    duals, specs, labels = _detectors(settings)
    mp = Path(model_path)
    mf = load_model(mp)
    eps = resolve_friction_eps(mf, config)
    model, gains = mf.dynamics(eps), mf.drive_gains
    observers = {  # bad tunings fail now, not after the first simulations
        s.label: make_detector(s, model, config) for s in specs if s.name != "ur"
    }
    robot = load_robot_config(config)
    sim = SimulationSettings.from_config(config.simulation)
    files = trajectory_files(settings)
    trajs = {p.name: load_trajectory(p) for p in files}
    if len(trajs) != len(files):
        raise InputError("[evaluate] two trajectories have the same file name")
    runs, plan = plan_campaign(
        settings, {n: float(tr.period) for n, tr in trajs.items()}, robot, det["tolerance"]
    )
    say(
        f"[evaluate] {len(plan)} collision(s) on {len(trajs)} trajectorie(s) "
        f"({', '.join(trajs)}): {len(runs)} simulated runs, detectors {', '.join(labels)}"
    )
    timings = {"simulate": 0.0, "detect": 0.0, "thresholds": 0.0}
    return _Campaign(
        settings, config, ds, det, duals, specs, labels, mp, mf, model, gains, observers, robot,
        sim, trajs, runs, plan, say, t_start, timings,
    )  # fmt: skip


def _simulate_free(c: _Campaign) -> tuple[dict[str, list[tuple[str, Log]]], int]:
    """The collision-free runs of every trajectory (those of one task share one plant
    integration): ``(trajectory -> [(run name, log)], runs simulated)``."""
    from ursafe.experiment.simulate import simulate_seeds

    n_sim = len(c.runs)
    k = 0
    free_logs: dict[str, list[tuple[str, Log]]] = {n: [] for n in c.trajs}
    for name in c.trajs:  # collision-free runs of one task share one plant integration
        mine = [r for r in c.runs if r.role == "free" and r.trajectory == name]
        if not mine:
            continue
        t0 = time.perf_counter()
        gen = simulate_seeds(
            c.trajs[name].evaluate, mine[0].duration, c.sim, [r.seed for r in mine],
            robot=c.robot, source="ursafe evaluate free run",
        )  # fmt: skip
        for r, log in zip(mine, gen, strict=True):
            k += 1
            free_logs[name].append((r.name, log))
            c.say(f"[evaluate] run {k}/{n_sim} {r.name} ({r.duration:g} s, collision-free)")
        c.timings["simulate"] += time.perf_counter() - t0
    return free_logs, k


def _fit_thresholds(
    c: _Campaign, free_logs: dict[str, list[tuple[str, Log]]], outdir: str | Path | None
) -> tuple[dict[str, dict[str, Any]], list[str]]:
    """The thresholds of every group (a trajectory, or ``"global"``) fitted on its
    collision-free runs: ``(group -> thresholds document as read_thresholds returns
    it, files written under outdir/thresholds/)``."""
    from ursafe.detection.thresholds.file import read_thresholds
    from ursafe.detection.thresholds.fit import build_thresholds
    from ursafe.io import write_json

    groups = {n: free_logs[n] for n in c.trajs}
    if c.settings.thresholds == "global":
        everything = [x for n in c.trajs for x in free_logs[n]]
        groups = {"global": everything}
    th_by_group: dict[str, dict[str, Any]] = {}
    th_files: list[str] = []
    t0 = time.perf_counter()
    for g, logs in groups.items():
        doc = build_thresholds(
            c.model,
            c.gains,
            logs,
            c.specs,
            c.ds,
            config=c.config,
            model_path=str(c.model_path),
            pi=c.mf.pi,
            dual=c.duals,
        )
        if outdir is not None:
            path = Path(outdir) / "thresholds" / f"{Path(g).stem}.json"
            write_json(path, doc)
            th_files.append(str(path))
            th_by_group[g] = read_thresholds(path)
        else:  # in memory: the same parsing as read_thresholds
            import json
            import tempfile

            with tempfile.TemporaryDirectory() as tmp:
                path = Path(tmp) / "th.json"
                path.write_text(json.dumps(doc))
                th_by_group[g] = read_thresholds(path)
    c.timings["thresholds"] += time.perf_counter() - t0
    return th_by_group, th_files


def _simulate_run(c: _Campaign, k: int, r: PlannedRun) -> Log:
    """Simulate the ``k``-th run ``r`` (with its collisions), with a progress line."""
    from ursafe.experiment.simulate import simulate

    n_sim = len(c.runs)
    t0 = time.perf_counter()
    log = simulate(
        c.trajs[r.trajectory].evaluate,
        r.duration,
        c.sim.replace(seed=r.seed),
        robot=c.robot,
        collisions=[c.plan[i] for i in r.collisions],
        source=f"ursafe evaluate {r.role} run",
    )
    c.timings["simulate"] += time.perf_counter() - t0
    c.say(
        f"[evaluate] run {k}/{n_sim} {r.name} ({r.duration:g} s, {len(r.collisions)} "
        f"collision(s)), {eta(k, n_sim, time.perf_counter() - c.t_start)}"
    )
    return log


ForceCheck = Callable[[str, int, "Collision"], tuple[float | None, float | None]]


def _force_checker(
    c: _Campaign,
    log: Log,
    est: dict[str, np.ndarray],
    th: dict[str, Any],
    ev_objs: dict[str, list[Event]],
) -> ForceCheck:
    """The ``force_check`` of :func:`_identification` for one log's events (its
    decoupled estimates cached for every check)."""
    from ursafe.detection.force import estimate_force
    from ursafe.detection.isolation import annotate_events, event_window

    ds = c.ds
    rho_cache: dict[str, Any] = {}  # this log's decoupled estimates, for every check

    def force_check(lab: str, k_ev: int, col: Collision) -> tuple[float | None, float | None]:
        """The event's peak force with the true contact point given, and the peak
        force of the true external torque at the assumed point (the point's error)."""
        e = copy.copy(ev_objs[lab][k_ev])
        at = dataclasses.replace(
            ds.isolation,
            contact_link=int(col.link),
            contact_point=(col.point[0], col.point[1], col.point[2]),
        )
        annotate_events(
            [e], log.t, log.q, est, th["detectors"], c.robot, at, c.observers, c.model, rho_cache
        )
        peak = None if not e.force else e.force.get("peak")
        t = np.asarray(log.t, dtype=float)
        sel = event_window(e, t)
        floor = estimate_force(
            c.robot, np.asarray(log.q)[sel], np.asarray(log.tau_ext, dtype=float)[sel],
            ds.isolation.contact_link, ds.isolation.contact_point, None, t[sel],
        ).summary(ds.isolation.force_smooth)["peak"]  # fmt: skip
        return peak, floor

    return force_check


def _count_false_positives(
    c: _Campaign,
    r: PlannedRun,
    log: Log,
    evals: dict[str, Any],
    windows: list[tuple[float, float]],
    fp: dict[str, dict[str, Any]],
) -> None:
    """Add run ``r``'s false positives, late events and collision-free hours to ``fp``."""
    t = np.asarray(log.t, dtype=float)
    t_lo, t_hi = float(t[0]) + c.det["warmup"], float(t[-1])
    tol = c.det["tolerance"]
    hours = _free_hours(t_lo, t_hi, windows, tol, c.settings.recovery)
    for lab in c.labels:
        ev = evals[lab]
        n_fp, n_late = _late_or_fp(ev["false_positive_events"], windows, tol, c.settings.recovery)
        key = "free_run_events" if r.role == "check" else "collision_run_events"
        fp[lab][key] += n_fp
        fp[lab]["late_events"] += n_late
        fp[lab]["hours"] += hours


def _collision_row(
    c: _Campaign,
    r: PlannedRun,
    j: int,
    log: Log,
    evals: dict[str, Any],
    events: dict[str, list[dict[str, Any]]],
    sigma: dict[str, np.ndarray | None],
    force_check: ForceCheck,
) -> dict[str, Any]:
    """The campaign row of run ``r``'s ``j``-th collision: the planned collision, its
    ground truth, every detector's delay and the isolation and force fields."""
    idx = r.collisions[j]
    col = c.plan[idx]
    labels = c.labels
    row_gt = evals[labels[0]]["collisions"][j]
    return {
        "index": idx,
        "run": r.name,
        "trajectory": r.trajectory,
        "kind": col.kind,
        "t": col.t,
        "force": col.force,
        "duration": col.duration,
        "link": col.link,
        "point": list(col.point),
        "direction": list(col.direction),
        "spec": col.spec(),
        "peak_tau_ext": round(float(row_gt.get("peak_tau_ext", 0.0)), 4),
        "joints_true": row_gt.get("joints_true", []),
        "delay": {
            lab: (
                None
                if not evals[lab]["collisions"][j]["detected"]
                else round(float(evals[lab]["collisions"][j]["delay"]), 6)
            )
            for lab in labels
        },
        **_identification(
            col, c.robot.n, log, evals, events, sigma, labels, j, c.ds.isolation.z, force_check
        ),
    }


def _collision_run(
    c: _Campaign, r: PlannedRun, k: int, th: dict[str, Any], fp: dict[str, dict[str, Any]]
) -> list[dict[str, Any]]:
    """Simulate the ``k``-th run ``r``, detect on it with the thresholds ``th``, add its
    false positives to ``fp`` and return the rows of its collisions."""
    from ursafe.detection.engine import detect_log

    log = _simulate_run(c, k, r)
    t0 = time.perf_counter()
    rep, est = detect_log(
        c.model,
        c.gains,
        log,
        th,
        c.ds,
        labels=[s.label for s in c.specs],
        log_name=r.name,
        pi=c.mf.pi,
        combos=c.duals,
        robot=c.robot,
    )
    c.timings["detect"] += time.perf_counter() - t0
    evs_by_label = {
        lab: [e.to_dict() for e in rep.events if e.observer == lab] for lab in rep.detectors
    }
    evs_by_label.update({lab: [e.to_dict() for e in evs] for lab, evs in rep.combo_events.items()})
    ev_objs = {lab: [e for e in rep.events if e.observer == lab] for lab in rep.detectors}
    ev_objs.update(rep.combo_events)
    force_check = _force_checker(c, log, est, th, ev_objs)
    sig_by_label = {}
    for lab in c.labels:
        first = lab if lab in th["detectors"] else lab.split("+")[0]
        sig_by_label[lab] = getattr(th["detectors"].get(first), "noise_std", None)
    gt = rep.ground_truth
    assert gt is not None  # simulated logs carry their collision labels
    evals = {**gt["per_detector"], **gt["combos"]}
    windows = [(w["t_on"], w["t_off"]) for w in gt["collisions"]]
    if len(windows) != len(r.collisions):
        raise InputError(  # pragma: no cover - the slots keep collisions apart
            f"{r.name}: {len(windows)} labelled collision(s) for {len(r.collisions)} planned"
        )
    _count_false_positives(c, r, log, evals, windows, fp)
    return [
        _collision_row(c, r, j, log, evals, evs_by_label, sig_by_label, force_check)
        for j in range(len(r.collisions))
    ]


def _result(
    c: _Campaign,
    rows: list[dict[str, Any]],
    fp: dict[str, dict[str, Any]],
    th_by_group: dict[str, dict[str, Any]],
    th_files: list[str],
) -> CampaignResult:
    """The campaign's result: the rows in collision order, the false-positive rates,
    every detector's statistics, the false-alarm statements and the timings."""
    labels = c.labels
    rows.sort(key=lambda x: x["index"])
    for lab in labels:
        h = fp[lab]["hours"]
        n = fp[lab]["free_run_events"] + fp[lab]["collision_run_events"]
        fp[lab]["hours"] = round(h, 6)
        fp[lab]["per_hour"] = round(n / h, 3) if h > 0 else None
    stats = {lab: detector_stats(rows, lab, c.settings) for lab in labels}
    for lab in labels:
        stats[lab]["identification"] = identification_stats(rows, lab, c.robot.n)
    fa_statement = {
        g: {
            lab: th.false_alarm
            for lab, th in doc_th["detectors"].items()
            if getattr(th, "false_alarm", None)
        }
        for g, doc_th in th_by_group.items()
    }
    timings = {k2: round(v, 3) for k2, v in c.timings.items()}
    timings["total"] = round(time.perf_counter() - c.t_start, 3)
    return CampaignResult(
        settings=c.settings,
        detection=c.det,
        labels=labels,
        runs=[dataclasses.asdict(r) for r in c.runs],
        collisions=rows,
        false_positives=fp,
        stats=stats,
        timings=timings,
        model=str(c.model_path),
        thresholds_files=th_files,
        false_alarm=fa_statement if c.ds.false_alarm_per_hour is not None else {},
    )


def run_campaign(
    model_path: str | Path,
    settings: CampaignSettings,
    config: Settings | Mapping[str, Any] | None = None,
    outdir: str | Path | None = None,
    progress: Callable[[str], None] | None = None,
    detection: DetectionSettings | None = None,
) -> CampaignResult:
    """Run a campaign (see the module docstring).

    Parameters
    ----------
    model_path : the identified ``model.json`` the detectors use.
    settings : the campaign.
    config : the typed config (``[simulation]``, ``[observers]``, ``[thresholds]``,
        ``[detection]``), or a merged config mapping (converted at once); the built-in
        one by default.
    outdir : where the thresholds files are written (``thresholds/``); none if None.
    progress : called with progress lines.
    detection : :class:`~ursafe.detection.settings.DetectionSettings` (default: from
        ``config``); the campaign's ``false_alarm_rate``, ``block`` and ``seed`` replace
        its false-alarm statement, block and bootstrap seed.
    """
    config = as_settings(config)
    say = progress or (lambda _m: None)
    c = _prepare(model_path, settings, config, detection, say, time.perf_counter())
    # 1. thresholds, on the collision-free runs
    free_logs, k = _simulate_free(c)
    th_by_group, th_files = _fit_thresholds(c, free_logs, outdir)
    free_logs.clear()
    # 2. detection on the other runs
    fp: dict[str, dict[str, Any]] = {
        lab: {"free_run_events": 0, "collision_run_events": 0, "late_events": 0, "hours": 0.0}
        for lab in c.labels
    }
    rows: list[dict[str, Any]] = []
    for r in c.runs:
        if r.role == "free":
            continue
        k += 1
        th = th_by_group["global" if settings.thresholds == "global" else r.trajectory]
        rows += _collision_run(c, r, k, th, fp)
    return _result(c, rows, fp, th_by_group, th_files)
