"""CLI: the model stage (`ursafe regressor`, `ursafe base`, `ursafe model`)."""

from __future__ import annotations

from pathlib import Path

import click

from ursafe.cli.common import handle_errors, load_cli_config, progress, robot_option

_URDF = click.option(
    "--urdf",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Robot URDF (default: the --robot's, configs/ur10e.urdf).",
)
_TIP = click.option(
    "--tip",
    default=None,
    metavar="LINK",
    help="The link the chain ends at (default: the end of the only chain of moving joints).",
)


def URDF_OPT(func):  # noqa: N802 - a decorator constant like the other modules' options
    """--urdf, --robot and --tip: the robot of the model commands."""
    return _URDF(_TIP(robot_option(func)))


def _robot_urdf(urdf: Path | None) -> Path:
    """--urdf, else --robot's URDF, else the default (the same resolver as -c configs)."""
    from ursafe.config import urdf_path

    if urdf is not None:
        return urdf
    return urdf_path(load_cli_config(None))


@click.command("regressor")
@URDF_OPT
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Where to write the generated module (default: ursafe/model/_generated_<robot>.py).",
)
@handle_errors
def regressor_cmd(urdf: Path | None, tip: str | None, output: Path | None) -> None:
    """Derive Y(q, qd, qdd), M, C^T qd, g symbolically and regenerate the NumPy module."""
    import time

    from ursafe.io import write_text
    from ursafe.model.generate import generate_module_source, generated_path
    from ursafe.model.urdf import load_urdf

    path = _robot_urdf(urdf)
    chain = load_urdf(path, tip=tip)
    progress(f"deriving the model of {chain.name!r} ({chain.n} joints) from {path} ...")
    t0 = time.perf_counter()
    src = generate_module_source(path, tip=tip)
    out = output or generated_path(chain.name)
    write_text(out, src)
    click.echo(f"wrote {out} ({src.count(chr(10))} lines) in {time.perf_counter() - t0:.1f} s")


@click.command("base")
@URDF_OPT
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the random samples.")
@click.option("--samples", type=int, default=50, show_default=True, help="Random samples stacked.")
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), default=None)
@handle_errors
def base_cmd(
    urdf: Path | None, tip: str | None, seed: int, samples: int, output: Path | None
) -> None:
    """Compute the base parameters (QR with pivoting) and print each as a combination."""
    from ursafe.io import write_json
    from ursafe.model import load_robot

    robot = load_robot(_robot_urdf(urdf), tip=tip)
    base = robot.base(seed=seed, n_samples=samples)
    click.echo(
        f"{base.n_base} base parameters: {base.n_base_rigid} rigid-body + rotor inertia,"
        f" {base.n_base - base.n_base_rigid} friction (seed {seed}, {samples} samples)"
    )
    for k, name in enumerate(base.names):
        click.echo(f"  pi_b[{k:2d}] = {name}")
    if output:
        write_json(output, base.to_dict())
        click.echo(f"wrote {output}")


@click.command("model")
@URDF_OPT
@handle_errors
def model_cmd(urdf: Path | None, tip: str | None) -> None:
    """Load the robot model and print a short report (joints, masses, base parameters)."""
    from ursafe.model import load_robot

    robot = load_robot(_robot_urdf(urdf), tip=tip)
    click.echo(f"robot {robot.chain.name!r} from {robot.chain.source}")
    click.echo(f"  URDF sha256 {robot.chain.sha256[:16]}..., generated model {robot.gen.__name__}")
    for j, inert in zip(robot.chain.joints, robot.chain.inertials, strict=True):
        click.echo(
            f"  {j.name:20s} mass {inert.mass:7.3f} kg  limits [{j.lower:+.3f}, {j.upper:+.3f}] rad"
            f"  {j.velocity:.3f} rad/s  {j.effort:.0f} N*m"
        )
    base = robot.base()
    click.echo(
        f"  regressor {robot.n} x {robot.n_params}; {base.n_base} base parameters"
        f" ({base.n_base_rigid} rigid + rotor, {base.n_base - base.n_base_rigid} friction)"
    )


COMMANDS = [regressor_cmd, base_cmd, model_cmd]
