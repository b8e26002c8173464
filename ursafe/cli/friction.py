"""CLI: `ursafe friction`, the nonlinear friction fit after the identification (§2.1 Remark)."""

from __future__ import annotations

import json
from pathlib import Path

import click

from ursafe.cli.common import handle_errors, load_cli_settings, progress, robot_option

PATH = click.Path(dir_okay=False, path_type=Path)
EXISTING = click.Path(dir_okay=False, path_type=Path)


def _parse_rows(text: str | None) -> tuple[int, int] | None:
    from ursafe.errors import InputError

    if text is None:
        return None
    try:
        a, b = (int(x) for x in text.split(":"))
    except ValueError:
        raise InputError(f"--rows: expected FIRST:LAST (1-based), got {text!r}") from None
    if not 1 <= a < b:
        raise InputError(f"--rows: need 1 <= FIRST < LAST, got {text!r}")
    return a, b


def _joints(text: str | None, n: int) -> list[int] | None:
    from ursafe.errors import InputError

    if not text:
        return None
    try:
        js = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise InputError(f"--joints: expected e.g. 1,2,6, got {text!r}") from None
    if not js or any(not 1 <= j <= n for j in js):
        raise InputError(f"--joints: joint numbers must be in 1..{n}, got {text!r}")
    return [j - 1 for j in js]


def _fmt(v: float) -> str:
    return "nan" if v != v else f"{v:.3f}"


@click.command("friction")
@click.argument("model_file", type=EXISTING)
@click.argument("logs", type=EXISTING, nargs=-1, required=True)
@click.option(
    "--kind",
    type=click.Choice(["stribeck"]),
    default="stribeck",
    show_default=True,
    help="Friction curve fitted per joint (Stribeck: Coulomb, static, viscous, speed).",
)
@click.option(
    "--transition",
    type=click.Choice(["hold", "smooth"]),
    default="hold",
    show_default=True,
    help="Zero-velocity handling: presliding state (hold) or tanh(qd/eps) (smooth).",
)
@click.option(
    "--loss",
    type=click.Choice(["linear", "soft_l1", "huber", "cauchy", "arctan"]),
    default="soft_l1",
    show_default=True,
    help="least_squares loss (robust losses down-weight samples off the curve).",
)
@click.option("--f-scale", type=float, default=None, help="Robust loss scale [N m] (auto).")
@click.option("--joints", default=None, help="Joints to fit, e.g. 1,2,6 (default: all excited).")
@click.option(
    "--play",
    default="0",
    show_default=True,
    help="Play half-width of the hold transition [rad], or 'auto' (log resolution).",
)
@click.option("--moving-speed", type=float, default=0.05, show_default=True, help="rad/s")
@click.option(
    "--min-samples",
    type=int,
    default=100,
    show_default=True,
    help="Fewest moving samples a joint needs for its curve to be fitted.",
)
@click.option("--validate", "val_log", type=EXISTING, default=None, help="Compare on this log.")
@click.option("--rows", default=None, help="FIRST:LAST rows (1-based) of the --validate log.")
@click.option("-o", "--output", type=PATH, required=True, help="Model with the friction block.")
@robot_option
@click.option("-c", "--config", type=EXISTING, default=None, help="TOML config ([processing]).")
@click.option("--json", "as_json", is_flag=True, help="Print the fit (and comparison) as JSON.")
@handle_errors
def friction_cmd(
    model_file: Path,
    logs: tuple[Path, ...],
    kind: str,
    transition: str,
    loss: str,
    f_scale: float | None,
    joints: str | None,
    play: str,
    moving_speed: float,
    min_samples: int,
    val_log: Path | None,
    rows: str | None,
    output: Path,
    config: Path | None,
    as_json: bool,
) -> None:
    """Fit a nonlinear (Stribeck) friction per joint on LOGS, after the linear identification.

    LOGS are single-joint runs (one joint moves, the others hold) or any log, as CSV
    (imported and processed with the config) or HDF5 (raw or processed). Each joint
    is fitted on the logs that move it in both directions, on the measured torque
    minus MODEL_FILE's rigid-body model. The output is MODEL_FILE plus a
    ``friction_model`` block, which `ursafe validate` then uses instead of the
    linear fv, fc, f0 (the observers still use the linear friction).
    """
    from ursafe.errors import InputError
    from ursafe.estimation.friction import FitSettings, fit_friction
    from ursafe.estimation.model_file import load_model
    from ursafe.model import load_robot_config
    from ursafe.processing.filtering import ProcessingConfig
    from ursafe.processing.load import load_signals_rows
    from ursafe.validation.friction import compare_friction

    if f_scale is not None and not f_scale > 0:
        raise InputError(f"--f-scale must be > 0, got {f_scale}")
    if play == "auto":
        play_v = None
    else:
        try:
            play_v = float(play)
        except ValueError:
            raise InputError(f"--play: expected a number or 'auto', got {play!r}") from None
        if not play_v >= 0:
            raise InputError(f"--play must be >= 0, got {play}")
    row_window = _parse_rows(rows)
    if row_window and val_log is None:
        raise InputError("--rows needs --validate")
    cfg = load_cli_settings(config)
    pcfg = ProcessingConfig.from_section(cfg.processing)
    model = load_model(model_file)
    robot = load_robot_config(cfg)
    if model.n != robot.n:
        raise InputError(f"{model_file}: {model.n} joints, the robot has {robot.n}")
    sel = _joints(joints, robot.n)
    sigs = []
    for p in logs:
        progress(f"reading {p} ...")
        sigs.append(load_signals_rows(p, pcfg, say=progress))
    settings = FitSettings(
        transition=transition,
        loss=loss,
        f_scale=f_scale,
        moving_speed=moving_speed,
        min_samples=min_samples,
        play=play_v,
    )
    progress(f"fitting the {kind} friction ({transition} transition) ...")
    res = fit_friction(robot, model, sigs, [str(p) for p in logs], sel, settings)
    res.model.provenance["model"] = str(model_file)
    out_model = model.with_friction_model(res.model)
    comparison = None
    if val_log is not None:
        vs = load_signals_rows(val_log, pcfg, row_window, say=progress)
        comparison = compare_friction(robot, {"linear": model, "nonlinear": out_model}, vs)
        comparison["log"] = str(val_log)
        comparison["rows"] = list(row_window) if row_window else None
        fitted = out_model.friction_model  # the fit's friction model (a copy): never None
        if fitted is not None:
            fitted.provenance["validation"] = {
                k: comparison[k] for k in ("log", "rows", "samples")
            } | {"rms": comparison["models"]["nonlinear"]["rms"]}
    out_model.save(output)
    if as_json:
        click.echo(json.dumps({"joints": res.table(), "comparison": comparison}, default=str))
        return
    click.echo(
        f"{'joint':>5} {'fv':>8} {'fc':>7} {'fs':>7} {'vs':>7} {'f0':>7} {'delta':>9}"
        f" {'eps':>7} {'RMS lin':>8} {'RMS nl':>7}  logs"
    )
    for row in res.table():
        j = row["joint"]
        if not row["fitted"]:
            click.echo(f"{j:>5} linear friction kept: {row.get('reason', '')}")
            continue
        click.echo(
            f"{j:>5} {row['fv']:8.3f} {row['fc']:7.3f} {row['fs']:7.3f} {row['vs']:7.3f}"
            f" {row['f0']:7.3f} {row['delta']:9.2e} {row['eps']:7.4f}"
            f" {row['rms_linear']:8.3f} {row['rms']:7.3f}  {len(row['logs'])}"
        )
    if comparison is not None:
        ml, mn = comparison["models"]["linear"], comparison["models"]["nonlinear"]
        click.echo(f"validation on {val_log} ({comparison['samples']} samples), RMS N*m:")
        click.echo(
            f"{'joint':>5} {'linear':>8} {'nonlin':>8} {'still %':>8}"
            f" {'still lin':>10} {'still nl':>9}"
        )
        for j in range(robot.n):
            click.echo(
                f"{j + 1:>5} {_fmt(ml['rms'][j]):>8} {_fmt(mn['rms'][j]):>8}"
                f" {100 * comparison['fraction_stand_still'][j]:8.1f}"
                f" {_fmt(ml['rms_stand_still'][j]):>10} {_fmt(mn['rms_stand_still'][j]):>9}"
            )
    click.echo(f"wrote {output}")


COMMANDS: list[click.Command] = [friction_cmd]
