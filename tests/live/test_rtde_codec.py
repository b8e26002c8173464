"""The RTDE codec shared by ursafe's socket client and the fake controller.

One table of RTDE types (UR's RTDE Guide: ``BOOL`` ... ``VECTOR6UINT32``) and one
packet reader/writer: what the fake writes is what the client reads, type by type,
and over a real socket (the fake in this process, the socket client connecting).
"""

from __future__ import annotations

import os
import time
from types import SimpleNamespace

import numpy as np
import pytest

from ursafe.live import rtde_codec as codec

#: the types UR's RTDE Guide documents for recipes, with their values per variable
DOCUMENTED = {
    "BOOL": 1,
    "UINT8": 1,
    "UINT32": 1,
    "UINT64": 1,
    "INT32": 1,
    "DOUBLE": 1,
    "VECTOR3D": 3,
    "VECTOR6D": 6,
    "VECTOR6INT32": 6,
    "VECTOR6UINT32": 6,
}

#: a value of each type at its extremes (what a struct of the wrong width would lose)
EXTREMES = {
    "BOOL": (True,),
    "UINT8": (255,),
    "UINT32": (2**32 - 1,),
    "UINT64": (2**64 - 1,),
    "INT32": (-(2**31),),
    "DOUBLE": (-1.5e300,),
    "VECTOR3D": (1.0, -2.0, 3.5),
    "VECTOR6D": (0.1, 0.2, 0.3, -0.4, 0.5, 6e-9),
    "VECTOR6INT32": (-(2**31), 2**31 - 1, 0, 1, -1, 253),
    "VECTOR6UINT32": (0, 2**32 - 1, 1, 2, 3, 4),
}

SIZES = {"?": 1, "B": 1, "I": 4, "Q": 8, "i": 4, "d": 8}


def _host(k: int) -> str:
    """A loopback address of this test process (parallel runs do not collide)."""
    return f"127.{(os.getpid() % 200) + 20}.{(os.getpid() // 200) % 250 + 1}.{200 + k}"


def test_the_documented_types_and_their_sizes():
    assert set(codec.TYPES) == set(DOCUMENTED)
    for ty, n in DOCUMENTED.items():
        assert codec.count(ty) == n, ty
        size = codec.data_struct([ty]).size - 1  # without the recipe id
        assert size == n * SIZES[codec.TYPES[ty][-1]], ty
        assert len(codec.zeros(ty)) == n and not any(codec.zeros(ty))
        assert codec.is_float(ty) == (ty in ("DOUBLE", "VECTOR3D", "VECTOR6D"))


def test_every_type_round_trips_through_setup_encode_decode():
    names = [f"v_{ty.lower()}" for ty in DOCUMENTED]
    types = list(DOCUMENTED)
    rec = codec.parse_setup(bytes([7]) + ",".join(types).encode(), names)
    assert rec.recipe_id == 7 and rec.types == tuple(types)
    body = codec.encode_data(rec.struct, 7, [EXTREMES[t] for t in types])
    got = codec.decode_data(body, rec)
    assert got == {n: EXTREMES[t] for n, t in zip(names, types, strict=True)}
    kind, rest = codec.split_packet(codec.pack_packet(b"U", body) + b"\x00")
    assert kind == (b"U", body) and rest == b"\x00"


def test_not_found_and_in_use_are_not_types():
    with pytest.raises(ConnectionError, match="not available"):
        codec.parse_setup(b"\x01DOUBLE,NOT_FOUND", ["a", "b"])
    with pytest.raises(ConnectionError, match="not available"):
        codec.parse_setup(b"\x01IN_USE", ["a"])
    with pytest.raises(codec.RTDEProtocolError):
        codec.setup_types(b"\x01DOUBLE", 2)


def test_client_and_fake_share_the_codec():
    from ursafe.live import rtde_socket
    from ursafe.testing import fake_rtde

    for name in ("split_packet", "parse_setup", "decode_data", "Recipe", "RTDEProtocolError"):
        assert getattr(rtde_socket, name) is getattr(codec, name), name
    assert fake_rtde.TYPES is codec.TYPES and fake_rtde.pack_packet is codec.pack_packet
    assert fake_rtde.PROTOCOL_VERSION == codec.PROTOCOL_VERSION == 2
    # every variable the fake serves has a type the client reads
    assert set(fake_rtde.RTDE_TYPES.values()) <= set(codec.TYPES)
    assert not hasattr(fake_rtde, "_FORMAT") and not hasattr(rtde_socket, "_FORMAT")


def _log(n: int = 400):
    t = np.arange(n) * 0.002
    q = np.tile(np.linspace(0.0, 0.5, 6), (n, 1)) + t[:, None]
    return SimpleNamespace(t=t, q=q, qd=np.ones((n, 6)), current=-np.ones((n, 6)), robot="ur10e")


def test_the_fake_streams_what_the_socket_client_reads():
    """Every variable the fake knows, over a socket: decoded by the client, equal to
    what the fake meant to send; the joints' mode says running (253), not idle."""
    from ursafe.live.rtde_socket import SocketRTDESource
    from ursafe.testing.fake_rtde import FROM_LOG, RTDE_TYPES, FakeController

    names = [n for n in RTDE_TYPES if n not in FROM_LOG]  # not in this log: NOT_FOUND
    log = _log()
    host = _host(1)
    fake = FakeController(log, host=host, dashboard=False)
    src = SocketRTDESource(host, 500.0, variables=names, optional=False)
    with fake:
        src.connect()
        try:
            t_end, got = time.monotonic() + 20.0, None
            while got is None and time.monotonic() < t_end:  # a hang guard
                src.timestamp()
                if src.has_pending():
                    got = src._pending
        finally:
            src.close()
    assert got is not None, "no data package"
    k = int(np.searchsorted(log.t, got["timestamp"][0]))
    assert got["timestamp"] == (log.t[k],)
    assert got["actual_q"] == tuple(log.q[k]) and got["actual_current"] == tuple(log.current[k])
    assert got["joint_mode"] == (253,) * 6
    assert got["robot_mode"] == (7,) and got["safety_mode"] == (1,)
    for n in names:  # every other value: the fake's own, with its type's width
        assert got[n] == tuple(fake._values(n, k, log.t[k])), n
        assert len(got[n]) == codec.count(RTDE_TYPES[n]), n


def test_fake_answers_not_found_for_an_unknown_name():
    """A name the fake does not know is answered NOT_FOUND: the client says it is not
    available; the fake still serves a good recipe on the next connection."""
    from ursafe.live.rtde_socket import SocketRTDESource
    from ursafe.testing.fake_rtde import FakeController

    host = _host(2)
    src = SocketRTDESource(host, 500.0, variables=["timestamp", "no_such_field"], optional=False)
    with FakeController(_log(), host=host, dashboard=False):
        with pytest.raises(ConnectionError, match="not available"):
            src.connect()
        src.close()
        s = SocketRTDESource(host, 500.0, variables=["timestamp"], optional=False)
        s.connect()  # the same fake still serves a good recipe
        s.close()
