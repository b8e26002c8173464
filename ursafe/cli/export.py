"""CLI: `ursafe export-urdf`, the identified model written back into its robot's URDF."""

from __future__ import annotations

from pathlib import Path

import click

from ursafe.cli.common import emit_json, handle_errors, progress
from ursafe.cli.options import json_flag, output_option

EXISTING = click.Path(exists=True, dir_okay=False, path_type=Path)


@click.command("export-urdf")
@click.argument("model", type=EXISTING)
@output_option("The URDF to write.")
@click.option(
    "--urdf",
    type=EXISTING,
    default=None,
    help="URDF to write into (default: the model's own, 'urdf' of model.json).",
)
@json_flag("Print what was written as JSON.")
@handle_errors
def export_urdf_cmd(model: Path, output: Path, urdf: Path | None, as_json: bool) -> None:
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

    res = export_urdf(model, output, urdf)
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


COMMANDS = [export_urdf_cmd]
