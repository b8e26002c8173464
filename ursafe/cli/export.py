"""CLI: `ursafe export-urdf`, the identified model written back into its robot's URDF."""

from __future__ import annotations

from pathlib import Path

import click

from ursafe.cli.common import emit_json, handle_errors, load_cli_settings, progress
from ursafe.cli.options import cli_robot, config_option, json_flag, output_option
from ursafe.errors import InputError

EXISTING = click.Path(exists=True, dir_okay=False, path_type=Path)


def _target_urdf(model: Path, urdf: Path | None, config: Path | None) -> Path | None:
    """The URDF to write into: ``--urdf``; else ``--robot``'s; else the one the ``-c``
    file names (its ``[model] urdf``, or its ``[model] robot``'s); else None (the
    model's own). A built-in arm's URDF is refused for a model of another arm."""
    arm = cli_robot()
    if urdf is not None and arm is not None:
        raise click.UsageError("--urdf and --robot both name the URDF to write into: give one")
    if config is None and arm is None:
        return urdf
    settings = load_cli_settings(config)  # checked like every -c file, even beside --urdf
    if urdf is not None:
        return urdf
    if arm is None and config is not None:
        from ursafe.io import read_toml

        named = read_toml(config).get("model", {})
        if not (named.get("urdf") or named.get("robot")):
            return None  # the file names no robot: the model's own URDF
    from ursafe.config import urdf_path
    from ursafe.estimation.model_file import load_model

    target = urdf_path(settings)
    name = settings.model.robot
    mf = load_model(model)
    if not settings.model.urdf and name != mf.robot_type.lower():
        who = f"--robot {arm}" if arm is not None else f"{config}: [model] robot = {name!r}"
        raise InputError(
            f"{who}: the model {mf.where} is of a {mf.robot_type!r}, not of a {name!r}; "
            "write it into its own robot's URDF"
        )
    return target


@click.command("export-urdf")
@click.argument("model", type=EXISTING)
@output_option("The URDF to write.")
@click.option(
    "--urdf",
    type=EXISTING,
    default=None,
    help="URDF to write into (default: --robot's, else the one the -c file names, else the "
    "model's own, 'urdf' of model.json).",
)
@json_flag("Print what was written as JSON.")
@config_option(
    "section [model]: the URDF written into when the file sets urdf or robot",
    robot_help="Write into this built-in arm's URDF (configs/ARM.urdf) instead of the "
    "model's own; the model must be of that arm. Not with --urdf.",
)
@handle_errors
def export_urdf_cmd(
    model: Path, output: Path, urdf: Path | None, as_json: bool, config: Path | None
) -> None:
    """Write a physically consistent model.json into its URDF (inertias, friction, drives).

    Per moving link the mass, centre of mass and inertia about the centre of mass
    (link frame); per joint <dynamics damping="fv" friction="fc"/> and a
    <transmission> with Drake's drake:rotor_inertia; rotor inertia, friction offset
    and drive gain in <ursafe_drive> elements (docs/robots.md). A plain URDF reader
    drops the rotor inertia: build Pinocchio with
    ursafe.estimation.export_urdf.load_pinocchio. The link frames of the model's URDF
    are kept. OLS/WLS models are refused.
    """
    from ursafe.estimation.export_urdf import export_urdf

    res = export_urdf(model, output, _target_urdf(model, urdf, config))
    for name in res.removed_inertials:
        progress(f"inertial of fixed link {name!r} dropped: it is part of its link's estimate")
    if as_json:
        emit_json(
            {
                "output": str(res.output),
                "source_urdf": str(res.source_urdf),
                "links": [
                    {
                        "link": li.link,
                        "mass": li.mass,
                        "com": li.com.tolist(),
                        "inertia_com": li.inertia_com.tolist(),
                    }
                    for li in res.links
                ],
                "removed_inertials": res.removed_inertials,
                "drives": res.drives,
            }
        )
        return
    click.echo(f"{'link':>16} {'mass (kg)':>10}  centre of mass (m)")
    for li in res.links:
        c = " ".join(f"{v:+.4f}" for v in li.com)
        click.echo(f"{li.link:>16} {li.mass:10.4f}  {c}")
    click.echo(f"wrote {res.output} (link frames of {res.source_urdf})")


COMMANDS: list[click.Command] = [export_urdf_cmd]
