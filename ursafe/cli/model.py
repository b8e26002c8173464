"""CLI: the model stage (`ursafe regressor`, `ursafe base`, `ursafe model`)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import click

from ursafe.cli.common import emit_json, handle_errors, load_cli_settings, progress
from ursafe.cli.options import FILE, config_option, json_option, output_option, report

_URDF = click.option(
    "--urdf",
    type=FILE,
    default=None,
    help="Robot URDF (default: the --robot's, configs/ur10e.urdf).",
)
_TIP = click.option(
    "--tip",
    default=None,
    metavar="LINK",
    help="The link the chain ends at (default: the end of the only chain of moving joints).",
)


F = TypeVar("F", bound=Callable[..., Any])


def URDF_OPT(func: F) -> F:  # noqa: N802 - a decorator constant like the other modules' options
    """--urdf and --tip (``--robot`` comes with ``-c``): the robot of the model commands."""
    return _URDF(_TIP(func))


CONFIG_OPT = config_option("sections [model]")


def _urdf(urdf: Path | None, config: Path | None) -> Path:
    """``--urdf``, else ``--robot``'s URDF, else the config's ``[model] urdf`` (one resolver)."""
    if urdf is not None:
        return urdf
    from ursafe.config import urdf_path

    return urdf_path(load_cli_settings(config))


@click.command("regressor")
@URDF_OPT
@output_option(
    "Where to write the generated module (default: ursafe/model/_generated_<robot>.py).",
    required=False,
)
@CONFIG_OPT
@json_option("what was written")
@handle_errors
def regressor_cmd(
    urdf: Path | None, tip: str | None, output: Path | None, config: Path | None, as_json: bool
) -> None:
    """Derive Y(q, qd, qdd), M, C^T qd, g symbolically and regenerate the NumPy module."""
    import time

    from ursafe.io import write_text
    from ursafe.model.generate import generate_module_source, generated_path
    from ursafe.model.urdf import load_urdf

    path = _urdf(urdf, config)
    chain = load_urdf(path, tip=tip)
    progress(f"deriving the model of {chain.name!r} ({chain.n} joints) from {path} ...")
    t0 = time.perf_counter()
    src = generate_module_source(path, tip=tip)
    out = output or generated_path(chain.name)
    write_text(out, src)
    wall = time.perf_counter() - t0
    report(
        as_json,
        {"output": out, "robot": chain.name, "lines": src.count("\n"), "seconds": wall},
        f"wrote {out} ({src.count(chr(10))} lines) in {wall:.1f} s",
    )


@click.command("base")
@URDF_OPT
@click.option(
    "--seed",
    type=int,
    default=None,
    help="Seed of the random samples (default: [model] base_seed, 0).",
)
@click.option(
    "--samples",
    type=int,
    default=None,
    help="Random samples stacked (default: [model] base_samples, 50).",
)
@output_option(
    "Write the base parameters (chosen columns and beta matrix) to this JSON file.",
    required=False,
)
@CONFIG_OPT
@json_option("the base parameters")
@handle_errors
def base_cmd(
    urdf: Path | None,
    tip: str | None,
    seed: int | None,
    samples: int | None,
    output: Path | None,
    config: Path | None,
    as_json: bool,
) -> None:
    """Compute the base parameters (QR with pivoting) and print each as a combination."""
    from ursafe.io import write_json
    from ursafe.model import load_robot
    from ursafe.model.base import base_sampling

    seed, samples = base_sampling(load_cli_settings(config), seed, samples)
    robot = load_robot(_urdf(urdf, config), tip=tip)
    base = robot.base(seed=seed, n_samples=samples)
    if output:
        write_json(output, base.to_dict())
    if as_json:
        emit_json(
            {
                "n_base": base.n_base,
                "n_base_rigid": base.n_base_rigid,
                "seed": seed,
                "samples": samples,
                "names": list(base.names),
                "output": output,
            }
        )
        return
    click.echo(
        f"{base.n_base} base parameters: {base.n_base_rigid} rigid-body + rotor inertia,"
        f" {base.n_base - base.n_base_rigid} friction (seed {seed}, {samples} samples)"
    )
    for k, name in enumerate(base.names):
        click.echo(f"  pi_b[{k:2d}] = {name}")
    if output:
        click.echo(f"wrote {output}")


@click.command("model")
@URDF_OPT
@CONFIG_OPT
@json_option("the report")
@handle_errors
def model_cmd(urdf: Path | None, tip: str | None, config: Path | None, as_json: bool) -> None:
    """Load the robot model and print a short report (joints, masses, base parameters)."""
    from ursafe.model import load_robot
    from ursafe.model.base import base_sampling

    seed, samples = base_sampling(load_cli_settings(config))
    robot = load_robot(_urdf(urdf, config), tip=tip)
    base = robot.base(seed, samples)
    if as_json:
        emit_json(
            {
                "robot": robot.chain.name,
                "urdf": str(robot.chain.source),
                "urdf_sha256": robot.chain.sha256,
                "joints": [
                    {
                        "name": j.name,
                        "mass": inert.mass,
                        "lower": j.lower,
                        "upper": j.upper,
                        "velocity": j.velocity,
                        "effort": j.effort,
                    }
                    for j, inert in zip(robot.chain.joints, robot.chain.inertials, strict=True)
                ],
                "regressor_shape": [robot.n, robot.n_params],
                "n_base": base.n_base,
                "n_base_rigid": base.n_base_rigid,
            }
        )
        return
    click.echo(f"robot {robot.chain.name!r} from {robot.chain.source}")
    click.echo(f"  URDF sha256 {robot.chain.sha256[:16]}..., generated model {robot.gen.__name__}")
    for j, inert in zip(robot.chain.joints, robot.chain.inertials, strict=True):
        click.echo(
            f"  {j.name:20s} mass {inert.mass:7.3f} kg  limits [{j.lower:+.3f}, {j.upper:+.3f}] rad"
            f"  {j.velocity:.3f} rad/s  {j.effort:.0f} N*m"
        )
    click.echo(
        f"  regressor {robot.n} x {robot.n_params}; {base.n_base} base parameters"
        f" ({base.n_base_rigid} rigid + rotor, {base.n_base - base.n_base_rigid} friction)"
    )


COMMANDS: list[click.Command] = [regressor_cmd, base_cmd, model_cmd]
