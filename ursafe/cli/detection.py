"""``ursafe detect``: replay logs through thresholded observers and report collision
events (thin layer over :mod:`ursafe.detection`).

``ursafe detect model.json LOG.h5 --thresholds th.json [--json] [--plot out.png]``
replays a log through the thresholded observers (the thresholds of
``ursafe thresholds``, :mod:`ursafe.cli.thresholds`) and reports collision events;
the text report is :mod:`ursafe.cli.detect_text`. Logs are ``ursafe-log/1`` HDF5
files or real UR CSV logs (imported on the fly).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from ursafe.cli import detection_inputs as inputs
from ursafe.cli.common import event_note, handle_errors, jsonable, load_cli_settings, progress
from ursafe.cli.detect_text import (
    WARMUP_EDGE,
    WHOLE_LOG,
    collision_line,
    detector_names,
    summary,
)
from ursafe.cli.detection_inputs import CONFIG_OPTION, EPS_OPTION, nonneg_option
from ursafe.cli.options import (
    detection_payload_options,
    json_flag,
    logs_argument,
    model_argument,
    observer_labels_option,
    payload_from_options,
    renamed_option,
    thresholds_option,
)
from ursafe.errors import InputError

if TYPE_CHECKING:
    import numpy as np

    from ursafe.detection.settings import DetectionSettings
    from ursafe.experiment.log import Log
    from ursafe.observers.dynamics import DynamicsModel

__all__ = ["COMMANDS", "WARMUP_EDGE", "WHOLE_LOG", "collision_line", "detect_cmd", "detector_names"]


@click.command("detect")
@model_argument()
@logs_argument("LOG.h5 [LOG.h5 ...]", name="log_paths")
@thresholds_option("Thresholds JSON (ursafe thresholds).")
@observer_labels_option()
@click.option(
    "--dual",
    "duals",
    multiple=True,
    metavar="FAST,SLOW",
    help="Report a dual detector (repeatable): two labels of the thresholds file, firing at "
    "the first detection of either. Default: the file's dual list, then [detection] dual.",
)
@json_flag("Print the report as JSON on stdout.")
@click.option(
    "--plot",
    "plot_path",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    metavar="FILE.png",
    help="Write a figure of the estimates, thresholds and detections (PNG/PDF/SVG).",
)
@click.option("--joints", default=None, metavar="2,4", help="Joints to plot (default all).")
@nonneg_option(
    "--merge-gap", "Crossings closer than this merge into one event (default [detection]).", "S"
)
@nonneg_option("--warmup", "Ignore crossings in the first seconds (default [detection]).", "S")
@nonneg_option(
    "--tolerance", "Ground truth: an event may start this long after a collision ends.", "S"
)
@renamed_option(
    "--threads",
    old="--workers",
    type=click.IntRange(min=1),
    default=1,
    show_default=True,
    help="Threads computing the model terms of several logs (the result does not change).",
)
@EPS_OPTION
@detection_payload_options()
@CONFIG_OPTION
@handle_errors
def detect_cmd(
    model_path: Path,
    log_paths: tuple[Path, ...],
    thresholds_path: Path,
    observers: tuple[str, ...],
    duals: tuple[str, ...],
    as_json: bool,
    plot_path: Path | None,
    joints: str | None,
    merge_gap: float | None,
    warmup: float | None,
    tolerance: float | None,
    friction_eps: float | None,
    config_path: Path | None,
    threads: int,
    payload_mass: float | None,
    payload_com: str | None,
    payload_inertia: str | None,
) -> None:
    """Replay LOG through thresholded observers and report collision events.

    Each event: start time (the detection instant), end time, the 1-based joints
    that crossed, the observer, the peak estimate [N m]; times are in the log's own
    time base. With ground truth in the log (`collision`, `tau_ext`), also the
    detection delay per collision, missed collisions and false positives. With
    target currents, the controller's own estimate diag(K)(I_target - I_real)
    (Eq. 38) is reported beside as a baseline.

    With several logs they are replayed together (the observers vectorised across
    logs), one report per log; --json prints a list of {"file", "exit_code", "report"}
    (or "error" for a log that could not be read or evaluated), and the exit code is
    the most severe of the logs' (1: a collision in some log; 3: a log not evaluated;
    4: a log that could not be read).
    """
    if len(log_paths) > 1 and plot_path is not None:
        raise click.UsageError("--plot draws one log: give one LOG with --plot")
    from ursafe.detection.engine import detect_log
    from ursafe.detection.settings import DetectionSettings
    from ursafe.detection.thresholds.file import read_thresholds

    config = load_cli_settings(config_path)
    settings = DetectionSettings.from_config(
        config, merge_gap=merge_gap, warmup=warmup, tolerance=tolerance
    )
    given = payload_from_options(payload_mass, payload_com, payload_inertia)
    if given is not None:
        settings = settings.replace(payload=given)
    from ursafe.io import malformed_as_input_error

    with malformed_as_input_error(thresholds_path, "thresholds file"):
        th = read_thresholds(thresholds_path)
    combos = settings.detect_combos(th, duals)
    if friction_eps is None:
        eps = th.get("friction_eps")
    else:
        eps = friction_eps if friction_eps > 0 else None
    model, gains, pi = inputs.load_model(model_path, eps)
    if len(log_paths) > 1:
        _detect_many(
            model, gains, pi, log_paths, th, observers, combos, settings, threads, as_json,
            model_path,
        )  # fmt: skip
        return
    log_path = log_paths[0]
    progress(f"reading {log_path}")
    log = inputs.read_log(log_path)
    inputs.same_robot(model_path, log, log_path)
    rep, est = detect_log(
        model,
        gains,
        log,
        th,
        settings,
        labels=list(observers) or None,
        log_name=str(log_path),
        pi=pi,
        combos=combos,
    )
    report = rep.to_dict()
    for w in report["warnings"]:
        progress(f"warning: {w}")
    if plot_path is not None:
        _plot(plot_path, log, est, th, report, joints)
        progress(f"wrote {plot_path}")
    if as_json:
        click.echo(json.dumps(jsonable(report), indent=2))
    else:
        for line in summary(report):
            click.echo(line)
    sys.exit(rep.exit_code)


def _detect_many(
    model: DynamicsModel,
    gains: np.ndarray,
    pi: np.ndarray | None,
    log_paths: tuple[Path, ...],
    th: dict[str, Any],
    observers: tuple[str, ...],
    combos: list[list[str]] | None,
    settings: DetectionSettings,
    threads: int,
    as_json: bool,
    model_path: Path,
) -> None:
    """``detect`` over several logs: one report each, exit code the most severe."""
    from ursafe.detection.engine import detect_logs
    from ursafe.errors import EXIT_BAD_INPUT, EXIT_OK, UrsafeError, most_severe

    entries: list[dict[str, Any]] = [{"file": str(p)} for p in log_paths]
    logs, idx = [], []
    for k, path in enumerate(log_paths):
        progress(f"reading {path}")
        try:
            lg = inputs.read_log(path)
            inputs.same_robot(model_path, lg, path)
            logs.append(lg)
            idx.append(k)
        except (UrsafeError, OSError, ValueError) as exc:
            msg = str(exc) if str(path) in str(exc) else f"{path}: {exc}"
            code = exc.exit_code if isinstance(exc, UrsafeError) else EXIT_BAD_INPUT
            entries[k].update(exit_code=code, error=msg)
    progress(f"replaying {len(logs)} log(s) together")
    reports = detect_logs(
        model,
        gains,
        logs,
        th,
        settings,
        labels=list(observers) or None,
        log_names=[str(log_paths[k]) for k in idx],
        pi=pi,
        combos=combos,
        workers=threads,
        errors="report",
    )
    for k, rep in zip(idx, reports, strict=True):
        if rep.error is not None:
            entries[k].update(exit_code=rep.exit_code, error=rep.error)
        else:
            entries[k].update(exit_code=rep.exit_code, report=rep.to_dict())
    for e in entries:
        for w in e.get("report", {}).get("warnings", []):
            progress(f"warning: {e['file']}: {w}")
        if "error" in e:
            progress(f"error: {e['error']}")
    if as_json:
        click.echo(json.dumps(jsonable(entries), indent=2))
    else:
        for e in entries:
            if "report" in e:
                for line in summary(e["report"]):
                    click.echo(line)
            else:
                click.echo(f"{e['file']}: not evaluated: {e['error']}")
    code = most_severe(e["exit_code"] for e in entries)
    if code != EXIT_OK:
        raise SystemExit(code)


def _plot(
    path: Path,
    log: Log,
    est: dict[str, Any],
    th: dict[str, Any],
    report: dict[str, Any],
    joints: str | None,
) -> None:
    """``--plot``: the estimates, bounds, events and notes of one log's report."""
    from ursafe.detection.engine import event_objects
    from ursafe.detection.events import collision_intervals
    from ursafe.detection.plots import plot_estimates

    sel = None
    if joints:
        try:
            sel = [int(j) for j in joints.split(",") if j.strip()]
        except ValueError:
            raise InputError(f"--joints: expected a list like 2,4, got {joints!r}") from None
    bounds = {lab: th_.bounds(log.t, log.qd) for lab, th_ in th["detectors"].items() if lab in est}
    events = event_objects(report["events"])
    if report.get("baseline"):
        events += event_objects(report["baseline"]["events"])
    coll = getattr(log, "collision", None)
    plot_estimates(
        path,
        log.t,
        est,
        thresholds=bounds,
        events=events,
        joints=sel,
        collisions=collision_intervals(log.t, coll) if coll is not None else None,
        tau_ext=getattr(log, "tau_ext", None),
        title=Path(report["log"]).name,
        notes=[(e["t_start"], event_note(e)) for e in report["combined"]],
    )


COMMANDS: list[click.Command] = [detect_cmd]
