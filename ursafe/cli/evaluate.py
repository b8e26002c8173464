"""CLI: ``ursafe evaluate``, Monte Carlo detection statistics on the simulator
(thin layer over :mod:`ursafe.workflows.evaluate`)."""

from __future__ import annotations

import json
from pathlib import Path

import click

from ursafe.cli.common import handle_errors, load_cli_config, progress, robot_option
from ursafe.cli.options import BUILTIN_DEFAULT, config_option, json_flag, output_option
from ursafe.errors import InputError


@click.command("evaluate")
@robot_option
@config_option(
    "[evaluate], [simulation], [observers], [thresholds], [detection]",
    over=BUILTIN_DEFAULT,
    name="config_path",
    robot=False,
)
@click.option(
    "--model",
    "model_path",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    metavar="MODEL.json",
    help="Identified model the detectors use. Default: run `ursafe identify` into "
    "OUTDIR/identify first.",
)
@click.option(
    "--collisions",
    type=int,
    default=None,
    metavar="N",
    help="Number of random collisions (default [evaluate] collisions: 200).",
)
@click.option("--seed", type=int, default=None, help="Seed of the campaign (default [evaluate]).")
@click.option(
    "--observer",
    "--detector",
    "detectors",
    multiple=True,
    metavar="SPEC",
    help="Detector configuration (repeatable; --detector is an older spelling):"
    " NAME[:k=v,...][@static|@dynamic], e.g. bandpass, ndob:beta=5, momentum@dynamic, ur."
    " Default: [evaluate] detectors. With --observer, dual detectors come only from --dual.",
)
@click.option(
    "--dual",
    "duals",
    multiple=True,
    metavar="FAST,SLOW",
    help="Dual detector (repeatable), e.g. bandpass,ndob:beta=5. Default: [evaluate] dual.",
)
@click.option(
    "--trajectory",
    "trajectories",
    multiple=True,
    metavar="TRAJ.json",
    help="Task trajectory (repeatable; a name in trajectories/ or a path). "
    "Default: every committed trajectories/*.json.",
)
@click.option(
    "--threshold-kind",
    type=click.Choice(["static", "dynamic"]),
    default=None,
    help="Threshold kind of detectors without an @kind suffix (default [thresholds] kind).",
)
@output_option(
    "Output folder: summary.json, report.md, detection_rate.png, delay.png, thresholds/.",
    folder=True,
    name="outdir",
)
@click.option(
    "--false-alarm-rate",
    "false_alarm_rate",
    default=None,
    metavar="RATE",
    help="Thresholds for this false-alarm rate per detector (e.g. 1/h) instead of the "
    "margin rule; needs [evaluate] free_runs >= 10 (or block). Default [evaluate] "
    "false_alarm_rate.",
)
@json_flag("Print the results table as JSON.")
@handle_errors
def evaluate_cmd(
    config_path: Path | None,
    model_path: Path | None,
    collisions: int | None,
    seed: int | None,
    detectors: tuple[str, ...],
    duals: tuple[str, ...],
    trajectories: tuple[str, ...],
    threshold_kind: str | None,
    outdir: Path,
    false_alarm_rate: str | None,
    as_json: bool,
) -> None:
    """Monte Carlo campaign: detection rate, delay against force, false positives per hour.

    Random collisions (force, duration, hard/soft, link, point, direction, time) are
    simulated on the task trajectories, several per run in separate time slots;
    thresholds come from collision-free runs of each trajectory, false positives from
    more collision-free runs and the collision-free stretches of the collision runs.
    For every detector configuration (and every dual detector FAST+SLOW): the
    detection rate and delay per kind, binned against the peak force (curves), and
    the false-positive rate per hour of collision-free motion. Deterministic for a
    seed; progress on stderr. Also per detector: the isolated contact link against
    the true one, the estimated against the true peak force, the smallest detected
    force; with --false-alarm-rate, the thresholds' stated rate.
    """
    from ursafe.detection.campaign_plan import CampaignSettings
    from ursafe.detection.settings import DetectionSettings
    from ursafe.settings import Settings
    from ursafe.workflows.evaluate import run_campaign
    from ursafe.workflows.evaluate_report import write_campaign

    if collisions is not None and collisions < 1:
        raise InputError(f"--collisions must be >= 1, got {collisions}")
    if seed is not None and seed < 0:
        raise InputError(f"--seed must be >= 0, got {seed}")
    cfg = load_cli_config(config_path)  # the mapping: identify checks the inputs it names
    config = Settings.from_config(cfg)
    detection = DetectionSettings.from_config(config, threshold_kind=threshold_kind)
    settings = CampaignSettings.from_config(
        config.evaluate,
        collisions=collisions,
        seed=seed,
        detectors=list(detectors) or None,
        dual=list(duals) or None,
        trajectories=list(trajectories) or None,
        false_alarm_rate=false_alarm_rate,
    )
    if model_path is None:
        from ursafe.workflows.identify import run_identify

        progress(f"[evaluate] no --model: identifying the simulated UR10e into {outdir}/identify")
        model_path = run_identify(cfg, outdir / "identify", progress).model_path
    elif not model_path.is_file():
        raise InputError(f"{model_path}: model file not found")
    res = run_campaign(
        model_path, settings, config, outdir=outdir, progress=progress, detection=detection
    )
    paths = write_campaign(res, outdir)
    rows = res.table()
    if as_json:
        click.echo(json.dumps(rows, indent=2))
    else:
        click.echo(
            f"{'detector':26s} {'detected':>9s} {'hard':>6s} {'soft':>6s} "
            f"{'hard ms':>8s} {'soft ms':>8s} {'FP':>4s} {'FP/h':>7s}"
        )
        for r in rows:

            def f(v: float | None, nd: int = 0) -> str:
                return "-" if v is None else f"{v:.{nd}f}"

            click.echo(
                f"{r['detector']:26s} {r['detected']:>9s} {f(r['hard_rate'], 2):>6s} "
                f"{f(r['soft_rate'], 2):>6s} {f(r['hard_delay_median_ms']):>8s} "
                f"{f(r['soft_delay_median_ms']):>8s} {r['fp']:>4d} {f(r['fp_per_hour'], 1):>7s}"
            )
    progress(f"[evaluate] wrote {', '.join(str(p) for p in paths.values())}")
    progress(f"[evaluate] {res.timings['total']:.1f} s in all")


COMMANDS: list[click.Command] = [evaluate_cmd]
