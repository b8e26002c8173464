"""``ursafe monitor``: watch a running UR over RTDE (thin layer over
:func:`ursafe.live.monitor.run_live`): the detector, the robot check, the printed
collisions and events, the register reaction, ``--on-collision`` and the live view.
See docs/monitor.md."""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from ursafe.cli.common import event_note, handle_errors, load_cli_settings, progress
from ursafe.cli.live_common import (
    _check_output,
    _client,
    _config_option,
    _fault_printer,
    _finish,
    _live_options,
    _recorder_factory,
    _source,
    _stop_on_sigterm,
)
from ursafe.cli.options import (
    FILE,
    cli_robot,
    detection_payload_options,
    json_flag,
    load_model_and_thresholds,
    observer_labels_option,
    payload_from_options,
    thresholds_option,
)
from ursafe.errors import InputError

_VIEW_WINDOW = 10.0


if TYPE_CHECKING:
    from ursafe.detection.events import Event
    from ursafe.detection.settings import DetectionSettings
    from ursafe.live.detector import LiveDetector
    from ursafe.live.events import Onset
    from ursafe.settings import Settings
    from ursafe.settings.runs import LiveSection

if TYPE_CHECKING:  # click types ParamType by its value since 8.2 (not generic before)
    _AddressType = click.ParamType[tuple[str, int], str | tuple[str, int]]
else:
    _AddressType = click.ParamType


class _ViewAddress(_AddressType):
    """``--view [HOST:]PORT`` as ``(host, port)`` (HOST default 127.0.0.1)."""

    name = "[HOST:]PORT"

    def convert(
        self,
        value: str | tuple[str, int],
        param: click.Parameter | None,
        ctx: click.Context | None,
    ) -> tuple[str, int]:
        if isinstance(value, tuple):
            return value
        from ursafe.live.view.server import parse_address

        try:
            return parse_address(str(value))
        except ValueError as exc:
            self.fail(str(exc), param, ctx)


def _start_view(address: tuple[str, int], det: Any) -> Any:
    """The live view of ``--view`` serving (its URL on stderr), before anything connects;
    a port that cannot be bound is a usage error (exit 2)."""
    from ursafe.live.view import LiveView, is_loopback

    host, port = address
    view = LiveView(det.labels, det.n, window=_VIEW_WINDOW, detector=det)
    try:
        url = view.start(host, port)
    except OSError as exc:
        why = exc.strerror or str(exc)
        raise click.BadParameter(
            f"cannot serve the live view on {host}:{port}: {why}", param_hint="'--view'"
        ) from None
    if not is_loopback(host):
        progress(
            f"warning: the live view {url} is reachable from other machines and has no "
            "authentication"
        )
    progress(f"view: {url}")
    return view


def _chain(*calls: Any) -> Any:
    """One callback calling each of ``calls`` (None left out) in order."""
    chosen = [c for c in calls if c is not None]

    def call(*args: Any) -> None:
        for c in chosen:
            c(*args)

    return call


#: the options of the commands reading a robot over RTDE (monitor, record)


@click.command("monitor")
@click.argument("host")
@click.option("--model", "model_path", required=True, type=FILE, help="Identified model.json.")
@thresholds_option()
@observer_labels_option()
@click.option(
    "--record",
    "record_path",
    type=FILE,
    default=None,
    help="Also record what was received (ursafe-log/1 HDF5).",
)
@click.option(
    "--on-collision",
    "on_collision",
    default=None,
    metavar="CMD",
    help="Run CMD (no shell) at each collision, with URSAFE_T, URSAFE_JOINTS, "
    "URSAFE_OBSERVER, URSAFE_PEAK in its environment, in the background.",
)
@click.option(
    "--on-collision-register",
    "register",
    type=click.IntRange(min=0, max=127),
    default=None,
    metavar="N",
    help="At a collision write the RTDE input register N (set up as an input recipe at "
    "connection; --client socket only): bit (default) sets boolean register N "
    "(read_input_boolean_register(N) in URScript; 64..127 are RTDE clients' own), int "
    "writes integer register N (0..47) with the code of the collision's first joint "
    "(1..6). Reset when the last event closed plus --register-hold.",
)
@click.option(
    "--register-kind",
    type=click.Choice(["bit", "int"]),
    default="bit",
    show_default=True,
    help="The register of --on-collision-register: boolean (bit) or integer (int).",
)
@click.option(
    "--register-hold",
    type=click.FloatRange(min=0.0),
    default=1.0,
    show_default=True,
    metavar="S",
    help="Seconds (controller clock) the register stays set after the last event closed.",
)
@click.option(
    "--protective-stop",
    is_flag=True,
    hidden=True,
    help="Removed: use --on-collision-register N and a thread of the robot's program.",
)
@click.option(
    "--realtime",
    is_flag=True,
    help="Ask for a fixed CPU, SCHED_FIFO and locked memory where the system permits; "
    "what is refused is said, never fatal.",
)
@click.option(
    "--no-robot-check",
    is_flag=True,
    help="Do not ask the Dashboard server (port 29999) for the robot's type.",
)
@click.option(
    "--view",
    "view_address",
    type=_ViewAddress(),
    default=None,
    metavar="[HOST:]PORT",
    help="Serve a live view on http://HOST:PORT/ (HOST default 127.0.0.1; PORT 0: a free "
    "port; the URL is printed on stderr): per joint each detector's estimate against its "
    f"band over the last {_VIEW_WINDOW:g} s, collisions and events, spans not evaluated, "
    "missed samples and the stream's health, payload and drift. No authentication: a "
    "HOST that is not loopback is warned about. See docs/monitor.md, Live view.",
)
@_live_options
@json_flag("One JSON line per collision and per closed event, then a summary line.")
@detection_payload_options()
@_config_option(
    "The robot expected (default: the model's): checked against model.json's robot and "
    "the Dashboard's answer; it also selects that arm's config defaults."
)
@handle_errors
def monitor_cmd(
    host: str,
    model_path: Path,
    thresholds_path: Path,
    observers: tuple[str, ...],
    record_path: Path | None,
    on_collision: str | None,
    register: int | None,
    register_kind: str,
    register_hold: float,
    protective_stop: bool,
    realtime: bool,
    no_robot_check: bool,
    view_address: tuple[str, int] | None,
    client: str | None,
    rate: float | None,
    duration: float | None,
    idle_exit: float | None,
    reconnect_timeout: float | None,
    as_json: bool,
    config_path: Path | None,
    payload_mass: float | None,
    payload_com: str | None,
    payload_inertia: str | None,
) -> None:
    """Watch a running UR over RTDE: streaming observers and thresholds, live.

    Every new sample (500 Hz on e-Series) goes through the same observer step()
    code `ursafe detect` replays, against the thresholds file's bounds; each
    collision is printed when it is declared (time, joints, observer, peak, the
    latency from receipt to decision), each event again when it closes. The default
    client reads every sample in order (--client socket); --client ur_rtde (optional)
    can miss samples under load. Late, repeated and missed samples are counted from
    the controller's time stamp. A lost connection is reported and retried; the
    observers then start again, with the warm-up. Invalid samples (NaN, infinite,
    implausible) never reach the observers, and a clock that goes back is handled as
    a reconnection; every span not evaluated is printed at once and in the last line.
    This is a monitor, NOT a certified safety function. Exit 3 when not every sample
    was evaluated (nothing received, stream lost, invalid samples, clock jumps; even
    with a collision), else 1 when a collision was found, 0 when none.
    """
    from ursafe.live.monitor import run_live

    if protective_stop:
        raise click.UsageError(
            "--protective-stop was removed: it uploaded ur_rtde's control script, which "
            "replaces the robot's program, and could not be tested; use "
            "--on-collision-register N with a thread of the robot's own program that stops "
            "or retracts (docs/monitor.md, 'The register reaction')"
        )
    action = _parse_action(on_collision)  # a usage error before anything else
    _check_output(record_path)
    config = load_cli_settings(config_path)
    live = config.live
    reaction = _register_reaction(register, register_kind, register_hold, client, live, as_json)
    client = _client(client, live)
    det, ds, robot = _detector(
        config, observers, model_path, thresholds_path, (payload_mass, payload_com, payload_inertia)
    )
    view = _start_view(view_address, det) if view_address is not None else None
    try:
        _check_robot(host, robot, no_robot_check, live)
        if realtime:
            from ursafe.live.realtime import request_realtime

            progress(request_realtime().text())
        progress(
            f"monitoring {host} with {', '.join(det.labels)} (warm-up {det.warmup:g} s); "
            "this is a monitor, not a certified safety function"
        )
        on_onset, on_event = _printers(as_json, action)
        src = _source(client, host, rate, live, inputs=reaction.variables if reaction else None)
        if reaction is not None:
            reaction.write = src.write_inputs
            progress(
                f"collision register: {reaction.name} ({reaction.rtde_type}), set at a collision, "
                f"reset {register_hold:g} s after the last event closed"
            )
        _stop_on_sigterm()
        res = run_live(
            src,
            period=1.0 / src.frequency,
            detector=det,
            reaction=reaction,
            record=_recorder_factory(robot, host) if record_path else None,
            record_path=record_path,
            duration=duration,
            idle_exit=idle_exit,
            stall_timeout=live.stall_timeout,
            reconnect_timeout=reconnect_timeout,
            on_onset=_chain(on_onset, view and view.on_onset),
            on_event=_chain(on_event, view and view.on_event),
            on_status=_chain(progress, view and view.on_status),
            on_fault=_chain(_fault_printer(as_json), view and view.on_fault),
            on_sample=view.on_sample if view is not None else None,
            follow_payload=ds.payload is None,
            max_gap_samples=ds.max_gap_samples,
        )
        _join_actions()
        _finish(res, as_json, "evaluated")
    finally:  # every way out (an error, Ctrl-C, the exit code's SystemExit): port closed
        if view is not None:
            view.close()


def _detector(
    config: Settings,
    observers: tuple[str, ...],
    model_path: Path,
    thresholds_path: Path,
    payload: tuple[float | None, str | None, str | None],
) -> tuple[LiveDetector, DetectionSettings, str]:
    """The streaming detector of the model and thresholds files, with the config's
    [detection] settings (a payload given by option replacing the config's), and the
    robot expected."""
    from ursafe.detection.settings import DetectionSettings
    from ursafe.live.detector import LiveDetector

    ds = DetectionSettings.from_config(config)
    given = payload_from_options(*payload)
    if given is not None:
        ds = ds.replace(payload=given)
    model, gains, mf, th = load_model_and_thresholds(model_path, thresholds_path)
    robot = _expected_robot(mf)
    det = LiveDetector(
        model,
        gains,
        th,
        labels=list(observers) or None,
        merge_gap=ds.merge_gap,
        warmup=ds.warmup,
        min_samples=ds.min_samples,
        baseline=True,
        isolation=ds.isolation,
        drift=ds.drift,
        payload=ds.payload,
    )
    return det, ds, robot


def _check_robot(host: str, robot: str, skip: bool, live: LiveSection) -> None:
    """The Dashboard's robot model against the robot expected (exit 4 when another)."""
    from ursafe.live.rtde import check_robot_model

    if skip:
        progress("robot type NOT checked (--no-robot-check)")
        return
    chk = check_robot_model(host, robot, live.dashboard_port)
    if not chk.ok:
        raise InputError(chk.message)
    progress(chk.message)


def _printers(as_json: bool, action: list[str] | None) -> tuple[Any, Any]:
    """``on_onset`` (a collision's line, then ``--on-collision``) and ``on_event``."""

    def on_onset(o: Onset, latency: float) -> None:
        rec = {
            "type": "collision",
            "t": o.t,
            "joints": o.joints,
            "observer": o.observer,
            "peak": o.peak,
            "peak_joint": o.peak_joint,
            "latency_ms": latency * 1e3,
        }
        if as_json:
            click.echo(json.dumps(rec), nl=True)
        else:
            click.echo(
                f"COLLISION t = {o.t:.3f} s joints {','.join(map(str, o.joints))} "
                f"({o.observer}, peak {o.peak:.1f} N m at joint {o.peak_joint}, "
                f"latency {latency * 1e3:.2f} ms)"
            )
        if action:
            _run_action(action, o)

    def on_event(ev: Event) -> None:
        if as_json:
            click.echo(json.dumps({"type": "event", **ev.to_dict()}))
        else:
            click.echo(
                f"  event {ev.observer}: t = {ev.t_start:.3f} .. {ev.t_end:.3f} s, joints "
                f"{','.join(map(str, ev.joints))}, peak {ev.peak:.1f} N m "
                f"(joint {ev.peak_joint}), "
                f"contact on {event_note(ev.to_dict())}"
            )

    return on_onset, on_event


def _expected_robot(mf: Any) -> str:
    """The robot ``monitor`` expects: ``--robot``, which must be the model's robot
    (exit 4 otherwise, before anything connects); default the model's."""
    given = cli_robot()
    if given is None:
        return str(mf.robot_type)
    if given != str(mf.robot_type).lower():
        raise InputError(
            f"--robot {given}: the model {mf.where} is of a {mf.robot_type!r}; use the model "
            "of the robot monitored"
        )
    return given


def _register_reaction(
    register: int | None,
    kind: str,
    hold: float,
    client: str | None,
    live: LiveSection,
    as_json: bool,
) -> Any:
    """``--on-collision-register``'s reaction (None without it); with the ur_rtde client
    a usage error (exit 2) before anything connects: the register is written through
    ursafe's socket client's input recipe."""
    if register is None:
        return None
    chosen = client or live.client
    if chosen != "socket":
        raise click.UsageError(
            f"--on-collision-register needs the socket client (--client socket, the "
            f"default); --client {chosen} cannot write it"
        )
    from ursafe.live.register import RegisterReaction

    try:
        reaction = RegisterReaction(register, kind, hold)
    except InputError as exc:
        raise click.BadParameter(str(exc), param_hint="'--on-collision-register'") from None

    def said(rec: dict[str, Any]) -> None:
        if as_json:
            click.echo(json.dumps(rec))
            return
        t = "connection" if rec["t"] is None else f"t = {rec['t']:.3f} s"
        failed = "" if rec["ok"] else " (NOT written: no connection)"
        click.echo(f"REGISTER {rec['register']} = {rec['value']} at {t} ({rec['why']}){failed}")

    reaction.on_write = said
    return reaction


def _parse_action(cmd: str | None) -> list[str] | None:
    """``--on-collision CMD`` split like a shell line, at start-up: a bad quote or an
    empty command is a usage error (exit 2) before anything connects."""
    if cmd is None:
        return None
    try:
        argv = shlex.split(cmd)
    except ValueError as exc:
        raise click.BadParameter(f"{cmd!r}: {exc}", param_hint="'--on-collision'") from None
    if not argv:
        raise click.BadParameter("an empty command", param_hint="'--on-collision'")
    return argv


#: threads running --on-collision commands (joined briefly at the end)
_ACTIONS: list[Any] = []


def _child_stdout() -> Any:
    """Where an ``--on-collision`` child writes: the monitor's stderr, never its stdout
    (``--json`` stays one JSON object per line); DEVNULL without a stderr file."""
    import sys

    try:
        return sys.__stderr__.fileno() if sys.__stderr__ is not None else subprocess.DEVNULL
    except (AttributeError, OSError, ValueError):
        return subprocess.DEVNULL


def _run_action(argv: list[str], onset: Any) -> None:
    """Run the user's command in a background thread (the monitor does not wait)."""
    import threading

    env = dict(os.environ)
    env.update(
        URSAFE_T=repr(onset.t),
        URSAFE_JOINTS=",".join(map(str, onset.joints)),
        URSAFE_OBSERVER=onset.observer,
        URSAFE_PEAK=repr(onset.peak),
    )

    out = _child_stdout()

    def run() -> None:
        try:
            subprocess.run(  # noqa: S603 - the user's command, no shell
                argv, env=env, check=False, stdin=subprocess.DEVNULL, stdout=out, stderr=out
            )
        except OSError as exc:
            progress(f"warning: --on-collision {shlex.join(argv)!r} failed: {exc}")

    th = threading.Thread(target=run, daemon=True)
    th.start()
    _ACTIONS.append(th)


def _join_actions(timeout: float = 10.0) -> None:
    t0 = time.monotonic()
    for th in _ACTIONS:
        th.join(max(0.0, timeout - (time.monotonic() - t0)))
    if any(th.is_alive() for th in _ACTIONS):
        progress("warning: an --on-collision command is still running")
    _ACTIONS.clear()
