"""A fake UR controller: an RTDE server (port 30004) and a Dashboard server (port 29999)
replaying a log at its own timing, for tests and for trying ``ursafe monitor`` without
a robot.

The RTDE side speaks the protocol of UR's "Real-Time Data Exchange (RTDE) Guide",
protocol version 2: every packet is a big-endian header ``uint16 size`` (header
included) + ``uint8 type``, then the payload. Packets, the RTDE types and data
packages are written with :mod:`ursafe.live.rtde_codec`, the codec ursafe's own RTDE
client reads them with.

===========  ==================================================  ==========================
type         client request                                      reply
===========  ==================================================  ==========================
``V`` (86)   request protocol version (uint16)                   uint8 accepted
``v`` (118)  get controller version                              4 x uint32 (major, minor,
                                                                 bugfix, build)
``O`` (79)   output setup: double frequency, names comma-sep.    uint8 recipe id + types
``I`` (73)   input setup: names comma-separated                  uint8 recipe id + types
``S`` (83)   start                                               uint8 accepted
``P`` (80)   pause                                               uint8 accepted
``M`` (77)   text message                                        (none)
``U`` (85)   input data package: uint8 recipe id + the values    (none)
===========  ==================================================  ==========================

**Inputs.** An input recipe (``I``) may name the general-purpose input registers
UR's guide documents for RTDE clients: ``input_bit_register_X`` (BOOL, X = 64..127),
``input_bit_registers0_to_31`` and ``input_bit_registers32_to_63`` (UINT32),
``input_int_register_X`` (INT32, X = 0..47) and ``input_double_register_X`` (DOUBLE,
X = 0..47). Another name is answered ``NOT_FOUND``; a register another connection's
recipe holds, or one of ``inputs_in_use`` (what a fieldbus would hold), ``IN_USE``;
either way the reply's recipe id is 0 and nothing is set up. A recipe accepted gets
id 2, 3, ... (the output recipe is 1) and its registers stay held until the
connection closes. Each input data package received is recorded in
:attr:`FakeController.received_inputs` as ``(sample_k, timestamp, name, value)`` per
variable: ``sample_k`` is the log index of the last data package the fake had sent
when the input arrived (-1 before the first) and ``timestamp`` the controller time
stamp it carried, so the input takes effect on the controller from the cycle after
``sample_k``; :attr:`FakeController.inputs` holds each register's current value (what
``read_input_boolean_register`` would read). A package of an unknown recipe id or of
the wrong length is counted (:attr:`FakeStats.bad_inputs`) and ignored.

Once started, data packages ``U`` + uint8 recipe id + the recipe's values are sent
at the log's timing: sample ``k`` leaves ``t_k - t_0`` seconds (divided by ``speed``)
after the first start, its ``timestamp`` field is the log's ``t_k``. The timeline is
the controller's, not the connection's: a client that reconnects gets the sample due
now, and the samples due while it was away are gone (as on a real controller). A recipe asked at a
frequency below the log's rate gets every ``round(rate / frequency)``-th sample (the
controller's decimation). Variables the log does not hold are sent as zeros (robot
and safety mode as running / normal, every joint mode as running); names the fake
does not know are answered ``NOT_FOUND``, as the controller does. The payload is the
log's: ``payload`` its ``payload_mass``, ``payload_cog`` its ``payload_com``
attribute (JSON list of 3), ``payload_inertia`` its ``payload_inertia`` attribute
(JSON 3x3, or UR's 6 values ``Ixx Iyy Izz Ixy Ixz Iyz``, sent as those 6);
``joint_temperatures`` is the log's ``joint_temperature`` dataset ((N, 6), deg C),
``actual_current_window`` and ``actual_current_as_torque`` its extras of those names
((N, 6)), each ``NOT_FOUND`` for a log without it (:data:`FROM_LOG`).

**Fault modes** (``fault=``, ``ursafe fake-robot --fault MODE``), each happening once,
when ``fault_at`` samples have been sent in all (``garbage`` with ``fault_at = 0``: on
every connection, instead of the handshake's replies -- a server that is no RTDE
controller):

==================  =====================================================================
``stall``           stop sending for ``fault_seconds`` (default: for good), the socket
                    stays open (a half-open connection); the controller's time goes on
``mid-packet``      send the first half of the next data package, then nothing more on
                    this connection (socket open); a new connection streams normally
``clock-jump``      the time stamps go back by ``fault_seconds`` (default: to the log's
                    first time stamp) without a disconnection: a controller restart
``nan``, ``inf``    one data package whose ``actual_current`` of joint 1 is NaN / +inf
``implausible``     one data package whose ``actual_current`` of joint 1 is 1e6 A
``malformed-size``  one packet header whose size field is 2 (< 3, the header's own
                    size), then the stream goes on
``garbage``         random bytes (``seed``) instead of packets, ``fault_seconds`` long
                    (default: for good), then the stream goes on (a client that lost
                    its place in the stream must reconnect)
``drop``            the next data package (``fault_seconds`` of them, default one) is
                    not sent, the stream goes on: packets lost, as the time stamps say
==================  =====================================================================

:attr:`FakeController.fault_done` is set once the fault happened, and
:attr:`FakeController.fault_sample` / :attr:`FakeController.fault_ts` say at which
sample of the log and which controller time stamp.

ur_rtde has no port option (it always connects to 30004), so each fake listens on
its own loopback address of ``127.0.0.0/8`` (``127.0.0.2``, ``127.0.0.3``, ...).

The Dashboard side answers the text commands ur_rtde's ``DashboardClient`` sends
(``get robot model``, ``get serial number``, ``PolyscopeVersion``, ``robotmode``,
``safetystatus``, ...) enough for the monitor's start-up check; it cannot run UR's
control script, so it cannot test a protective stop.

>>> with FakeController(log, host="127.0.0.5") as fake:   # doctest: +SKIP
...     fake.wait_started(5.0)
"""

from __future__ import annotations

import socket
import struct
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ursafe.errors import InputError
from ursafe.live.rtde import OPTIONAL_FIELDS
from ursafe.live.rtde_codec import (
    HEADER,
    PROTOCOL_VERSION,
    TYPES,
    data_struct,
    encode_data,
    pack_packet,
    zeros,
)

__all__ = [
    "FAULTS",
    "wait_listening",
    "DASHBOARD_PORT",
    "RTDE_PORT",
    "RTDE_TYPES",
    "FakeController",
    "FakeStats",
    "input_type",
    "robot_model_name",
]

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


def _log_extra(log: Any, name: str) -> Any:
    extras = getattr(log, "extras", None) or {}
    try:
        return extras.get(name, extras.get(f"extra/{name}"))
    except (AttributeError, TypeError):
        return None


def _log_payload_vectors(log: Any) -> tuple[tuple[float, ...], tuple[float, ...]]:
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


class FakeController:
    """Replay a log as a UR controller over RTDE (and a minimal Dashboard server).

    Parameters
    ----------
    log : ursafe.experiment.log.Log
        The log to replay (``t``, ``q``, ``qd``, ``current``; ``current_target`` and
        ``torque_target`` when present).
    host : str
        Loopback address to listen on (port 30004 and 29999).
    speed : float
        Replay speed (1 = the log's real rate).
    start : int
        Index of the first sample sent.
    stop_after : int, optional
        Go away (close the connection and stop serving) after sending this many
        samples in all.
    loop : bool
        Start again at the first sample after the last (timestamps keep increasing).
    controller_version : tuple of 4 ints
        What ``v`` answers (default 5.11.0).
    robot_model : str, optional
        What the Dashboard answers to ``get robot model`` (default from ``log.robot``).
    dashboard : bool
        Serve the Dashboard port too.
    fault : str, optional
        A fault mode of :data:`FAULTS` (see the module docstring).
    fault_at : int
        Samples sent (in all) before the fault happens.
    payload_changes : sequence of (t, mass, (x, y, z))
        From log time ``t`` on, the controller reports this payload (a new tool set on
        the pendant; its inertia as not configured).
    inputs_in_use : sequence of str
        Input registers answered ``IN_USE`` (held by a fieldbus, say).
    fault_seconds : float, optional
        ``stall`` / ``garbage``: how long (None: for good); ``clock-jump``: how far back
        [s] (None: to the log's first time stamp).
    seed : int
        Seed of the ``garbage`` bytes.
    record_sends : bool
        Keep ``(timestamp, time.perf_counter())`` of every data package when it was
        handed to the socket in :attr:`send_times` (the monotonic clock is the machine's:
        a client in another process can measure its latency from the send).
    """

    def __init__(
        self,
        log: Any,
        host: str = "127.0.0.2",
        speed: float = 1.0,
        start: int = 0,
        stop_after: int | None = None,
        loop: bool = False,
        controller_version: tuple[int, int, int, int] = (5, 11, 0, 0),
        robot_model: str | None = None,
        dashboard: bool = True,
        fault: str | None = None,
        fault_at: int = 0,
        fault_seconds: float | None = None,
        seed: int = 0,
        payload_changes: Any = (),
        inputs_in_use: Any = (),
        record_sends: bool = False,
    ) -> None:
        self.send_times: list[tuple[float, float]] | None = [] if record_sends else None
        if fault is not None and fault not in FAULTS:
            raise InputError(
                f"fake controller: unknown fault {fault!r} (one of {', '.join(FAULTS)})"
            )
        if fault_at < 0 or (fault_seconds is not None and not fault_seconds >= 0):
            raise InputError("fake controller: fault_at and fault_seconds must be >= 0")
        self.fault = fault
        self.fault_at = int(fault_at)
        self.fault_seconds = fault_seconds
        #: the fault happened (each fault happens once)
        self.fault_done = threading.Event()
        #: the log's sample index and the time stamp sent at the fault (None before it)
        self.fault_sample: int | None = None
        self.fault_ts: float | None = None
        self._fault_lock = threading.Lock()
        self._rng = np.random.default_rng(seed)
        self._garbage_until: float | None = None  # garbage at connection: wall-clock end
        #: how far the time stamps sent are behind the log's (clock-jump)
        self._ts_offset = 0.0
        self.t = np.asarray(log.t, dtype=float)
        if self.t.ndim != 1 or self.t.size < 2:
            raise InputError("fake controller: the log needs at least 2 samples")
        if not speed > 0:
            raise InputError(f"fake controller: speed must be > 0, got {speed}")
        if not 0 <= start < self.t.size:
            raise InputError(f"fake controller: start {start} outside the log")
        self.data: dict[str, np.ndarray] = {}
        for var, name in LOG_FIELDS.items():
            value = getattr(log, name, None)
            if value is not None:
                self.data[var] = np.asarray(value, dtype=float)
        self.payload = float(getattr(log, "payload_mass", 0.0) or 0.0)
        self.payload_cog, self.payload_inertia = _log_payload_vectors(log)
        #: (log time, mass, cog (3,)) from which the controller reports another payload
        self.payload_changes = sorted(
            (float(tc), float(m), tuple(float(x) for x in c)) for tc, m, c in payload_changes
        )
        for tc, m, c in self.payload_changes:
            if not (np.isfinite(tc) and np.isfinite(m) and m >= 0 and len(c) == 3):
                raise InputError(f"fake controller: bad payload change {(tc, m, c)}")
        for var, extra in FROM_LOG.items():
            arr = _log_extra(log, extra)
            if arr is None:
                continue
            arr = np.asarray(arr, dtype=float)
            if arr.shape != (self.t.size, 6):
                raise InputError(
                    f"fake controller: {extra} has shape {arr.shape}, expected ({self.t.size}, 6)"
                )
            self.data[var] = arr
        self.host = host
        self.speed = float(speed)
        self.start = int(start)
        self.stop_after = stop_after
        self.loop = loop
        self.version = controller_version
        self.model_name = robot_model or robot_model_name(str(getattr(log, "robot", "ur10e")))
        self.dashboard = dashboard
        self.stats = FakeStats()
        self._stop = threading.Event()
        self._socks: list[socket.socket] = []
        self._threads: list[threading.Thread] = []
        self.period = float(np.median(np.diff(self.t)))
        self._wall0: float | None = None
        self._clock_lock = threading.Lock()
        #: index of the last sample sent (-1: none yet) and the time stamp it carried
        self.last_sent = -1
        self.last_sent_ts = float("nan")
        #: every input received: (sample_k, timestamp, name, value) (module docstring)
        self.received_inputs: list[tuple[int, float, str, Any]] = []
        #: the input registers' current values, by name
        self.inputs: dict[str, Any] = {}
        self._inputs_in_use = set(inputs_in_use)
        self._input_owner: dict[str, int] = {}  # register -> connection index
        self._input_lock = threading.Lock()
        self._next_input_id = 2

    # ------------------------------------------------------------------ lifecycle
    def __enter__(self) -> FakeController:
        self.serve()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def serve(self) -> None:
        """Open the listening sockets and serve in background threads."""
        ports = [(RTDE_PORT, self._rtde_session)]
        if self.dashboard:
            ports.append((DASHBOARD_PORT, self._dashboard_session))
        for port, handler in ports:
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                s.bind((self.host, port))
            except OSError as exc:
                s.close()
                self.close()
                raise InputError(
                    f"fake controller: cannot listen on {self.host}:{port}: {exc}"
                ) from None
            s.listen(4)
            s.settimeout(0.2)
            self._socks.append(s)
            th = threading.Thread(target=self._accept, args=(s, handler), daemon=True)
            th.start()
            self._threads.append(th)

    def close(self) -> None:
        """Stop serving: close every socket (clients see the connection drop)."""
        self._stop.set()
        for s in self._socks:
            try:
                s.close()
            except OSError:
                pass
        for th in self._threads:
            th.join(timeout=2.0)
        self._socks.clear()
        self._threads.clear()

    def wait_started(self, timeout: float) -> bool:
        """Block until a client started the data stream (True) or ``timeout`` passed."""
        return self.stats.started.wait(timeout)

    @property
    def stopped(self) -> bool:
        """The fake stopped serving (:meth:`close`, or ``stop_after`` reached)."""
        return self._stop.is_set()

    # ------------------------------------------------------------------ servers
    def _accept(self, s: socket.socket, handler: Any) -> None:
        conns: list[socket.socket] = []
        while not self._stop.is_set():
            try:
                conn, _ = s.accept()
            except TimeoutError:
                continue
            except OSError:
                break
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            conns.append(conn)
            threading.Thread(target=handler, args=(conn,), daemon=True).start()
        for c in conns:
            try:
                c.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            c.close()
        try:
            s.close()  # stop listening: a client now gets "connection refused"
        except OSError:
            pass

    def _dashboard_session(self, conn: socket.socket) -> None:
        answers = {
            "get robot model": self.model_name,
            "get serial number": "20205500000",
            "polyscopeversion": "URSoftware 5.11.0.0 (fake ursafe controller)",
            "robotmode": "Robotmode: RUNNING",
            "safetymode": "Safetymode: NORMAL",
            "safetystatus": "Safetystatus: NORMAL",
            "programstate": "PLAYING <unnamed>",
            "running": "Program running: true",
            "is in remote control": "true",
            "get loaded program": "No program loaded",
        }
        try:
            conn.sendall(b"Connected: Universal Robots Dashboard Server\n")
            buf = b""
            conn.settimeout(0.2)
            while not self._stop.is_set():
                try:
                    chunk = conn.recv(1024)
                except TimeoutError:
                    continue
                if not chunk:
                    break
                buf += chunk
                while b"\n" in buf:
                    line, buf = buf.split(b"\n", 1)
                    cmd = line.decode("utf-8", "replace").strip()
                    if cmd.lower() == "quit":
                        conn.sendall(b"Disconnected\n")
                        return
                    reply = answers.get(cmd.lower(), f"could not understand: '{cmd}'")
                    conn.sendall(reply.encode() + b"\n")
        except OSError:
            pass
        finally:
            conn.close()

    def _take_fault(self, kinds: tuple[str, ...]) -> str | None:
        """The fault, if it is one of ``kinds`` and due now (each happens once)."""
        if self.fault not in kinds or self.fault_done.is_set():
            return None
        if self.fault == "garbage" and self.fault_at == 0:
            return None  # garbage at connection time: _rtde_session
        with self._fault_lock:
            if self.fault_done.is_set() or self.stats.samples_sent < self.fault_at:
                return None
            self.fault_done.set()
            return self.fault

    def _garbage(self, n: int = 256) -> bytes:
        with self._fault_lock:
            return self._rng.bytes(n)

    def _garbage_session(self, conn: socket.socket, closed: threading.Event) -> bool:
        """``garbage`` at ``fault_at = 0``: answer with random bytes while its time lasts
        (True: this connection got garbage, and is closed)."""
        if self.fault != "garbage" or self.fault_at != 0:
            return False
        now = time.monotonic()
        with self._fault_lock:
            if self._garbage_until is None:
                span = self.fault_seconds
                self._garbage_until = np.inf if span is None else now + span
                self.fault_ts, self.fault_sample = None, None
        if now >= self._garbage_until:
            return False
        self.fault_done.set()
        try:
            while not self._stop.is_set() and time.monotonic() < self._garbage_until:
                conn.sendall(self._garbage())
                try:  # read (and ignore) what the client asks
                    if not conn.recv(4096):
                        break
                except TimeoutError:
                    pass
                time.sleep(0.005)
        except OSError:
            pass
        finally:
            closed.set()
            try:
                conn.close()
            except OSError:
                pass
        return True

    def _rtde_session(self, conn: socket.socket) -> None:
        self.stats.connections += 1
        recipe: list[str] = []
        types: list[str] = []
        streaming = threading.Event()
        closed = threading.Event()  # this connection ended: its sender stops
        sender: threading.Thread | None = None
        sent = [0]
        self.stats.per_connection.append(0)
        idx = len(self.stats.per_connection) - 1
        decimate = [1]
        conn.settimeout(0.2)
        if self._garbage_session(conn, closed):
            return
        lock = threading.Lock()
        dropped = threading.Event()
        in_recipes: dict[int, tuple[list[str], struct.Struct]] = {}

        def send(data: bytes) -> bool:
            with lock:
                try:
                    conn.sendall(data)
                    return True
                except OSError:
                    return False

        try:
            while not self._stop.is_set():
                try:
                    head = conn.recv(3, socket.MSG_WAITALL)
                except TimeoutError:
                    if dropped.is_set():
                        break
                    continue
                except OSError:
                    break
                if len(head) < 3:
                    break
                size, kind = HEADER.unpack(head)
                if size < 3:  # not RTDE: the controller drops such a client
                    break
                body = _recv_exact(conn, size - 3) if size > 3 else b""
                if body is None:
                    break
                k = bytes([kind])
                if k == b"V" and len(body) >= 2:
                    (ver,) = struct.unpack(">H", body[:2])
                    send(pack_packet(b"V", struct.pack(">B", int(ver == PROTOCOL_VERSION))))
                elif k == b"v":
                    send(pack_packet(b"v", struct.pack(">IIII", *self.version)))
                elif k == b"O" and len(body) >= 8:
                    (freq,) = struct.unpack(">d", body[:8])
                    names = [n for n in body[8:].decode("ascii", "replace").split(",") if n]
                    types = [self._type(n) for n in names]
                    recipe = names
                    rate = 1.0 / self.period
                    decimate[0] = max(1, round(rate / freq)) if freq > 0 else 1
                    send(pack_packet(b"O", struct.pack(">B", 1) + ",".join(types).encode()))
                elif k == b"S":
                    ok = bool(recipe) and all(ty in TYPES for ty in types)
                    send(pack_packet(b"S", struct.pack(">B", int(ok))))
                    if ok and sender is None:
                        streaming.set()
                        sender = threading.Thread(
                            target=self._stream,
                            args=(
                                send, recipe, data_struct(types), streaming, sent, idx,
                                decimate[0], dropped, closed,
                            ),
                            daemon=True,
                        )  # fmt: skip
                        sender.start()
                    elif ok:
                        streaming.set()
                elif k == b"P":
                    streaming.clear()
                    send(pack_packet(b"P", struct.pack(">B", 1)))
                elif k == b"I":
                    names = [n for n in body.decode("ascii", "replace").split(",") if n]
                    rid, itypes = self._input_setup(names, idx)
                    if rid:
                        in_recipes[rid] = (names, data_struct(itypes))
                    send(pack_packet(b"I", struct.pack(">B", rid) + ",".join(itypes).encode()))
                elif k == b"U":
                    self._input_data(body, in_recipes)
                # text messages ('M') and unknown types: no reply
        finally:
            streaming.clear()
            closed.set()
            with self._input_lock:  # this connection's registers are free again
                for n in [n for n, o in self._input_owner.items() if o == idx]:
                    del self._input_owner[n]
            try:
                conn.close()
            except OSError:
                pass

    def _input_setup(self, names: list[str], conn: int) -> tuple[int, list[str]]:
        """``(recipe id, types)`` of an input recipe (id 0: refused, nothing held)."""
        with self._input_lock:
            types = []
            for n in names:
                t = input_type(n)
                if t != "NOT_FOUND" and (
                    n in self._inputs_in_use or self._input_owner.get(n, conn) != conn
                ):
                    t = "IN_USE"
                types.append(t)
            if not names or any(t not in TYPES for t in types):
                return 0, types
            for n in names:
                self._input_owner[n] = conn
                self.inputs.setdefault(n, zeros(input_type(n))[0])
            rid = self._next_input_id
            self._next_input_id = min(255, rid + 1)
            return rid, types

    def _input_data(self, body: bytes, recipes: dict[int, tuple[list[str], struct.Struct]]) -> None:
        """Record an input data package (module docstring), with the sample it came at."""
        rec = recipes.get(body[0]) if body else None
        if rec is None or len(body) != rec[1].size:
            self.stats.bad_inputs += 1
            return
        k, ts = self.last_sent, self.last_sent_ts
        vals = rec[1].unpack(body)[1:]
        with self._input_lock:
            for n, v in zip(rec[0], vals, strict=True):
                self.inputs[n] = v
                self.received_inputs.append((k, ts, n, v))

    def _type(self, name: str) -> str:
        """The RTDE type of an output variable, ``NOT_FOUND`` when the fake has none."""
        if name in FROM_LOG and name not in self.data:
            return "NOT_FOUND"  # the log does not hold it: the fake does not invent it
        return RTDE_TYPES.get(name, "NOT_FOUND")

    def _values(self, var: str, k: int, t: float) -> Any:
        if var == "timestamp":
            return (t,)
        if var in self.data:
            return tuple(self.data[var][k])
        if var in ("payload", "payload_cog", "payload_inertia"):
            mass, cog, inertia = self.payload, self.payload_cog, self.payload_inertia
            for tc, m, c in self.payload_changes:  # the setting in force at time t
                if self.t[k] >= tc - 1e-9:
                    mass, cog, inertia = m, c, (0.0,) * 6
            return {"payload": (mass,), "payload_cog": cog, "payload_inertia": inertia}[var]
        if var in _CONSTANTS:
            v = _CONSTANTS[var]
            return v if isinstance(v, tuple) else (v,)
        return zeros(RTDE_TYPES[var])

    def _position(self, now: float) -> tuple[int, int]:
        """``(lap, k)``: the next sample due at wall-clock ``now`` on the controller's
        own timeline (it runs from the first start, whoever is connected)."""
        if self._wall0 is None:
            self._wall0 = now
        elapsed = (now - self._wall0) * self.speed + (self.t[self.start] - self.t[0])
        span = self.t[-1] - self.t[0] + self.period
        lap = int(elapsed // span) if self.loop else 0
        k = int(np.searchsorted(self.t - self.t[0], elapsed - lap * span, side="left"))
        return lap, k

    def _hold(self, seconds: float | None, closed: threading.Event) -> bool:
        """Wait ``seconds`` (None: for good) or until the fake stops or the connection
        ends; True when the wait ran out (the stream may go on)."""
        t_end = None if seconds is None else time.monotonic() + seconds
        while not self._stop.is_set() and not closed.is_set():
            if t_end is not None and time.monotonic() >= t_end:
                return True
            time.sleep(0.005)
        return False

    def _stream(
        self,
        send: Any,
        recipe: list[str],
        layout: struct.Struct,
        streaming: threading.Event,
        sent: list[int],
        idx: int,
        step: int,
        dropped: threading.Event,
        closed: threading.Event,
    ) -> None:
        self.stats.started.set()
        N = self.t.size
        span = self.t[-1] - self.t[0] + self.period
        with self._clock_lock:
            lap, k = self._position(time.perf_counter())
        i_cur = recipe.index("actual_current") if "actual_current" in recipe else None
        while not self._stop.is_set() and not closed.is_set():
            if k >= N:
                if not self.loop:
                    self.stats.finished.set()  # the end of the replay
                    break
                k, lap = k - N, lap + 1
            ts = float(self.t[k] + lap * span)
            due = self._wall0 + (ts - self.t[self.start]) / self.speed
            while True:
                wait = due - time.perf_counter()
                if wait <= 0 or self._stop.is_set():
                    break
                time.sleep(min(wait, 0.002) if wait > 0.0005 else 0)
            if not streaming.is_set():  # paused: the controller's time goes on
                time.sleep(0.001)
                lap, k = self._position(time.perf_counter())
                continue
            fault = self._take_fault(FAULTS)
            if fault is not None:
                self.fault_sample, self.fault_ts = k, ts - self._ts_offset
            if fault == "clock-jump":
                back = ts - self._ts_offset - self.t[0]
                self._ts_offset += back if self.fault_seconds is None else self.fault_seconds
            if fault == "drop":  # these packages are lost: the next one says so
                n_drop = 1
                if self.fault_seconds is not None:
                    n_drop = max(1, int(round(self.fault_seconds / self.period)))
                self.stats.dropped += n_drop
                k += step * n_drop
                continue
            values = [self._values(v, k, ts - self._ts_offset) for v in recipe]
            if fault in ("nan", "inf", "implausible") and i_cur is not None:
                bad = {"nan": np.nan, "inf": np.inf, "implausible": 1e6}[fault]
                values[i_cur] = (bad, *values[i_cur][1:])
            packet = pack_packet(b"U", encode_data(layout, 1, values))
            if fault in ("stall", "garbage"):
                if fault == "stall":
                    ok = self._hold(self.fault_seconds, closed)
                else:
                    t_end = (
                        None
                        if self.fault_seconds is None
                        else time.monotonic() + self.fault_seconds
                    )
                    ok = True
                    while not self._stop.is_set() and not closed.is_set():
                        if t_end is not None and time.monotonic() >= t_end:
                            break
                        if not send(self._garbage(len(packet))):
                            ok = False
                            break
                        time.sleep(self.period / self.speed)
                    ok = ok and not self._stop.is_set() and not closed.is_set()
                if not ok:
                    break
                lap, k = self._position(time.perf_counter())  # the controller's time went on
                continue
            if fault == "mid-packet":
                send(packet[: len(packet) // 2])
                self._hold(None, closed)  # nothing more on this connection
                break
            if fault == "malformed-size":
                send(struct.pack(">HB", 2, ord("U")))  # size 2 < 3: no valid packet
            if time.perf_counter() - due > self.period / self.speed:
                self.stats.late_sends += 1
            # said before the send: an input the client sends on this sample is recorded
            # with it, never with the one before
            self.last_sent, self.last_sent_ts = k, ts - self._ts_offset
            if not send(packet):
                break
            if self.send_times is not None:
                self.send_times.append((ts - self._ts_offset, time.perf_counter()))
            sent[0] += 1
            self.stats.samples_sent += 1
            self.stats.per_connection[idx] += 1
            k += step
            if self.stop_after is not None and self.stats.samples_sent >= self.stop_after:
                dropped.set()  # the controller goes away: it stops serving
                self._stop.set()
                self.stats.finished.set()
                break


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
