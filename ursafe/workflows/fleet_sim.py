"""A synthetic fleet of simulated UR10e arms (``ursafe simulate-fleet``).

``N`` arms, each a simulated UR10e (:func:`ursafe.experiment.simulate.simulate`) whose
truth parameters are the ``[simulation]`` values perturbed per arm: rotor inertia
``J``, friction ``fv, fc, f0`` (paper Eq. 3) and drive gains ``K`` (Eq. 9) each
scaled by ``1 + perturbation * u`` with ``u`` uniform in ``[-1, 1]``. Each arm gets

* its **model** ``model.json`` (``ursafe-model/1``): the arm's truth parameters with
  an identification error -- viscous and Coulomb friction and the drive gains
  scaled by ``1 + model_error * z``, ``z`` standard normal -- so that the detectors
  see a model error as on a real robot (the rigid-body part is the URDF's, exact);
* its **thresholds** ``thresholds.json`` (``ursafe-thresholds/1``): static (or
  ``[thresholds] kind``) bounds of the ``[detection]`` observers, plus the Eq. (38)
  baseline, from one collision-free run of ``free_duration`` seconds
  (:func:`ursafe.detection.thresholds.fit.build_thresholds`, as ``ursafe thresholds``);
* ``logs_per_robot`` **logs** of ``duration`` seconds, one after the other from
  ``start`` (a new noise seed and a new phase of the task trajectory each), with a
  collision schedule of their own: a Poisson number (mean ``collisions_per_log``,
  at most one per ``slot`` seconds) of hard or soft contacts of random force, link,
  point and direction. The ground truth stays in each log (``collision``,
  ``tau_ext``) and in ``schedule.json``.

The folder then holds ``manifest.toml`` (:mod:`ursafe.fleet.manifest`), so
``ursafe fleet DIR/manifest.toml -o OUT`` runs at once. Everything is a function of
``seed``: the same settings give the same files.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import functools
import math
import os
import shutil
import tempfile
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ursafe.config import number_pair
from ursafe.errors import InputError

if TYPE_CHECKING:
    from ursafe.detection.specs import DetectorSpec
    from ursafe.estimation.model_file import IdentifiedModel
    from ursafe.experiment.simulate import SimulationSettings
    from ursafe.model.robot import Robot
    from ursafe.settings import Settings
    from ursafe.settings.runs import SimulateFleetSection
    from ursafe.trajectory import Trajectory

__all__ = ["FleetSimSettings", "SimulatedFleet", "simulate_fleet", "write_manifest_toml"]

_PERTURBED = ("rotor_inertia", "viscous", "coulomb", "offset", "drive_gains")


@dataclass(frozen=True)
class FleetSimSettings:
    """Settings of a synthetic fleet (config section ``[simulate_fleet]``).

    Attributes
    ----------
    robots : int
        Number of arms ``N``.
    logs_per_robot : int
        Logs per arm.
    duration : float
        Length of each log [s].
    free_duration : float
        Length of each arm's collision-free run for its thresholds [s].
    collisions_per_log : float
        Mean number of contacts per log (Poisson), at most one per ``slot``.
    slot : float
        Seconds per contact slot (contact, detection tolerance and recovery).
    hard_fraction : float
        Probability that a contact is hard (an impact) rather than soft (a push).
    hard_force, soft_force : (float, float)
        Force ranges [N], sampled log-uniformly.
    links : tuple of int
        Links a contact may hit (7 = tool0).
    perturbation : float
        Relative spread of the arms' truth ``J, fv, fc, f0, K`` around ``[simulation]``.
    model_error : float
        Relative standard deviation of the identification error of each model.
    trajectories : tuple of str
        Task trajectories (files, or names in ``trajectories/``); arm ``i`` runs
        ``trajectories[i % len]``.
    log_rate : float
        Logging rate [Hz]; 0 = ``[simulation] log_rate``.
    start : str
        ISO 8601 time of the first log of every arm (UTC if no offset is given).
    gap : float
        Pause between two logs of an arm [s].
    seed : int
        Seed of everything random (perturbations, schedules, noise).
    """

    robots: int
    logs_per_robot: int = 3
    duration: float = 30.0
    free_duration: float = 40.0
    collisions_per_log: float = 1.5
    slot: float = 6.0
    hard_fraction: float = 0.5
    hard_force: tuple[float, float] = (80.0, 300.0)
    soft_force: tuple[float, float] = (50.0, 150.0)
    links: tuple[int, ...] = (3, 4, 5, 6, 7)
    perturbation: float = 0.1
    model_error: float = 0.02
    trajectories: tuple[str, ...] = ("validation.json",)
    log_rate: float = 0.0
    start: str = "2026-01-05T06:00:00+00:00"
    gap: float = 60.0
    seed: int = 0

    def __post_init__(self) -> None:
        w = "[simulate_fleet]"
        ints = {"robots": self.robots, "logs_per_robot": self.logs_per_robot, "seed": self.seed}
        for name, v in ints.items():
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < (name != "seed"):
                raise InputError(
                    f"{w} {name} must be an integer >= {int(name != 'seed')}, got {v!r}"
                )
        positive = {
            "duration": self.duration,
            "free_duration": self.free_duration,
            "slot": self.slot,
        }
        nonneg = {
            "collisions_per_log": self.collisions_per_log,
            "perturbation": self.perturbation,
            "model_error": self.model_error,
            "log_rate": self.log_rate,
            "gap": self.gap,
        }
        for name, v in positive.items():  # type: ignore[assignment]
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise InputError(f"{w} {name} must be > 0, got {v!r}")
        for name, v in nonneg.items():  # type: ignore[assignment]
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise InputError(f"{w} {name} must be >= 0, got {v!r}")
        if self.perturbation >= 1:
            raise InputError(
                f"{w} perturbation must be < 1 (a relative spread), got {self.perturbation}"
            )
        if not 0 <= self.hard_fraction <= 1:
            raise InputError(f"{w} hard_fraction must be in [0, 1], got {self.hard_fraction}")
        object.__setattr__(
            self, "hard_force", number_pair(self.hard_force, "[simulate_fleet] hard_force")
        )
        object.__setattr__(
            self, "soft_force", number_pair(self.soft_force, "[simulate_fleet] soft_force")
        )
        links = tuple(int(x) for x in self.links)
        if not links or any(not 1 <= x <= 7 for x in links):
            raise InputError(f"{w} links must be a non-empty list of 1..7, got {self.links!r}")
        object.__setattr__(self, "links", links)
        trajs = tuple(str(x) for x in self.trajectories)
        if not trajs:
            raise InputError(f"{w} trajectories must name at least one trajectory")
        object.__setattr__(self, "trajectories", trajs)
        start_time(self.start)

    @classmethod
    def from_config(cls, section: SimulateFleetSection, **overrides: Any) -> FleetSimSettings:
        """Settings from the typed ``[simulate_fleet]`` section, then ``overrides`` (the
        command-line values that are not None; ``robots`` is one of them)."""
        known = {f.name for f in dataclasses.fields(cls)}
        values: dict[str, Any] = {
            f.name: getattr(section, f.name) for f in dataclasses.fields(cls) if f.name != "robots"
        }
        given = {k: v for k, v in overrides.items() if v is not None}
        unknown = sorted(set(given) - known)
        if unknown:
            raise InputError(f"[simulate_fleet]: unknown key(s) {', '.join(unknown)}")
        values.update(given)
        for k in ("hard_force", "soft_force", "links", "trajectories"):
            if k in values:
                values[k] = tuple(values[k])
        return cls(**values)


def start_time(text: str) -> dt.datetime:
    """Parse an ISO 8601 time (UTC when it has no offset)."""
    try:
        t = dt.datetime.fromisoformat(str(text))
    except ValueError:
        raise InputError(f"not an ISO 8601 time: {text!r}") from None
    return t if t.tzinfo else t.replace(tzinfo=dt.UTC)


@dataclass
class SimulatedFleet:
    """What :func:`simulate_fleet` wrote: the manifest, per-arm files, the schedule."""

    outdir: Path
    manifest: Path
    robots: list[dict[str, Any]]
    schedule: dict[str, Any]

    @property
    def n_logs(self) -> int:
        return sum(len(r["logs"]) for r in self.robots)


def _trajectory_path(name: str) -> Path:
    from ursafe.config import TRAJECTORY_DIR

    p = Path(name)
    for c in (p, TRAJECTORY_DIR / p, TRAJECTORY_DIR / p.name):
        if c.is_file():
            return c
    raise InputError(f"[simulate_fleet] trajectory {name!r} not found (nor in {TRAJECTORY_DIR})")


def _slot_room(s: FleetSimSettings, tolerance: float, log_rate: float) -> tuple[float, float]:
    """``(shortest impact, room for a contact in a slot)`` [s], checked."""
    lo = min(0.05, max(0.01, 2.5 / log_rate))  # an impact: 10-50 ms, >= 2.5 logging periods
    room = s.slot - tolerance - 0.5  # a contact, its detection tolerance, 0.5 s recovery
    if room < lo:
        raise InputError(
            f"[simulate_fleet] slot = {s.slot:g} s leaves no room for a contact: it must exceed "
            f"the detection tolerance ({tolerance:g} s) + 0.5 s + {lo:g} s"
        )
    return lo, room


def _schedule(
    s: FleetSimSettings,
    rng: np.random.Generator,
    robot: Robot,
    warmup: float,
    tolerance: float,
    log_rate: float,
) -> list[Any]:
    """The contacts of one log (deterministic for the generator's state)."""
    from ursafe.detection.campaign_plan import link_segment as _link_segment
    from ursafe.experiment.collisions import make_collision

    first = warmup + 0.5  # contacts start after the detection warm-up
    lo, room = _slot_room(s, tolerance, log_rate)
    n_slots = int(math.floor((s.duration - first - 0.5) / s.slot))
    k = min(int(rng.poisson(s.collisions_per_log)), max(n_slots, 0))
    out = []
    for j in range(k):
        hard = bool(rng.random() < s.hard_fraction)
        f_lo, f_hi = s.hard_force if hard else s.soft_force
        force = float(np.exp(rng.uniform(np.log(f_lo), np.log(f_hi))))
        if hard:
            dur = float(rng.uniform(lo, max(lo, 0.05)))
        else:
            dur = min(float(rng.uniform(0.5, 2.0)), room)
        s0 = first + j * s.slot
        t_on = float(rng.uniform(s0, s0 + room - dur))
        link = int(s.links[int(rng.integers(len(s.links)))])
        point = float(rng.random()) * _link_segment(robot, link)
        d = rng.standard_normal(3)
        d /= np.linalg.norm(d)
        out.append(
            make_collision(
                "hard" if hard else "soft",
                round(t_on, 6),
                link,
                round(force, 3),
                round(dur, 6),
                tuple(np.round(d, 6)),
                tuple(np.round(point, 6)),
                None if hard else round(float(rng.uniform(0.25, 0.5)) * dur, 6),
            )
        )
    return out


def _toml_str(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def write_manifest_toml(path: Path, robots: Sequence[dict[str, Any]]) -> None:
    """Write a fleet manifest (``ursafe-fleet/1``, see :mod:`ursafe.fleet.manifest`)."""
    from ursafe.io import write_text

    lines = [
        "# ursafe fleet manifest: per robot its model, thresholds and logs",
        "# (paths relative to this file; `ursafe fleet manifest.toml -o OUT`)",
        'schema = "ursafe-fleet/1"',
        "",
    ]
    for r in robots:
        lines += [
            "[[robot]]",
            f"name = {_toml_str(r['name'])}",
            f"model = {_toml_str(r['model'])}",
            f"thresholds = {_toml_str(r['thresholds'])}",
            "logs = [",
        ]
        for lg in r["logs"]:
            lines.append(
                f"  {{ path = {_toml_str(lg['path'])}, start = {_toml_str(lg['start'])} }},"
            )
        lines += ["]", ""]
    write_text(path, "\n".join(lines))


def simulate_fleet(
    settings: FleetSimSettings,
    outdir: str | Path,
    config: Settings | Mapping[str, Any] | None = None,
    progress: Callable[[str], None] | None = None,
) -> SimulatedFleet:
    """Simulate a fleet and write its files (see the module docstring).

    Parameters
    ----------
    settings : the fleet. outdir : output folder (created).
    config : the typed config, or a merged config mapping (converted at once; None: the
        built-in config): ``[simulation]`` (the nominal arm), ``[observers]``,
        ``[thresholds]``, ``[detection]`` (the detectors and their defaults).
    progress : called with progress lines.

    Returns
    -------
    SimulatedFleet
    """
    from ursafe.settings import as_settings

    config = as_settings(config)
    say = progress or (lambda _m: None)
    final = Path(outdir)
    if final.exists() and not final.is_dir():
        raise InputError(f"{final}: exists and is not a folder")
    if final.is_dir() and any(final.iterdir()):
        raise InputError(f"{final}: exists and is not empty; give a new folder")
    final.parent.mkdir(parents=True, exist_ok=True)
    # everything is written into a temporary folder beside, renamed at the end: a failure
    # or an interruption leaves nothing half-written
    out = Path(tempfile.mkdtemp(prefix=f".{final.name}.", dir=final.parent))
    try:
        fleet = _simulate_into(settings, out, final, config, say)
        if final.is_dir():
            final.rmdir()  # empty, checked above
        os.replace(out, final)
    except BaseException:
        shutil.rmtree(out, ignore_errors=True)
        raise
    return fleet


@dataclass
class _Fleet:
    """What every arm of :func:`_simulate_into` shares: the settings, the config, the
    nominal arm, the detection's warm-up and tolerance, the detectors (and duals), the
    task trajectories, the robot model and where the files go (written into ``out``,
    named as under ``final``)."""

    s: FleetSimSettings
    config: Settings
    nominal: SimulationSettings
    warmup: float
    tolerance: float
    duals: list[list[str]]
    specs: list[DetectorSpec]
    trajs: dict[str, Trajectory]
    robot: Robot
    out: Path
    final: Path
    say: Callable[[str], None]


def _fleet(
    settings: FleetSimSettings,
    out: Path,
    final: Path,
    config: Settings,
    say: Callable[[str], None],
) -> _Fleet:
    """The nominal arm, the detectors and the trajectories of the fleet (the slots'
    room checked now, not after the first simulations)."""
    from ursafe.detection.baseline import BASELINE_NAME
    from ursafe.detection.specs import parse_dual, parse_spec
    from ursafe.experiment.simulate import SimulationSettings
    from ursafe.model import load_robot
    from ursafe.trajectory import load_trajectory

    s = settings
    nominal = SimulationSettings.from_config(config.simulation)
    if s.log_rate:
        nominal = nominal.replace(log_rate=float(s.log_rate))
    dc = config.detection
    warmup, tolerance = dc.warmup, dc.tolerance
    _slot_room(s, tolerance, nominal.log_rate)  # fails now, not after the first simulations
    duals = [parse_dual(d) for d in dc.dual]
    spec_text = list(dict.fromkeys([*dc.observers, *(x for p in duals for x in p)]))
    specs = [parse_spec(x) for x in spec_text]
    if dc.baseline and BASELINE_NAME not in spec_text:
        specs.append(parse_spec(BASELINE_NAME))  # simulated logs have target currents
    trajs = {name: load_trajectory(_trajectory_path(name)) for name in s.trajectories}
    robot = load_robot()
    return _Fleet(
        s, config, nominal, warmup, tolerance, duals, specs, trajs, robot, out, final, say
    )


def _arm_model(
    f: _Fleet, name: str, rng: np.random.Generator
) -> tuple[SimulationSettings, IdentifiedModel]:
    """An arm's truth (the nominal arm perturbed) and its model (the truth with an
    identification error of the friction and the drive gains)."""
    from ursafe.estimation.model_file import IdentifiedModel
    from ursafe.experiment.simulate import truth_params

    s, nominal, robot = f.s, f.nominal, f.robot
    scale = {k: 1.0 + s.perturbation * rng.uniform(-1.0, 1.0, 6) for k in _PERTURBED}
    truth = nominal.replace(
        **{k: tuple(np.asarray(getattr(nominal, k)) * scale[k]) for k in _PERTURBED}
    )
    pi_true = truth_params(robot, truth)
    pi_model = pi_true.copy()
    per = pi_model.size // robot.n
    for j in range(robot.n):
        for off in (11, 12):  # fv, fc (paper Eq. 3 order)
            pi_model[per * j + off] *= 1.0 + s.model_error * rng.standard_normal()
    gains = np.asarray(truth.drive_gains) * (1.0 + s.model_error * rng.standard_normal(6))
    model = IdentifiedModel(
        pi=pi_model,
        drive_gains=gains,
        method="simulated",
        friction_eps=truth.friction_eps,
        provenance={
            "source": "ursafe simulate-fleet",
            "robot": name,
            "seed": s.seed,
            "model_error": s.model_error,
            "perturbation": s.perturbation,
            "pi_truth": pi_true.tolist(),
            "drive_gains_truth": list(truth.drive_gains),
        },
    )
    return truth, model


def _task_reference(traj: Trajectory) -> Callable[..., Any]:
    """The task trajectory as a reference ``(t, phase=0) -> traj.evaluate(t + phase)``."""

    def reference(t: np.ndarray, phase: float = 0.0, tr: Trajectory = traj) -> Any:
        return tr.evaluate(np.asarray(t) + phase)

    return reference


def _arm_thresholds(
    f: _Fleet,
    name: str,
    truth: SimulationSettings,
    rng: np.random.Generator,
    reference: Callable[..., Any],
    period: float,
) -> None:
    """An arm's collision-free run (``free.h5``) and the thresholds fitted on it with
    its model (``thresholds.json``)."""
    from ursafe.detection.settings import DetectionSettings
    from ursafe.detection.thresholds.fit import build_thresholds
    from ursafe.estimation.model_file import load_model
    from ursafe.experiment.log import write_log
    from ursafe.experiment.simulate import simulate
    from ursafe.io import write_json

    s, say, rdir = f.s, f.say, f.out / name
    say(f"[simulate-fleet] {name}: collision-free run of {s.free_duration:g} s (thresholds)")
    if s.free_duration < period:
        say(
            f"[simulate-fleet] warning: free_duration {s.free_duration:g} s is shorter than "
            f"the task's period ({period:g} s): the thresholds do not cover the whole task, "
            "expect false positives"
        )
    free = simulate(
        reference,
        s.free_duration,
        truth.replace(seed=int(rng.integers(1, 2**31 - 1))),
        robot=f.robot,
        source=f"ursafe simulate-fleet {name} collision-free run",
    )
    write_log(rdir / "free.h5", free)
    mf = load_model(rdir / "model.json")
    dyn, dgains = mf.dynamics(), mf.drive_gains
    doc = build_thresholds(
        dyn,
        dgains,
        [(str(f.final / name / "free.h5"), free)],
        f.specs,
        DetectionSettings.from_config(f.config).replace(false_alarm_rate=""),
        config=f.config,
        model_path=str(f.final / name / "model.json"),
        pi=mf.pi,
        dual=f.duals,
    )
    write_json(rdir / "thresholds.json", doc)


def _arm_logs(
    f: _Fleet,
    name: str,
    truth: SimulationSettings,
    rng: np.random.Generator,
    reference: Callable[..., Any],
    period: float,
    t0: dt.datetime,
    schedule: dict[str, Any],
) -> list[dict[str, Any]]:
    """An arm's logs, one after the other from ``t0``, each with its own collisions,
    noise seed and phase of the task (added to ``schedule``): the manifest's entries."""
    from ursafe.experiment.log import write_log
    from ursafe.experiment.simulate import simulate

    s = f.s
    logs = []
    for k in range(s.logs_per_robot):
        collisions = _schedule(s, rng, f.robot, f.warmup, f.tolerance, truth.log_rate)
        phase = float(rng.uniform(0.0, period))
        seed = int(rng.integers(1, 2**31 - 1))
        begin = t0 + dt.timedelta(seconds=k * (s.duration + s.gap))
        rel = f"{name}/logs/{name}-{k + 1:03d}.h5"
        log = simulate(
            functools.partial(reference, phase=phase),
            s.duration,
            truth.replace(seed=seed),
            robot=f.robot,
            collisions=collisions,
            source=f"ursafe simulate-fleet {name} log {k + 1}",
        )
        log.attrs["start_time"] = begin.isoformat()
        write_log(f.out / rel, log)
        logs.append({"path": rel, "start": begin.isoformat()})
        schedule["logs"][rel] = {
            "robot": name,
            "start": begin.isoformat(),
            "phase": phase,
            "seed": seed,
            "collisions": [c.to_dict() for c in collisions],
        }
        f.say(
            f"[simulate-fleet] {name}: log {k + 1}/{s.logs_per_robot} "
            f"({s.duration:g} s, {len(collisions)} contact(s))"
        )
    return logs


def _simulate_into(
    settings: FleetSimSettings,
    out: Path,
    final: Path,
    config: Settings,
    say: Callable[[str], None],
) -> SimulatedFleet:
    """:func:`simulate_fleet` writing into ``out``, naming the files as under ``final``."""
    from ursafe.io import write_json

    f = _fleet(settings, out, final, config, say)
    s = f.s
    rng = np.random.default_rng(s.seed)
    t0 = start_time(s.start)
    width = max(2, len(str(s.robots)))
    robots: list[dict[str, Any]] = []
    schedule: dict[str, Any] = {"schema": "ursafe-fleet-schedule/1", "seed": s.seed, "logs": {}}
    for i in range(s.robots):
        name = f"arm{i + 1:0{width}d}"
        truth, model = _arm_model(f, name, rng)
        rdir = out / name
        rdir.mkdir(parents=True, exist_ok=True)
        model.save(rdir / "model.json")
        traj_name = s.trajectories[i % len(s.trajectories)]
        traj = f.trajs[traj_name]
        period = float(traj.period)
        reference = _task_reference(traj)
        _arm_thresholds(f, name, truth, rng, reference, period)
        entry: dict[str, Any] = {
            "name": name,
            "model": f"{name}/model.json",
            "thresholds": f"{name}/thresholds.json",
            "trajectory": traj_name,
            "logs": _arm_logs(f, name, truth, rng, reference, period, t0, schedule),
        }
        robots.append(entry)
    manifest = out / "manifest.toml"
    write_json(out / "schedule.json", schedule)
    write_manifest_toml(manifest, robots)
    return SimulatedFleet(
        outdir=final, manifest=final / "manifest.toml", robots=robots, schedule=schedule
    )
