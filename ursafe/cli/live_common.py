"""What the live commands share (``monitor``, ``record``, ``fake-robot``): their
``-c``/``--robot`` option, the RTDE client and its source, the recording, the
session's last lines and SIGTERM handled like Ctrl-C."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from ursafe.cli.common import progress
from ursafe.cli.options import (
    BUILTIN_DEFAULT,
    config_option,
    options,
    rate_option,
    seconds_option,
)
from ursafe.errors import EXIT_OK, InputError

if TYPE_CHECKING:
    from ursafe.settings.runs import LiveSection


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


def _stop_on_sigterm() -> None:
    """SIGTERM (``kill``, systemd) ends a live session like Ctrl-C: cleanly."""
    import signal

    def _term(*_: Any) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, _term)


def _client(client: str | None, live: LiveSection) -> str:
    """``--client``, else ``[live] client`` (default socket); ur_rtde must be installed
    when it is chosen."""
    client = client or live.client
    if client == "ur_rtde":
        from ursafe.live.rtde import require_ur_rtde

        require_ur_rtde()
    return client


def _source(
    client: str,
    host: str,
    rate: float | None,
    live: LiveSection,
    inputs: list[str] | None = None,
) -> Any:
    """The RTDE source at ``--rate``, else ``[live] frequency`` (500 Hz); ``inputs``:
    the input recipe's variables (socket client only)."""
    frequency = rate or live.frequency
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
