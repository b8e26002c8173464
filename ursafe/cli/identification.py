"""CLI: processing, drive gains, estimation and validation (identification steps 5-7)."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from ursafe.cli.common import emit_json, handle_errors, json_option, progress
from ursafe.config import urdf_path

PATH = click.Path(dir_okay=False, path_type=Path)
EXISTING = click.Path(dir_okay=False, path_type=Path)
CONFIG = click.option(
    "-c",
    "--config",
    type=EXISTING,
    default=None,
    help="TOML config merged over configs/ur10e.toml.",
)


def _signals(path: Path, cfg: dict, payload_mass: float = 0.0):
    """Processed signals of a log (CSV, RTDE CSV or HDF5; a raw log is processed here)."""
    from ursafe.processing.load import load_signals

    return load_signals(path, cfg.get("processing"), progress, payload_mass)


def _cfg(config):
    from ursafe.config import load_config

    return load_config(config)


def _est_cfg(cfg) -> dict:
    e = dict(cfg.get("estimation", {}))
    eps = e.get("friction_eps", 0.0)
    e["friction_eps"] = eps if eps and eps > 0 else None
    return e


@click.command("process")
@click.argument("raw", type=EXISTING)
@click.option("-o", "--output", type=PATH, required=True, help="Processed HDF5 log.")
@CONFIG
@click.option(
    "--rows",
    default=None,
    metavar="FIRST,LAST",
    help="Keep only this 1-based inclusive row window before processing (lines of a"
    " headerless UR CSV, samples otherwise): what [identify.rows] does in `ursafe identify`.",
)
@click.option(
    "--payload-mass",
    type=float,
    default=0.0,
    show_default=True,
    metavar="KG",
    help="Payload of a CSV log [kg] (an HDF5 log carries its own).",
)
@json_option("the processing summary")
@handle_errors
def process_cmd(raw: Path, output: Path, config, rows, payload_mass, as_json) -> None:
    """Filter (zero-phase Butterworth), differentiate, trim a raw log (step 5).

    RAW is an ursafe-log/1 HDF5 file, a headerless UR CSV log or an RTDE CSV
    recording (imported on the fly, as `ursafe import` would).
    """
    from ursafe.experiment.importers import load_any_log
    from ursafe.experiment.log import write_log
    from ursafe.processing.filtering import ProcessingConfig, process

    cfg = ProcessingConfig.from_dict(_cfg(config).get("processing"))
    log, _ = load_any_log(raw, payload_mass)
    if rows is not None:
        from ursafe.experiment.rows import parse_rows, row_window

        log = row_window(log, raw, parse_rows(rows), "--rows")
    out = process(log, cfg, where=str(raw))
    write_log(output, out)
    if as_json:
        emit_json(
            {
                "output": output,
                "samples": out.n_samples,
                "raw_samples": log.n_samples,
                "duration": out.duration,
                "t_start": float(out.t[0]),
                "t_end": float(out.t[-1]),
            }
        )
        return
    click.echo(
        f"wrote {output}: {out.n_samples} samples ({log.n_samples} raw), {out.duration:.2f} s"
    )


@click.command("drive-gains")
@click.argument("unloaded", type=EXISTING)
@click.argument("loaded", type=EXISTING)
@click.option("--payload-mass", type=float, required=True, help="Known payload mass (kg).")
@click.option(
    "--method",
    type=click.Choice(["sdp", "ols", "tls"]),
    default=None,
    help="Variant returned as the gains (default: [estimation] drive_gain_method, sdp).",
)
@click.option(
    "--fix-gain",
    "fix_gain",
    multiple=True,
    metavar="J=VALUE",
    help="A drive gain known beforehand (1-based joint, N*m/A); repeatable."
    " Default: [estimation] fixed_drive_gains.",
)
@click.option("-o", "--output", type=PATH, required=True, help="gains.json")
@CONFIG
@json_option("the gains, their standard deviations and the variants")
@handle_errors
def drive_gains_cmd(
    unloaded, loaded, payload_mass, method, fix_gain, output, config, as_json
) -> None:
    """Drive gains from an unloaded / loaded pair of processed logs (paper Eq. 9-10).

    Prints each gain with its (cluster-robust) standard deviation, the OLS and TLS
    variants, and the payload signal ratio; warns about gains the experiment
    determines poorly.
    """
    from ursafe.estimation.drive_gains import estimate_drive_gains, parse_fixed_gains
    from ursafe.io import write_json
    from ursafe.model import load_robot

    cfg = _cfg(config)
    e = _est_cfg(cfg)
    method = method or e.get("drive_gain_method", "sdp")
    robot = load_robot(urdf_path(cfg))
    if fix_gain:
        fixed = parse_fixed_gains(list(fix_gain), "--fix-gain", robot.n)
    else:
        fixed = parse_fixed_gains(
            e.get("fixed_drive_gains", {}), "[estimation] fixed_drive_gains", robot.n
        )
    base = robot.base(cfg["model"].get("base_seed", 0), cfg["model"].get("base_samples", 50))
    su = _signals(unloaded, cfg)
    sl = _signals(loaded, cfg, payload_mass)
    progress("solving the drive-gain problem (OLS, TLS, SDP) ...")
    from ursafe.estimation.estimate import urdf_mass_bounds

    res = estimate_drive_gains(
        robot,
        base,
        su,
        sl,
        payload_mass,
        method,
        e["friction_eps"],
        robot.pi_urdf,
        mass_bounds=urdf_mass_bounds(robot, e.get("mass_bounds", 0.0)),
        fixed=fixed,
    )
    d = res.to_dict()
    d["inputs"] = {"unloaded": str(unloaded), "loaded": str(loaded)}
    write_json(output, d)
    for w in res.warnings if as_json else []:
        click.echo(f"warning: {w}", err=True)
    if as_json:
        emit_json({**d, "output": output})
        return
    click.echo(f"{'joint':>5} {'K (N*m/A)':>10} {'std':>8} {'OLS':>8} {'TLS':>8} {'signal':>7}")
    for j in range(robot.n):
        mark = "  (fixed)" if j in res.fixed else ""
        click.echo(
            f"{j + 1:>5} {res.gains[j]:10.4f} {res.std[j]:8.4f}"
            f" {res.methods['ols'][j]:8.4f} {res.methods['tls'][j]:8.4f}"
            f" {res.signal_ratio[j]:7.2f}{mark}"
        )
    for w in res.warnings:
        click.echo(f"warning: {w}", err=True)
    click.echo(f"wrote {output}")


def _read_gains(path: Path | None):
    """(gains, std) from gains.json; (None, None) without a file."""
    if path is None:
        return None, None
    import numpy as np

    from ursafe.errors import InputError
    from ursafe.io import read_json

    d = read_json(path, "drive-gains file")
    if not isinstance(d, dict) or "drive_gains" not in d:
        raise InputError(f"{path}: no 'drive_gains' in the drive-gains file")
    k = np.asarray(d["drive_gains"], dtype=float)
    if k.ndim != 1 or not np.all(np.isfinite(k)) or np.any(k <= 0):
        raise InputError(f"{path}: drive gains must be positive finite numbers, got {k}")
    std = np.asarray(d.get("drive_gains_std") or np.full(k.shape, np.nan), dtype=float)
    return k, std


@click.command("estimate")
@click.argument("processed", type=EXISTING)
@click.option("--drive-gains", "gains", type=EXISTING, default=None, help="gains.json")
@click.option(
    "--method",
    type=click.Choice(["ols", "wls", "pc"]),
    default=None,
    help="Estimator (default: [estimation] method of the config, pc).",
)
@click.option(
    "--consistency",
    type=click.Choice(["physical", "semi-physical"]),
    default=None,
    help="LMI of the pc method: Eq. (8) physical or Eq. (7) semi-physical"
    " (default: [estimation] consistency of the config, physical).",
)
@click.option("-o", "--output", type=PATH, required=True, help="model.json")
@CONFIG
@json_option("the estimate's summary (cond, base parameters, consistency)")
@handle_errors
def estimate_cmd(processed, gains, method, consistency, output, config, as_json) -> None:
    """Estimate the dynamic parameters by OLS, WLS or physically consistent SDP (step 6)."""
    from ursafe.errors import SolverError
    from ursafe.estimation.estimate import estimate, urdf_mass_bounds
    from ursafe.model import load_robot

    cfg = _cfg(config)
    e = _est_cfg(cfg)
    method = method or e.get("method", "pc")
    consistency = consistency or e.get("consistency", "physical")
    robot = load_robot(urdf_path(cfg))
    sig = _signals(processed, cfg)
    k, k_std = _read_gains(gains)
    try:
        model = estimate(
            robot,
            sig,
            k,
            method,
            cfg["model"].get("base_seed", 0),
            cfg["model"].get("base_samples", 50),
            e["friction_eps"],
            consistency,
            e.get("regularization", 1e-3),
            mass_bounds=urdf_mass_bounds(robot, e.get("mass_bounds", 0.0)),
            where=str(processed),
            provenance={"log": str(processed), "drive_gains": str(gains) if gains else None},
        )
    except SolverError as exc:
        fb = getattr(exc, "fallback", None)
        if fb is not None:
            alt = output.with_name(output.stem + "-ols" + output.suffix)
            fb.save(alt)
            click.echo(f"error: {exc}; the OLS result was written to {alt}", err=True)
            sys.exit(exc.exit_code)
        raise
    if k_std is not None:
        model.drive_gains_std = k_std
    status = str(model.extra.get("sdp_status", ""))
    if "inaccurate" in status or "failed" in status:
        progress(f"warning: SDP status {status}")
    if k is None:
        progress(
            "warning: no --drive-gains: fitted on the log's measured torque; model.json"
            " records drive gains of 1"
        )
    model.save(output)
    if as_json:
        emit_json(
            {
                "output": output,
                "method": method,
                "cond": model.cond,
                "n_base": len(model.pi_b),
                "pi_b": model.pi_b,
                "base_names": list(model.base_names),
                "drive_gains": model.drive_gains,
                "sdp_status": status or None,
            }
        )
        return
    click.echo(f"{method}: cond(W_b) = {model.cond:.2f}, {len(model.pi_b)} base parameters")
    click.echo(f"wrote {output}")


@click.command("validate")
@click.argument("model_file", type=EXISTING)
@click.argument("processed", type=EXISTING)
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON on stdout.")
@click.option(
    "--plot",
    type=PATH,
    default=None,
    metavar="FILE.png",
    help="Figure like the paper's Fig. 2 (PNG).",
)
@CONFIG
@handle_errors
def validate_cmd(model_file, processed, as_json, plot, config) -> None:
    """Torque prediction on a different trajectory: RMS and relative error (step 7).

    PROCESSED may also be a raw log (HDF5, UR CSV or RTDE CSV): it is then processed
    with the config's [processing] settings first, and a line on stderr says so.
    """
    from ursafe.detection.modelfile import load_identified_model
    from ursafe.estimation.model_file import load_model
    from ursafe.validation.validate import plot_validation, validate

    model = load_model(model_file)
    robot, _, _ = load_identified_model(model_file)  # the URDF the model names
    res = validate(robot, model, _signals(processed, _cfg(config)))
    if plot:
        plot_validation(res, plot, f"validation of {model_file.name} on {processed.name}")
    if as_json:
        emit_json(res.to_dict())
        return
    click.echo(f"{'joint':>5} {'RMS (N*m)':>10} {'rel. err (%)':>13}")
    for j in range(robot.n):
        click.echo(f"{j + 1:>5} {res.rms[j]:10.3f} {res.rre[j]:13.2f}")


COMMANDS = [process_cmd, drive_gains_cmd, estimate_cmd, validate_cmd]
