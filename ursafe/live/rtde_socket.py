"""A minimal in-order RTDE client (no ur_rtde): every data package, none overwritten.

ur_rtde's getters return the *latest* sample its background thread received: when
the monitor's process is descheduled for longer than a period (2 ms at 500 Hz), or
the controller's packets arrive bunched, a poller misses samples. This client reads
the RTDE stream itself (UR's "Real-Time Data Exchange (RTDE) Guide", protocol
version 2: ``V`` version, ``v`` controller version, ``O`` output setup, optionally
``I`` input setup, ``S`` start, then ``U`` data packages; with ``inputs`` it writes
input data packages too, :meth:`SocketRTDESource.write_inputs`) and hands out every
package in order: TCP buffers what arrives while the process is not running, so a late
monitor catches up instead of dropping (latency grows, nothing is lost). Same interface as
:class:`~ursafe.live.rtde.RTDESource`; ``ursafe monitor --client socket``.

**Bounded by design.** No read blocks for long: every wait is a ``select`` with a
timeout (``poll_timeout`` while streaming, ``reply_timeout`` for the whole of each
handshake reply, however much else the server sends meanwhile), so the monitor's loop
always gets control back to check its stop flag and its stream deadline (a half-open
connection, a stall in the middle of a packet). What is not RTDE raises
:class:`RTDEProtocolError` (a :class:`ConnectionError`; the monitor then drops the
connection and reconnects), never an endless loop:

* a packet whose size field is below 3 (the header's own size);
* a data package (``U``) whose length or recipe id is not the recipe's;
* while streaming, a packet of another type than ``U`` or ``M`` (text message), or
  more than :data:`MAX_SKIPPED` text messages in a row;
* a setup reply (``O``) that is empty, not ASCII, or lists another number of
  types than the variables asked.

The pure functions :func:`split_packet`, :func:`parse_setup` and
:func:`decode_data` are the packet reader (fuzzed by the tests); they, the packet
writer and the table of RTDE types are :mod:`ursafe.live.rtde_codec`, which the fake
controller (:mod:`ursafe.testing.fake_rtde`) uses too.
"""

from __future__ import annotations

import math
import select
import socket
import struct
import time
from collections import deque
from typing import Any

import numpy as np

from ursafe.errors import InputError
from ursafe.live.rtde import OPTIONAL_FIELDS, OPTIONAL_VARIABLES, RTDE_VARIABLES
from ursafe.live.rtde_codec import (
    PROTOCOL_VERSION,
    TYPES,
    Recipe,
    RTDEProtocolError,
    decode_data,
    encode_data,
    pack_packet,
    parse_setup,
    setup_types,
    split_packet,
)

__all__ = [
    "MAX_SKIPPED",
    "RTDEProtocolError",
    "Recipe",
    "SocketRTDESource",
    "decode_data",
    "parse_setup",
    "split_packet",
]

#: Non-data packets (text messages) accepted in a row while streaming.
MAX_SKIPPED = 64


class SocketRTDESource:
    """In-order RTDE samples from ``host:port`` (see the module docstring).

    ``variables`` default to :data:`~ursafe.live.rtde.RTDE_VARIABLES`; with
    ``optional`` the variables of :data:`~ursafe.live.rtde.OPTIONAL_VARIABLES` are
    asked too and kept when the controller has them.
    """

    def __init__(
        self,
        host: str,
        frequency: float = 500.0,
        variables: list[str] | None = None,
        port: int = 30004,
        poll_timeout: float = 0.005,
        reply_timeout: float = 2.0,
        optional: bool = True,
        inputs: list[str] | None = None,
    ) -> None:
        self.host = host
        self.port = port
        self.frequency = float(frequency)
        self.variables = list(variables or RTDE_VARIABLES)
        self.optional = optional and variables is None
        self.poll_timeout = poll_timeout
        self.reply_timeout = reply_timeout
        self._sock: socket.socket | None = None
        self._buf = b""
        #: [bytes of that recv still in the buffer, its time.perf_counter()]
        self._rx: deque[list[Any]] = deque()
        #: time.perf_counter() when the last packet returned had arrived (its last
        #: byte's recv); the monitor's latency runs from here
        self.received_at: float | None = None
        self._alive = False
        self._last_ts = float("nan")
        self._pending: dict[str, Any] | None = None
        self._recipe: Recipe | None = None
        self._payload: float | None = None
        #: the optional variables the controller has (after connect)
        self.available: list[str] = []
        #: why the last connection was dropped (a protocol error), "" if none
        self.error = ""
        #: input variables written by :meth:`write_inputs` (an ``I`` recipe set up at
        #: each connection, before the start)
        self.inputs = list(inputs or [])
        self._input_recipe: Recipe | None = None

    # ---------------------------------------------------------------- protocol
    def _send(self, kind: bytes, payload: bytes = b"") -> None:
        assert self._sock is not None
        self._sock.sendall(pack_packet(kind, payload))

    def _fail(self, exc: RTDEProtocolError) -> RTDEProtocolError:
        self._alive = False
        self.error = f"RTDE {self.host}:{self.port}: {exc}"
        return RTDEProtocolError(self.error)

    def _packet(self, timeout: float) -> tuple[bytes, bytes] | None:
        """The next packet ``(type, body)``, or None when none completed within
        ``timeout`` [s] (or the connection closed)."""
        t_end = time.monotonic() + timeout
        while True:
            size = len(self._buf)
            try:
                pkt, self._buf = split_packet(self._buf)
            except RTDEProtocolError as exc:
                raise self._fail(exc) from None
            if pkt is not None:
                self._consumed(size - len(self._buf))
                return pkt
            if self._sock is None or not self._alive:
                return None
            left = max(0.0, t_end - time.monotonic())
            try:
                ready, _, _ = select.select([self._sock], [], [], left)
            except (OSError, ValueError):
                ready = []
                self._alive = False
            if not ready:
                return None
            try:
                chunk = self._sock.recv(65536)
            except OSError:
                chunk = b""
            if not chunk:
                self._alive = False
                return None
            self._rx.append([len(chunk), time.perf_counter()])
            self._buf += chunk

    def _consumed(self, n: int) -> None:
        """``n`` bytes of the buffer made a packet: :attr:`received_at` is the time of
        the ``recv`` that brought its last byte (not when it was read from the buffer:
        a late process does not hide its own queue)."""
        rx = self._rx
        while n > 0 and rx:
            take = min(rx[0][0], n)
            n -= take
            self.received_at = rx[0][1]
            if take == rx[0][0]:
                rx.popleft()
            else:
                rx[0][0] -= take

    def _reply(self, kind: bytes) -> bytes:
        """The body of the next ``kind`` packet, within ``reply_timeout`` in all."""
        t_end = time.monotonic() + self.reply_timeout
        while True:
            left = t_end - time.monotonic()
            pkt = self._packet(left) if left > 0 else None
            if pkt is None:
                raise ConnectionError(
                    f"RTDE {self.host}:{self.port}: no {kind.decode()!r} reply within "
                    f"{self.reply_timeout:g} s"
                )
            if pkt[0] == kind:
                return pkt[1]

    def _optional_found(self, names: list[str]) -> list[str]:
        """Ask the recipe with every optional variable; those answered ``NOT_FOUND``
        are left out (the recipe is set up again without them)."""
        full = names + OPTIONAL_VARIABLES
        self._send(b"O", struct.pack(">d", self.frequency) + ",".join(full).encode())
        types = setup_types(self._reply(b"O"), len(full))
        return [
            n for n, t in zip(full, types, strict=True) if n in OPTIONAL_VARIABLES and t in TYPES
        ]

    def _setup(self, names: list[str]) -> Recipe:
        self._send(b"O", struct.pack(">d", self.frequency) + ",".join(names).encode())
        return parse_setup(self._reply(b"O"), names)

    def _setup_inputs(self) -> Recipe:
        """The input recipe (``I``: the names, comma-separated; the reply: uint8 recipe
        id + the types). A variable answered ``NOT_FOUND`` (no such input) or
        ``IN_USE`` (another RTDE client or the fieldbus writes it) is refused for good:
        :class:`~ursafe.errors.InputError`, not a connection error to retry."""
        body = self._reply_to(b"I", ",".join(self.inputs).encode())
        types = setup_types(body, len(self.inputs))
        bad = [f"{n}: {t}" for n, t in zip(self.inputs, types, strict=True) if t not in TYPES]
        if bad or body[0] == 0:
            why = "; ".join(bad) or "recipe id 0"
            hint = ""
            if "IN_USE" in why:
                hint = " (IN_USE: another RTDE client or the fieldbus writes it)"
            raise InputError(f"RTDE {self.host}: the controller refused the input {why}{hint}")
        return parse_setup(body, self.inputs)

    def _reply_to(self, kind: bytes, payload: bytes) -> bytes:
        self._send(kind, payload)
        return self._reply(kind)

    def write_inputs(self, values: list[tuple[Any, ...]]) -> bool:
        """Send the input data package (``U`` + the input recipe's id + ``values``, a
        tuple per variable of :attr:`inputs`); False when it could not be sent (no
        connection, no input recipe, the socket failed: the connection is then down)."""
        r = self._input_recipe
        if r is None or self._sock is None or not self._alive:
            return False
        try:
            self._sock.sendall(pack_packet(b"U", encode_data(r.struct, r.recipe_id, values)))
        except OSError:
            self._alive = False
            return False
        return True

    def connect(self) -> None:
        self.close()
        self.error = ""
        try:
            self._sock = socket.create_connection((self.host, self.port), timeout=2.0)
        except OSError as exc:
            raise ConnectionError(f"RTDE {self.host}:{self.port}: {exc}") from None
        self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._alive = True
        self._buf = b""
        try:
            self._send(b"V", struct.pack(">H", PROTOCOL_VERSION))
            v = self._reply(b"V")
            if not v or not v[0]:
                raise ConnectionError(f"RTDE {self.host}: protocol version 2 refused")
            self._send(b"v")
            self._reply(b"v")
            names = list(self.variables)
            self.available, self._recipe = [], None
            if self.optional:  # the optional fields the controller has
                opt = self._optional_found(names)
                self._recipe = self._setup(names + opt)
                self.available = opt
            else:
                self._recipe = self._setup(names)
            self._input_recipe = self._setup_inputs() if self.inputs else None
            self._send(b"S")
            s = self._reply(b"S")
            if not s or not s[0]:
                raise ConnectionError(f"RTDE {self.host}: start refused")
        except RTDEProtocolError as exc:
            self.close()
            raise self._fail(exc) from None
        except InputError:
            self.close()
            raise
        except OSError as exc:
            self.close()
            if isinstance(exc, ConnectionError) and str(exc).startswith("RTDE"):
                raise
            raise ConnectionError(f"RTDE {self.host}:{self.port}: {exc}") from None

    # ---------------------------------------------------------------- source API
    def connected(self) -> bool:
        return self._sock is not None and self._alive

    def has_pending(self) -> bool:
        """A sample was received and not read yet (its time stamp may be NaN)."""
        return self._pending is not None

    def timestamp(self) -> float:
        """The time stamp of the next sample in order (waits up to ``poll_timeout``);
        the last one again when none came.

        Raises
        ------
        RTDEProtocolError
            What came is not RTDE (the connection is marked down).
        """
        if self._pending is None and self._sock is not None and self._alive:
            pkt = self._packet(self.poll_timeout)
            skipped = 0
            while pkt is not None and pkt[0] != b"U":
                if pkt[0] != b"M":
                    raise self._fail(RTDEProtocolError(f"packet type {pkt[0]!r} while streaming"))
                skipped += 1
                if skipped > MAX_SKIPPED:
                    raise self._fail(RTDEProtocolError(f"{skipped} text messages in a row"))
                pkt = self._packet(0.0)
            if pkt is not None:
                assert self._recipe is not None
                try:
                    v = decode_data(pkt[1], self._recipe)
                except RTDEProtocolError as exc:
                    raise self._fail(exc) from None
                self._pending = v
                self._last_ts = float(v["timestamp"][0])
                if "payload" in v:
                    self._payload = float(v["payload"][0])
        return self._last_ts

    def read(self) -> dict[str, Any]:
        v = self._pending or {}
        self._pending = None
        out = {
            "t": float(v["timestamp"][0]),
            "q": np.asarray(v["actual_q"], dtype=float),
            "qd": np.asarray(v["actual_qd"], dtype=float),
            "current": np.asarray(v["actual_current"], dtype=float),
            "current_target": np.asarray(v["target_current"], dtype=float),
            "torque_target": np.asarray(v["target_moment"], dtype=float),
            "extra/joint_control_output": np.asarray(v["joint_control_output"], dtype=float),
            "extra/robot_mode": float(v["robot_mode"][0]),
            "extra/safety_mode": float(v["safety_mode"][0]),
        }
        if "payload" in v:
            out["payload_mass"] = float(v["payload"][0])
        if "payload_cog" in v:
            out["payload_com"] = np.asarray(v["payload_cog"], dtype=float)
        if "payload_inertia" in v:
            out["payload_inertia"] = np.asarray(v["payload_inertia"], dtype=float)
        for var, name in OPTIONAL_FIELDS.items():
            if var in v:
                out[name] = np.asarray(v[var], dtype=float)
        return out

    def payload(self) -> float | None:
        """The configured payload mass [kg] of the latest sample (None before one)."""
        p = self._payload
        return p if p is not None and math.isfinite(p) else None

    def close(self) -> None:
        if self._sock is not None:
            try:
                self._sock.close()
            except OSError:
                pass
        self._sock = None
        self._alive = False
        self._input_recipe = None
        self._pending = None
        self._buf = b""
        self._rx.clear()
        self._last_ts = float("nan")
