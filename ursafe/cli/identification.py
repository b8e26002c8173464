"""CLI: processing, drive gains, estimation and validation (identification steps 5-7)."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from ursafe.cli.common import emit_json, handle_errors, json_option, load_cli_settings, progress
from ursafe.cli.options import FILE, config_option, output_option
from ursafe.settings.choices import CONSISTENCIES

if TYPE_CHECKING:
    from ursafe.experiment.log import Log

CONFIG = config_option()


@click.command("process")
@click.argument("raw", type=FILE)
@output_option("Processed HDF5 log.")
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
def process_cmd(
    raw: Path,
    output: Path,
    config: Path | None,
    rows: str | None,
    payload_mass: float,
    as_json: bool,
) -> None:
    """Filter (zero-phase Butterworth), differentiate, trim a raw log (step 5).

    RAW is an ursafe-log/1 HDF5 file, a headerless UR CSV log or an RTDE CSV
    recording (imported on the fly, as `ursafe import` would).
    """
    from ursafe.experiment.importers import load_any_log
    from ursafe.experiment.log import write_log
    from ursafe.processing.filtering import ProcessingConfig, process

    cfg = ProcessingConfig.from_section(load_cli_settings(config).processing)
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
@click.argument("unloaded", type=FILE)
@click.argument("loaded", type=FILE)
@click.option("--payload-mass", type=float, required=True, help="Known payload mass (kg).")
@click.option(
    "--payload-com",
    default=None,
    metavar="X,Y,Z",
    help="The payload's centre of mass in the tool-flange frame (m), as the UR controller's"
    " payload_cog. Default: [identify] payload_com, else the loaded log's record, else unknown.",
)
@click.option(
    "--payload-inertia",
    default=None,
    metavar="IXX,IYY,IZZ[,IXY,IXZ,IYZ]",
    help="The payload's inertia about its centre of mass (kg*m^2, tool-flange axes);"
    " default: unknown (estimated).",
)
@click.option(
    "--method",
    type=click.Choice(["oe", "sdp", "ols", "tls"]),
    default=None,
    help="Variant returned as the gains (default: [estimation] drive_gain_method, oe).",
)
@click.option(
    "--fix-gain",
    "fix_gain",
    multiple=True,
    metavar="J=VALUE",
    help="A drive gain known beforehand (1-based joint, N*m/A); repeatable."
    " Default: [estimation] fixed_drive_gains.",
)
@click.option("--no-prior", is_flag=True, help="Every gain from the data (the paper's method).")
@output_option("gains.json")
@CONFIG
@json_option("the gains, their standard deviations and the variants")
@handle_errors
def drive_gains_cmd(
    unloaded: Path,
    loaded: Path,
    payload_mass: float,
    payload_com: str | None,
    payload_inertia: str | None,
    method: str | None,
    fix_gain: tuple[str, ...],
    no_prior: bool,
    as_json: bool,
    output: Path,
    config: Path | None,
) -> None:
    """Drive gains from an unloaded / loaded pair of processed logs (paper Eq. 9-10).

    A gain the payload determines (payload signal ratio at least [estimation.drive_gain_prior]
    min_signal_ratio) is combined with the prior; one it does not determine comes from
    the prior. Prints each gain with its standard deviation and source (data, prior,
    fixed), the OLS and TLS variants and the payload signal ratio. The pair is checked
    first: the same log twice, the two swapped, or a mass / centre of mass other than
    the loaded log records is an error.
    """
    from ursafe.estimation.drive_gains import drive_gains_of_logs

    res, d = drive_gains_of_logs(
        unloaded,
        loaded,
        payload_mass,
        load_cli_settings(config),
        output,
        payload_com=payload_com,
        payload_inertia=payload_inertia,
        method=method,
        fixed=fix_gain,
        use_prior=not no_prior,
        say=progress,
    )
    if as_json:
        emit_json({**d, "output": output})
        return
    click.echo(
        f"{'joint':>5} {'K (N*m/A)':>10} {'std':>8} {'source':>7} {'OLS':>8} {'TLS':>8}"
        f" {'SDP':>8} {'signal':>7}"
    )
    for j in range(len(res.gains)):
        click.echo(
            f"{j + 1:>5} {res.gains[j]:10.4f} {res.std[j]:8.4f} {res.source[j]:>7}"
            f" {res.methods['ols'][j]:8.4f} {res.methods['tls'][j]:8.4f}"
            f" {res.methods['sdp'][j]:8.4f} {res.signal_ratio[j]:7.2f}"
        )
    click.echo(f"wrote {output}")


@click.command("estimate")
@click.argument("processed", type=FILE, nargs=-1, required=True)
@click.option("--drive-gains", "gains", type=FILE, default=None, help="gains.json")
@click.option(
    "--method",
    type=click.Choice(["ols", "wls", "pc"]),
    default=None,
    help="Estimator (default: [estimation] method of the config, pc).",
)
@click.option(
    "--consistency",
    type=click.Choice(CONSISTENCIES),
    default=None,
    help="LMI of the pc method: Eq. (8) physical or Eq. (7) semi-physical"
    " (default: [estimation] consistency of the config, physical).",
)
@output_option("model.json")
@CONFIG
@json_option("the estimate's summary (cond, base parameters, consistency)")
@handle_errors
def estimate_cmd(
    processed: tuple[Path, ...],
    gains: Path | None,
    method: str | None,
    consistency: str | None,
    as_json: bool,
    output: Path,
    config: Path | None,
) -> None:
    """Estimate the dynamic parameters by OLS, WLS or physically consistent SDP (step 6).

    Several runs are stacked, each with its own weight from its own noise; a raw log
    (HDF5, UR CSV or RTDE CSV) is processed with the config's [processing] settings
    first, and a line on stderr says so. Each joint's Coulomb transition is identified
    from the data ([estimation] friction_transition = "auto") unless the config fixes it.
    """
    from ursafe.errors import SolverError
    from ursafe.estimation.drive_gains import read_gains_file
    from ursafe.estimation.estimate import estimate, urdf_mass_bounds
    from ursafe.estimation.settings import transition_mode
    from ursafe.model import load_robot_config
    from ursafe.processing.filtering import signals
    from ursafe.processing.load import load_processed

    settings = load_cli_settings(config)
    e = settings.estimation
    method = method or e.method
    consistency = consistency or e.consistency
    robot = load_robot_config(settings)
    logs = [load_processed(p, settings.processing, progress) for p in processed]
    sigs = [signals(lg, str(p)) for lg, p in zip(logs, processed, strict=True)]
    k, k_std, k_src = read_gains_file(gains)
    mode, eps = transition_mode(e)
    if mode:
        progress(f"identifying the Coulomb transitions on {len(sigs)} run(s) ...")
    try:
        model = estimate(
            robot,
            sigs,
            k,
            method,
            settings.model.base_seed,
            settings.model.base_samples,
            eps,
            consistency,
            e.regularization,
            mass_bounds=urdf_mass_bounds(robot, e.mass_bounds),
            where=", ".join(str(p) for p in processed),
            provenance={
                "logs": [str(p) for p in processed],
                "drive_gains": str(gains) if gains else None,
                "processing": _processing_of(logs[0]),
            },
            transition=mode,
        )
    except SolverError as exc:
        fb = getattr(exc, "fallback", None)
        if fb is not None:
            from ursafe.outputs import check_outputs

            alt = output.with_name(output.stem + "-ols" + output.suffix)
            ins = [("PROCESSED", p) for p in processed]
            ins += [("--drive-gains", gains)] if gains is not None else []
            check_outputs([("the OLS fallback beside -o", alt)], ins)
            fb.save(alt)
            click.echo(f"error: {exc}; the OLS result was written to {alt}", err=True)
            sys.exit(exc.exit_code)
        raise
    if k_std is not None:
        model.drive_gains_std = k_std
    if k_src:
        model.extra["drive_gains_source"] = k_src
    status = str(model.extra.get("sdp_status", ""))
    if "inaccurate" in status or "failed" in status:
        progress(f"warning: SDP status {status}")
    if k is None:
        progress(
            "warning: no --drive-gains: fitted on the log's measured torque; model.json"
            " records drive gains of 1"
        )
    model.save(output)
    trans = model.extra.get("friction_transition")
    summary = {
        "model": str(output),
        "method": method,
        "runs": len(sigs),
        "cond": model.cond,
        "n_base": len(model.pi_b),
        "pi_b": model.pi_b,
        "base_names": list(model.base_names),
        "drive_gains": model.drive_gains,
        "sdp_status": status or None,
        "friction_transition": [j["label"] for j in trans["joints"]] if trans else None,
    }
    if as_json:
        emit_json(summary)
        return
    click.echo(
        f"{method}: {len(sigs)} run(s), cond(W_b) = {model.cond:.2f},"
        f" {len(model.pi_b)} base parameters"
    )
    if trans:
        for j in trans["joints"]:
            click.echo(f"  joint {j['joint']}: Coulomb transition {j['label']}")
    click.echo(f"wrote {output}")


def _processing_of(log: Log) -> dict[str, Any] | None:
    """The processing settings a processed log records (for model.json)."""
    try:
        d = json.loads(log.attrs.get("processed", "null"))
    except (TypeError, ValueError):
        return None
    return d if isinstance(d, dict) else None


@click.command("validate")
@click.argument("model_file", type=FILE)
@click.argument("logs", type=FILE, nargs=-1, required=True)
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON on stdout.")
@click.option(
    "--plot",
    type=FILE,
    default=None,
    metavar="FILE.png",
    help="Figure like the paper's Fig. 2 (PNG).",
)
@CONFIG
@handle_errors
def validate_cmd(
    model_file: Path, logs: tuple[Path, ...], as_json: bool, plot: Path | None, config: Path | None
) -> None:
    """Torque and current prediction on other runs: RMS (N*m, A) and relative error (step 7).

    LOGS: processed or raw logs (HDF5, UR CSV, RTDE CSV); a raw log is processed with
    the model's own processing settings (recorded in model.json), and a line on stderr
    says so. With several logs: per run and pooled.
    """
    from ursafe.estimation.model_file import load_model
    from ursafe.experiment.importers import load_any_log
    from ursafe.validation.validate import plot_validation, validate_logs

    model = load_model(model_file)
    robot = model.robot()  # the URDF the model names
    loaded = []
    for p in logs:
        lg, notes = load_any_log(p)
        for note in notes:
            progress(f"{p}: {note}")
        model.check_log_robot(lg, str(p))  # another arm's log is refused, as by detect
        loaded.append((str(p), lg))
    runs, pool = validate_logs(robot, model, loaded, say=progress)
    if plot:
        title = f"validation of {model_file.name} on {Path(logs[0]).name}"
        plot_validation(runs[0], plot, title)
    if as_json:
        # top level: the pooled errors (one log: that log's), then each run
        emit_json({**pool.to_dict(), "runs": [r.to_dict() for r in runs]})
        return
    for r in [*runs, pool] if len(runs) > 1 else runs:
        click.echo(f"{r.name}: {r.t.size} samples")
        click.echo(f"{'joint':>5} {'RMS (N*m)':>10} {'RMS (A)':>9} {'rel. err (%)':>13}")
        for j in range(robot.n):
            click.echo(f"{j + 1:>5} {r.rms[j]:10.3f} {r.rms_current[j]:9.4f} {r.rre[j]:13.2f}")


COMMANDS: list[click.Command] = [process_cmd, drive_gains_cmd, estimate_cmd, validate_cmd]
