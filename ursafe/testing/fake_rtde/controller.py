"""The fake UR controller: a log replayed over RTDE (port 30004) and a minimal
Dashboard server (port 29999), with fault modes (:mod:`ursafe.testing.fake_rtde`)."""

from __future__ import annotations

import socket
import struct
import threading
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from ursafe.errors import InputError
from ursafe.live.rtde_codec import (
    TYPES,
    zeros,
)
from ursafe.testing.fake_rtde.constants import (
    _CONSTANTS,
    DASHBOARD_PORT,
    FAULTS,
    FROM_LOG,
    LOG_FIELDS,
    RTDE_PORT,
    RTDE_TYPES,
    FakeStats,
    _log_extra,
    _log_payload_vectors,
    input_type,
    robot_model_name,
)
from ursafe.testing.fake_rtde.session import rtde_session

if TYPE_CHECKING:
    from ursafe.experiment.log import Log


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
        log: Log,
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
        rtde_session(self, conn)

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
