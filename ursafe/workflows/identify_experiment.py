"""Steps 3-4 of `ursafe identify`: the experiment, simulated or recorded.

The simulated experiment (:func:`_simulate_experiment`: the trajectories checked against
the arm's limits, the identification, loaded, validation and slow runs) or the
config's recorded logs (:func:`_recorded_experiment`, in their row windows), and the
simulator's truth as a model (:func:`truth_model`), the noise floor of the validation.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ursafe.errors import InputError
from ursafe.io import write_text
from ursafe.progress import Steps
from ursafe.trajectory.limits import require_robot_limits
from ursafe.workflows.common import data_folder, identify_row_window, load_log, resolve_path

if TYPE_CHECKING:
    from collections.abc import Callable

    from ursafe.estimation.model_file import IdentifiedModel
    from ursafe.experiment.log import Log
    from ursafe.experiment.simulate import SimulationSettings
    from ursafe.model.base import BaseModel
    from ursafe.model.robot import Robot
    from ursafe.processing.filtering import Signals
    from ursafe.settings import Settings
    from ursafe.settings.pipeline import IdentifySection

__all__ = ["SLOW_RUN", "SLOW_RUN_NAME", "truth_model"]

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
