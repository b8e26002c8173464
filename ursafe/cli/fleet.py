"""CLI commands for fleets (thin layer over :mod:`ursafe.fleet` and
:mod:`ursafe.workflows.fleet_sim`).

``ursafe fleet MANIFEST -o OUTDIR [--scheduler ADDRESS | --workers N | --serial]``
replays every log of a fleet manifest through ``detect`` on a Dask cluster;
``ursafe simulate-fleet N -o DIR`` writes a synthetic fleet (logs, models,
thresholds and ``manifest.toml``) to try it on. docs/fleet.md.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import click

from ursafe.cli.common import handle_errors, load_cli_settings, progress
from ursafe.cli.options import (
    BUILTIN_DEFAULT,
    FILE,
    cli_robot,
    config_option,
    friction_eps_option,
    json_flag,
    observer_labels_option,
    output_option,
    rate_option,
    seconds_option,
)

#: the sections of the fleet commands' config
_SECTIONS = "[fleet], [detection], [simulate_fleet], [simulation], [thresholds]"


def _check_fleet_robot(manifest: Any) -> None:
    """``fleet --robot ARM``: every robot of the manifest (whose entries name no arm) is
    of that arm; a model.json of another arm is an error of the manifest (exit 4,
    nothing replayed). A model that cannot be read fails its own logs in the replay."""
    arm = cli_robot()
    if arm is None:
        return
    from ursafe.errors import InputError, UrsafeError
    from ursafe.estimation.model_file import load_model

    for r in manifest.robots:
        try:
            kind = load_model(r.model).robot_type
        except (UrsafeError, OSError, ValueError, KeyError):
            continue
        if kind.lower() != arm:
            raise InputError(
                f"{manifest.path}: robot {r.name!r}: its model {r.model} is of a {kind!r}, "
                f"not of a {arm!r} (--robot {arm})"
            )


def _address(_ctx: click.Context, _param: click.Parameter, value: str | None) -> str | None:
    if value is None:
        return None
    from ursafe.errors import UrsafeError
    from ursafe.fleet.execute import check_address

    try:
        return check_address(value)
    except UrsafeError as exc:
        raise click.BadParameter(str(exc)) from None


@click.command("fleet")
@click.argument("manifest", metavar="MANIFEST", type=FILE)
@output_option(
    "Output folder: events table, logs.csv, failures.json, summary.json, report.md, fleet.png.",
    folder=True,
    name="outdir",
)
@click.option(
    "--scheduler",
    default=None,
    metavar="ADDRESS",
    callback=_address,
    help="A running Dask scheduler, e.g. tcp://10.0.0.5:8786 (default: a local cluster).",
)
@click.option(
    "--workers",
    type=click.IntRange(min=0),
    default=None,
    help="Local cluster worker processes, one thread each (default [fleet] workers; "
    "0 = one per usable core).",
)
@click.option("--serial", is_flag=True, help="Replay in this process, without Dask.")
@click.option(
    "--group-size",
    type=click.IntRange(min=0),
    default=None,
    help="Logs of one robot per task (default [fleet] group_size; 0 = about four tasks per "
    "worker).",
)
@seconds_option(
    "--connect-timeout",
    "Seconds to wait for --scheduler to answer (default [fleet] connect_timeout).",
    positive=True,
)
@click.option(
    "--format",
    "fmt",
    type=click.Choice(["csv", "parquet"]),
    default=None,
    help="Events table format (parquet needs pyarrow, the extra 'tables'). Default [fleet].",
)
@observer_labels_option(
    "Detector of the thresholds files to run (repeatable). Default: all of them."
)
@friction_eps_option(
    "Smooth the Coulomb sign as tanh(qd/eps) (0 = sign). Default: each thresholds file's.",
    nonnegative=True,
)
@click.option(
    "--plot",
    "plot_path",
    type=FILE,
    default=None,
    metavar="FILE.png",
    help="Write the events per robot per hour and per joint here (default OUTDIR/fleet.png).",
)
@json_flag("Print the summary as JSON on stdout.")
@config_option(
    _SECTIONS,
    over=BUILTIN_DEFAULT,
    name="config_path",
    robot_help="The arm of every robot of the manifest (its entries name none): each "
    "model.json must be of it (else exit 4, nothing replayed), and that arm's config "
    "defaults apply, as in detect. Default: no check, the config's [model] robot "
    "(ur10e) for the defaults.",
)
@handle_errors
def fleet_cmd(
    manifest: Path,
    outdir: Path,
    scheduler: str | None,
    workers: int | None,
    serial: bool,
    group_size: int | None,
    connect_timeout: float | None,
    fmt: str | None,
    observers: tuple[str, ...],
    friction_eps: float | None,
    plot_path: Path | None,
    as_json: bool,
    config_path: Path | None,
) -> None:
    """Replay a fleet's logs through `ursafe detect`, on a Dask cluster.

    MANIFEST (TOML or CSV) lists per robot its model.json, thresholds file and logs
    (files or globs; HDF5, UR CSV, RTDE CSV). Each log gives the events of `ursafe
    detect` on it; a log that fails is recorded with its error and the others go on.
    Exit code: the most severe over the fleet (0 clear, 1 a collision, 3 a log not
    evaluated, 4 a bad log or input, 5 internal).
    """
    from ursafe.fleet.manifest import read_manifest
    from ursafe.fleet.replay import DetectOptions
    from ursafe.fleet.workflow import FleetSettings, check_outputs, run_fleet, write_fleet

    if scheduler and serial:
        raise click.UsageError("--scheduler and --serial exclude each other")
    if scheduler and workers is not None:
        raise click.UsageError("--workers applies to the local cluster, not to --scheduler")
    config = load_cli_settings(config_path)
    settings = FleetSettings.from_config(
        config.fleet,
        workers=workers,
        scheduler=scheduler,
        serial=serial or None,
        group_size=group_size,
        connect_timeout=connect_timeout,
        format=fmt,
    )
    options = DetectOptions.from_config(config, labels=observers or None, friction_eps=friction_eps)
    m = read_manifest(manifest)
    _check_fleet_robot(m)
    check_outputs(m, outdir, settings.format, plot_path)
    result = run_fleet(m, settings, options, progress)
    s = write_fleet(result, outdir, settings.format, plot_path)
    for lr in result.failures:
        progress(f"failed: {lr.log} ({lr.robot}): {lr.error}")
    progress(f"wrote {outdir}")
    if as_json:
        click.echo(json.dumps(s, indent=2, default=str))
    else:
        st = s["status"]
        click.echo(
            f"{s['n_logs']} log(s) of {s['n_robots']} robot(s) on {s['where']}: "
            f"{st['clear']} clear, {st['collision']} collision, {st['not evaluated']} not "
            f"evaluated, {st['failed']} failed; {s['n_events']} event(s)"
        )
        rate = s["robot_hours_per_minute"]
        click.echo(
            f"{s['robot_hours']:.3f} robot-hours replayed in {s['replay_s']:.1f} s"
            + (f" ({rate:.3f} robot-hours per minute)" if rate is not None else "")
            + f"; cluster start and warm-up {s['setup_s']:.1f} s, wall {s['wall_s']:.1f} s"
        )
        for name, d in s["robots"].items():
            click.echo(
                f"  {name}: {d['logs']} log(s), {d['events']} event(s), {d['failed']} failed"
            )
    if result.exit_code:
        sys.exit(result.exit_code)


@click.command("simulate-fleet")
@click.argument("robots", metavar="N", type=click.IntRange(min=1))
@output_option(
    "Output folder (manifest.toml, schedule.json, one folder per arm).", folder=True, name="outdir"
)
@click.option("--logs-per-robot", type=click.IntRange(min=1), default=None, help="Logs per arm.")
@seconds_option("--duration", "Length of each log.", positive=True)
@seconds_option(
    "--free-duration", "Length of each arm's collision-free run (its thresholds).", positive=True
)
@click.option(
    "--collisions-per-log",
    type=click.FloatRange(min=0),
    default=None,
    help="Mean number of contacts per log (Poisson).",
)
@rate_option("Logging rate (default [simulation] log_rate).")
@click.option("--start", default=None, metavar="ISO8601", help="Time of every arm's first log.")
@click.option("--seed", type=click.IntRange(min=0), default=None, help="Seed of everything.")
@json_flag("Print what was written as JSON.")
@config_option(_SECTIONS, over=BUILTIN_DEFAULT, name="config_path", robot=False)
@handle_errors
def simulate_fleet_cmd(
    robots: int,
    outdir: Path,
    logs_per_robot: int | None,
    duration: float | None,
    free_duration: float | None,
    collisions_per_log: float | None,
    rate: float | None,
    start: str | None,
    seed: int | None,
    as_json: bool,
    config_path: Path | None,
) -> None:
    """A synthetic fleet of N simulated UR10e arms, to try `ursafe fleet` on.

    Each arm has perturbed truth parameters, its own model.json (with an
    identification error), thresholds from a collision-free run and logs with a
    seeded collision schedule of its own; DIR/manifest.toml lists them, so
    `ursafe fleet DIR/manifest.toml -o OUT` runs at once. Settings: [simulate_fleet].
    The arms are UR10e arms (the fleet simulation has the UR10e's model only), so there
    is no --robot.
    """
    from ursafe.workflows.fleet_sim import FleetSimSettings, simulate_fleet

    config = load_cli_settings(config_path)
    settings = FleetSimSettings.from_config(
        config.simulate_fleet,
        robots=robots,
        logs_per_robot=logs_per_robot,
        duration=duration,
        free_duration=free_duration,
        collisions_per_log=collisions_per_log,
        log_rate=rate,
        start=start,
        seed=seed,
    )
    fleet = simulate_fleet(settings, outdir, config, progress)
    n_contacts = sum(len(v["collisions"]) for v in fleet.schedule["logs"].values())
    progress(f"wrote {fleet.manifest}")
    if as_json:
        click.echo(
            json.dumps(
                {
                    "manifest": str(fleet.manifest),
                    "robots": fleet.robots,
                    "n_logs": fleet.n_logs,
                    "n_contacts": n_contacts,
                },
                indent=2,
            )
        )
    else:
        click.echo(
            f"{settings.robots} arm(s), {fleet.n_logs} log(s) of {settings.duration:g} s, "
            f"{n_contacts} contact(s): {fleet.manifest}"
        )


COMMANDS: list[click.Command] = [fleet_cmd, simulate_fleet_cmd]
