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


@click.command("run")
@CONFIG
@click.option(
    "-o",
    "--output",
    "outdir",
    type=click.Path(file_okay=False, path_type=Path),
    default=Path("out/run"),
    show_default=True,
    help="Output folder.",
)
@handle_errors
def run_cmd(config: Path | None, outdir: Path) -> None:
    """The whole road: identify, fit thresholds, detect simulated collisions (make run)."""
    from ursafe.config import load_config
    from ursafe.pipeline import run_all

    ident, det = run_all(load_config(config), outdir, progress)
    for m, r in ident.rms.items():
        click.echo(f"validation RMS ({m}): " + " ".join(f"{v:.3f}" for v in r) + " N*m")
    click.echo(f"{'run':24s} {'detector':14s} detected missed FP  delay (ms)")
    for r in det.summary:
        click.echo(
            f"{r['run']:24s} {r['detector']:14s} {r['detected']:>4d}/{r['collisions']:<3d}"
            f" {r['missed']:>5d} {r['false_positives']:>3d}  "
            + (", ".join(f"{d:.0f}" for d in r["delay_ms"]) or "-")
        )
    free = det.reports.get("free-check", {})
    click.echo(f"collision-free check run: {len(free.get('combined', []))} false positive(s)")
    click.echo(f"report: {outdir / 'report.md'}")


COMMANDS = [identify_cmd, run_cmd]
