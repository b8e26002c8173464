"""The register reaction: ``ursafe monitor --on-collision-register N``.

A simulated hard collision is streamed by the fake controller (in this process, ursafe's
socket client) to the monitor; the fake records every input data package with the
index of the controller sample it had sent when the package arrived. Timing is counted
in controller samples (their time stamps), never in wall time: the register must reach
the fake within :data:`LOOP_SAMPLES` samples of the sample at which the monitor
declared the collision (the fake replays in real time, 2 ms a sample, and shares the
machine with the monitor: the loop's latency and a descheduled thread are allowed two
samples), and its reset within as many of the sample the rule names: the first whose
time stamp is ``--register-hold`` after the sample that closed the event (the first
after the event's last sample out of band plus ``merge_gap``). Timeouts are hang
guards, never timing assertions.
"""

from __future__ import annotations

import json
import os
import socket
import struct
import time
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

ROOT = Path(__file__).resolve().parents[2]
#: the simulated hard collision [s]
T_HIT = 3.0  # conftest.LIVE_T_HIT: the hit of the shared live_sim run
#: controller samples allowed between the decision's sample and the register's arrival
LOOP_SAMPLES = 2
#: --register-hold of the tests [s] (the reset falls within the 4 s log)
HOLD = 0.2


def _host(k: int) -> str:
    """A loopback address of this test process (apart from the other live tests')."""
    return f"127.{(os.getpid() % 200) + 20}.{(os.getpid() // 200) % 250 + 1}.{200 + k}"


def _cli(args: list[str]):
    from ursafe.cli.main import main

    return CliRunner().invoke(main, args)


def _lines(text: str) -> list[dict]:
    return [json.loads(line) for line in text.splitlines() if line.startswith("{")]


@pytest.fixture(scope="module")
def sim(live_sim):
    """The shared simulated runs and thresholds (conftest's ``live_sim``)."""
    return live_sim


def _monitor(sim, host, *extra):
    return _cli(
        [
            "monitor", host, "--model", str(sim["model"]), "--thresholds", str(sim["th"]),
            "--no-robot-check", "--json", *extra,
        ]
    )  # fmt: skip


def _index(t_log: np.ndarray, t: float) -> int:
    k = int(np.argmin(np.abs(t_log - t)))
    assert abs(t_log[k] - t) < 1e-9, (t, t_log[k])
    return k


@pytest.mark.parametrize(
    "kind, n, name",
    [
        ("bit", 0, "input_bit_registers0_to_31"),
        # slow (a 5 s real-time replay each): the fast suite runs the default kind (bit);
        # the int register's range is checked fast (test_register_out_of_range_...)
        pytest.param("int", 24, "input_int_register_24", marks=pytest.mark.slow),
    ],
)
def test_register_set_after_the_detection_and_reset_by_the_rule(sim, kind, n, name):
    from ursafe.cli.common import load_cli_config
    from ursafe.detection.settings import DetectionSettings
    from ursafe.settings import Settings
    from ursafe.testing.fake_rtde import FakeController

    merge_gap = DetectionSettings.from_config(Settings.from_config(load_cli_config(None))).merge_gap
    t_log = np.asarray(sim["log"].t)
    fake = FakeController(sim["log"], host=_host(0 if kind == "bit" else 1), dashboard=False)
    with fake:
        r = _monitor(
            sim, fake.host, "--client", "socket", "--on-collision-register", str(n),
            "--register-kind", kind, "--register-hold", str(HOLD),
            "--idle-exit", "1.0", "--duration", "30",
        )  # fmt: skip
    assert r.exit_code == 1, r.output  # a collision, every sample evaluated
    out = _lines(r.stdout)
    onsets = [o for o in out if o["type"] == "collision"]
    events = [o for o in out if o["type"] == "event"]
    regs = [o for o in out if o["type"] == "register"]
    # the hit (the arm's motion after it may cross again later: the first event is the
    # hit's, and the rule is checked on it)
    onset, ev = onsets[0], events[0]
    assert T_HIT <= onset["t"] <= T_HIT + 0.2 and ev["t_start"] == onset["t"], out
    code = 1 if kind == "bit" else onset["joints"][0]
    assert 1 <= code <= 6

    # what the monitor says it wrote: 0 at the connection, set at the decision's sample,
    # reset at the rule's sample (before any later collision)
    assert [(x["why"], x["value"]) for x in regs[:3]] == [
        ("connected", 0), ("collision", code), ("reset", 0),
    ]  # fmt: skip
    assert len(onsets) == 1 or regs[2]["t"] < onsets[1]["t"]
    assert all(x["ok"] and x["register"] == name for x in regs)
    assert regs[-1]["value"] == 0  # reset at the end whatever came after
    k_det = _index(t_log, onset["t"])
    assert regs[1]["t"] == onset["t"]
    # the closing sample: the first more than merge_gap after the last out of band (the
    # events' own comparison, in the same floating point); the reset: hold after it
    k_close = int(np.flatnonzero(t_log - ev["t_end"] > merge_gap)[0])
    k_reset = int(np.flatnonzero(t_log >= t_log[k_close] + HOLD - 1e-9)[0])
    assert _index(t_log, regs[2]["t"]) == k_reset

    # what the controller received, counted in its own samples
    got = [x for x in fake.received_inputs if x[2] == name]
    assert len(got) == len(regs) and [v for _, _, _, v in got[:3]] == [0, code, 0], got
    (k0, _, _, _), (k_set, ts_set, _, _), (k_off, ts_off, _, _) = got[:3]
    assert k0 <= 1  # before (or at) the first sample: a stale value is cleared
    assert 0 <= k_set - k_det <= LOOP_SAMPLES, (k_det, k_set)
    assert ts_set == t_log[k_set]
    assert 0 <= k_off - k_reset <= LOOP_SAMPLES, (k_reset, k_off)
    assert ts_off == t_log[k_off]
    assert fake.inputs[name] == 0  # what a URScript thread reads at the end
    assert fake.stats.bad_inputs == 0


def test_register_with_ur_rtde_is_a_usage_error_before_connecting(sim):
    r = _monitor(
        sim, "127.0.0.1", "--client", "ur_rtde", "--on-collision-register", "64",
        "--reconnect-timeout", "1",
    )  # fmt: skip
    assert r.exit_code == 2, r.output
    assert "--on-collision-register needs the socket client" in r.output


def test_register_out_of_range_is_a_usage_error(sim):
    r = _monitor(sim, "127.0.0.1", "--on-collision-register", "48", "--register-kind", "int")
    assert r.exit_code == 2, r.output
    assert "integer input register 48" in r.output


def test_register_in_use_stops_the_monitor(sim):
    """A register the controller answers IN_USE (a fieldbus holds it): exit 4 with the
    reason, not an endless reconnection."""
    from ursafe.testing.fake_rtde import FakeController

    fake = FakeController(
        sim["log"], host=_host(2), dashboard=False, inputs_in_use=["input_bit_register_64"]
    )
    with fake:
        r = _monitor(sim, fake.host, "--on-collision-register", "64", "--duration", "20")
    assert r.exit_code == 4, r.output
    assert "input_bit_register_64: IN_USE" in r.output
    assert fake.received_inputs == []


# ------------------------------------------------------------------------------------------
# the fake controller's input recipes
# ------------------------------------------------------------------------------------------
def _setup_inputs(sock: socket.socket, names: str) -> tuple[int, list[str]]:
    from ursafe.live.rtde_codec import pack_packet, split_packet

    sock.sendall(pack_packet(b"I", names.encode()))
    buf = b""
    while True:
        pkt, buf = split_packet(buf)
        if pkt is not None:
            assert pkt[0] == b"I"
            return pkt[1][0], pkt[1][1:].decode().split(",")
        chunk = sock.recv(4096)
        assert chunk
        buf += chunk


def _wait(cond, timeout: float = 5.0) -> None:
    """Until ``cond()`` (a hang guard)."""
    t_end = time.monotonic() + timeout
    while not cond() and time.monotonic() < t_end:
        time.sleep(0.01)


def test_fake_input_recipes_not_found_in_use_and_received():
    from ursafe.live.rtde_codec import data_struct, encode_data, pack_packet
    from ursafe.testing.fake_rtde import FakeController, input_type

    assert input_type("input_bit_register_64") == "BOOL"
    assert input_type("input_bit_register_0") == "NOT_FOUND"  # 0..63: the UINT32 words
    assert input_type("input_bit_registers0_to_31") == "UINT32"
    assert input_type("input_int_register_47") == "INT32"
    assert input_type("input_int_register_48") == "NOT_FOUND"
    assert input_type("input_double_register_3") == "DOUBLE"

    class Log:
        t = np.arange(100) * 0.002
        q = qd = current = np.zeros((100, 6))

    fake = FakeController(Log(), host=_host(3), dashboard=False)
    with fake:
        a = socket.create_connection((fake.host, 30004), timeout=2.0)
        b = socket.create_connection((fake.host, 30004), timeout=2.0)
        try:
            rid, types = _setup_inputs(a, "input_int_register_30,no_such_input")
            assert (rid, types) == (0, ["INT32", "NOT_FOUND"])
            rid, types = _setup_inputs(a, "input_int_register_30,input_bit_register_70")
            assert rid >= 2 and types == ["INT32", "BOOL"]
            rid_b, types_b = _setup_inputs(b, "input_int_register_30")
            assert (rid_b, types_b) == (0, ["IN_USE"])  # held by the other connection
            st = data_struct(types)
            a.sendall(pack_packet(b"U", encode_data(st, rid, [(5,), (True,)])))
            a.sendall(pack_packet(b"U", struct.pack(">Bi", 99, 1)))  # an unknown recipe
            _wait(lambda: len(fake.received_inputs) == 2 and fake.stats.bad_inputs == 1)
            assert [(n, v) for _, _, n, v in fake.received_inputs] == [
                ("input_int_register_30", 5), ("input_bit_register_70", True),
            ]  # fmt: skip
            assert fake.received_inputs[0][0] == -1  # before any data package was sent
            assert fake.inputs == {"input_int_register_30": 5, "input_bit_register_70": True}
            assert fake.stats.bad_inputs == 1
        finally:
            a.close()
        # a's registers are free again once it closed
        _wait(lambda: not fake._input_owner)
        rid_b, types_b = _setup_inputs(b, "input_int_register_30")
        assert rid_b >= 2 and types_b == ["INT32"]
        b.close()
