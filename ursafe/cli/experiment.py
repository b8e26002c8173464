"""CLI commands for the experiment stage (thin layer over :mod:`ursafe.experiment`).

``ursafe import LOG.csv -o run.h5`` converts a real UR10e CSV log;
``ursafe simulate TRAJECTORY -o run.h5`` runs a simulated UR10e experiment.
Both write an ``ursafe-log/1`` file atomically.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import click

from ursafe.cli.common import config_option, emit_json, handle_errors, json_option, progress
from ursafe.errors import InputError


@click.command("import")
@click.argument("csv_path", metavar="LOG.csv", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "-o",
    "--output",
    required=True,
    type=click.Path(dir_okay=False, path_type=Path),
    help="Output ursafe-log/1 HDF5 file.",
)
@click.option(
    "--payload-mass",
    type=float,
    default=0.0,
    show_default=True,
    metavar="KG",
    help="Payload on the flange during the run [kg].",
)
@click.option("--json", "as_json", is_flag=True, help="Print the import report as JSON.")
@click.option(
    "--rows",
    default=None,
    metavar="FIRST,LAST",
    help="Keep only these lines of the file (1-based, inclusive; samples for an RTDE CSV):"
    " the row windows of [identify.rows], so the step-by-step route matches `ursafe identify`.",
)
@config_option("[import.limits]")
@handle_errors
def import_cmd(
    csv_path: Path,
    output: Path,
    payload_mass: float,
    as_json: bool,
    rows: str | None,
    config: Path | None,
) -> None:
    """Import a real UR10e CSV log (headerless 31/25/19 columns or RTDE with header).

    Bad rows (blank, wrong field count, unparseable, non-finite or implausible
    values beyond [import.limits], truncated last line, non-increasing time) are
    skipped and reported. Time stays in the robot's controller time base.
    """
    from ursafe.config import load_config
    from ursafe.experiment.importers import import_csv
    from ursafe.experiment.log import write_log

    limits = load_config(config).get("import", {}).get("limits", {})
    log, report = import_csv(csv_path, payload_mass=payload_mass, limits=limits)
    n_imported = log.n_samples
    if rows is not None:
        from ursafe.experiment.rows import parse_rows, row_window

        log = row_window(log, csv_path, parse_rows(rows), "--rows")
    write_log(output, log)
    if as_json:
        doc = {**report.to_dict(), "output": str(output)}
        if rows is not None:
            doc["rows"] = rows
            doc["kept_in_rows"] = log.n_samples
        emit_json(doc)
    else:
        for line in report.lines():
            click.echo(line)
        if rows is not None:
            click.echo(f"rows {rows}: {log.n_samples} of the {n_imported} samples kept")
        click.echo(f"wrote {output} ({log.n_samples} samples)")


@click.command("simulate")
@click.argument("trajectory", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "-o",
    "--output",
    required=True,
    type=click.Path(dir_okay=False, path_type=Path),
    help="Output ursafe-log/1 HDF5 file.",
)
@click.option(
    "--payload-mass",
    type=float,
    default=0.0,
    show_default=True,
    metavar="KG",
    help="Payload on the flange [kg]; its geometry: payload_com, payload_radius in [simulation].",
)
@click.option(
    "--rate",
    type=click.FloatRange(min=0.0, min_open=True),
    default=None,
    metavar="HZ",
    help="Logging rate [Hz] (default 500).",
)
@click.option("--seed", type=int, default=None, metavar="S", help="Seed of the sensor noise.")
@click.option(
    "--duration",
    type=float,
    default=None,
    metavar="S",
    help="Simulated time [s] (default: one trajectory period).",
)
@click.option(
    "--collision",
    "collisions",
    multiple=True,
    metavar="SPEC",
    help="External force, e.g. 'hard:t=12,link=4,force=80' or "
    "'soft:t=20,link=6,force=40,duration=1.5,dir=0,0,-1' (repeatable; docs/simulation.md).",
)
@click.option("--noise-free", is_flag=True, help="No sensor noise, quantisation or jitter.")
@click.option(
    "-c",
    "--config",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="TOML config merged over configs/ur10e.toml (section [simulation]).",
)
@json_option("the run's summary")
@handle_errors
def simulate_cmd(
    trajectory: Path,
    output: Path,
    payload_mass: float,
    rate: float | None,
    seed: int | None,
    duration: float | None,
    collisions: tuple[str, ...],
    noise_free: bool,
    config: Path | None,
    as_json: bool,
) -> None:
    """Simulate the UR10e tracking TRAJECTORY (trajectory JSON or .mat) in closed loop.

    The plant is the truth robot of the config's [simulation] section (URDF
    parameters plus rotor inertia, friction and drive gains); the controller
    uses the nominal (URDF) model. Logged with encoder quantisation, velocity
    and current noise at --rate; collisions add ground truth tau_ext and labels.
    """
    from ursafe.config import load_config
    from ursafe.experiment.collisions import parse_collision
    from ursafe.experiment.log import write_log
    from ursafe.experiment.simulate import SimulationSettings, simulate

    specs = [parse_collision(s) for s in collisions]
    cfg = load_config(config)
    settings = SimulationSettings.from_config(cfg.get("simulation", {}))
    overrides: dict[str, object] = {}
    if rate is not None:
        overrides["log_rate"] = rate
    if seed is not None:
        overrides["seed"] = seed
    if noise_free:
        overrides["noise_free"] = True
    settings = settings.replace(**overrides)
    ref = _load_reference(trajectory)
    T = duration if duration is not None else ref[1]
    if T is None:
        raise InputError(f"{trajectory}: trajectory has no period; give --duration")
    start = time.perf_counter()
    from ursafe.config import urdf_path
    from ursafe.model import load_robot

    log = simulate(
        ref[0],
        T,
        robot=load_robot(urdf_path(cfg)),
        settings=settings,
        payload_mass=payload_mass,
        collisions=specs,
        progress=progress,
        source=f"simulated from {trajectory.name}",
    )
    write_log(output, log)
    wall = time.perf_counter() - start
    if as_json:
        emit_json(
            {
                "output": output,
                "samples": log.n_samples,
                "duration": log.duration,
                "wall_seconds": wall,
                "collisions": [c.spec() for c in specs],
                "seed": settings.seed,
            }
        )
        return
    click.echo(
        f"wrote {output}: {log.n_samples} samples, {log.duration:.2f} s simulated "
        f"in {wall:.1f} s; {len(specs)} collision(s)"
    )


def _load_reference(path: Path) -> tuple[Callable[..., Any], float | None]:
    """Adapt a trajectory file to ``reference(t) -> (q, qd, qdd)`` and its period."""
    try:
        from ursafe.trajectory import load_trajectory
    except ImportError:
        try:
            from ursafe.trajectory.fileformat import load_trajectory
        except ImportError as exc:  # the trajectory stage is not available
            raise InputError(f"cannot read trajectory files: {exc}") from None
    if not path.exists():
        raise InputError(f"{path}: trajectory file not found")
    traj = load_trajectory(path)
    period = getattr(traj, "period", None)
    return traj.evaluate, (float(period) if period is not None else None)


COMMANDS: list[click.Command] = [import_cmd, simulate_cmd]
