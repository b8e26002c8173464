"""CLI commands for the experiment stage (thin layer over :mod:`ursafe.experiment`).

``ursafe import LOG.csv -o run.h5`` converts a real UR10e CSV log (or a ROS 2 bag);
``ursafe simulate TRAJECTORY -o run.h5`` runs a simulated UR10e experiment.
Both write an ``ursafe-log/1`` file atomically.
"""

from __future__ import annotations

import time
from pathlib import Path

import click

from ursafe.cli.common import handle_errors, load_cli_settings, progress
from ursafe.cli.options import (
    FILE,
    config_option,
    json_option,
    output_option,
    payload_mass_option,
    rate_option,
    report,
    robot_option,
)
from ursafe.errors import InputError
from ursafe.settings.choices import ROS_EFFORTS

#: -o of the commands writing a log
LOG_OUT = output_option("Output ursafe-log/1 HDF5 file.")


@click.command("import")
@click.argument("csv_path", metavar="LOG.csv|BAG", type=click.Path(dir_okay=True, path_type=Path))
@LOG_OUT
@payload_mass_option("Payload on the flange during the run [kg].")
@click.option(
    "--effort",
    type=click.Choice(ROS_EFFORTS),
    default=None,
    help="ROS 2 bags: what JointState.effort holds (default [ros] effort: current, in A).",
)
@click.option("--topic", default=None, help="ROS 2 bags: the JointState topic ([ros]).")
@click.option(
    "--drive-gains",
    "gains_path",
    type=FILE,
    default=None,
    help="ROS 2 bags with --effort torque: drive gains JSON (or model.json), current = tau/K.",
)
@json_option("the import report")
@click.option(
    "--rows",
    default=None,
    metavar="FIRST,LAST",
    help="Keep only these lines of the file (1-based, inclusive; samples for an RTDE CSV):"
    " the row windows of [identify.rows], so the step-by-step route matches `ursafe identify`.",
)
@config_option("sections [import.limits], [ros]")
@handle_errors
def import_cmd(
    csv_path: Path,
    output: Path,
    payload_mass: float,
    effort: str | None,
    topic: str | None,
    gains_path: Path | None,
    as_json: bool,
    rows: str | None,
    config: Path | None,
) -> None:
    """Import a real UR10e CSV log (headerless 31/25/19 columns or RTDE with header),
    or a ROS 2 bag of UR's ROS 2 driver (folder, .db3 or .mcap: /joint_states).

    Bad rows (blank, wrong field count, unparseable, non-finite or implausible
    values beyond [import.limits], truncated last line, non-increasing time) are
    skipped and reported. Time stays in the robot's controller time base (bags: the
    header stamps). Bag joints are reordered by name into the robot's order ([ros]
    joint_names).
    """
    from ursafe.experiment.log import write_log
    from ursafe.experiment.recording import import_recording

    log, rep = import_recording(
        csv_path,
        load_cli_settings(config),
        payload_mass,
        effort=effort,
        topic=topic,
        drive_gains_path=gains_path,
    )
    n_imported = log.n_samples
    if rows is not None:
        from ursafe.experiment.rows import parse_rows, row_window

        log = row_window(log, csv_path, parse_rows(rows), "--rows")
    write_log(output, log)
    doc = {**rep.to_dict(), "output": str(output)}
    lines = list(rep.lines())
    if rows is not None:
        doc["rows"] = rows
        doc["kept_in_rows"] = log.n_samples
        lines.append(f"rows {rows}: {log.n_samples} of the {n_imported} samples kept")
    report(as_json, doc, [*lines, f"wrote {output} ({log.n_samples} samples)"])


@click.command("simulate")
@click.argument("trajectory", type=FILE)
@LOG_OUT
@payload_mass_option(
    "Payload on the flange [kg]; its geometry: payload_com, payload_radius in [simulation]."
)
@rate_option("Logging rate [Hz] (default 500).")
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
@robot_option
@config_option("section [simulation]", robot=False)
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
    from ursafe.experiment.collisions import parse_collision
    from ursafe.experiment.log import write_log
    from ursafe.experiment.simulate import SimulationSettings, simulate
    from ursafe.model import load_robot_config
    from ursafe.trajectory.design import load_reference

    specs = [parse_collision(s) for s in collisions]
    cfg = load_cli_settings(config)
    settings = SimulationSettings.from_config(cfg.simulation)
    overrides = {"log_rate": rate, "seed": seed, "noise_free": True if noise_free else None}
    settings = settings.replace(**{k: v for k, v in overrides.items() if v is not None})
    reference, period = load_reference(trajectory)
    T = duration if duration is not None else period
    if T is None:
        raise InputError(f"{trajectory}: trajectory has no period; give --duration")
    start = time.perf_counter()
    log = simulate(
        reference,
        T,
        robot=load_robot_config(cfg),
        settings=settings,
        payload_mass=payload_mass,
        collisions=specs,
        progress=progress,
        source=f"simulated from {trajectory.name}",
    )
    write_log(output, log)
    wall = time.perf_counter() - start
    report(
        as_json,
        {
            "output": output,
            "samples": log.n_samples,
            "duration": log.duration,
            "wall_seconds": wall,
            "collisions": [c.spec() for c in specs],
            "seed": settings.seed,
        },
        f"wrote {output}: {log.n_samples} samples, {log.duration:.2f} s simulated "
        f"in {wall:.1f} s; {len(specs)} collision(s)",
    )


COMMANDS: list[click.Command] = [import_cmd, simulate_cmd]
