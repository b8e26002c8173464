"""``ursafe thresholds``: detection thresholds from collision-free logs (thin layer
over :func:`ursafe.detection.thresholds.fit.build_thresholds`).

``ursafe thresholds model.json FREE.h5 [FREE2.h5 ...] --observer NAME -o th.json``
computes static per-joint bounds from collision-free logs. Beyond one static
threshold (docs/detection-extensions.md): the band-pass observer ``bandpass``, dual
detectors ``--dual FAST,SLOW`` and time-varying thresholds ``--threshold-kind
dynamic`` (or a spec suffix ``@dynamic``). Logs are ``ursafe-log/1`` HDF5 files or
real UR CSV logs (imported on the fly).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from ursafe.cli import detection_inputs as inputs
from ursafe.cli.common import handle_errors, load_cli_settings, progress
from ursafe.cli.detection_inputs import CONFIG_OPTION, EPS_OPTION, nonneg_option
from ursafe.cli.options import (
    detection_payload_options,
    json_flag,
    logs_argument,
    model_argument,
    output_option,
    payload_from_options,
)

if TYPE_CHECKING:
    from ursafe.experiment.log import Log


@click.command("thresholds")
@model_argument()
@logs_argument("FREE.h5 [FREE2.h5 ...]")
@click.option(
    "--observer",
    "observers",
    multiple=True,
    metavar="NAME[:k=v,...]",
    help="Detector (repeatable): momentum, ndob, sliding, kalman, filtered, bandpass, ur "
    "(Eq. 38), optionally with parameters, e.g. ndob:beta=5, and a threshold kind suffix "
    "@static / @dynamic. Default: [detection] observers.",
)
@click.option(
    "--dual",
    "duals",
    multiple=True,
    metavar="FAST,SLOW",
    help="A fast and a slow detector together (repeatable), e.g. bandpass,ndob:beta=5: both get "
    "their own thresholds and the file records the pair for `ursafe detect`. "
    "Default: [detection] dual when no --observer is given.",
)
@click.option(
    "--threshold-kind",
    type=click.Choice(["static", "dynamic"]),
    default=None,
    help="static: constant bounds; dynamic: c0 + c1 |qd| + c2 |qdd| per joint, the tightest "
    "envelope of the collision-free estimates (LP). Default [thresholds] kind.",
)
@nonneg_option("--margin", "Relative margin (default [thresholds]).")
@nonneg_option("--abs-margin", "Absolute margin [N m].", "NM")
@nonneg_option("--warmup", "Seconds skipped per log.", "S")
@click.option(
    "--false-alarm-rate",
    "false_alarm_rate",
    default=None,
    metavar="RATE",
    help="Static bounds for this false-alarm rate per detector (e.g. 1/10h, 1/10min, 0.5/h) "
    "from an extreme-value fit of the block maxima of the collision-free estimates, with "
    "the expected rate and its 90 % interval. Default [thresholds] false_alarm_rate "
    '("" = the margin rule).',
)
@click.option(
    "--block",
    type=float,
    default=None,
    metavar="S",
    help="Block length [s] of the false-alarm fit (e.g. the task period). Default "
    "[thresholds] block (0 = one block per log).",
)
@click.option(
    "--phases",
    type=int,
    default=None,
    metavar="P",
    help="Phases per block of the false-alarm fit (--block = the task period): one fit per "
    "phase of the task. Default [thresholds] false_alarm_phases (1).",
)
@output_option("Output thresholds JSON.")
@EPS_OPTION
@detection_payload_options()
@CONFIG_OPTION
@json_flag("Also print the thresholds as JSON.")
@click.option(
    "--allow-outliers",
    is_flag=True,
    help="Do not refuse a collision-free run whose extreme is an isolated outlier "
    "(more than 10x its 99 % band; see docs/observers.md).",
)
@handle_errors
def thresholds_cmd(
    model_path: Path,
    logs: tuple[Path, ...],
    observers: tuple[str, ...],
    duals: tuple[str, ...],
    threshold_kind: str | None,
    margin: float | None,
    abs_margin: float | None,
    warmup: float | None,
    false_alarm_rate: str | None,
    block: float | None,
    phases: int | None,
    output: Path,
    friction_eps: float | None,
    config_path: Path | None,
    as_json: bool,
    allow_outliers: bool,
    payload_mass: float | None,
    payload_com: str | None,
    payload_inertia: str | None,
) -> None:
    """Static per-joint thresholds from collision-free logs (paper §3.4, Figure 8).

    Bounds exceed the extremes of each observer's estimate over all given logs by
    the margin: ub = max + margin |max| + abs_margin, lb = min - margin |min| -
    abs_margin. One log of a task gives task-specific bounds, several logs covering
    the workspace give global bounds. Without --observer: the [detection] observers,
    plus the Eq. 38 baseline `ur` when every log has target currents. With
    --false-alarm-rate the bounds are chosen for that rate instead (at least 10 blocks
    of collision-free data: several runs of the task, or --block to cut them).
    """
    from ursafe.detection.settings import DetectionSettings
    from ursafe.detection.thresholds.fit import build_thresholds
    from ursafe.io import write_json

    config = load_cli_settings(config_path)
    settings = DetectionSettings.from_config(
        config,
        margin=margin,
        abs_margin=abs_margin,
        threshold_warmup=warmup,
        threshold_kind=threshold_kind,
        false_alarm_rate=false_alarm_rate,
        block=block,
        false_alarm_phases=phases,
    )
    if allow_outliers:
        settings = settings.replace(outlier_ratio=None)
    given = payload_from_options(payload_mass, payload_com, payload_inertia)
    if given is not None:
        settings = settings.replace(payload=given)
    specs, dual_pairs = settings.threshold_detectors(observers, duals)
    from ursafe.estimation.model_file import resolve_friction_eps

    eps = resolve_friction_eps(model_path, config, friction_eps)
    model, gains, pi = inputs.load_model(model_path, eps)
    loaded = _read_free_logs(model_path, logs)
    if settings.adds_baseline(observers, duals, [lg for _, lg in loaded]):
        specs.append(settings.baseline_spec())
    progress(f"replaying {len(loaded)} log(s) through {', '.join(s.label for s in specs)}")
    doc = build_thresholds(
        model,
        gains,
        loaded,
        specs,
        settings,
        config=config,
        model_path=str(model_path),
        pi=pi,
        dual=dual_pairs,
    )
    write_json(output, doc)
    if as_json:
        click.echo(json.dumps(doc, indent=2))
        return
    _print_thresholds(doc, dual_pairs, output)


def _read_free_logs(model_path: Path, logs: tuple[Path, ...]) -> list[tuple[str, Log]]:
    """``(name, log)`` of each collision-free log, checked against the model's robot;
    the calibration warnings of each go to stderr."""
    from ursafe.experiment.log import calibration_warnings

    loaded = []
    for p in logs:
        progress(f"reading {p}")
        loaded.append((str(p), inputs.read_log(p)))
        inputs.same_robot(model_path, loaded[-1][1], p)
        for w in calibration_warnings(loaded[-1][1], str(p)):
            progress(w)
    return loaded


def _print_thresholds(doc: dict[str, Any], dual_pairs: list[list[str]], output: Path) -> None:
    """The bounds of each detector on stdout, the false-alarm fits on stderr."""
    # the result goes to stdout (progress stays on stderr)
    from ursafe.detection.specs import display_label

    for label, d in doc["detectors"].items():
        lo = ", ".join(f"{v:.2f}" for v in d["lower"])
        hi = ", ".join(f"{v:.2f}" for v in d["upper"])
        label = display_label(label, d.get("params"))
        click.echo(f"{label}: lower [{lo}] upper [{hi}] N m")
        fa = d.get("false_alarm")
        if fa:
            ci = fa["ci90_per_hour"]
            progress(
                f"{label}: expected false alarms {fa['expected_per_hour']:.3g}/h "
                f"(90 % interval {ci[0]:.3g} .. {ci[1]:.3g}/h; {fa['n_blocks']} blocks of "
                f"{fa['block_s']:.3g} s)" + "".join(f"; {n}" for n in fa["notes"])
            )
        if d.get("kind") == "dynamic":
            cu = "; ".join(
                "{:.2f} + {:.2f}|qd| + {:.2f}|qdd|".format(*c) for c in d["dynamic"]["coef_upper"]
            )
            click.echo(f"{label}: dynamic upper (before the margin) [{cu}]")
    for pair in dual_pairs:
        click.echo(f"dual detector {'+'.join(pair)}")
    click.echo(f"wrote {output}")


COMMANDS: list[click.Command] = [thresholds_cmd]
