"""One RTDE connection of the fake controller: the handshake, the recipes, the inputs it
receives, and the stream of data packages in the log's time (with the fault modes)."""

from __future__ import annotations

import socket
import struct
import threading
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from ursafe.live.rtde_codec import (
    HEADER,
    PROTOCOL_VERSION,
    TYPES,
    data_struct,
    encode_data,
    pack_packet,
)
from ursafe.testing.fake_rtde.constants import FAULTS, _recv_exact

if TYPE_CHECKING:
    from ursafe.testing.fake_rtde.controller import FakeController


def rtde_session(fake: FakeController, conn: socket.socket) -> None:
    fake.stats.connections += 1
    recipe: list[str] = []
    types: list[str] = []
    streaming = threading.Event()
    closed = threading.Event()  # this connection ended: its sender stops
    sender: threading.Thread | None = None
    sent = [0]
    fake.stats.per_connection.append(0)
    idx = len(fake.stats.per_connection) - 1
    decimate = [1]
    conn.settimeout(0.2)
    if fake._garbage_session(conn, closed):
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
        while not fake._stop.is_set():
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
                send(pack_packet(b"v", struct.pack(">IIII", *fake.version)))
            elif k == b"O" and len(body) >= 8:
                (freq,) = struct.unpack(">d", body[:8])
                names = [n for n in body[8:].decode("ascii", "replace").split(",") if n]
                types = [fake._type(n) for n in names]
                recipe = names
                rate = 1.0 / fake.period
                decimate[0] = max(1, round(rate / freq)) if freq > 0 else 1
                send(pack_packet(b"O", struct.pack(">B", 1) + ",".join(types).encode()))
            elif k == b"S":
                ok = bool(recipe) and all(ty in TYPES for ty in types)
                send(pack_packet(b"S", struct.pack(">B", int(ok))))
                if ok and sender is None:
                    streaming.set()
                    sender = threading.Thread(
                        target=stream,
                        args=(
                            fake, send, recipe, data_struct(types), streaming, sent, idx,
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
                rid, itypes = fake._input_setup(names, idx)
                if rid:
                    in_recipes[rid] = (names, data_struct(itypes))
                send(pack_packet(b"I", struct.pack(">B", rid) + ",".join(itypes).encode()))
            elif k == b"U":
                fake._input_data(body, in_recipes)
            # text messages ('M') and unknown types: no reply
    finally:
        streaming.clear()
        closed.set()
        with fake._input_lock:  # this connection's registers are free again
            for n in [n for n, o in fake._input_owner.items() if o == idx]:
                del fake._input_owner[n]
        try:
            conn.close()
        except OSError:
            pass


def stream(
    fake: FakeController,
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
    fake.stats.started.set()
    N = fake.t.size
    span = fake.t[-1] - fake.t[0] + fake.period
    with fake._clock_lock:
        lap, k = fake._position(time.perf_counter())
    i_cur = recipe.index("actual_current") if "actual_current" in recipe else None
    while not fake._stop.is_set() and not closed.is_set():
        if k >= N:
            if not fake.loop:
                fake.stats.finished.set()  # the end of the replay
                break
            k, lap = k - N, lap + 1
        ts = float(fake.t[k] + lap * span)
        due = fake._wall0 + (ts - fake.t[fake.start]) / fake.speed
        while True:
            wait = due - time.perf_counter()
            if wait <= 0 or fake._stop.is_set():
                break
            time.sleep(min(wait, 0.002) if wait > 0.0005 else 0)
        if not streaming.is_set():  # paused: the controller's time goes on
            time.sleep(0.001)
            lap, k = fake._position(time.perf_counter())
            continue
        fault = fake._take_fault(FAULTS)
        if fault is not None:
            fake.fault_sample, fake.fault_ts = k, ts - fake._ts_offset
        if fault == "clock-jump":
            back = ts - fake._ts_offset - fake.t[0]
            fake._ts_offset += back if fake.fault_seconds is None else fake.fault_seconds
        if fault == "drop":  # these packages are lost: the next one says so
            n_drop = 1
            if fake.fault_seconds is not None:
                n_drop = max(1, int(round(fake.fault_seconds / fake.period)))
            fake.stats.dropped += n_drop
            k += step * n_drop
            continue
        values = [fake._values(v, k, ts - fake._ts_offset) for v in recipe]
        if fault in ("nan", "inf", "implausible") and i_cur is not None:
            bad = {"nan": np.nan, "inf": np.inf, "implausible": 1e6}[fault]
            values[i_cur] = (bad, *values[i_cur][1:])
        packet = pack_packet(b"U", encode_data(layout, 1, values))
        if fault in ("stall", "garbage"):
            if fault == "stall":
                ok = fake._hold(fake.fault_seconds, closed)
            else:
                t_end = (
                    None if fake.fault_seconds is None else time.monotonic() + fake.fault_seconds
                )
                ok = True
                while not fake._stop.is_set() and not closed.is_set():
                    if t_end is not None and time.monotonic() >= t_end:
                        break
                    if not send(fake._garbage(len(packet))):
                        ok = False
                        break
                    time.sleep(fake.period / fake.speed)
                ok = ok and not fake._stop.is_set() and not closed.is_set()
            if not ok:
                break
            lap, k = fake._position(time.perf_counter())  # the controller's time went on
            continue
        if fault == "mid-packet":
            send(packet[: len(packet) // 2])
            fake._hold(None, closed)  # nothing more on this connection
            break
        if fault == "malformed-size":
            send(struct.pack(">HB", 2, ord("U")))  # size 2 < 3: no valid packet
        if time.perf_counter() - due > fake.period / fake.speed:
            fake.stats.late_sends += 1
        # said before the send: an input the client sends on this sample is recorded
        # with it, never with the one before
        fake.last_sent, fake.last_sent_ts = k, ts - fake._ts_offset
        if not send(packet):
            break
        if fake.send_times is not None:
            fake.send_times.append((ts - fake._ts_offset, time.perf_counter()))
        sent[0] += 1
        fake.stats.samples_sent += 1
        fake.stats.per_connection[idx] += 1
        k += step
        if fake.stop_after is not None and fake.stats.samples_sent >= fake.stop_after:
            dropped.set()  # the controller goes away: it stops serving
            fake._stop.set()
            fake.stats.finished.set()
            break
