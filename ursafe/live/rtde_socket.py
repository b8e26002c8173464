"""A minimal in-order RTDE client (no ur_rtde): every data package, none overwritten.

ur_rtde's getters return the *latest* sample its background thread received: when
the monitor's process is descheduled for longer than a period (2 ms at 500 Hz), or
the controller's packets arrive bunched, a poller misses samples. This client reads
the RTDE stream itself (UR's "Real-Time Data Exchange (RTDE) Guide", protocol
version 2: ``V`` version, ``v`` controller version, ``O`` output setup, ``S`` start,
then ``U`` data packages) and hands out every package in order: TCP buffers what
arrives while the process is not running, so a late monitor catches up instead of
dropping (latency grows, nothing is lost). Same interface as
:class:`~ursafe.live.rtde.RTDESource`; ``ursafe monitor --client socket``.
"""

from __future__ import annotations

import select
import socket
import struct
from typing import Any

import numpy as np

from ursafe.live.rtde import RTDE_VARIABLES

__all__ = ["SocketRTDESource"]

_FORMAT = {
    "DOUBLE": "d",
    "VECTOR6D": "6d",
    "VECTOR3D": "3d",
    "INT32": "i",
    "UINT32": "I",
    "UINT64": "Q",
    "UINT8": "B",
    "BOOL": "?",
    "VECTOR6INT32": "6i",
}


class SocketRTDESource:
    """In-order RTDE samples from ``host:port`` (see the module docstring)."""

    def __init__(
        self,
        host: str,
        frequency: float = 500.0,
        variables: list[str] | None = None,
        port: int = 30004,
        poll_timeout: float = 0.005,
    ) -> None:
        self.host = host
        self.port = port
        self.frequency = float(frequency)
        self.variables = list(variables or RTDE_VARIABLES)
        self.poll_timeout = poll_timeout
        self._sock: socket.socket | None = None
        self._buf = b""
        self._alive = False
        self._last_ts = float("nan")
        self._pending: dict[str, Any] | None = None
        self._struct: struct.Struct | None = None
        self._slices: list[tuple[str, int, int]] = []
        self._payload: float | None = None

    # ---------------------------------------------------------------- protocol
    def _send(self, kind: bytes, payload: bytes = b"") -> None:
        assert self._sock is not None
        self._sock.sendall(struct.pack(">HB", 3 + len(payload), kind[0]) + payload)

    def _packet(self, timeout: float | None) -> tuple[bytes, bytes] | None:
        """The next packet ``(type, body)``, or None when none came within ``timeout``."""
        while True:
            if len(self._buf) >= 3:
                size, kind = struct.unpack(">HB", self._buf[:3])
                if len(self._buf) >= size:
                    body = self._buf[3:size]
                    self._buf = self._buf[size:]
                    return bytes([kind]), body
            assert self._sock is not None
            ready, _, _ = select.select([self._sock], [], [], timeout)
            if not ready:
                return None
            try:
                chunk = self._sock.recv(65536)
            except OSError:
                chunk = b""
            if not chunk:
                self._alive = False
                return None
            self._buf += chunk

    def _reply(self, kind: bytes, timeout: float = 5.0) -> bytes:
        while True:
            pkt = self._packet(timeout)
            if pkt is None:
                raise ConnectionError(f"RTDE {self.host}:{self.port}: no {kind!r} reply")
            if pkt[0] == kind:
                return pkt[1]

    def connect(self) -> None:
        self.close()
        try:
            self._sock = socket.create_connection((self.host, self.port), timeout=2.0)
        except OSError as exc:
            raise ConnectionError(f"RTDE {self.host}:{self.port}: {exc}") from None
        self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._alive = True
        self._buf = b""
        try:
            self._send(b"V", struct.pack(">H", 2))
            if not self._reply(b"V")[0]:
                raise ConnectionError(f"RTDE {self.host}: protocol version 2 refused")
            self._send(b"v")
            self._reply(b"v")
            names = ",".join(self.variables).encode()
            self._send(b"O", struct.pack(">d", self.frequency) + names)
            body = self._reply(b"O")
            types = body[1:].decode().split(",")
            bad = [n for n, t in zip(self.variables, types, strict=False) if t not in _FORMAT]
            if bad or len(types) != len(self.variables):
                raise ConnectionError(f"RTDE {self.host}: variables not available: {bad}")
            fmt, self._slices, pos = ">B", [], 0
            for n, t in zip(self.variables, types, strict=True):
                f = _FORMAT[t]
                k = int(f[:-1]) if len(f) > 1 else 1
                self._slices.append((n, pos, k))
                fmt += f
                pos += k
            self._struct = struct.Struct(fmt)
            self._send(b"S")
            if not self._reply(b"S")[0]:
                raise ConnectionError(f"RTDE {self.host}: start refused")
        except OSError as exc:
            self.close()
            raise ConnectionError(f"RTDE {self.host}:{self.port}: {exc}") from None

    # ---------------------------------------------------------------- source API
    def connected(self) -> bool:
        return self._sock is not None and self._alive

    def timestamp(self) -> float:
        """The time stamp of the next sample in order (waits up to ``poll_timeout``);
        the last one again when none came."""
        if self._pending is None and self._sock is not None and self._alive:
            pkt = self._packet(self.poll_timeout)
            while pkt is not None and pkt[0] != b"U":
                pkt = self._packet(0.0)
            if pkt is not None:
                assert self._struct is not None
                vals = self._struct.unpack(pkt[1])[1:]
                v = {n: vals[p : p + k] for n, p, k in self._slices}
                self._pending = v
                self._last_ts = float(v["timestamp"][0])
                if "payload" in v:
                    self._payload = float(v["payload"][0])
        return self._last_ts

    def read(self) -> dict[str, Any]:
        v = self._pending or {}
        self._pending = None
        return {
            "t": float(v["timestamp"][0]),
            "q": np.asarray(v["actual_q"]),
            "qd": np.asarray(v["actual_qd"]),
            "current": np.asarray(v["actual_current"]),
            "current_target": np.asarray(v["target_current"]),
            "torque_target": np.asarray(v["target_moment"]),
            "extra/joint_control_output": np.asarray(v["joint_control_output"]),
            "extra/robot_mode": float(v["robot_mode"][0]),
            "extra/safety_mode": float(v["safety_mode"][0]),
        }

    def payload(self) -> float | None:
        """The configured payload mass [kg] of the latest sample (None before one)."""
        return self._payload

    def close(self) -> None:
        if self._sock is not None:
            try:
                self._sock.close()
            except OSError:
                pass
        self._sock = None
        self._alive = False
        self._pending = None
