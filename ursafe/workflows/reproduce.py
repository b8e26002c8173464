"""`ursafe reproduce`: the paper's figures and tables, regenerated on the simulated UR10e.

Everything in the report is computed in the run from the artefacts it writes
(no typed-in numbers except the paper's own values, quoted beside ours):

* Figure 1  – the excitation trajectory (q, qd, qdd against the limits)
* Figure 2  – validation torques
* Figures 3-6 – NDOB, momentum, Kalman and filtered-dynamics estimates for several tunings,
  joints 2 and 4 as in the paper (plus an unnumbered sliding-mode figure, which the paper
  does not have: ``figure-sliding.png``)
* Figures 7-8 – thresholds and detection instants for a hard and a soft collision
* Tables 1-2 – identified link, motor and friction parameters with standard deviations
* Table 3  – observer computation time measured here, tuning simplicity and flexibility
* Tables 4-5 – detection time per joint for a hard and a soft collision, several tunings,
  and the controller's own estimate (Eq. 38)

The analysis is :mod:`ursafe.workflows.case_study`, the figures
:mod:`ursafe.workflows.figures`, the Markdown :mod:`ursafe.workflows.reproduce_report`;
the real-log variant is :mod:`ursafe.workflows.reproduce_real`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ursafe.io import staged, write_json, write_text
from ursafe.workflows import reproduce_report as md
from ursafe.workflows.case_study import (
    ALL_SPECS,
    COLLISION_FIGURES,
    FIGURE_FILES,
    FIGURE_TUNINGS,
    TABLE_DETECTORS,
    batch_times,
    collision_detections,
    estimates,
    static_thresholds,
    step_times,
    thresholds_table,
)
from ursafe.workflows.common import resolve_path
from ursafe.workflows.figures import tuning_figure
from ursafe.workflows.identify import run_identify

if TYPE_CHECKING:
    from ursafe.experiment.collisions import Collision
    from ursafe.experiment.log import Log
    from ursafe.model.robot import Robot
    from ursafe.observers.dynamics import DynamicsModel
    from ursafe.settings import Settings

__all__ = ["TABLE_DETECTORS", "ReproduceResult", "observer_figures", "reproduce"]


@dataclass
class ReproduceResult:
    """What a reproduction wrote: the folder, its ``report.md`` and Tables 4-5
    (``tables[kind][detector] = {"per_joint", "overall"}``, s)."""

    outdir: Path
    report: Path
    tables: dict[str, Any] = field(default_factory=dict)


def observer_figures(
    model: DynamicsModel,
    gains: np.ndarray,
    log: Log,
    settings: Settings,
    outdir: Path,
    title: str,
    collisions: list[tuple[float, float]] | None,
    window: tuple[float, float] | None = None,
) -> list[str]:
    """Figures 3-6 (and the sliding-mode figure) of ``log`` into ``outdir``; their report lines."""
    figs = []
    for fig, specs in FIGURE_TUNINGS.items():
        est = estimates(model, gains, log, specs, settings, fig)
        name = f"{FIGURE_FILES[fig]}.png"
        tuning_figure(outdir / name, log, est, f"{fig}: {title}", collisions, window)
        figs.append((fig, name))
    return md.observer_lines(figs)


def table_3(model: DynamicsModel, gains: np.ndarray, log: Log, settings: Settings) -> list[str]:
    """Table 3 measured on ``log`` (streaming and batch times of each observer)."""
    return md.table_3(
        step_times(model, gains, log, settings), batch_times(model, gains, log, settings)
    )


def _simulated_runs(
    settings: Settings, robot: Robot, progress: Callable[[str], None]
) -> tuple[list[tuple[str, Log]], dict[str, tuple[Collision, Log]]]:
    """``[reproduce] duration`` (0: one period) of ``task_trajectory`` per run: the
    collision-free runs (``free_runs`` seeds) and the hard and soft collisions (seed 30)."""
    from ursafe.experiment.collisions import parse_collision
    from ursafe.experiment.simulate import SimulationSettings, simulate
    from ursafe.trajectory import load_trajectory

    rp = settings.reproduce
    task = load_trajectory(resolve_path(rp.task_trajectory))
    duration = float(rp.duration or task.period)
    sim = SimulationSettings.from_config(settings.simulation)
    progress("[reproduce] collision-free runs for the thresholds")
    free = [
        (f"free-{s}", simulate(task.evaluate, duration, sim.replace(seed=int(s)), robot=robot))
        for s in rp.free_runs
    ]
    scen = {}
    for kind, spec in (("hard", rp.hard_collision), ("soft", rp.soft_collision)):
        col = parse_collision(spec)
        scen[kind] = (
            col,
            simulate(task.evaluate, duration, sim.replace(seed=30), robot=robot, collisions=[col]),
        )
    return free, scen


@staged
def reproduce(
    settings: Settings | Mapping[str, Any] | None,
    outdir: Path,
    progress: Callable[[str], None] = print,
) -> ReproduceResult:
    """The paper's case study on the built-in simulated UR10e.

    Settings: ``[identify]`` (the identification,
    :func:`~ursafe.workflows.identify.run_identify`), ``[reproduce]``
    (``task_trajectory``, one period of it per run, ``free_runs`` seeds,
    ``hard_collision`` / ``soft_collision`` specs), ``[thresholds]``, ``[detection]``;
    a merged config mapping (or None: the built-in config) is converted at once
    (:func:`~ursafe.settings.as_settings`).
    """
    from ursafe.estimation.model_file import load_model, resolve_friction_eps
    from ursafe.model import load_robot_config
    from ursafe.settings import as_settings
    from ursafe.trajectory import load_trajectory
    from ursafe.trajectory.limits import Limits
    from ursafe.trajectory.plot import plot_trajectory

    settings = as_settings(settings)
    outdir = Path(outdir)
    ident = run_identify(settings, outdir / "identify", progress)
    traj = load_trajectory(resolve_path(settings.identify.trajectory))
    limits = traj.meta.get("limits") or Limits.from_section(settings.trajectory)
    plot_trajectory(
        traj,
        outdir / "figure-1.png",
        limits,
        cond=traj.meta.get("cond"),
        title="Figure 1: excitation trajectory",
    )
    mf = load_model(ident.model_path)
    eps = resolve_friction_eps(mf, settings)
    model, gains = mf.dynamics(eps), mf.drive_gains

    robot = load_robot_config(settings)
    free, scen = _simulated_runs(settings, robot, progress)
    progress("[reproduce] thresholds for every tuning")
    th = static_thresholds(model, gains, free, ALL_SPECS, settings)
    write_json(outdir / "thresholds.json", thresholds_table(th))
    # Figures 3-6 on the hard collision (the paper: a collision with the wrist)
    col, log = scen["hard"]
    lines_obs = observer_figures(
        model,
        gains,
        log,
        settings,
        outdir,
        "hard collision",
        [(col.t, col.t + col.duration)],
        (col.t - 1.0, col.t + 2.0),
    )
    # Tables 4-5, Figures 7-8
    tables = {}
    fig_lines = []
    for k, kind in enumerate(("hard", "soft")):
        col, log = scen[kind]
        num = COLLISION_FIGURES[kind]
        fig = f"figure-{num}.png"
        rows = collision_detections(
            model,
            gains,
            log,
            th,
            settings,
            kind,
            col.t - 0.5,
            outdir / fig,
            f"Figure {num}: {kind} collision, thresholds and detections",
            collisions=[(col.t, col.t + col.duration)],
            window=(col.t - 1.0, col.t + col.duration + 1.5),
        )
        tables[kind] = {lab: {"per_joint": v[0], "overall": v[1]} for lab, v in rows.items()}
        fig_lines += [
            f"### Table {4 + k}: detection time per joint (s), {kind} collision "
            f"`{col.spec()}` (contact at t = {col.t:.3f} s)",
            "",
            *md.detection_table(rows, robot.n, col.t),
            "",
            *md.paper_times(kind, rows),
            "",
            f"![Figure {num}]({fig})",
            "",
        ]
    write_json(outdir / "detection-tables.json", tables)
    progress("[reproduce] observer timing (Table 3)")
    t3 = table_3(model, gains, scen["hard"][1], settings)
    t1, t2 = md.tables_1_2(ident.model_path)
    report = md.report(
        "simulated UR10e",
        ident,
        t1,
        t2,
        t3,
        lines_obs,
        fig_lines,
        "identify/validation.png",
        "figure-1.png",
        command="ursafe reproduce",
    )
    write_text(outdir / "report.md", report)
    return ReproduceResult(outdir, outdir / "report.md", tables)
