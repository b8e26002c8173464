"""CLI: ``ursafe trajectory optimize | sweep | show | export | import`` (paper §2.1, §3.2)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import click
import numpy as np

from ursafe.cli.common import emit_json, handle_errors, json_option, plot_option, progress
from ursafe.errors import InputError, SolverError
from ursafe.progress import eta

#: A trajectory whose base regressor is worse conditioned than this identifies nothing
#: (the paper's is ~100; a rank-deficient one is ~1e15).
MAX_COND = 1e6

CONFIG_OPT = click.option(
    "-c",
    "--config",
    "config",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="TOML config merged over configs/ur10e.toml (its [trajectory] section).",
)


def _section(config: Path | None) -> tuple[dict[str, Any], dict[str, Any]]:
    from ursafe.config import load_config

    cfg = load_config(config)
    sec = cfg.get("trajectory")
    if not isinstance(sec, dict):
        raise InputError(f"{config or 'default config'}: no [trajectory] section")
    return cfg, sec


def _limits_q0(sec: dict[str, Any], where: str):
    from ursafe.trajectory.limits import Limits

    limits = Limits.from_mapping(sec, where=where)
    if "q0" not in sec:
        raise InputError(f"{where}: missing q0")
    limits.validate(q0=sec["q0"], where=where)
    return limits, sec["q0"]


def _csv(kind: type, text: str, name: str) -> list:
    try:
        return [kind(v) for v in str(text).split(",") if v.strip()]
    except ValueError:
        raise InputError(f"{name}: expected comma-separated numbers, got {text!r}") from None


def _run_optimize(cfg, sec, where, **overrides):
    from ursafe.trajectory.optimize import (
        OptimizeSettings,
        base_model_from_config,
        optimize_trajectory,
    )

    settings = OptimizeSettings.from_config(sec, **overrides)
    limits, q0 = _limits_q0(sec, where)
    regressor, info = base_model_from_config(cfg)
    return optimize_trajectory(regressor, limits, q0, settings, progress=progress, base_info=info)


@click.group("trajectory")
def trajectory_group() -> None:
    """Excitation trajectories: Fourier series + quintic (Eq. 4), optimised for cond(W_b)."""


@trajectory_group.command("optimize")
@click.option("-N", "--harmonics", type=int, default=None, help="Harmonics N (config: 12).")
@click.option("-T", "--period", type=float, default=None, help="Period T in s (config: 30).")
@click.option(
    "--objective",
    type=click.Choice(["cond", "logdet"]),
    default=None,
    help="cond(W_b) (the paper's, Eq. 5) or -log det(W_b^T W_b) (config: cond).",
)
@click.option("--seed", type=int, default=None, help="Seed of the random starts (config: 0).")
@click.option("--restarts", type=int, default=None, help="Random starts (config: 8).")
@CONFIG_OPT
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False, path_type=Path),
    required=True,
    help="Trajectory JSON file to write.",
)
@json_option("cond(W_b), the limit ratios and the time taken")
@handle_errors
def optimize_cmd(harmonics, period, objective, seed, restarts, config, output, as_json) -> None:
    """Minimise cond(W_b) (or -log det) subject to the joint limits; write the JSON file."""
    from ursafe.trajectory.fileformat import save_trajectory

    cfg, sec = _section(config)
    where = f"{config or 'configs/ur10e.toml'}: [trajectory]"
    res = _run_optimize(
        cfg, sec, where, harmonics=harmonics, period=period, objective=objective,
        seed=seed, restarts=restarts,
    )  # fmt: skip
    rep = res.report
    if not rep.within_limits or not np.isfinite(res.cond) or res.cond > MAX_COND:
        why = "; ".join(rep.violations()[:2]) or f"cond(W_b) = {res.cond:.3g}"
        raise SolverError(
            f"trajectory optimize: no feasible, well-conditioned trajectory was found ({why}); "
            f"nothing was written to {output}. Check the [trajectory] limits and q0"
        )
    save_trajectory(output, res.trajectory)
    if as_json:
        emit_json(
            {
                "output": output,
                "harmonics": res.trajectory.harmonics,
                "period": res.trajectory.period,
                "cond": res.cond,
                "max_qd_ratio": rep.qd_ratio,
                "max_qdd_ratio": rep.qdd_ratio,
                "within_limits": rep.within_limits,
                "wall_time_s": res.wall_time_s,
            }
        )
        return
    click.echo(
        f"wrote {output}: N={res.trajectory.harmonics} T={res.trajectory.period:g} s "
        f"cond(W_b)={res.cond:.3f} max|qd|/limit={max(rep.qd_ratio):.3f} "
        f"max|qdd|/limit={max(rep.qdd_ratio):.3f} within limits, {res.wall_time_s:.1f} s"
    )


@trajectory_group.command("sweep")
@click.option("--harmonics", "harm", default=None, help="Comma list (config: 5,8,10,12,15).")
@click.option("--periods", default=None, help="Comma list of periods in s (config: 20,30,40,50).")
@click.option("--restarts", type=int, default=None, help="Random starts per cell (config: 1).")
@click.option("--seed", type=int, default=None, help="Seed of the random starts (config: 0).")
@CONFIG_OPT
@click.option(
    "-o", "--output", type=click.Path(file_okay=False, path_type=Path), required=True,
    help="Folder for N<N>T<T>.json files and summary.json / summary.md.",
)  # fmt: skip
@json_option("the summary table")
@handle_errors
def sweep_cmd(harm, periods, restarts, seed, config, output, as_json) -> None:
    """The paper's grid T x N: optimise every cell and write a summary table."""
    from ursafe.io import write_json, write_text
    from ursafe.trajectory.fileformat import save_trajectory

    cfg, sec = _section(config)
    where = f"{config or 'configs/ur10e.toml'}: [trajectory]"
    ns = (
        _csv(int, harm, "--harmonics")
        if harm
        else list(sec.get("sweep_harmonics", [5, 8, 10, 12, 15]))
    )
    ts = (
        _csv(float, periods, "--periods")
        if periods
        else list(sec.get("sweep_periods", [20, 30, 40, 50]))
    )
    r = restarts if restarts is not None else int(sec.get("sweep_restarts", 1))
    rows = []
    t0 = time.perf_counter()
    for period in ts:
        for n in ns:
            done = len(rows)
            progress(
                f"[sweep] N={n} T={period:g} s ({done + 1}/{len(ns) * len(ts)};"
                f" {eta(done, len(ns) * len(ts), time.perf_counter() - t0)})"
            )
            res = _run_optimize(cfg, sec, where, harmonics=n, period=period, restarts=r, seed=seed)
            name = f"N{n}T{period:g}.json"
            save_trajectory(output / name, res.trajectory)
            rep = res.report
            rows.append({
                "harmonics": n, "period": period, "cond": res.cond,
                "max_qd_ratio": max(rep.qd_ratio.tolist()),
                "max_qdd_ratio": max(rep.qdd_ratio.tolist()),
                "within_limits": rep.within_limits, "wall_time_s": res.wall_time_s, "file": name,
            })  # fmt: skip
    total = time.perf_counter() - t0
    write_json(output / "summary.json", {"rows": rows, "total_wall_time_s": total})
    lines = [
        "| N | T [s] | cond(W_b) | max qd/limit | max qdd/limit | time [s] |",
        "|---|---|---|---|---|---|",
    ]
    for row in rows:
        lines.append(
            f"| {row['harmonics']} | {row['period']:g} | {row['cond']:.2f} | "
            f"{row['max_qd_ratio']:.3f} | {row['max_qdd_ratio']:.3f} | {row['wall_time_s']:.1f} |"
        )
    table = "\n".join(lines) + "\n"
    write_text(output / "summary.md", table)
    if as_json:
        emit_json({"rows": rows, "total_wall_time_s": total, "output": output})
        return
    click.echo(table + f"total {total:.0f} s; wrote {output}/summary.json, summary.md")


def _limits_for(traj, config: Path | None):
    """The file's own limits, or the config's when -c is given or the file has none."""
    if config is None and traj.meta.get("limits") is not None:
        return traj.meta["limits"]
    _, sec = _section(config)
    from ursafe.trajectory.limits import Limits

    return Limits.from_mapping(sec, where=f"{config or 'configs/ur10e.toml'}: [trajectory]")


def _cond(traj, config: Path | None) -> float:
    from ursafe.trajectory.optimize import COND_DT, base_model_from_config, condition_number

    cfg, sec = _section(config)
    regressor, _ = base_model_from_config(cfg)
    return condition_number(regressor, traj, float(sec.get("grid_dt", COND_DT)))


@trajectory_group.command("show")
@click.argument("file", type=click.Path(dir_okay=False, path_type=Path))
@plot_option("q, qd, qdd against the limits (the paper's Figure 1; PNG, PDF, SVG)")
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), default=None,
              hidden=True, help="Deprecated spelling of --plot.")  # fmt: skip
@click.option("--json", "as_json", is_flag=True, help="Print cond and limit ratios as JSON.")
@CONFIG_OPT
@handle_errors
def show_cmd(
    file: Path, plot: Path | None, output: Path | None, as_json: bool, config: Path | None
) -> None:
    """Check a trajectory on a 0.01 s grid against its limits and print cond(W_b)."""
    from ursafe.trajectory.fileformat import load_trajectory
    from ursafe.trajectory.limits import check_trajectory

    if output is not None:
        if plot is not None:
            raise click.UsageError("give the figure once, with --plot")
        progress("note: `trajectory show -o FILE` is now `--plot FILE`")
        plot = output
    output = plot
    traj = load_trajectory(file)
    limits = _limits_for(traj, config)
    rep = check_trajectory(traj, limits)
    cond = _cond(traj, config)
    if output is not None:
        from ursafe.trajectory.plot import plot_trajectory

        plot_trajectory(traj, output, limits, cond=cond, title=f"{file.name}")
        progress(f"wrote {output}")
    if as_json:
        out = {
            "cond": cond,
            "max_qd_ratio": rep.qd_ratio.tolist(),
            "max_qdd_ratio": rep.qdd_ratio.tolist(),
            "within_limits": rep.within_limits,
        }
        emit_json(out)
        return
    click.echo(f"{file}: N = {traj.harmonics}, T = {traj.period:g} s, wf = {traj.wf:.6f} rad/s")
    click.echo(f"  q0 = {[round(v, 6) for v in traj.q0.tolist()]}")
    click.echo(f"  cond(W_b) = {cond:.3f} (our base regressor)")
    if traj.meta.get("cond") is not None:
        click.echo(f"  cond recorded in the file = {float(traj.meta['cond']):.3f}")
    click.echo(f"  max |qd| / limit  = {[round(v, 4) for v in rep.qd_ratio.tolist()]}")
    click.echo(f"  max |qdd| / limit = {[round(v, 4) for v in rep.qdd_ratio.tolist()]}")
    click.echo(f"  q reached: min {[round(v, 4) for v in rep.q_lo.tolist()]}")
    click.echo(f"             max {[round(v, 4) for v in rep.q_hi.tolist()]}")
    click.echo(f"  within limits: {'yes' if rep.within_limits else 'NO'}")
    for v in rep.violations():
        click.echo(f"    {v}")


def _check_physical(traj, design, cfg, sec, file: Path) -> None:
    """Refuse a trajectory beyond the robot's own limits; warn about the design ones.

    The robot's limits are the position and velocity ranges of its description and
    ``[trajectory] hard_qdd_max`` (:data:`~ursafe.trajectory.limits.HARD_QDD_MAX`),
    checked on a dense grid (0.01 s, maxima polished); the design limits the
    optimiser used (tighter, e.g. the paper's) only give warnings on stderr.
    """
    from ursafe.config import urdf_path
    from ursafe.model.urdf import load_urdf
    from ursafe.trajectory.limits import HARD_QDD_MAX, check_trajectory, robot_limits

    urdf = urdf_path(cfg)
    hard = robot_limits(load_urdf(urdf), sec.get("hard_qdd_max", HARD_QDD_MAX))
    rep = check_trajectory(traj, hard)
    if not rep.within_limits:
        v = rep.violations()
        more = f" (and {len(v) - 1} more)" if len(v) > 1 else ""
        raise InputError(
            f"{file}: leaves the robot's own limits ({urdf.name}, qdd <= "
            f"{float(np.max(hard.qdd_max)):g} rad/s^2): {v[0]}{more}; no program was written"
        )
    for w in check_trajectory(traj, design).violations():
        progress(f"warning: {file}: beyond the design limits: {w}")


@trajectory_group.command("export")
@click.argument("file", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--urscript", is_flag=True, required=True, help="Export as a URScript program.")
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False, path_type=Path),
    required=True,
    help="URScript program to write (.script).",
)
@click.option("--cycles", type=int, default=1, show_default=True, help="Periods to run.")
@click.option("--dt", type=float, default=None, help="speedj cycle in s (config: 0.002).")
@click.option("--kp", type=float, default=None, help="Position feedback gain 1/s (config: 0).")
@CONFIG_OPT
@json_option("what was written")
@handle_errors
def export_cmd(file, urscript, output, cycles, dt, kp, config, as_json) -> None:
    """Write a URScript program running the trajectory in velocity mode (speedj)."""
    from ursafe.io import write_text
    from ursafe.trajectory.fileformat import load_trajectory
    from ursafe.trajectory.urscript import to_urscript

    cfg, sec = _section(config)
    traj = load_trajectory(file)
    limits = _limits_for(traj, config)
    _check_physical(traj, limits, cfg, sec, file)
    text = to_urscript(
        traj, limits, cycles=cycles,
        dt=dt if dt is not None else float(sec.get("urscript_dt", 0.002)),
        kp=kp if kp is not None else float(sec.get("urscript_kp", 0.0)),
        movej_speed=float(sec.get("movej_speed", 0.3)),
        movej_acc=float(sec.get("movej_acc", 0.5)),
    )  # fmt: skip
    write_text(output, text)
    if as_json:
        emit_json({"output": output, "lines": text.count("\n"), "cycles": cycles})
        return
    click.echo(f"wrote {output} ({text.count(chr(10))} lines)")


@trajectory_group.command("import")
@click.argument("file", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False, path_type=Path),
    required=True,
    help="Trajectory JSON file to write.",
)
@CONFIG_OPT
@json_option("cond(W_b) and the limit check")
@handle_errors
def import_cmd(file: Path, output: Path, config: Path | None, as_json: bool) -> None:
    """Import one of the paper's .mat trajectories (a, b, c_pol, traj_par) as JSON."""
    import numpy as np

    from ursafe.trajectory.fileformat import import_mat, save_trajectory
    from ursafe.trajectory.limits import Limits, check_trajectory
    from ursafe.trajectory.optimize import COND_DT, base_model_from_config, condition_number

    cfg, sec = _section(config)
    default_limits = Limits.from_mapping(sec, where="[trajectory]")
    traj = import_mat(file, default_limits=default_limits)
    regressor, info = base_model_from_config(cfg)
    dt = float(sec.get("grid_dt", COND_DT))
    cond = condition_number(regressor, traj, dt)
    prov = dict(traj.meta.get("provenance") or {})
    dt_paper = prov.get("paper_check_dt") or 0.5
    t_paper = np.arange(0.0, traj.period + 1e-9, dt_paper)
    prov["cond_paper_grid"] = condition_number(regressor, traj, t=t_paper)
    prov["base_model"] = info
    from ursafe import __version__

    prov.update({"tool": "ursafe", "version": __version__})
    lim = traj.meta.get("limits")
    meta: dict[str, Any] = {"cond": cond, "cond_grid_dt": dt, "provenance": prov}
    if lim is not None:
        rep = check_trajectory(traj, lim)
        meta["check"] = rep.to_dict()
    traj = traj.with_meta(**meta)
    save_trajectory(output, traj)
    if as_json:
        emit_json(
            {
                "output": output,
                "harmonics": traj.harmonics,
                "period": traj.period,
                "cond": cond,
                "cond_paper_grid": prov["cond_paper_grid"],
                "check": meta.get("check"),
            }
        )
        return
    click.echo(
        f"wrote {output}: N={traj.harmonics} T={traj.period:g} s, c_pol {prov['c_pol_order']}, "
        f"cond(W_b) = {cond:.2f} ({dt:g} s grid), {prov['cond_paper_grid']:.2f} on the "
        f"paper's {dt_paper:g} s grid"
    )
    if lim is not None and not meta["check"]["within_limits"]:
        for v in rep.violations():
            click.echo(f"  note: {v}")


COMMANDS: list = [trajectory_group]
