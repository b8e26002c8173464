"""CLI commands for a running robot (thin layer over :mod:`ursafe.live`).

``ursafe monitor HOST --model model.json --thresholds th.json [--record FILE.h5]``
watches a UR controller over RTDE and prints collisions as they are declared;
``ursafe record HOST -o log.h5 [--duration S]`` records it; ``ursafe fake-robot
LOG.h5 [--host 127.0.0.x]`` replays a log as a controller (RTDE + Dashboard) to try
both without a robot. See docs/monitor.md.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import click

from ursafe.cli.common import handle_errors, load_cli_settings, progress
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
from ursafe.cli.monitor import monitor_cmd
from ursafe.cli.options import (
    FILE,
    cli_robot,
    json_flag,
    output_option,
    read_log,
    seconds_option,
)
from ursafe.testing.fake_rtde import FAULTS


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
    config = load_cli_settings(config_path)
    live = config.live
    client = _client(client, live)
    src = _source(client, host, rate, live)
    make = _recorder_factory(config.model.robot, host)
    _stop_on_sigterm()
    res = run_live(
        src,
        period=1.0 / src.frequency,
        record=make,
        record_path=output,
        duration=duration,
        idle_exit=idle_exit,
        stall_timeout=live.stall_timeout,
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
    host = host or load_cli_settings(config_path).live.fake_host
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
