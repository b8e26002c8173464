"""CLI: ``ursafe trajectory optimize | sweep | show | export | import`` (paper §2.1, §3.2)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, TypeVar

import click

from ursafe.cli.common import emit_json, handle_errors, load_cli_settings, progress
from ursafe.cli.options import (
    FILE,
    config_option,
    json_flag,
    json_option,
    output_option,
    plot_option,
    report,
    seconds_option,
)
from ursafe.errors import InputError, SolverError

if TYPE_CHECKING:
    from ursafe.settings import Settings

T = TypeVar("T")

CONFIG_OPT = config_option("its [trajectory] section")
#: -o of the commands writing one trajectory file
TRAJECTORY_OUT = output_option("Trajectory JSON file to write.")
TRAJECTORY_FILE = click.argument("file", type=FILE)
SEED_OPT = click.option(
    "--seed", type=int, default=None, help="Seed of the random starts (config: 0)."
)


def _section(config: Path | None) -> tuple[Settings, str]:
    """The settings of the config and how errors name its [trajectory] section."""
    return load_cli_settings(config), f"{config or 'configs/ur10e.toml'}: [trajectory]"


def _csv(kind: Callable[[str], T], text: str, name: str) -> list[T]:
    try:
        return [kind(v) for v in str(text).split(",") if v.strip()]
    except ValueError:
        raise InputError(f"{name}: expected comma-separated numbers, got {text!r}") from None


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
@SEED_OPT
@click.option("--restarts", type=int, default=None, help="Random starts (config: 8).")
@click.option(
    "--workers", type=click.IntRange(min=0), default=None,
    help="Starts run in parallel processes (0: every usable core; config: 0). The result "
    "is deterministic for a seed and a number of workers.",
)  # fmt: skip
@seconds_option(
    "--time-budget",
    "Wall-time budget in s: no start begins after it, running starts stop at it and "
    "the best so far is kept (the result then depends on the machine's speed).",
    positive=True,
)
@CONFIG_OPT
@TRAJECTORY_OUT
@json_option("cond(W_b), the limit ratios and the time taken")
@handle_errors
def optimize_cmd(
    harmonics: int | None,
    period: float | None,
    objective: str | None,
    seed: int | None,
    restarts: int | None,
    workers: int | None,
    time_budget: float | None,
    config: Path | None,
    output: Path,
    as_json: bool,
) -> None:
    """Minimise cond(W_b) (or -log det) subject to the joint limits; write the JSON file."""
    from ursafe.trajectory.design import optimize_from_config, unusable_reason
    from ursafe.trajectory.fileformat import save_trajectory

    settings, where = _section(config)
    res = optimize_from_config(
        settings, where, progress, harmonics=harmonics, period=period, objective=objective,
        seed=seed, restarts=restarts, workers=workers, time_budget=time_budget,
    )  # fmt: skip
    why = unusable_reason(res)
    if why is not None:
        raise SolverError(
            f"trajectory optimize: no feasible, well-conditioned trajectory was found ({why}); "
            f"nothing was written to {output}. Check the [trajectory] limits and q0"
        )
    save_trajectory(output, res.trajectory)
    rep = res.report
    report(
        as_json,
        {
            "output": output,
            "harmonics": res.trajectory.harmonics,
            "period": res.trajectory.period,
            "cond": res.cond,
            "max_qd_ratio": rep.qd_ratio,
            "max_qdd_ratio": rep.qdd_ratio,
            "within_limits": rep.within_limits,
            "wall_time_s": res.wall_time_s,
        },
        f"wrote {output}: N={res.trajectory.harmonics} T={res.trajectory.period:g} s "
        f"cond(W_b)={res.cond:.3f} max|qd|/limit={max(rep.qd_ratio):.3f} "
        f"max|qdd|/limit={max(rep.qdd_ratio):.3f} within limits, {res.wall_time_s:.1f} s",
    )


@trajectory_group.command("sweep")
@click.option("--harmonics", "harm", default=None, help="Comma list (config: 5,8,10,12,15).")
@click.option("--periods", default=None, help="Comma list of periods in s (config: 20,30,40,50).")
@click.option("--restarts", type=int, default=None, help="Random starts per cell (config: 1).")
@SEED_OPT
@CONFIG_OPT
@output_option("Folder for N<N>T<T>.json files and summary.json / summary.md.", folder=True)
@json_option("the summary table")
@handle_errors
def sweep_cmd(
    harm: str | None,
    periods: str | None,
    restarts: int | None,
    seed: int | None,
    config: Path | None,
    output: Path,
    as_json: bool,
) -> None:
    """The paper's grid T x N: optimise every cell and write a summary table."""
    from ursafe.trajectory.design import SweepSettings, sweep

    settings, where = _section(config)
    grid = SweepSettings.from_config(
        settings.trajectory,
        harmonics=_csv(int, harm, "--harmonics") if harm else None,
        periods=_csv(float, periods, "--periods") if periods else None,
        restarts=restarts,
        seed=seed,
    )
    res = sweep(settings, where, grid, output, progress)
    total = res.total_wall_time_s
    report(
        as_json,
        {"rows": res.rows, "total_wall_time_s": total, "output": output},
        res.markdown() + f"total {total:.0f} s; wrote {output}/summary.json, summary.md",
    )


@trajectory_group.command("show")
@TRAJECTORY_FILE
@plot_option("q, qd, qdd against the limits (the paper's Figure 1; PNG, PDF, SVG)")
@output_option("Deprecated spelling of --plot.", required=False, hidden=True)
@json_flag("Print cond and limit ratios as JSON.")
@CONFIG_OPT
@handle_errors
def show_cmd(
    file: Path, plot: Path | None, output: Path | None, as_json: bool, config: Path | None
) -> None:
    """Check a trajectory on a 0.01 s grid against its limits and print cond(W_b)."""
    from ursafe.trajectory.design import design_limits, trajectory_cond
    from ursafe.trajectory.fileformat import load_trajectory
    from ursafe.trajectory.limits import check_trajectory

    if output is not None:
        if plot is not None:
            raise click.UsageError("give the figure once, with --plot")
        progress("note: `trajectory show -o FILE` is now `--plot FILE`")
        plot = output
    traj = load_trajectory(file)
    settings, where = _section(config)
    limits = design_limits(traj, settings.trajectory, where, prefer_file=config is None)
    rep = check_trajectory(traj, limits)
    cond = trajectory_cond(settings, traj)
    if plot is not None:
        from ursafe.trajectory.plot import plot_trajectory

        plot_trajectory(traj, plot, limits, cond=cond, title=f"{file.name}")
        progress(f"wrote {plot}")
    if as_json:
        emit_json(
            {
                "cond": cond,
                "max_qd_ratio": rep.qd_ratio.tolist(),
                "max_qdd_ratio": rep.qdd_ratio.tolist(),
                "within_limits": rep.within_limits,
            }
        )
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


@trajectory_group.command("export")
@TRAJECTORY_FILE
@click.option("--urscript", is_flag=True, required=True, help="Export as a URScript program.")
@output_option("URScript program to write (.script).")
@click.option("--cycles", type=int, default=1, show_default=True, help="Periods to run.")
@click.option("--dt", type=float, default=None, help="speedj cycle in s (config: 0.002).")
@click.option("--kp", type=float, default=None, help="Position feedback gain 1/s (config: 0).")
@CONFIG_OPT
@json_option("what was written")
@handle_errors
def export_cmd(
    file: Path,
    urscript: bool,
    output: Path,
    cycles: int,
    dt: float | None,
    kp: float | None,
    config: Path | None,
    as_json: bool,
) -> None:
    """Write a URScript program running the trajectory in velocity mode (speedj).

    Every value written into the program (the motion, kp, dt, movej speed and
    acceleration, speedj's acceleration) is checked against the robot's own limits
    first (docs/trajectory.md); a value beyond them exits 4 and nothing is written.
    """
    from ursafe.io import write_text
    from ursafe.trajectory.design import check_physical, design_limits, urscript_program
    from ursafe.trajectory.fileformat import load_trajectory

    settings, where = _section(config)
    traj = load_trajectory(file)
    limits = design_limits(traj, settings.trajectory, where, prefer_file=config is None)
    for warning in check_physical(traj, limits, settings, file):
        progress(f"warning: {warning}")
    text = urscript_program(
        traj, limits, settings.trajectory, cycles=cycles, dt=dt, kp=kp,
        settings=settings, file=file, where=where,
    )  # fmt: skip
    write_text(output, text)
    report(
        as_json,
        {"output": output, "lines": text.count("\n"), "cycles": cycles},
        f"wrote {output} ({text.count(chr(10))} lines)",
    )


@trajectory_group.command("import")
@TRAJECTORY_FILE
@TRAJECTORY_OUT
@CONFIG_OPT
@json_option("cond(W_b) and the limit check")
@handle_errors
def import_cmd(file: Path, output: Path, config: Path | None, as_json: bool) -> None:
    """Import one of the paper's .mat trajectories (a, b, c_pol, traj_par) as JSON."""
    from ursafe.trajectory.design import import_paper_trajectory
    from ursafe.trajectory.fileformat import save_trajectory

    settings, _ = _section(config)
    imp = import_paper_trajectory(file, settings)
    traj = imp.trajectory
    save_trajectory(output, traj)
    if as_json:
        emit_json(
            {
                "output": output,
                "harmonics": traj.harmonics,
                "period": traj.period,
                "cond": imp.cond,
                "cond_paper_grid": imp.cond_paper_grid,
                "check": traj.meta.get("check"),
            }
        )
        return
    click.echo(
        f"wrote {output}: N={traj.harmonics} T={traj.period:g} s, c_pol "
        f"{imp.provenance['c_pol_order']}, cond(W_b) = {imp.cond:.2f} ({imp.cond_dt:g} s grid), "
        f"{imp.cond_paper_grid:.2f} on the paper's {imp.paper_dt:g} s grid"
    )
    if imp.report is not None and not imp.report.within_limits:
        for v in imp.report.violations():
            click.echo(f"  note: {v}")


COMMANDS: list[click.Command] = [trajectory_group]
