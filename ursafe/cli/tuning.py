"""CLI commands for observer tuning (thin layer over :mod:`ursafe.observers.tuning.kalman`
and :mod:`ursafe.observers.ndob_gain`).

``ursafe tune kalman model.json JOINTWISE1 [JOINTWISE2 ...] [-o kalman.toml] [--json]``
identifies the Kalman observer's covariances from single-joint logs (paper §3.3.2);
``ursafe tune ndob model.json --beta 30,30,30,10,10,10 [--json]`` solves the LMI of
Eq. (20) for the NDOB gain (§3.3.1). Logs are ``ursafe-log/1`` HDF5 files or real UR
CSV logs (imported on the fly).
"""

from __future__ import annotations

import json
from pathlib import Path

import click
import numpy as np

from ursafe.cli.common import handle_errors, load_cli_settings, progress
from ursafe.cli.options import (
    BUILTIN_DEFAULT,
    config_option,
    friction_eps_option,
    json_flag,
    logs_argument,
    model_argument,
    output_option,
)
from ursafe.errors import InputError


def _floats(text: str | None, what: str) -> list[float] | None:
    """``"30,30,10"`` or ``"[30, 30, 10]"`` -> floats (None passes through)."""
    if text is None:
        return None
    body = text.strip().strip("[]")
    try:
        vals = [float(x) for x in body.replace(";", ",").split(",") if x.strip()]
    except ValueError:
        raise InputError(f"{what}: expected comma-separated numbers, got {text!r}") from None
    if not vals:
        raise InputError(f"{what}: expected comma-separated numbers, got {text!r}")
    return vals


def _one_or_all(vals: list[float] | None, what: str) -> float | list[float] | None:
    if vals is None:
        return None
    return vals[0] if len(vals) == 1 else vals


_config_option = config_option(
    "[processing], [observers], [trajectory]", over=BUILTIN_DEFAULT, name="config_path"
)
_json = json_flag("Print the result as JSON (stdout).")


def _g(x: float) -> str:
    return f"{x:.4g}"


@click.group("tune")
def tune() -> None:
    """Observer tuning: Kalman covariances from data, NDOB gain by LMI (paper §3.3)."""


@tune.command("kalman")
@model_argument()
@logs_argument("JOINTWISE1 [JOINTWISE2 ...]")
@output_option(
    "Write the [observers.kalman] TOML block here (usable as -c config).", required=False
)
@click.option(
    "--q-tau",
    default=None,
    metavar="V[,V...]",
    help="Also write this Q_tau [(N m)^2/s] (the external-torque random walk: not identified).",
)
@click.option(
    "--filtered-current",
    is_flag=True,
    help="Use the filtered current for tau = K i (default: the raw current the observer sees).",
)
@click.option(
    "--keep-missing",
    is_flag=True,
    help="Joints no log identifies keep the config's Q_p / R_qd instead of an error.",
)
@click.option(
    "--rest-velocity",
    type=float,
    default=None,
    metavar="RAD/S",
    help="A joint moves above this |qd| (default 0.02).",
)
@click.option(
    "--min-duration",
    type=float,
    default=None,
    metavar="S",
    help="Shortest constant-velocity segment (default 0.5 s).",
)
@click.option(
    "--max-acceleration",
    type=float,
    default=None,
    metavar="RAD/S2",
    help="Largest smoothed |qdd| in a constant-velocity segment (default 0.05).",
)
@click.option(
    "--min-velocity",
    type=float,
    default=None,
    metavar="RAD/S",
    help="Slowest constant-velocity segment (default 0.05 rad/s).",
)
@friction_eps_option()
@_config_option
@_json
@handle_errors
def tune_kalman_cmd(
    model_path: Path,
    logs: tuple[Path, ...],
    output: Path | None,
    q_tau: str | None,
    filtered_current: bool,
    keep_missing: bool,
    rest_velocity: float | None,
    min_duration: float | None,
    max_acceleration: float | None,
    min_velocity: float | None,
    friction_eps: float | None,
    config_path: Path | None,
    as_json: bool,
) -> None:
    """Kalman observer covariances from single-joint logs (paper §3.3.2).

    Each log moves one joint (found automatically). The variance of the unmodelled
    torque tau_um = K i - (M qdd + C qd + F + g) of the moving joint gives Q_p =
    var(tau_um) dt; the variance of qd - mean over constant-velocity segments (found
    automatically in every log, for every joint) gives R_qd; the observer forms
    R_p = M R_qd M^T itself. The external-torque covariance Q_tau is the one
    parameter left to you (--q-tau, or the config's value).
    """

    from ursafe.estimation.model_file import load_model
    from ursafe.experiment.importers import load_any_log
    from ursafe.io import write_text
    from ursafe.observers.tuning.kalman import config_fallback, tune_kalman
    from ursafe.observers.tuning.segments import KalmanTuningSettings
    from ursafe.observers.tuning.toml import kalman_toml
    from ursafe.processing.filtering import ProcessingConfig
    from ursafe.settings import as_settings

    config = load_cli_settings(config_path)
    qt = _one_or_all(_floats(q_tau, "--q-tau"), "--q-tau")
    settings = KalmanTuningSettings(current="filtered" if filtered_current else "raw")
    settings = settings.with_overrides(
        rest_velocity=rest_velocity,
        min_duration=min_duration,
        max_acceleration=max_acceleration,
        min_velocity=min_velocity,
    )
    proc = ProcessingConfig.from_section(config.processing)
    from ursafe.estimation.model_file import resolve_friction_eps

    eps = resolve_friction_eps(model_path, as_settings(config), friction_eps)
    mf = load_model(model_path)
    model, gains = mf.dynamics(eps), mf.drive_gains
    loaded = []
    for p in logs:
        progress(f"reading {p}")
        log, notes = load_any_log(p)
        for line in notes:
            progress(line)
        mf.check_log_robot(log, str(p))  # another arm's log is refused, as by detect
        loaded.append(log)
    kcfg = config.observers.table("kalman")
    fallback = config_fallback(config.observers) if keep_missing else None
    res = tune_kalman(
        model,
        gains,
        loaded,
        names=[p.name for p in logs],
        processing=proc,
        settings=settings,
        fallback=fallback,
    )
    text = kalman_toml(res, q_tau=qt, model=model_path)
    if output is not None:
        write_text(output, text)
        progress(f"wrote {output}")
    if as_json:
        doc = res.to_dict()
        doc["model"] = str(model_path)
        doc["Q_tau"] = qt if qt is not None else kcfg.get("Q_tau")
        from ursafe.io import _to_jsonable

        click.echo(json.dumps(_to_jsonable(doc), indent=2))
        return
    n = res.Q_p.size
    click.echo(
        f"{'joint':>5}  {'log':<28} {'samples':>7} {'mean':>7} {'std':>7}  {'Q_p':>10}"
        f"  {'segs':>4} {'std(qd)':>9} {'R_qd':>10}  {'R_p median':>10}"
    )
    by_joint: dict[int, list[str]] = {}
    for d in res.logs:
        by_joint.setdefault(d.joint, []).append(d.name)
    for j in range(n):
        name = ", ".join(by_joint.get(j, ["(config)"]))
        mean = "-" if np.isnan(res.tau_um_mean[j]) else f"{res.tau_um_mean[j]:7.3f}"
        std = "-" if np.isnan(res.tau_um_var[j]) else f"{np.sqrt(res.tau_um_var[j]):7.3f}"
        src = {"segments": "", "pooled": " (pooled)", "config": " (config)"}[res.R_qd_source[j]]
        click.echo(
            f"{j + 1:>5}  {name[:28]:<28} {res.tau_um_samples[j]:>7d} {mean:>7} {std:>7}"
            f"  {res.Q_p[j]:10.4g}  {res.R_qd_segments[j]:>4d} {np.sqrt(res.R_qd[j]):9.3g}"
            f" {res.R_qd[j]:10.4g}  {res.R_p_median[j]:10.4g}{src}"
        )
    click.echo(
        f"tau_um = K i - model torque [N m] on the moving joint ({settings.current} current); "
        f"Q_p = var(tau_um) * dt, dt = {res.dt:.4g} s [(N m)^2 s]"
    )
    click.echo(
        f"R_qd [(rad/s)^2] from {len(res.segments)} constant-velocity segment(s); "
        "R_p = M R_qd M^T [(N m s)^2] is formed by the observer"
    )
    for line in res.notes:
        click.echo(f"note: {line}")
    cur = kcfg.get("Q_tau")
    click.echo(
        "not identified: Q_tau, the external-torque random walk [(N m)^2/s] -- the one "
        "parameter left to you (larger = faster, noisier); "
        + (f"written: {qt}" if qt is not None else f"the config's value applies ({cur})")
    )


@tune.command("ndob")
@model_argument()
@click.option(
    "--beta",
    default=None,
    metavar="B[,B...]",
    help="Requested convergence rate per joint [1/s] (one value = all joints).",
)
@click.option(
    "--gamma",
    default=None,
    metavar="G[,G...]",
    help="Solve Eq. (20) for this diagonal Gamma instead of rates.",
)
@click.option(
    "--structure",
    type=click.Choice(["diagonal", "full"]),
    default="diagonal",
    help="Diagonal or full symmetric Y.",
)
@click.option(
    "--inertia",
    type=click.Choice(["samples", "bound"]),
    default="samples",
    help="Rate constraints on the sampled M(q) or on the paper's bound sigma2 I.",
)
@click.option("--xi", type=float, default=None, help="Bound of |dM/dt| (default: computed).")
@click.option("--y-max", type=float, default=None, help="Upper bound Y <= y_max I.")
@click.option(
    "--samples",
    type=int,
    default=None,
    help="Sampled configurations (default [observers.ndob] bound_samples).",
)
@_config_option
@_json
@handle_errors
def tune_ndob_cmd(
    model_path: Path,
    beta: str | None,
    gamma: str | None,
    structure: str,
    inertia: str,
    xi: float | None,
    y_max: float | None,
    samples: int | None,
    config_path: Path | None,
    as_json: bool,
) -> None:
    """NDOB gain Y by the LMI of Eq. (20) for per-joint convergence rates (paper §3.3.1).

    Minimises trace(Y) subject to Y + Y^T - xi I >= 2 s B^1/2 M(q_k) B^1/2 and
    >= 2 s min(beta) M(q_k) at the sampled configurations (B = diag(beta)): Eq. (20)
    with the Gamma that makes every error decay at least at min(beta) and joint i at
    about beta_i. L = Y M(q)^-1. Use the result with the detector spec
    ndob:gain=lmi,beta=[...] or [observers.ndob] gain = "lmi".
    """
    from ursafe.estimation.model_file import load_model
    from ursafe.observers import observer_defaults
    from ursafe.observers.ndob_gain import ndob_lmi_from_defaults

    if (beta is None) == (gamma is None):
        raise InputError("tune ndob: give --beta (per-joint rates) or --gamma (Eq. 20's Gamma)")
    config = load_cli_settings(config_path)
    b = _floats(beta, "--beta")
    g = _floats(gamma, "--gamma")
    d = observer_defaults("ndob", config)
    model = load_model(model_path).dynamics()
    n = model.n
    for vals, what in ((b, "--beta"), (g, "--gamma")):
        if vals is not None and len(vals) not in (1, n):
            raise InputError(f"{what}: expected 1 or {n} values, got {len(vals)}")
    progress("solving the LMI of Eq. (20) (cvxpy + Clarabel)")
    res = ndob_lmi_from_defaults(
        model,
        d,
        _one_or_all(b, "--beta"),
        Gamma=_one_or_all(g, "--gamma"),
        xi=xi,
        samples=samples,
        structure=structure,
        inertia=inertia,
        y_max=y_max,
    )
    if as_json:
        doc = res.to_dict()
        doc["model"] = str(model_path)
        click.echo(json.dumps(doc, indent=2))
        return
    click.echo(
        f"xi = {_g(res.xi)} (bound of |dM/dt|), sigma2 = {_g(res.sigma2)}, "
        f"{res.n_samples} sampled configurations, safety {res.safety:g}, {res.structure} Y, "
        f"inertia {res.inertia}; solver {res.status} in {res.solve_time:.2f} s"
    )
    if structure == "full":
        click.echo("Y =")
        for row in res.Y:
            click.echo("  [" + ", ".join(f"{v:10.4g}" for v in row) + "]")
    click.echo(
        f"{'joint':>5} {'beta':>8} {'Y_ii':>10} {'Eq.21 y':>10}   "
        f"{'(Y M^-1)_ii min':>15} {'max':>10}  [1/s]"
    )
    for i in range(n):
        bi = "-" if res.beta is None else _g(res.beta[i])
        ya = "-" if res.y_analytic is None else f"{res.y_analytic[i]:10.4g}"
        click.echo(
            f"{i + 1:>5} {bi:>8} {res.Y[i, i]:10.4g} {ya:>10}   "
            f"{res.rate_joint[i, 0]:15.4g} {res.rate_joint[i, 1]:10.4g}"
        )
    click.echo(
        f"guaranteed rate of every error (Lyapunov, min over samples of lambda_min(Y - xi/2, M)): "
        f"{_g(res.rate_guaranteed)} 1/s; slowest frozen-inertia mode of Y M^-1: "
        f"{_g(res.rate_mode)} 1/s"
    )
    click.echo(
        f"Eq. (20) holds with the reported Gamma: min eigenvalue {res.eq20_min_eig:.3g} >= 0"
    )
    if res.beta is not None:
        spec = (
            _g(res.beta[0])
            if np.ptp(res.beta) == 0
            else "[" + ",".join(_g(v) for v in res.beta) + "]"
        )
        extra = "" if structure == "diagonal" else f",structure={structure}"
        extra += "" if inertia == "samples" else f",inertia={inertia}"
        click.echo(f"use: --observer 'ndob:gain=lmi,beta={spec}{extra}'")


COMMANDS: list[click.Command] = [tune]
