"""CLI commands for a running robot (thin layer over :mod:`ursafe.live`).

``ursafe monitor HOST --model model.json --thresholds th.json [--record FILE.h5]``
watches a UR controller over RTDE and prints collisions as they are declared;
``ursafe record HOST -o log.h5 [--duration S]`` records it; ``ursafe fake-robot
LOG.h5 [--host 127.0.0.x]`` replays a log as a controller (RTDE + Dashboard) to try
both without a robot. See docs/monitor.md.
"""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from ursafe.cli.common import event_note, handle_errors, load_cli_config, progress
from ursafe.cli.options import (
    BUILTIN_DEFAULT,
    FILE,
    cli_robot,
    config_option,
    detection_payload_options,
    json_flag,
    load_model_and_thresholds,
    observer_labels_option,
    options,
    output_option,
    payload_from_options,
    rate_option,
    read_log,
    seconds_option,
    thresholds_option,
)
from ursafe.errors import EXIT_OK, InputError
from ursafe.testing.fake_rtde import FAULTS


def _config_option(robot_help: str) -> Any:
    """``-c/--config`` ([live], [detection]) and ``--robot``, with what the arm is here."""
    return config_option(
        "[live], [detection]", over=BUILTIN_DEFAULT, name="config_path", robot_help=robot_help
    )


def _check_output(out: Path | None) -> None:
    """A recording's path: an HDF5 name in an existing folder (an output equal to an
    input is refused for every command by ``handle_errors``)."""
    if out is None:
        return
    if out.suffix.lower() not in (".h5", ".hdf5"):
        raise InputError(f"{out}: a recording is an HDF5 file (.h5)")
    if not out.parent.is_dir():
        raise InputError(f"{out}: folder {out.parent} does not exist")


def _recorder_factory(robot: str, host: str) -> Any:
    """``make(path, first_sample)``: a recorder of the fields the controller sends, with
    the payload it is configured with (``payload_mass``, ``payload_com``,
    ``payload_inertia`` attributes, :func:`ursafe.model.payload.payload_attrs`'s form)."""
    from ursafe.live.recorder import LogRecorder, optional_fields

    fields = [
        "current_target",
        "torque_target",
        "extra/joint_control_output",
        "extra/robot_mode",
        "extra/safety_mode",
    ]

    def make(path: Path, first: dict[str, Any]) -> LogRecorder:
        mass, attrs = _payload_of(first, host)
        extra = optional_fields(first)  # what the controller has (its setup reply says)
        return LogRecorder(
            path,
            fields=fields + extra,
            robot=robot,
            payload_mass=mass,
            source=f"RTDE {host} (ursafe live recording)",
            attrs=attrs,
        )

    return make


def _payload_of(sample: dict[str, Any], host: str) -> tuple[float, dict[str, str]]:
    """The payload mass and attributes a sample reports (0 and none when it has none;
    an implausible one is warned about and left out)."""
    from ursafe.model.payload import payload_attrs, sample_payload

    p = sample_payload(sample)
    if p is None:
        if sample.get("payload_mass") is not None:
            progress(f"warning: {host}: the controller's payload is not recorded (implausible)")
        return 0.0, {}
    return p.mass, payload_attrs(p)


def _summary_line(res: Any) -> str:
    s = res.stats
    return (
        f"{s.received} samples received, {s.missed} missed ({s.gaps} gaps), {s.late} late, "
        f"{s.repeated} repeated polls, {s.invalid} invalid, {s.stream_lost} stream loss(es), "
        f"{s.clock_jumps} clock jump(s), {s.reconnects} reconnection(s)"
    )


def _fault_printer(as_json: bool) -> Any:
    """Print a span not evaluated on stdout the moment it begins (``on_fault``)."""

    def on_fault(span: Any) -> None:
        if as_json:
            click.echo(json.dumps({"type": "not_evaluated", **span.to_dict()}))
        else:
            t = "the start" if span.t_from is None else f"t = {span.t_from:.3f} s"
            click.echo(f"NOT EVALUATED from {t}: {span.reason}")

    return on_fault


#: seconds of the live view's time plots (``monitor --view``)
_VIEW_WINDOW = 10.0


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
_live_options = options(
    click.option(
        "--client",
        type=click.Choice(["socket", "ur_rtde"]),
        default=None,
        help="RTDE client: socket (default [live] client: ursafe's own in-order reader, "
        "every sample in order; a late monitor catches up instead of missing samples) or "
        "ur_rtde (the optional ur_rtde package, pip install 'ursafe[robot]'; its getters "
        "return the latest sample: it can miss samples under load).",
    ),
    rate_option(
        "RTDE output rate (default [live] frequency: 500, the e-Series rate).",
        low=1.0,
        high=500.0,
        old="--frequency",
    ),
    seconds_option("--duration", "Stop after S seconds (default: until Ctrl-C)."),
    seconds_option(
        "--idle-exit",
        "Stop when connected but no new sample came for S seconds (end of a replay).",
    ),
    seconds_option(
        "--reconnect-timeout",
        "Give up (exit 3) when a lost connection is not back within S s (default: never).",
    ),
)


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
    from ursafe.detection.settings import DetectionSettings
    from ursafe.live.detector import LiveDetector
    from ursafe.live.monitor import run_live
    from ursafe.live.rtde import check_robot_model

    if protective_stop:
        raise click.UsageError(
            "--protective-stop was removed: it uploaded ur_rtde's control script, which "
            "replaces the robot's program, and could not be tested; use "
            "--on-collision-register N with a thread of the robot's own program that stops "
            "or retracts (docs/monitor.md, 'The register reaction')"
        )
    action = _parse_action(on_collision)  # a usage error before anything else
    _check_output(record_path)
    config = load_cli_config(config_path)
    lcfg = config.get("live", {})
    reaction = _register_reaction(register, register_kind, register_hold, client, lcfg, as_json)
    ds = DetectionSettings.from_config(config)
    given = payload_from_options(payload_mass, payload_com, payload_inertia)
    if given is not None:
        ds = ds.replace(payload=given)
    client = _client(client, lcfg)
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
    view = _start_view(view_address, det) if view_address is not None else None
    try:
        if no_robot_check:
            progress("robot type NOT checked (--no-robot-check)")
        else:
            chk = check_robot_model(host, robot, int(lcfg.get("dashboard_port", 29999)))
            if not chk.ok:
                raise InputError(chk.message)
            progress(chk.message)
        if realtime:
            from ursafe.live.realtime import request_realtime

            progress(request_realtime().text())
        progress(
            f"monitoring {host} with {', '.join(det.labels)} (warm-up {det.warmup:g} s); "
            "this is a monitor, not a certified safety function"
        )

        def on_onset(o: Any, latency: float) -> None:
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

        def on_event(ev: Any) -> None:
            if as_json:
                click.echo(json.dumps({"type": "event", **ev.to_dict()}))
            else:
                click.echo(
                    f"  event {ev.observer}: t = {ev.t_start:.3f} .. {ev.t_end:.3f} s, joints "
                    f"{','.join(map(str, ev.joints))}, peak {ev.peak:.1f} N m "
                    f"(joint {ev.peak_joint}), "
                    f"contact on {event_note(ev.to_dict())}"
                )

        src = _source(client, host, rate, lcfg, inputs=reaction.variables if reaction else None)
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
            stall_timeout=float(lcfg.get("stall_timeout", 0.25)),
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


def _payload_change(text: str) -> tuple[float, float, tuple[float, float, float]]:
    """``T,MASS[,X,Y,Z]`` of ``fake-robot --payload-change``."""
    try:
        v = [float(x) for x in text.split(",")]
    except ValueError:
        v = []
    if len(v) not in (2, 5):
        raise click.BadParameter(
            f"{text!r}: expected T,MASS or T,MASS,X,Y,Z", param_hint="'--payload-change'"
        )
    com = (v[2], v[3], v[4]) if len(v) == 5 else (0.0, 0.0, 0.0)
    return v[0], v[1], com


def _stop_on_sigterm() -> None:
    """SIGTERM (``kill``, systemd) ends a live session like Ctrl-C: cleanly."""
    import signal

    def _term(*_: Any) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, _term)


def _client(client: str | None, lcfg: dict[str, Any]) -> str:
    """``--client``, else ``[live] client`` (default socket); ur_rtde must be installed
    when it is chosen."""
    client = client or str(lcfg.get("client", "socket"))
    if client == "ur_rtde":
        from ursafe.live.rtde import require_ur_rtde

        require_ur_rtde()
    return client


def _register_reaction(
    register: int | None,
    kind: str,
    hold: float,
    client: str | None,
    lcfg: dict[str, Any],
    as_json: bool,
) -> Any:
    """``--on-collision-register``'s reaction (None without it); with the ur_rtde client
    a usage error (exit 2) before anything connects: the register is written through
    ursafe's socket client's input recipe."""
    if register is None:
        return None
    chosen = client or str(lcfg.get("client", "socket"))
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


def _source(
    client: str,
    host: str,
    rate: float | None,
    lcfg: dict[str, Any],
    inputs: list[str] | None = None,
) -> Any:
    """The RTDE source at ``--rate``, else ``[live] frequency`` (500 Hz); ``inputs``:
    the input recipe's variables (socket client only)."""
    frequency = rate or float(lcfg.get("frequency", 500.0))
    if client == "socket":
        from ursafe.live.rtde_socket import SocketRTDESource

        return SocketRTDESource(host, frequency, inputs=inputs)
    from ursafe.live.rtde import RTDESource

    return RTDESource(host, frequency)


def _finish(res: Any, as_json: bool, what: str) -> None:
    """The session's last line (text or ``--json``) on stdout, then its exit code
    (docs/monitor.md: 3 not evaluated, 1 collision, 0 clear)."""
    for path in res.recordings:
        progress(f"wrote {path}")
    if not res.recordings:
        progress("no recording written: no sample was received")
    if as_json:
        click.echo(json.dumps(res.summary()))
    else:
        click.echo(_summary_line(res))
        lat = res.latency_summary()
        if lat["p50_ms"] is not None:
            click.echo(
                f"latency receipt -> decision: p50 {lat['p50_ms']:.3f} ms, "
                f"p99 {lat['p99_ms']:.3f} ms, max {lat['max_ms']:.3f} ms"
            )
        for d in res.drift:
            for f in d.get("findings", []):
                click.echo(
                    f"drift ({d['detector']}) from t = {f['t']:.3f} s, joint(s) "
                    f"{','.join(map(str, f['joints']))}: {f['cause']} ({f['size']}); {f['action']}"
                )
        click.echo(res.summary_text(what))
    if res.exit_code != EXIT_OK:
        raise SystemExit(res.exit_code)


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


@click.command("record")
@click.argument("host")
@output_option("Output ursafe-log/1 HDF5 file (flushed every second).")
@_live_options
@json_flag("Print the summary as JSON.")
@_config_option("The robot stored in the log (default: [model] robot of the config, ur10e).")
@handle_errors
def record_cmd(
    host: str,
    output: Path,
    client: str | None,
    rate: float | None,
    duration: float | None,
    idle_exit: float | None,
    reconnect_timeout: float | None,
    as_json: bool,
    config_path: Path | None,
) -> None:
    """Record a UR over RTDE: time stamp, q, qd, actual and target current, target moment.

    For identification and thresholds without UR's own recorder; the target current
    and target moment make the Eq. 38 baseline work on the recording. The payload
    mass the controller is configured with is stored. Stops at --duration, Ctrl-C, or
    --idle-exit; a lost connection is reported and retried. Exit 3 when nothing was
    received or the stream had a fault (lost, invalid samples, clock jumps), else 0.
    """
    from ursafe.live.monitor import run_live

    _check_output(output)
    config = load_cli_config(config_path)
    lcfg = config.get("live", {})
    client = _client(client, lcfg)
    src = _source(client, host, rate, lcfg)
    make = _recorder_factory(str(config["model"]["robot"]), host)
    _stop_on_sigterm()
    res = run_live(
        src,
        period=1.0 / src.frequency,
        record=make,
        record_path=output,
        duration=duration,
        idle_exit=idle_exit,
        stall_timeout=float(lcfg.get("stall_timeout", 0.25)),
        reconnect_timeout=reconnect_timeout,
        on_status=progress,
        on_fault=_fault_printer(as_json),
    )
    _finish(res, as_json, "recorded")


@click.command("fake-robot")
@click.argument("log_path", metavar="LOG.h5", type=FILE)
@click.option("--host", default=None, help="Loopback address (default [live] fake_host).")
@click.option(
    "--speed",
    type=click.FloatRange(min=0.01),
    default=1.0,
    show_default=True,
    help="Replay speed (1 = the log's rate).",
)
@click.option("--start", type=click.IntRange(min=0), default=0, help="First sample sent.")
@click.option(
    "--stop-after",
    type=click.IntRange(min=1),
    default=None,
    metavar="N",
    help="Drop the connection after N samples (to try a connection loss).",
)
@click.option("--loop", is_flag=True, help="Replay again and again (time keeps increasing).")
@click.option(
    "--robot-model",
    default=None,
    metavar="TEXT",
    help="The Dashboard's answer to 'get robot model', verbatim (default: --robot's, else "
    "the log's robot's); not with --robot.",
)
@click.option(
    "--fault",
    type=click.Choice(FAULTS),
    default=None,
    help=f"Inject one fault (docs/monitor.md): {', '.join(FAULTS)}.",
)
@click.option(
    "--fault-at",
    type=click.IntRange(min=0),
    default=0,
    show_default=True,
    metavar="N",
    help="The fault happens after N samples sent (garbage with 0: at every connection).",
)
@seconds_option(
    "--fault-seconds",
    "stall / garbage: how long (default: for good); clock-jump: how far back (default: "
    "to the log's start).",
)
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the garbage bytes.")
@click.option(
    "--payload-change",
    "payload_changes",
    multiple=True,
    metavar="T,MASS[,X,Y,Z]",
    help="From log time T [s] on, report this payload [kg] at this centre of mass [m] "
    "(a tool change set on the pendant; repeatable).",
)
@seconds_option(
    "--duration", "Stop serving after S seconds (default: at the end of the replay + 2 s)."
)
@json_flag("Print what was sent as JSON at the end.")
@_config_option("The robot the fake reports on its Dashboard (default: the log's robot).")
@handle_errors
def fake_robot_cmd(
    log_path: Path,
    host: str | None,
    speed: float,
    start: int,
    stop_after: int | None,
    loop: bool,
    robot_model: str | None,
    fault: str | None,
    fault_at: int,
    fault_seconds: float | None,
    seed: int,
    payload_changes: tuple[str, ...],
    duration: float | None,
    as_json: bool,
    config_path: Path | None,
) -> None:
    """Replay LOG as a UR controller: RTDE on HOST:30004, Dashboard on HOST:29999.

    Speaks the RTDE protocol (version negotiation, controller version, output
    recipe, start/pause, data packages at the log's timing), so `ursafe monitor
    HOST` and `ursafe record HOST` connect to it (ursafe's own client, or ur_rtde
    unchanged with --client ur_rtde). It cannot run UR's control script (no
    protective stop). --fault injects one fault of a broken controller or network,
    to try the monitor's fail-safe behaviour.
    """
    from ursafe.testing.fake_rtde import FakeController, robot_model_name

    arm = cli_robot()
    if arm is not None and robot_model is not None:
        raise click.UsageError("--robot and --robot-model both name the robot reported: give one")
    config = load_cli_config(config_path)
    host = host or str(config.get("live", {}).get("fake_host", "127.0.0.2"))
    log = read_log(log_path)
    fake = FakeController(
        log,
        host=host,
        speed=speed,
        start=start,
        stop_after=stop_after,
        loop=loop,
        robot_model=robot_model_name(arm) if arm is not None else robot_model,
        fault=fault,
        fault_at=fault_at,
        fault_seconds=fault_seconds,
        seed=seed,
        payload_changes=[_payload_change(c) for c in payload_changes],
    )
    _stop_on_sigterm()  # stop serving and report, like Ctrl-C
    with fake:
        progress(
            f"fake {fake.model_name} at {host}:30004 (RTDE) and :29999 (Dashboard), "
            f"{log.n_samples - start} samples at {1 / fake.period / 1:.0f} Hz x {speed:g}"
        )
        t0 = time.monotonic()
        try:
            while True:
                time.sleep(0.05)
                if duration is not None and time.monotonic() - t0 >= duration:
                    break
                if fake.stopped:
                    break
                if duration is None and not loop and fake.stats.finished.is_set():
                    time.sleep(2.0)
                    break
        except KeyboardInterrupt:
            pass
    st = fake.stats
    if as_json:
        click.echo(
            json.dumps(
                {
                    "host": host,
                    "samples_sent": st.samples_sent,
                    "connections": st.connections,
                    "per_connection": st.per_connection,
                    "late_sends": st.late_sends,
                    "fault": fault,
                    "fault_done": fake.fault_done.is_set(),
                    "fault_sample": fake.fault_sample,
                    "fault_ts": fake.fault_ts,
                }
            )
        )
    progress(
        f"sent {st.samples_sent} samples over {st.connections} connection(s), "
        f"{st.late_sends} more than one period late"
    )


COMMANDS: list[click.Command] = [monitor_cmd, record_cmd, fake_robot_cmd]
