"""CLI: the end-to-end pipelines (`ursafe identify`, `ursafe run`)."""

from __future__ import annotations

from pathlib import Path

import click

from ursafe.cli.common import handle_errors, progress

CONFIG = click.option(
    "-c",
    "--config",
    type=click.Path(dir_okay=False, exists=True, path_type=Path),
    default=None,
    help="TOML config merged over configs/ur10e.toml.",
)


@click.command("identify")
@CONFIG
@click.option(
    "-o",
    "--output",
    "outdir",
    type=click.Path(file_okay=False, path_type=Path),
    default=Path("out/identify"),
    show_default=True,
    help="Output folder.",
)
@handle_errors
def identify_cmd(config: Path | None, outdir: Path) -> None:
    """Run the seven identification steps end to end (simulated UR10e by default)."""
    from ursafe.config import load_config
    from ursafe.pipeline import run_identify

    res = run_identify(load_config(config), outdir, progress)
    click.echo(f"model: {res.model_path}")
    for m, r in res.rms.items():
        click.echo(f"validation RMS ({m}): " + " ".join(f"{v:.3f}" for v in r) + " N*m")
    click.echo(f"report: {outdir / 'report.md'}")


COMMANDS = [identify_cmd]
