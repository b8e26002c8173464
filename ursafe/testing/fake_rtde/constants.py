"""The fake controller's constants: ports, fault modes, the variables it serves and
what it answers for them, the log fields it replays; its counters."""

from __future__ import annotations

import socket
import threading
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ursafe.errors import InputError
from ursafe.live.rtde import OPTIONAL_FIELDS

if TYPE_CHECKING:
    from ursafe.experiment.log import Log

RTDE_PORT = 30004
DASHBOARD_PORT = 29999

#: The fault modes of :class:`FakeController` (module docstring).
FAULTS = (
    "stall",
    "mid-packet",
    "clock-jump",
    "nan",
    "inf",
    "implausible",
    "malformed-size",
    "garbage",
    "drop",
)

#: Output variables the fake knows, with their RTDE types (RTDE Guide, controller 5.x).
RTDE_TYPES: dict[str, str] = {
    "timestamp": "DOUBLE",
    "target_q": "VECTOR6D",
    "target_qd": "VECTOR6D",
    "target_qdd": "VECTOR6D",
    "target_current": "VECTOR6D",
    "target_moment": "VECTOR6D",
    "actual_q": "VECTOR6D",
    "actual_qd": "VECTOR6D",
    "actual_current": "VECTOR6D",
    "joint_control_output": "VECTOR6D",
    "actual_TCP_pose": "VECTOR6D",
    "actual_TCP_speed": "VECTOR6D",
    "actual_TCP_force": "VECTOR6D",
    "target_TCP_pose": "VECTOR6D",
    "target_TCP_speed": "VECTOR6D",
    "actual_digital_input_bits": "UINT64",
    "joint_temperatures": "VECTOR6D",
    "actual_execution_time": "DOUBLE",
    "robot_mode": "INT32",
    "joint_mode": "VECTOR6INT32",
    "safety_mode": "INT32",
    "safety_status": "INT32",
    "actual_tool_accelerometer": "VECTOR3D",
    "speed_scaling": "DOUBLE",
    "target_speed_fraction": "DOUBLE",
    "actual_momentum": "DOUBLE",
    "actual_main_voltage": "DOUBLE",
    "actual_robot_voltage": "DOUBLE",
    "actual_robot_current": "DOUBLE",
    "actual_joint_voltage": "VECTOR6D",
    "actual_digital_output_bits": "UINT64",
    "runtime_state": "UINT32",
    "robot_status_bits": "UINT32",
    "safety_status_bits": "UINT32",
    "standard_analog_input0": "DOUBLE",
    "standard_analog_input1": "DOUBLE",
    "standard_analog_output0": "DOUBLE",
    "standard_analog_output1": "DOUBLE",
    "payload": "DOUBLE",
    "payload_cog": "VECTOR3D",
    "payload_inertia": "VECTOR6D",
    "ft_raw_wrench": "VECTOR6D",
    "actual_current_window": "VECTOR6D",
    "actual_current_as_torque": "VECTOR6D",
}

#: Output variables sent only when the log holds them (its extra of that name, (N, 6)),
#: else answered ``NOT_FOUND``: what not every controller has, and the fake must not
#: invent (the joints' temperatures; UR's own allowed current deviation [A]; the
#: current as torque [N m] of newer controllers).
FROM_LOG = {var: f.removeprefix("extra/") for var, f in OPTIONAL_FIELDS.items()}

#: Log fields behind RTDE variables.
LOG_FIELDS = {
    "actual_q": "q",
    "actual_qd": "qd",
    "actual_current": "current",
    "target_current": "current_target",
    "target_moment": "torque_target",
}

#: Constant values of a running robot: robot mode RUNNING (7), safety mode NORMAL (1),
#: runtime state PLAYING (2), speed scaling 1, every joint mode RUNNING (253; 255 is
#: idle).
_CONSTANTS = {
    "robot_mode": 7,
    "safety_mode": 1,
    "safety_status": 1,
    "runtime_state": 2,
    "speed_scaling": 1.0,
    "target_speed_fraction": 1.0,
    "joint_mode": (253,) * 6,
    "robot_status_bits": 0b1111,
    "safety_status_bits": 1,
}


def robot_model_name(robot: str) -> str:
    """The Dashboard server's answer to ``get robot model`` for a robot name
    (``ur10e`` -> ``UR10``: the Dashboard reports the size, not the series)."""
    r = robot.strip().upper()
    if r.endswith("E") and r[:-1].startswith("UR"):
        r = r[:-1]
    return r


@dataclass
class FakeStats:
    """What the fake did: connections accepted, samples sent (per connection too), and
    how many left late."""

    connections: int = 0
    samples_sent: int = 0
    #: samples sent more than one period after they were due (the fake was descheduled:
    #: the client receives them bunched, and a latest-sample poller may miss some)
    late_sends: int = 0
    per_connection: list[int] = field(default_factory=list)
    #: input data packages ignored (unknown recipe id, wrong length)
    bad_inputs: int = 0
    #: data packages not sent (fault ``drop``)
    dropped: int = 0
    started: threading.Event = field(default_factory=threading.Event)
    finished: threading.Event = field(default_factory=threading.Event)


def _log_extra(log: Log, name: str) -> Any:
    extras = getattr(log, "extras", None) or {}
    try:
        return extras.get(name, extras.get(f"extra/{name}"))
    except (AttributeError, TypeError):
        return None


def _log_payload_vectors(log: Log) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """``payload_cog`` (3) and ``payload_inertia`` (UR's 6: Ixx Iyy Izz Ixy Ixz Iyz) of
    a log's ``payload_com`` / ``payload_inertia`` attributes (zeros when absent)."""
    import json

    attrs = getattr(log, "attrs", None) or {}

    def vec(name: str) -> np.ndarray | None:
        v = attrs.get(name)
        if v is None:
            return None
        try:
            arr = np.asarray(json.loads(v) if isinstance(v, str) else v, dtype=float)
        except (TypeError, ValueError):
            raise InputError(
                f"fake controller: attribute {name!r} is not a list of numbers"
            ) from None
        if not np.all(np.isfinite(arr)):
            raise InputError(f"fake controller: attribute {name!r} is not finite")
        return arr

    com = vec("payload_com")
    cog: tuple[float, ...]
    if com is None:
        cog = (0.0, 0.0, 0.0)
    elif com.shape == (3,):
        cog = tuple(float(x) for x in com)
    else:
        raise InputError(f"fake controller: payload_com has shape {com.shape}, expected (3,)")
    inert = vec("payload_inertia")
    if inert is None:
        six: tuple[float, ...] = (0.0,) * 6
    elif inert.shape == (6,):
        six = tuple(float(x) for x in inert)
    elif inert.shape == (3, 3):
        i = inert
        six = tuple(float(x) for x in (i[0, 0], i[1, 1], i[2, 2], i[0, 1], i[0, 2], i[1, 2]))
    else:
        raise InputError(f"fake controller: payload_inertia has shape {inert.shape}")
    return cog, six


def _recv_exact(conn: socket.socket, n: int) -> bytes | None:
    buf = b""
    while len(buf) < n:
        try:
            chunk = conn.recv(n - len(buf))
        except (OSError, TimeoutError):
            return None
        if not chunk:
            return None
        buf += chunk
    return buf


def input_type(name: str) -> str:
    """The RTDE type of an input register the fake accepts (module docstring), else
    ``NOT_FOUND``."""
    if name in ("input_bit_registers0_to_31", "input_bit_registers32_to_63"):
        return "UINT32"
    for prefix, lo, hi, t in (
        ("input_bit_register_", 64, 127, "BOOL"),
        ("input_int_register_", 0, 47, "INT32"),
        ("input_double_register_", 0, 47, "DOUBLE"),
    ):
        rest = name[len(prefix) :] if name.startswith(prefix) else ""
        if rest.isdigit() and str(int(rest)) == rest and lo <= int(rest) <= hi:
            return t
    return "NOT_FOUND"


def wait_listening(host: str, timeout: float = 20.0, port: int = DASHBOARD_PORT) -> None:
    """Wait until a (fake) controller at ``host`` accepts connections on ``port`` (dashboard).

    Raises
    ------
    TimeoutError
        Nothing listened within ``timeout`` seconds.
    """
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        try:
            socket.create_connection((host, port), timeout=0.5).close()
            return
        except OSError:
            time.sleep(0.1)
    raise TimeoutError(f"fake controller at {host} did not start")
