"""CLI: ``ursafe crossval``, leave-one-run-out cross-validation against the published model."""

from __future__ import annotations

from pathlib import Path

import click

from ursafe.cli.common import (
    config_option,
    data_option,
    emit_json,
    handle_errors,
    json_option,
    load_cli_config,
    plot_option,
    progress,
    resolve_data_dir,
)


def _reference_dir(reference: Path | None, data: Path | None) -> Path:
    """``--reference``, or the shared layout's ``DATA/../../reference/ur10e``."""
    if reference is not None:
        return reference
    d = data
    if d is None:
        from ursafe.errors import InputError

        raise InputError("--reference: the folder of the published model is not given")
    return d.resolve().parent.parent / "reference" / "ur10e"


@click.command("crossval")
@config_option("[identify], [processing], [estimation]")
@data_option()
@click.option(
    "--reference",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Folder of the published model (dynamic_calibration_parameters.txt and"
    " dynamic_calibration_ur10e.urdf); default: DATA/../../reference/ur10e.",
)
@click.option(
    "--run",
    "runs",
    type=click.Path(dir_okay=False, path_type=Path),
    multiple=True,
    help="An identification run (repeat; relative to --data); default: every log of"
    " DATA/identification/.",
)
@click.option(
    "--target",
    type=float,
    default=0.8,
    show_default=True,
    help="Ratio of current RMS (identified / published) every joint should reach.",
)
@click.option(
    "-o",
    "--output",
    "outdir",
    type=click.Path(file_okay=False, path_type=Path),
    default=Path("out/crossval"),
    show_default=True,
    help="Output folder (crossval.json, report.md, crossval.png).",
)
@plot_option("the bar chart of the ratios (also crossval.png in the output folder)")
@json_option("the cross-validation (crossval.json)")
@handle_errors
def crossval_cmd(
    config: Path | None,
    data: Path | None,
    reference: Path | None,
    runs: tuple[Path, ...],
    target: float,
    outdir: Path,
    plot: Path | None,
    as_json: bool,
) -> None:
    """Leave one identification run out: fit on the others, compare with the published model.

    Each fold fits the pc model (and, with [identify] jointwise, its nonlinear
    friction) on all identification runs but one, with the drive gains of the config's
    unloaded / loaded pair, and evaluates it on the run held out and on the
    validation run, beside the paper authors' published model on the same samples.
    Minutes per fold on the real logs: e.g. -c configs/ur10e-real.toml --data DIR.
    """
    from ursafe.io import atomic_dir, write_json, write_text
    from ursafe.settings import Settings
    from ursafe.validation.crossval.config import crossval_from_config
    from ursafe.validation.crossval.plot import plot_crossval
    from ursafe.validation.crossval.report import ratio_table, render

    cfg = load_cli_config(config)
    data_dir = resolve_data_dir(data, Settings.from_config(cfg))
    ref = _reference_dir(reference, data_dir)
    cv, info = crossval_from_config(cfg, ref, data_dir, list(runs) or None, target, progress)
    doc = {**cv.to_dict(), "inputs": info}
    with atomic_dir(outdir) as tmp:
        write_json(tmp / "crossval.json", doc)
        plot_crossval(cv, tmp / "crossval.png")
        write_text(tmp / "report.md", render(cv, info, "crossval.png"))
    if plot is not None:
        plot_crossval(cv, plot)
    if as_json:
        emit_json({**doc, "output": outdir, "report": outdir / "report.md"})
        return
    for m in cv.models:
        click.echo(f"{m} / {cv.reference}, current RMS ratio per joint:")
        click.echo("\n".join(ratio_table(cv, m)))
        ratio, fold, run, joint = cv.worst(m)
        verdict = "reached" if cv.met(m) else "not reached"
        click.echo(f"target <= {cv.target:g}: {verdict} (worst {ratio:.2f}, joint {joint}, {run})")
    click.echo(f"report: {outdir / 'report.md'}")


COMMANDS: list[click.Command] = [crossval_cmd]
