"""The trajectory stage from a config: what ``ursafe trajectory ...`` computes.

The commands only parse their options and print; this module reads the
``[trajectory]`` section (limits, ``q0``, the grids), evaluates cond(W_b) of
Eq. (5) with the project's base regressor, decides whether an optimised
trajectory is usable, runs the paper's T x N sweep (§3.2), checks a trajectory
against the robot's own limits before a program is written, and records the
provenance of an imported ``.mat`` trajectory.

>>> from ursafe.settings import load_settings
>>> settings = load_settings()
>>> res = optimize_from_config(settings, "[trajectory]", harmonics=5, restarts=1)
>>> unusable_reason(res) is None
True
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ursafe.errors import InputError
from ursafe.trajectory.fourier import Trajectory
from ursafe.trajectory.limits import LimitReport, Limits, check_trajectory
from ursafe.trajectory.optimize import (
    OptimizeResult,
    OptimizeSettings,
    base_model_from_config,
    condition_number,
    optimize_trajectory,
)

if TYPE_CHECKING:
    from ursafe.settings import Settings
    from ursafe.settings.pipeline import TrajectorySection

Progress = Callable[[str], None]

#: A trajectory whose base regressor is worse conditioned than this identifies nothing
#: (the paper's is ~100; a rank-deficient one is ~1e15).
MAX_COND = 1e6
#: The grid the paper's authors checked their trajectories on [s] (when the ``.mat``
#: file does not say).
PAPER_CHECK_DT = 0.5
#: The paper's T x N grid (§3.2): the defaults of ``[trajectory] sweep_*``.
SWEEP_HARMONICS = (5, 8, 10, 12, 15)
SWEEP_PERIODS = (20.0, 30.0, 40.0, 50.0)


def _quiet(_msg: str) -> None:
    return None


# --------------------------------------------------------------------------- the config


def limits_and_q0(trajectory: TrajectorySection, where: str) -> tuple[Limits, np.ndarray]:
    """The design limits and the start/end position ``q0`` of the ``[trajectory]`` section.

    Raises
    ------
    InputError
        The limits cannot hold, or ``q0`` is outside them (``where`` names the section).
    """
    limits = Limits.from_section(trajectory, where=where)
    limits.validate(q0=trajectory.q0, where=where)
    return limits, np.asarray(trajectory.q0, dtype=float)


def design_limits(
    traj: Trajectory, trajectory: TrajectorySection, where: str, *, prefer_file: bool = True
) -> Limits:
    """The limits a trajectory is checked against: its file's own (when ``prefer_file``
    and the file records some), else those of the ``[trajectory]`` section."""
    if prefer_file and traj.meta.get("limits") is not None:
        return traj.meta["limits"]
    return Limits.from_section(trajectory, where=where)


def trajectory_cond(settings: Settings, traj: Trajectory) -> float:
    """cond(W_b) of Eq. (5) with the settings' base regressor (``[model]``) on
    ``[trajectory] grid_dt``."""
    regressor, _ = base_model_from_config(settings.model)
    return condition_number(regressor, traj, settings.trajectory.grid_dt)


# --------------------------------------------------------------------------- optimise


def optimize_from_config(
    settings: Settings,
    where: str,
    progress: Progress | None = None,
    **overrides: Any,
) -> OptimizeResult:
    """:func:`~ursafe.trajectory.optimize.optimize_trajectory` with the ``[trajectory]``
    settings, limits and ``q0`` and the ``[model]``'s base regressor.

    Parameters
    ----------
    settings : Settings
        The settings (``where`` names their ``[trajectory]`` section in errors).
    progress : callable, optional
        Told a line per start and round.
    **overrides
        :class:`~ursafe.trajectory.optimize.OptimizeSettings` given on the command
        line; None keeps the section's.
    """
    options = OptimizeSettings.from_config(settings.trajectory, **overrides)
    limits, q0 = limits_and_q0(settings.trajectory, where)
    regressor, info = base_model_from_config(settings.model)
    return optimize_trajectory(regressor, limits, q0, options, progress=progress, base_info=info)


def unusable_reason(res: OptimizeResult) -> str | None:
    """Why an optimised trajectory must not be used (None: it can be).

    It must hold its limits and have a finite cond(W_b) of at most :data:`MAX_COND`.
    """
    rep = res.report
    if rep.within_limits and np.isfinite(res.cond) and res.cond <= MAX_COND:
        return None
    return "; ".join(rep.violations()[:2]) or f"cond(W_b) = {res.cond:.3g}"


# --------------------------------------------------------------------------- sweep


@dataclass
class SweepSettings:
    """The cells of the T x N sweep: every period with every number of harmonics."""

    harmonics: list[int] = field(default_factory=lambda: list(SWEEP_HARMONICS))
    periods: list[float] = field(default_factory=lambda: list(SWEEP_PERIODS))
    restarts: int = 1
    seed: int | None = None

    @classmethod
    def from_config(cls, section: TrajectorySection, **overrides: Any) -> SweepSettings:
        """From ``[trajectory] sweep_harmonics, sweep_periods, sweep_restarts``;
        ``overrides`` that are not None win."""
        s = cls(
            harmonics=list(section.sweep_harmonics),
            periods=list(section.sweep_periods),
            restarts=section.sweep_restarts,
        )
        for k, v in overrides.items():
            if v is not None:
                setattr(s, k, list(v) if isinstance(v, list | tuple) else v)
        return s


@dataclass
class SweepResult:
    """One row per cell (``harmonics``, ``period``, ``cond``, limit ratios, ``file``)."""

    rows: list[dict[str, Any]]
    total_wall_time_s: float

    def markdown(self) -> str:
        """The summary table (summary.md)."""
        lines = [
            "| N | T [s] | cond(W_b) | max qd/limit | max qdd/limit | time [s] |",
            "|---|---|---|---|---|---|",
        ]
        for row in self.rows:
            lines.append(
                f"| {row['harmonics']} | {row['period']:g} | {row['cond']:.2f} | "
                f"{row['max_qd_ratio']:.3f} | {row['max_qdd_ratio']:.3f} | "
                f"{row['wall_time_s']:.1f} |"
            )
        return "\n".join(lines) + "\n"


def sweep(
    settings: Settings,
    where: str,
    grid: SweepSettings,
    outdir: Path,
    progress: Progress | None = None,
) -> SweepResult:
    """Optimise every cell of the grid; write ``N<N>T<T>.json`` per cell as it is done,
    then ``summary.json`` and ``summary.md`` into ``outdir``.

    Each cell is :func:`optimize_from_config` of ``settings`` with the cell's harmonics
    and period and the ``grid``'s restarts and seed.
    """
    from ursafe.io import write_json, write_text
    from ursafe.progress import eta
    from ursafe.trajectory.fileformat import save_trajectory

    say = progress or _quiet
    ns, ts = grid.harmonics, grid.periods
    rows: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    for period in ts:
        for n in ns:
            done = len(rows)
            say(
                f"[sweep] N={n} T={period:g} s ({done + 1}/{len(ns) * len(ts)};"
                f" {eta(done, len(ns) * len(ts), time.perf_counter() - t0)})"
            )
            res = optimize_from_config(
                settings, where, progress, harmonics=n, period=period,
                restarts=grid.restarts, seed=grid.seed,
            )  # fmt: skip
            name = f"N{n}T{period:g}.json"
            save_trajectory(outdir / name, res.trajectory)
            rep = res.report
            rows.append({
                "harmonics": n, "period": period, "cond": res.cond,
                "max_qd_ratio": max(rep.qd_ratio.tolist()),
                "max_qdd_ratio": max(rep.qdd_ratio.tolist()),
                "within_limits": rep.within_limits, "wall_time_s": res.wall_time_s, "file": name,
            })  # fmt: skip
    result = SweepResult(rows, time.perf_counter() - t0)
    write_json(
        outdir / "summary.json", {"rows": rows, "total_wall_time_s": result.total_wall_time_s}
    )
    write_text(outdir / "summary.md", result.markdown())
    return result


# --------------------------------------------------------------------------- export


def hard_limits(settings: Settings) -> tuple[Limits, str]:
    """The robot's own limits and its URDF's file name: the position and velocity ranges
    of its description (``[model]``) and ``[trajectory] hard_qdd_max`` (default
    :data:`~ursafe.trajectory.limits.HARD_QDD_MAX`)."""
    from ursafe.config import urdf_path
    from ursafe.model.urdf import load_urdf
    from ursafe.trajectory.limits import robot_limits

    urdf = urdf_path(settings.model)
    return robot_limits(load_urdf(urdf), settings.trajectory.hard_qdd_max), urdf.name


def check_physical(traj: Trajectory, design: Limits, settings: Settings, file: Any) -> list[str]:
    """Refuse a trajectory beyond the robot's own limits; return the design-limit warnings.

    The robot's limits are the position and velocity ranges of its description and
    ``[trajectory] hard_qdd_max`` (:data:`~ursafe.trajectory.limits.HARD_QDD_MAX`),
    checked on a dense grid (0.01 s, maxima polished); the design limits the
    optimiser used (tighter, e.g. the paper's) only give warnings.
    """
    hard, urdf = hard_limits(settings)
    rep = check_trajectory(traj, hard)
    if not rep.within_limits:
        v = rep.violations()
        more = f" (and {len(v) - 1} more)" if len(v) > 1 else ""
        raise InputError(
            f"{file}: leaves the robot's own limits ({urdf}, qdd <= "
            f"{float(np.max(hard.qdd_max)):g} rad/s^2): {v[0]}{more}; no program was written"
        )
    return [
        f"{file}: beyond the design limits: {w}"
        for w in check_trajectory(traj, design).violations()
    ]


def urscript_program(
    traj: Trajectory,
    limits: Limits,
    trajectory: TrajectorySection,
    cycles: int = 1,
    dt: float | None = None,
    kp: float | None = None,
    *,
    settings: Settings | None = None,
    file: Any = None,
    where: str = "[trajectory]",
) -> str:
    """The URScript program of ``traj`` with ``[trajectory] urscript_dt, urscript_kp,
    movej_speed, movej_acc`` of the section ``trajectory`` (``dt``, ``kp`` given: they
    win).

    Every value written is checked against the robot's own limits first
    (:func:`hard_limits` of ``settings``, default the UR10e's;
    :func:`ursafe.trajectory.urscript.check_program`): a value beyond them raises
    :class:`InputError` naming it and where it came from (``file``: the trajectory file,
    ``where``: how the config section is named), and nothing is written.
    """
    from ursafe.trajectory.urscript import to_urscript

    hard, urdf = hard_limits(settings) if settings is not None else (None, "ur10e.urdf")
    own = file is not None and traj.meta.get("limits") is limits
    sources = {
        "kp": "--kp" if kp is not None else f"{where} urscript_kp",
        "dt": "--dt" if dt is not None else f"{where} urscript_dt",
        "movej_speed": f"{where} movej_speed",
        "movej_acc": f"{where} movej_acc",
        "qdd_max": (f"the limits of {file}" if own else f"{where} qdd_max")
        + ", speedj's acceleration",
        "cycles": "--cycles",
    }
    try:
        return to_urscript(
            traj, limits, cycles=cycles,
            dt=dt if dt is not None else trajectory.urscript_dt,
            kp=kp if kp is not None else trajectory.urscript_kp,
            movej_speed=trajectory.movej_speed,
            movej_acc=trajectory.movej_acc,
            hard=hard, sources=sources, robot=Path(urdf).stem,
        )  # fmt: skip
    except InputError as exc:
        if file is None:
            raise
        raise InputError(f"{file}: {exc}") from None


# --------------------------------------------------------------------------- import


@dataclass
class ImportedTrajectory:
    """A ``.mat`` trajectory with cond(W_b) on our grid and on the paper's, and provenance.

    ``trajectory.meta`` holds ``cond``, ``cond_grid_dt``, ``provenance`` and, when the
    file records limits, ``check`` (the limit report).
    """

    trajectory: Trajectory
    cond: float
    cond_dt: float
    cond_paper_grid: float
    paper_dt: float
    report: LimitReport | None

    @property
    def provenance(self) -> dict[str, Any]:
        return self.trajectory.meta["provenance"]


def import_paper_trajectory(path: Path, settings: Settings) -> ImportedTrajectory:
    """Import one of the paper's ``.mat`` trajectories and record what it is.

    The file's missing limits are the ``[trajectory]`` ones of ``settings``; cond(W_b)
    is evaluated with the ``[model]``'s base regressor on ``[trajectory] grid_dt``
    and on the grid the paper's authors used (``paper_check_dt`` of the file, else
    :data:`PAPER_CHECK_DT`); the provenance records both, the base-column choice and
    this tool's version.
    """
    from ursafe import __version__
    from ursafe.trajectory.fileformat import import_mat

    sec = settings.trajectory
    traj = import_mat(path, default_limits=Limits.from_section(sec, where="[trajectory]"))
    regressor, info = base_model_from_config(settings.model)
    dt = sec.grid_dt
    cond = condition_number(regressor, traj, dt)
    prov = dict(traj.meta.get("provenance") or {})
    dt_paper = prov.get("paper_check_dt") or PAPER_CHECK_DT
    t_paper = np.arange(0.0, traj.period + 1e-9, dt_paper)
    prov["cond_paper_grid"] = condition_number(regressor, traj, t=t_paper)
    prov["base_model"] = info
    prov.update({"tool": "ursafe", "version": __version__})
    lim = traj.meta.get("limits")
    meta: dict[str, Any] = {"cond": cond, "cond_grid_dt": dt, "provenance": prov}
    rep = None
    if lim is not None:
        rep = check_trajectory(traj, lim)
        meta["check"] = rep.to_dict()
    return ImportedTrajectory(
        traj.with_meta(**meta), cond, dt, prov["cond_paper_grid"], dt_paper, rep
    )


# --------------------------------------------------------------------------- simulation


def load_reference(path: Path) -> tuple[Callable[..., Any], float | None]:
    """A trajectory file as ``reference(t) -> (q, qd, qdd)`` and its period (None: none)."""
    from ursafe.trajectory.fileformat import load_trajectory

    if not path.exists():
        raise InputError(f"{path}: trajectory file not found")
    traj = load_trajectory(path)
    period = getattr(traj, "period", None)
    return traj.evaluate, (float(period) if period is not None else None)
