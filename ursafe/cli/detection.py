"""CLI commands for the detection stage (thin layer over :mod:`ursafe.detection`).

``ursafe thresholds model.json FREE.h5 [FREE2.h5 ...] --observer NAME -o th.json``
computes static per-joint bounds from collision-free logs;
``ursafe detect model.json LOG.h5 --thresholds th.json [--json] [--plot out.png]``
replays a log through the thresholded observers and reports collision events.
Beyond one static threshold (docs/detection-extensions.md): the band-pass observer
``bandpass``, dual detectors ``--dual FAST,SLOW`` and time-varying thresholds
``--threshold-kind dynamic`` (or a spec suffix ``@dynamic``).
Logs are ``ursafe-log/1`` HDF5 files or real UR CSV logs (imported on the fly).
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any

import click

from ursafe.cli.common import event_note, handle_errors, jsonable, load_cli_config, progress
from ursafe.cli.options import (
    BUILTIN_DEFAULT,
    Decorator,
    config_option,
    detection_payload_options,
    friction_eps_option,
    json_flag,
    logs_argument,
    model_argument,
    observer_labels_option,
    output_option,
    payload_from_options,
    renamed_option,
    thresholds_option,
)
from ursafe.cli.options import read_log as _read_options_log
from ursafe.errors import InputError


def _load_model(path: Path, friction_eps: float | None) -> tuple[Any, Any, Any]:
    """``(model, drive_gains, pi)`` of ``model.json`` (monkeypatched in tests)."""
    from ursafe.estimation.model_file import load_model

    m = load_model(path)
    return m.dynamics(friction_eps), m.drive_gains, m.pi


def _read_log(path: Path) -> Any:
    """Read a log (monkeypatched in tests)."""
    return _read_options_log(path)


def _same_robot(model_path: Path, log: Any, log_path: Path) -> None:
    from ursafe.estimation.model_file import check_log_robot

    check_log_robot(model_path, log, str(log_path))


_config_option = config_option(
    "[observers], [thresholds], [detection]", over=BUILTIN_DEFAULT, name="config_path"
)
_eps_option = friction_eps_option()


def _finite(_ctx: click.Context, _param: click.Parameter, value: float | None) -> float | None:
    if value is not None and not math.isfinite(value):
        raise click.BadParameter(f"{value} is not a finite number")
    return value


def _nonneg(flag: str, help_text: str, metavar: str | None = None) -> Decorator:
    """A finite ``>= 0`` float option defaulting to the config (None)."""
    return click.option(
        flag,
        type=click.FloatRange(min=0.0),
        default=None,
        metavar=metavar,
        help=help_text,
        callback=_finite,
    )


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
@_nonneg("--margin", "Relative margin (default [thresholds]).")
@_nonneg("--abs-margin", "Absolute margin [N m].", "NM")
@_nonneg("--warmup", "Seconds skipped per log.", "S")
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
@_eps_option
@detection_payload_options()
@_config_option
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

    config = load_cli_config(config_path)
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
    model, gains, pi = _load_model(model_path, eps)
    loaded = []
    from ursafe.experiment.log import calibration_warnings

    for p in logs:
        progress(f"reading {p}")
        loaded.append((str(p), _read_log(p)))
        _same_robot(model_path, loaded[-1][1], p)
        for w in calibration_warnings(loaded[-1][1], str(p)):
            progress(w)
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
@_nonneg(
    "--merge-gap", "Crossings closer than this merge into one event (default [detection]).", "S"
)
@_nonneg("--warmup", "Ignore crossings in the first seconds (default [detection]).", "S")
@_nonneg("--tolerance", "Ground truth: an event may start this long after a collision ends.", "S")
@renamed_option(
    "--threads",
    old="--workers",
    type=click.IntRange(min=1),
    default=1,
    show_default=True,
    help="Threads computing the model terms of several logs (the result does not change).",
)
@_eps_option
@detection_payload_options()
@_config_option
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

    config = load_cli_config(config_path)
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
    model, gains, pi = _load_model(model_path, eps)
    if len(log_paths) > 1:
        _detect_many(
            model, gains, pi, log_paths, th, observers, combos, settings, threads, as_json,
            model_path,
        )  # fmt: skip
        return
    log_path = log_paths[0]
    progress(f"reading {log_path}")
    log = _read_log(log_path)
    _same_robot(model_path, log, log_path)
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
        for line in _summary(report):
            click.echo(line)
    sys.exit(rep.exit_code)


def _detect_many(
    model: Any,
    gains: Any,
    pi: Any,
    log_paths: tuple[Path, ...],
    th: dict[str, Any],
    observers: tuple[str, ...],
    combos: list[list[str]] | None,
    settings: Any,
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
            lg = _read_log(path)
            _same_robot(model_path, lg, path)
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
                for line in _summary(e["report"]):
                    click.echo(line)
            else:
                click.echo(f"{e['file']}: not evaluated: {e['error']}")
    code = most_severe(e["exit_code"] for e in entries)
    if code != EXIT_OK:
        raise SystemExit(code)


def _plot(
    path: Path,
    log: Any,
    est: dict[str, Any],
    th: dict[str, Any],
    report: dict[str, Any],
    joints: str | None,
) -> None:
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


def _force_text(e: dict[str, Any]) -> str:
    """The contact force of an event, or why there is none and what changes it."""
    f = e.get("force")
    if not f:
        return "no force (the model's kinematics do not match the log)"
    if f.get("peak") is None:
        return "no force (no sample of the event to solve)"
    if not f.get("valid"):
        why = f.get("note") or "the isolated link cannot carry the contact point"
        return f"no force: {why} ([isolation] contact_link, contact_point)"
    return f"|F| {f['peak']:.0f} N (cond {f['cond_at_peak']:.1f})"


def collision_line(e: dict[str, Any], report: dict[str, Any]) -> str:
    """One line per detected collision (a combined event): when, which detectors saw
    it, joints, contact link, the force or why there is none, and a flag when it
    starts at the end of the warm-up or covers the whole log (a changed condition
    rather than a contact, more likely)."""
    iso = e.get("isolation") or {}
    names = detector_names(report)
    dets = sorted({ev["observer"] for ev in report["events"]
                   if ev["t_start"] <= e["t_end"] and ev["t_end"] >= e["t_start"]})  # fmt: skip
    dets = [names.get(d, d) for d in dets]
    link = iso.get("link")
    alt = iso.get("alternatives") or []
    where = f"link {link if link is not None else '?'}" + (
        f" (or {'/'.join(map(str, alt))})" if alt else ""
    )
    line = (
        f"COLLISION at {e['t_start']:.3f} s ({', '.join(dets) or e['observer']}): joints "
        f"{','.join(map(str, e['joints']))}, contact on {where}, {_force_text(e)}"
    )
    for note in iso.get("ambiguity", []):
        line += f"; {note}"
    cov = report.get("coverage") or {}
    t_eval = cov.get("t_evaluated_from")
    span = report["t_last"] - (t_eval if t_eval is not None else report["t_first"])
    if t_eval is not None and e["t_start"] - t_eval <= WARMUP_EDGE:
        line += (
            "; FLAG: starts at the end of the warm-up (a condition there from the start: "
            "payload, friction, model?)"
        )
    if span > 0 and (e["t_end"] - e["t_start"]) >= WHOLE_LOG * span:
        line += "; FLAG: covers the whole log (a changed condition rather than a contact?)"
    return line


#: An event starting within this time of the warm-up's end is flagged [s].
WARMUP_EDGE = 0.05
#: An event covering this share of the evaluated log is flagged.
WHOLE_LOG = 0.9


def detector_names(report: dict[str, Any]) -> dict[str, str]:
    """label -> how ``detect`` prints it (:func:`~ursafe.detection.specs.display_label`:
    the label, and the parameters it ran with that the label does not say)."""
    from ursafe.detection.specs import display_label

    return {
        lab: display_label(lab, d.get("params"))
        for lab, d in (report.get("detectors") or {}).items()
    }


def _summary(report: dict[str, Any]) -> list[str]:
    names = detector_names(report)
    lines = [
        f"{report['log']}: {report['n_samples']} samples, "
        f"t = {report['t_first']:.3f} .. {report['t_last']:.3f} s"
    ]
    cov = report.get("coverage")
    if cov:
        from ursafe.detection.coverage import format_spans

        lines.append(
            f"  evaluated: {cov['n_evaluated']} samples from t = {cov['t_evaluated_from']:.3f} s "
            f"(after a {cov['warmup']:.3g} s warm-up), {100 * cov['fraction']:.1f} % coverage "
            f"of the whole log ({100 * cov.get('window_fraction', cov['fraction']):.1f} % after "
            "the warm-up)"
        )
        lines.append(f"  not evaluated: {format_spans(cov)}")
        for lab, f in (cov.get("per_detector_fraction") or {}).items():
            if f < cov["fraction"]:
                lines.append(f"  {names.get(lab, lab)}: {100 * f:.1f} % coverage of the whole log")
        for c in cov.get("unevaluated_collisions") or []:
            lines.append(
                f"  NOT EVALUATED: the labelled collision at t = {c['t_on']:.3f} .. "
                f"{c['t_off']:.3f} s lies in the {c['reason']} (exit 3)"
            )
    for lab, d in report["detectors"].items():
        lines.append(f"  {names[lab]}: {d['n_events']} event(s)")
    for e in report["events"]:
        joints = ",".join(map(str, e["joints"]))
        who = names.get(e["observer"], e["observer"])
        lines.append(
            f"    {who}: t = {e['t_start']:.3f} .. {e['t_end']:.3f} s, joints {joints}, "
            f"peak {e['peak']:.1f} N m (joint {e['peak_joint']})"
        )
    for e in report["combined"]:
        lines.append("  " + collision_line(e, report))
    fd = report["first_detection"]
    lines.append(f"  first detection: {'none' if fd is None else f'{fd:.3f} s'}")
    p = report.get("payload") or {}
    if p.get("mass"):
        com = ", ".join(f"{x:.3g}" for x in p.get("com") or (0, 0, 0))
        lines.append(f"  payload in the model: {p['mass']:.4g} kg at ({com}) m ({p.get('source')})")
    for d in report.get("drift") or []:
        who = names.get(d["detector"], d["detector"])
        for f in d.get("findings", []):
            lines.append(
                f"  DRIFT ({who}) from t = {f['t']:.3f} s, joint(s) "
                f"{','.join(map(str, f['joints']))}: {f['cause']} ({f['size']}); {f['action']}"
            )
    for lab, c in (report.get("combos") or {}).items():
        fdc = c["first_detection"]
        lines.append(
            f"  dual {lab}: {len(c['events'])} event(s), first "
            + ("none" if fdc is None else f"{fdc:.3f} s")
        )
    b = report.get("baseline")
    if b:
        if b["thresholded"]:
            lines.append(f"  baseline {b['label']} (Eq. 38): {len(b['events'])} event(s)")
            for e in b["events"]:
                lines.append(
                    f"    t = {e['t_start']:.3f} s, joints {','.join(map(str, e['joints']))}"
                )
        else:
            lines.append("  baseline (Eq. 38): no thresholds")
    gt = report.get("ground_truth")
    if gt:
        c = gt["combined"]
        delays = ", ".join(
            f"{r['delay'] * 1000:.0f} ms" if r["detected"] else "missed" for r in c["collisions"]
        )
        lines.append(
            f"  ground truth: {c['n_collisions']} collision(s), detected {c['n_detected']}, "
            f"missed {c['missed']}, false positives {c['false_positives']}"
            + (f"; delays {delays}" if delays else "")
        )
        for lab, cc in (gt.get("combos") or {}).items():
            d = ", ".join(
                f"{r['delay'] * 1000:.0f} ms" if r["detected"] else "missed"
                for r in cc["collisions"]
            )
            lines.append(
                f"  ground truth, dual {lab}: detected {cc['n_detected']}, missed {cc['missed']}, "
                f"false positives {cc['false_positives']}" + (f"; delays {d}" if d else "")
            )
    return lines


COMMANDS: list[click.Command] = [thresholds_cmd, detect_cmd]
