"""CLI: the end-to-end pipelines (`ursafe identify`, `ursafe run`)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from ursafe.cli.common import (
    data_option,
    emit_json,
    handle_errors,
    json_option,
    load_cli_config,
    progress,
    resolve_data_dir,
    with_robot,
)
from ursafe.cli.options import Decorator

if TYPE_CHECKING:
    from ursafe.workflows.identify import IdentifyResult

CONFIG = click.option(
    "-c",
    "--config",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="TOML config merged over configs/ur10e.toml.",
)
CONFIG = with_robot(CONFIG)


def _output_option(default: str) -> Decorator:
    """``-o/--output`` folder option with a per-command default."""
    return click.option(
        "-o",
        "--output",
        "outdir",
        type=click.Path(file_okay=False, path_type=Path),
        default=Path(default),
        show_default=True,
        help="Output folder.",
    )


def _identify_doc(res: IdentifyResult, outdir: Path) -> dict[str, Any]:
    return {
        "model": res.model_path,
        "drive_gains": res.gains,
        "validation_rms": res.rms,
        "timings": res.timings,
        "report": outdir / "report.md",
    }


def _echo_rms(rms: Mapping[str, Sequence[float]]) -> None:
    for m, r in rms.items():
        click.echo(f"validation RMS ({m}): " + " ".join(f"{v:.3f}" for v in r) + " N*m")


@click.command("identify")
@CONFIG
@data_option()
@_output_option("out/identify")
@json_option("the model path, drive gains and validation RMS")
@handle_errors
def identify_cmd(config: Path | None, data: Path | None, outdir: Path, as_json: bool) -> None:
    """Run the seven identification steps end to end (simulated UR10e by default).

    With a config that names recorded logs (``[identify] source = "logs"``), relative
    log names are looked up in --data (or URSAFE_DATA, or the config's
    ``[identify] data_dir``, environment variables expanded).
    """
    from ursafe.settings import Settings
    from ursafe.workflows.identify import run_identify

    cfg = load_cli_config(config)
    data_dir = resolve_data_dir(data, Settings.from_config(cfg))
    res = run_identify(cfg, outdir, progress, data_dir=data_dir)
    if as_json:
        emit_json(_identify_doc(res, outdir))
        return
    click.echo(f"model: {res.model_path}")
    _echo_rms(res.rms)
    click.echo(f"report: {outdir / 'report.md'}")


@click.command("run")
@CONFIG
@data_option()
@_output_option("out/run")
@json_option("the identification summary and the detection table")
@handle_errors
def run_cmd(config: Path | None, data: Path | None, outdir: Path, as_json: bool) -> None:
    """The whole road: identify, fit thresholds, detect simulated collisions (make run)."""
    from ursafe.settings import Settings
    from ursafe.workflows.run import run_all

    cfg = load_cli_config(config)
    data_dir = resolve_data_dir(data, Settings.from_config(cfg))
    ident, det = run_all(cfg, outdir, progress, data_dir=data_dir)
    if as_json:
        free = det.reports.get("free-check", {})
        emit_json(
            {
                **_identify_doc(ident, outdir / "identify"),
                "thresholds": det.thresholds_path,
                "detection": det.summary,
                "free_check_false_positives": len(free.get("combined", [])),
                "report": outdir / "report.md",
            }
        )
        return
    _echo_rms(ident.rms)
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


@click.command("reproduce")
@CONFIG
@_output_option("out/reproduce")
@json_option("the report path and the detection tables")
@handle_errors
def reproduce_cmd(config: Path | None, outdir: Path, as_json: bool) -> None:
    """The paper's figures and tables on the simulated UR10e (make reproduce)."""
    from ursafe.workflows.reproduce import reproduce

    res = reproduce(load_cli_config(config), outdir, progress)
    if as_json:
        emit_json({"report": res.report, "tables": res.tables})
        return
    click.echo(f"report: {res.report}")


@click.command("reproduce-real")
@data_option(required=True)
@CONFIG
@_output_option("out/reproduce-real")
@json_option("the report path and the detection tables")
@handle_errors
def reproduce_real_cmd(data: Path, config: Path | None, outdir: Path, as_json: bool) -> None:
    """The paper's road on the real UR10e logs (make reproduce-real DATA=...)."""
    from ursafe.config import CONFIG_DIR
    from ursafe.settings import Settings
    from ursafe.workflows.reproduce_real import reproduce_real

    cfg = load_cli_config(config or CONFIG_DIR / "ur10e-real.toml")
    data_dir = resolve_data_dir(data, Settings.from_config(cfg))
    res = reproduce_real(cfg, outdir, progress, data_dir=data_dir)
    if as_json:
        emit_json({"report": res.report, "tables": res.tables})
        return
    click.echo(f"report: {res.report}")


COMMANDS: list[click.Command] = [identify_cmd, run_cmd, reproduce_cmd, reproduce_real_cmd]
