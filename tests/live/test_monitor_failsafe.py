"""The monitor's fail-safe rule against a faulty controller.

"It evaluates every sample it is given, or says at once and loudly that it does not"
(docs/monitor.md): each fault mode of :class:`ursafe.testing.fake_rtde.FakeController`
(stall, mid-packet, clock jump, NaN / inf / implausible sample, malformed size,
garbage) is a test: the monitor's exit code is not 0, its last line (text and
``--json``) says what was not evaluated from when to when, its recording is a valid
file, and a collision after the fault it recovered from is still reported. The RTDE
packet reader is fuzzed: it returns or raises a documented error, without hanging.

The fake runs in this process for ursafe's own socket client (``--client socket``,
the default: pure Python); for ur_rtde (``--client ur_rtde``) it runs in a
subprocess (ur_rtde holds the GIL while it connects). Timeouts here are hang guards,
never timing assertions.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import struct
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as hs

ROOT = Path(__file__).resolve().parents[2]
PY = sys.executable
#: the replay speed of the in-process fake (4 s of log in 2 s) and the monitor's idle exit
SPEED, IDLE = 2.0, "1.0"
#: ... for a stream the monitor never has to connect to again (no fault, a dropped
#: package, an invalid sample, a clock jump): 4 s of log in 1 s, a 0.5 s idle exit (the
#: socket client reads in order, what TCP buffered while it was busy included; a stream
#: it must reconnect to keeps SPEED and IDLE, the reconnection's wait counts as idle)
FAST_SPEED, FAST_IDLE = 4.0, "0.5"
#: the faults after which the monitor connects again
RECONNECTS = ("stall", "mid-packet", "malformed-size", "garbage")
#: the simulated hard collision (after every fault's recovery and warm-up)
T_HIT = 3.0  # conftest.LIVE_T_HIT: the hit of the shared live_sim run


def _host(k: int) -> str:
    """A loopback address of this test process (parallel runs do not collide)."""
    return f"127.{(os.getpid() % 200) + 20}.{(os.getpid() // 200) % 250 + 1}.{100 + k}"


def _cli(args: list[str]):
    from ursafe.cli.main import main

    return CliRunner().invoke(main, args)


def _lines(text: str) -> list[dict]:
    return [json.loads(line) for line in text.splitlines() if line.startswith("{")]


@pytest.fixture(scope="module")
def sim(live_sim):
    """The shared simulated runs and thresholds (conftest's ``live_sim``)."""
    return live_sim


def _monitor(sim, host, rec, *extra):
    return _cli(
        [
            "monitor", host, "--model", str(sim["model"]), "--thresholds", str(sim["th"]),
            "--record", str(rec), "--client", "socket", "--no-robot-check", *extra,
        ]
    )  # fmt: skip


def _run_fault(sim, tmp_path, k, fault, *extra, **kw):
    """Replay the collision log through a faulty fake, monitor it (socket client)."""
    from ursafe.testing.fake_rtde import FakeController

    host = _host(k)
    rec = tmp_path / "rec.h5"
    speed, idle = (SPEED, IDLE) if fault in RECONNECTS else (FAST_SPEED, FAST_IDLE)
    fake = FakeController(sim["log"], host=host, speed=speed, fault=fault, dashboard=False, **kw)
    with fake:
        r = _monitor(sim, host, rec, "--idle-exit", idle, "--duration", "30", *extra)
    return r, rec, fake


def _check_recordings(paths):
    from ursafe.experiment.log import read_log

    for p in paths:
        log = read_log(p)
        assert log.attrs["recording"] == "complete", p
        assert np.all(np.diff(log.t) > 0), p
    return [read_log(p) for p in paths]


def _detect_coverage(sim, rec) -> dict:
    d = _cli(["detect", str(sim["model"]), str(rec), "--thresholds", str(sim["th"]), "--json"])
    assert d.exit_code in (0, 1), d.output
    return json.loads(d.stdout)["coverage"]


def test_no_fault_exits_1_and_summarises(sim, tmp_path):
    r, rec, fake = _run_fault(sim, tmp_path, 0, None, "--json")
    assert r.exit_code == 1, r.output
    out = _lines(r.stdout)
    s = out[-1]
    assert s["type"] == "summary" and s["exit_code"] == 1 and s["stop_reason"] == "idle"
    assert [x["reason"] for x in s["not_evaluated"]][0] == "warm-up"
    assert not any(x["fault"] for x in s["not_evaluated"])
    assert any(T_HIT <= o["t"] <= T_HIT + 0.5 for o in out if o["type"] == "collision")
    _check_recordings(s["recordings"])
    # the monitor's coverage is the recording's, by detect's one definition
    cov = s["coverage"]
    assert cov["missed"] == 0 and cov["sent"] == s["stats"]["received"]
    assert cov["fraction"] == pytest.approx(_detect_coverage(sim, rec)["fraction"], rel=1e-9)
    assert 0.5 < cov["fraction"] < 1.0  # the warm-up is not evaluated


def test_dropped_packets_are_said_and_lower_the_coverage(sim, tmp_path):
    """Three data packages the controller never sent (fault ``drop``, at 2 s): the
    monitor says so at once (exit 3), counts them as sent and not evaluated, and its
    coverage equals detect's on the recording, which has the same hole."""
    r, rec, fake = _run_fault(
        sim, tmp_path, 40, "drop", "--json", fault_at=1000, fault_seconds=0.006
    )
    assert fake.fault_done.is_set() and fake.stats.dropped == 3
    assert r.exit_code == 3, r.output
    out = _lines(r.stdout)
    s = out[-1]
    said = [x for x in out if x["type"] == "not_evaluated" and x["reason"] == "missed samples"]
    assert said, out  # at once, before the summary
    spans = [x for x in s["not_evaluated"] if x["reason"] == "missed samples"]
    assert len(spans) == 1 and spans[0]["count"] == 3 and spans[0]["fault"]
    assert spans[0]["t_from"] < fake.fault_ts < spans[0]["t_to"] + 1e-9
    cov = s["coverage"]
    assert cov["missed"] == 3 and cov["sent"] == s["stats"]["received"] + 3
    theirs = _detect_coverage(sim, rec)
    assert theirs["missed"] == 3 and not theirs["gaps"]
    assert cov["fraction"] == pytest.approx(theirs["fraction"], rel=1e-9)
    # the same stream without the hole covers 3 samples more
    full = (cov["evaluated_time"] + 3 * 0.002) / cov["span"]
    assert cov["fraction"] < full
    assert any(T_HIT <= o["t"] <= T_HIT + 0.5 for o in out if o["type"] == "collision")


#: fault -> (what the not-evaluated span says, the fault's sample)
FAULTS = {
    "stall": ("stream lost: no new sample for 0.25 s", 150),
    "mid-packet": ("stream lost: no new sample for 0.25 s", 150),
    "clock-jump": ("clock went back from 0.298 to 0.000 s", 150),
    "nan": ("invalid sample: actual_current joint 1 = nan", 150),
    "inf": ("invalid sample: actual_current joint 1 = inf", 150),
    "implausible": ("invalid sample: actual_current joint 1 = 1000000.0", 150),
    "malformed-size": ("stream lost: not RTDE", 150),
    "garbage": ("stream lost: ", 150),
}


#: faults the slow suite runs, the fast one runs another of the same path: ``inf`` and
#: ``implausible`` are invalid samples as ``nan`` is (``test_check_sample_names_the_value``
#: names each value), ``mid-packet`` a stream without a new sample as ``stall`` is,
#: ``garbage`` a stream that is not RTDE as ``malformed-size`` is (and garbage from the
#: first byte: ``test_monitor_and_record_exit_3_when_nothing_received``)
SLOW_FAULTS = ("inf", "implausible", "mid-packet", "garbage")


@pytest.mark.parametrize(
    "fault",
    [pytest.param(f, marks=[pytest.mark.slow] if f in SLOW_FAULTS else []) for f in FAULTS],
)
def test_fault_is_said_and_a_later_collision_still_reported(sim, tmp_path, fault):
    """Each fault once, at 0.3 s: exit 3, the span not evaluated printed at once and in
    the summary (from when to when), valid recordings, and the hit at 3.0 s reported."""
    reason, at = FAULTS[fault]
    k = list(FAULTS).index(fault) + 1
    r, rec, fake = _run_fault(sim, tmp_path, k, fault, "--json", fault_at=at)
    assert fake.fault_done.is_set()
    assert r.exit_code == 3, r.output  # not evaluated outranks the collision found
    out = _lines(r.stdout)
    s = out[-1]
    assert s["type"] == "summary" and s["exit_code"] == 3, s
    assert "not evaluated" in s["exit_meaning"] and "collision" in s["exit_meaning"]
    spans = [x for x in s["not_evaluated"] if x["fault"]]
    assert spans and spans[0]["reason"].startswith(reason), spans
    said = [x for x in out if x["type"] == "not_evaluated"]  # at once, before the summary
    assert said and said[0]["reason"] == spans[0]["reason"]
    first = spans[0]
    assert first["t_from"] is not None and first["t_to"] is not None  # from when to when
    assert first["t_from"] <= fake.fault_ts + 1e-9
    if fault != "clock-jump":
        assert first["t_to"] >= first["t_from"]
    # the observers started again (a warm-up after the fault), then caught the hit
    assert any(x["reason"].startswith("warm-up after") for x in s["not_evaluated"])
    shift = fake._ts_offset  # clock-jump: the stream's clock is behind the log's
    onsets = [o["t"] + shift for o in out if o["type"] == "collision"]
    assert any(T_HIT <= t <= T_HIT + 0.5 for t in onsets), (onsets, r.stderr)
    recs = _check_recordings(s["recordings"])
    assert len(recs) == (2 if fault == "clock-jump" else 1)
    total = sum(x.n_samples for x in recs)
    if fault in ("nan", "inf", "implausible"):  # the invalid sample is not recorded
        assert s["stats"]["invalid"] == 1 and total == s["stats"]["received"]
        assert not np.any(np.isin(recs[0].t, [fake.fault_ts]))
    assert total == s["stats"]["received"]


def test_fault_summary_in_text_is_the_last_line(sim, tmp_path):
    r, rec, fake = _run_fault(sim, tmp_path, 20, "nan", fault_at=150)
    assert r.exit_code == 3, r.output
    lines = r.stdout.strip().splitlines()
    last = lines[-1]
    assert last.startswith("summary: ") and last.endswith(
        "exit 3 (not evaluated: the stream had faults, a collision was found too)"
    )
    assert "0.300 s .. 0.300 s (invalid sample: actual_current joint 1 = nan)" in last, last
    assert "0.302 s .. 1.302 s (warm-up after invalid sample)" in last
    assert "1350 samples evaluated (t = 0.000 .. 4.000 s) of 2000 received" in last
    assert any(x.startswith("NOT EVALUATED from t = 0.300 s: invalid sample") for x in lines)
    assert any(x.startswith("COLLISION t = 3.0") for x in lines), lines


# ------------------------------------------------------------------------------------------
# nothing received, --on-collision, stopping while stuck
# ------------------------------------------------------------------------------------------
def test_monitor_and_record_exit_3_when_nothing_received(sim, tmp_path):
    """A fake that sends garbage at every connection: never a sample. Bounded by
    --reconnect-timeout; exit 3, no recording, the summary says so."""
    from ursafe.testing.fake_rtde import FakeController

    host = _host(30)
    fake = FakeController(sim["log"], host=host, fault="garbage", fault_at=0, dashboard=False)
    with fake:
        r = _monitor(sim, host, tmp_path / "m.h5", "--reconnect-timeout", "1", "--json")
        r2 = _cli(["record", host, "-o", str(tmp_path / "r.h5"), "--client", "socket",
                   "--reconnect-timeout", "1"])  # fmt: skip
    assert fake.fault_done.is_set()
    assert r.exit_code == 3, r.output
    s = _lines(r.stdout)[-1]
    assert s["exit_code"] == 3 and s["stats"]["received"] == 0 and s["recordings"] == []
    assert s["not_evaluated"][0]["reason"].startswith("no sample received (could not connect")
    assert r2.exit_code == 3, r2.output
    last = r2.stdout.strip().splitlines()[-1]
    assert "0 samples recorded" in last and "no sample received" in last and "exit 3" in last
    assert not (tmp_path / "m.h5").exists() and not (tmp_path / "r.h5").exists()


def test_on_collision_bad_quote_is_a_usage_error_before_connecting(sim, tmp_path):
    r = _monitor(sim, _host(31), tmp_path / "rec.h5", "--on-collision", "echo 'unbalanced")
    assert r.exit_code == 2, r.output
    assert "--on-collision" in r.output and "quotation" in r.output
    assert "connect" not in r.output


def test_on_collision_child_does_not_write_into_json(sim, tmp_path, capfd):
    """The child's stdout goes to the monitor's stderr: --json stays JSON."""
    from ursafe.testing.fake_rtde import FakeController

    host = _host(32)
    fake = FakeController(sim["log"], host=host, speed=FAST_SPEED, dashboard=False)
    with fake:
        r = _monitor(sim, host, tmp_path / "rec.h5", "--idle-exit", FAST_IDLE, "--json",
                     "--on-collision", "echo CHILD-WROTE-THIS")  # fmt: skip
    assert r.exit_code == 1, r.output
    assert "CHILD-WROTE-THIS" not in r.stdout
    for line in r.stdout.strip().splitlines():
        json.loads(line)
    assert "CHILD-WROTE-THIS" in capfd.readouterr().err


class _Stuck:
    """A source that connects, then never gives a sample (and connects again)."""

    host = "stuck"

    def __init__(self):
        self.connects = 0

    def connect(self):
        self.connects += 1

    def connected(self):
        return True

    def timestamp(self):
        return float("nan")  # nothing yet, ever

    def read(self):  # pragma: no cover - never new
        raise AssertionError

    def close(self):
        pass


def test_sigterm_ends_a_session_stuck_on_a_silent_stream():
    """A half-open connection forever: the deadline reports it (not exit 0), SIGTERM
    still ends the session (the stop flag is checked between every bounded wait)."""
    from ursafe.live.monitor import run_live

    src = _Stuck()
    timer = threading.Timer(0.8, signal.raise_signal, args=(signal.SIGTERM,))
    timer.start()
    done: list = []
    try:
        res = run_live(src, period=0.002, stall_timeout=0.1, retry_every=0.05)
        done.append(res)
    finally:
        timer.cancel()
    res = done[0]
    assert res.stop_reason == "interrupted"
    assert res.exit_code == 3 and res.stats.stream_lost == 1 and src.connects >= 2
    assert res.not_evaluated[0].reason.startswith("no sample received")


# ------------------------------------------------------------------------------------------
# the RTDE packet reader, fuzzed: returns or raises a documented error, never hangs
# ------------------------------------------------------------------------------------------
def _vars():
    from ursafe.live.rtde import RTDE_VARIABLES

    return list(RTDE_VARIABLES)


VARS = _vars()


def _recipe():
    from ursafe.live.rtde_socket import parse_setup
    from ursafe.testing.fake_rtde import RTDE_TYPES

    return parse_setup(b"\x01" + ",".join(RTDE_TYPES[v] for v in VARS).encode(), VARS)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(size=hs.integers(0, 65535), kind=hs.integers(0, 255), body=hs.binary(max_size=300))
def test_fuzz_split_packet(size, kind, body):
    from ursafe.live.rtde_socket import RTDEProtocolError, split_packet

    buf = struct.pack(">HB", size, kind) + body
    try:
        pkt, rest = split_packet(buf)
    except RTDEProtocolError:
        assert size < 3
        return
    assert size >= 3
    if pkt is None:
        assert rest == buf and len(buf) < size
    else:
        assert pkt[0] == bytes([kind]) and len(pkt[1]) == size - 3 and rest == buf[size:]


@settings(max_examples=300, deadline=None)
@given(body=hs.binary(max_size=200), rid=hs.integers(0, 255))
def test_fuzz_decode_data(body, rid):
    from ursafe.live.rtde_socket import RTDEProtocolError, decode_data

    rec = _recipe()
    try:
        v = decode_data(bytes([rid]) + body, rec)
    except RTDEProtocolError:
        return
    assert rid == rec.recipe_id and set(v) == set(VARS)


@settings(max_examples=300, deadline=None)
@given(
    body=hs.one_of(
        hs.binary(max_size=120),
        hs.lists(
            hs.sampled_from(["DOUBLE", "VECTOR6D", "INT32", "NOT_FOUND", "X", ""]), max_size=8
        ).map(lambda ts: b"\x01" + ",".join(ts).encode()),
    )
)
def test_fuzz_parse_setup(body):
    from ursafe.live.rtde_socket import RTDEProtocolError, parse_setup

    try:
        rec = parse_setup(body, VARS)
    except (RTDEProtocolError, ConnectionError):  # documented: not RTDE / not available
        return
    assert len(rec.slices) == len(VARS)


def _feed(data: bytes):
    """``SocketRTDESource`` streaming from a socket pair whose server writes ``data``
    then goes silent: every call returns (or raises the documented error) in time."""
    from ursafe.live.rtde_socket import RTDEProtocolError, SocketRTDESource

    a, b = socket.socketpair()
    src = SocketRTDESource("fuzz", poll_timeout=0.001)
    src._sock, src._alive, src._recipe = a, True, _recipe()
    b.sendall(data)
    out: list = []

    def run():
        try:
            for _ in range(len(data) // 3 + 5):
                ts = src.timestamp()
                if src.has_pending():
                    src.read()
                out.append(ts)
            out.append("done")
        except RTDEProtocolError as exc:
            out.append(exc)

    th = threading.Thread(target=run, daemon=True)
    th.start()
    th.join(20.0)  # a hang guard, not a timing assertion
    alive = th.is_alive()
    a.close()
    b.close()
    assert not alive, "the packet reader hung"
    assert out and (out[-1] == "done" or isinstance(out[-1], RTDEProtocolError))


@settings(max_examples=120, deadline=None)
@given(
    chunks=hs.lists(
        hs.one_of(
            hs.binary(max_size=64),
            hs.tuples(hs.integers(0, 80), hs.sampled_from(b"UMVvOSPx"), hs.binary(max_size=80)).map(
                lambda t: struct.pack(">HB", t[0], t[1]) + t[2]
            ),
        ),
        max_size=8,
    )
)
def test_fuzz_socket_stream(chunks):
    _feed(b"".join(chunks))


def test_socket_reader_valid_packets_and_size_below_3():
    rec = _recipe()
    n = len(rec.struct.unpack(bytes(rec.struct.size))) - 1
    good = struct.pack(">HB", 3 + rec.struct.size, ord("U")) + rec.struct.pack(1, *range(n))
    _feed(good * 3)
    _feed(good + struct.pack(">HB", 2, ord("U")) + good)  # raises, does not loop


# ------------------------------------------------------------------------------------------
# ur_rtde (the optional client): the fake in a subprocess, the monitor too (hang guard)
# ------------------------------------------------------------------------------------------
def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _fake_proc(sim, host, *extra):
    from ursafe.testing.fake_rtde import wait_listening

    p = subprocess.Popen(
        [PY, "-m", "ursafe.cli.main", "fake-robot", str(sim["coll"]), "--host", host,
         "--speed", str(SPEED), "--duration", "20", *extra],
        env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    wait_listening(host, 20.0)
    return p


def _monitor_proc(sim, host, rec, *extra):
    return subprocess.run(
        [PY, "-m", "ursafe.cli.main", "monitor", host, "--model", str(sim["model"]),
         "--thresholds", str(sim["th"]), "--record", str(rec), "--client", "ur_rtde",
         "--no-robot-check", "--json", *extra],
        env=_env(), capture_output=True, text=True, timeout=90,  # a hang guard
    )  # fmt: skip


@pytest.mark.parametrize(
    "fault, extra",
    [
        ("garbage", ["--fault-at", "0"]),
        pytest.param("stall", ["--fault-at", "150"], marks=pytest.mark.slow),  # ~11 s
    ],
)
def test_ur_rtde_client_garbage_and_stall(sim, tmp_path, fault, extra):
    """ur_rtde never hangs on a server that is not RTDE (bounded by the probe and
    --reconnect-timeout: exit 3, nothing received); a stall is a lost stream (exit 3),
    the hit after the reconnection is still reported."""
    pytest.importorskip("rtde_receive")
    host = _host(40 if fault == "garbage" else 41)
    rec = tmp_path / "rec.h5"
    # a loop: ur_rtde takes up to ~2 s to let go of a stalled connection
    fake = _fake_proc(sim, host, "--fault", fault, "--loop", *extra)
    try:
        r = _monitor_proc(sim, host, rec, "--reconnect-timeout", "1", "--duration", "6")
    finally:
        fake.kill()
        fake.wait()
    assert r.returncode == 3, r.stderr
    s = _lines(r.stdout)[-1]
    assert s["type"] == "summary" and s["exit_code"] == 3
    if fault == "garbage":
        assert s["stats"]["received"] == 0 and not rec.exists()
        assert "not an RTDE controller" in r.stderr
    else:
        lost = [x for x in s["not_evaluated"] if x["fault"]]
        assert lost[0]["reason"] == "stream lost: no new sample for 0.25 s"
        assert lost[0]["t_to"] is not None  # back
        lap = sim["log"].t[-1] - sim["log"].t[0] + 0.002
        onsets = [o["t"] for o in _lines(r.stdout) if o["type"] == "collision"]
        assert any(t > lost[0]["t_to"] and T_HIT <= t % lap <= T_HIT + 0.5 for t in onsets), (
            onsets,
            r.stderr,
        )
        _check_recordings(s["recordings"])


# ------------------------------------------------------------------------------------------
# the payload and the joint temperatures, served by the fake and recorded
# ------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def loaded_log(sim):
    """The collision log (first 1.5 s) with a declared payload and joint temperatures."""
    import dataclasses

    from ursafe.experiment.log import write_log

    log = sim["log"]
    n = 750
    temp = 30.0 + np.linspace(0.0, 1.0, n)[:, None] + np.arange(6)[None, :]
    cut = {
        f.name: (getattr(log, f.name)[:n] if isinstance(getattr(log, f.name), np.ndarray)
                 and getattr(log, f.name).ndim >= 1 and getattr(log, f.name).shape[0] == log.t.size
                 else getattr(log, f.name))
        for f in dataclasses.fields(log)
    }  # fmt: skip
    cut["extras"] = {"joint_temperature": temp}
    cut["payload_mass"] = 2.5
    inertia = [[0.01, 0.001, 0.0], [0.001, 0.02, 0.0], [0.0, 0.0, 0.03]]
    cut["attrs"] = {"payload_com": json.dumps([0.01, -0.02, 0.05]),
                    "payload_inertia": json.dumps(inertia)}  # fmt: skip
    path = sim["dir"] / "loaded.h5"
    write_log(path, type(log)(**cut))
    return path


def _check_payload(rec_path, src_path):
    from ursafe.experiment.log import read_log

    src, got = read_log(src_path), read_log(rec_path)
    assert got.payload_mass == 2.5
    assert json.loads(got.attrs["payload_com"]) == pytest.approx([0.01, -0.02, 0.05])
    np.testing.assert_allclose(
        json.loads(got.attrs["payload_inertia"]), json.loads(src.attrs["payload_inertia"])
    )
    temp = got.extras["joint_temperature"]
    assert temp.shape == (got.n_samples, 6)
    idx = np.searchsorted(src.t, got.t)
    np.testing.assert_array_equal(temp, src.extras["joint_temperature"][idx])


def test_record_payload_and_temperatures_socket(sim, loaded_log, tmp_path):
    from ursafe.experiment.log import read_log
    from ursafe.testing.fake_rtde import FakeController

    host = _host(50)
    out = tmp_path / "rec.h5"
    with FakeController(read_log(loaded_log), host=host, speed=SPEED, dashboard=False):
        r = _cli(["record", host, "-o", str(out), "--client", "socket", "--idle-exit", "0.5"])
    assert r.exit_code == 0, r.output
    _check_payload(out, loaded_log)


def test_record_without_temperatures_has_no_such_dataset(sim, tmp_path):
    from ursafe.experiment.log import read_log
    from ursafe.testing.fake_rtde import FakeController

    host = _host(51)
    out = tmp_path / "rec.h5"
    fake = FakeController(sim["log"], host=host, speed=4.0, dashboard=False, stop_after=300)
    with fake:
        r = _cli(["record", host, "-o", str(out), "--client", "socket", "--idle-exit", "0.5",
                  "--reconnect-timeout", "0.5"])  # fmt: skip
    got = read_log(out)
    assert "joint_temperature" not in got.extras and got.payload_mass == 0.0
    assert "payload_com" not in got.attrs
    assert r.exit_code in (0, 3), r.output  # the fake went away: its end, or a loss


@pytest.mark.slow  # two subprocesses: ~10 s
def test_record_payload_and_temperatures_ur_rtde(sim, loaded_log, tmp_path):
    pytest.importorskip("rtde_receive")
    from ursafe.testing.fake_rtde import wait_listening

    host = _host(52)
    out = tmp_path / "rec.h5"
    fake = subprocess.Popen(
        [PY, "-m", "ursafe.cli.main", "fake-robot", str(loaded_log), "--host", host,
         "--speed", str(SPEED), "--duration", "20"],
        env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        wait_listening(host, 20.0)
        r = subprocess.run(
            [PY, "-m", "ursafe.cli.main", "record", host, "-o", str(out), "--client", "ur_rtde",
             "--idle-exit", "0.5"],
            env=_env(), capture_output=True, text=True, timeout=90,
        )  # fmt: skip
    finally:
        fake.kill()
        fake.wait()
    # ur_rtde may miss samples under load: said at once (MISSED ...), exit 3
    assert r.returncode == 0 or (r.returncode == 3 and "MISSED" in r.stderr), r.stderr
    _check_payload(out, loaded_log)


# ------------------------------------------------------------------------------------------
# the rule without the network: a scripted in-order source
# ------------------------------------------------------------------------------------------
class _Script:
    """An in-order source replaying a list of samples, then silent."""

    host = "script"

    def __init__(self, samples):
        self.samples = list(samples)
        self.k = 0

    def connect(self):
        pass

    def connected(self):
        return True

    def has_pending(self):
        return self.k < len(self.samples)

    def timestamp(self):
        return self.samples[self.k]["t"] if self.has_pending() else float("nan")

    def read(self):
        self.k += 1
        return self.samples[self.k - 1]

    def close(self):
        pass


def _samples(ts, **bad):
    z = np.zeros(6)
    out = [{"t": float(t), "q": z, "qd": z, "current": z} for t in ts]
    for k, (key, value) in bad.items():  # e.g. s5=("current", [nan, ...])
        out[int(k[1:])][key] = value
    return out


def test_check_sample_names_the_value():
    from ursafe.live.monitor import check_sample

    z = np.zeros(6)
    ok = {"t": 1.0, "q": z, "qd": z, "current": z}
    assert check_sample(ok) is None
    assert check_sample({**ok, "t": float("nan")}) == "timestamp = nan"
    assert check_sample({**ok, "qd": np.r_[0, 0, 30.0, 0, 0, 0]}) == (
        "actual_qd joint 3 = 30.0 (limit 20)"
    )
    assert check_sample({**ok, "q": np.zeros(0)}) == "actual_q has 0 values, not 6"
    assert check_sample({**ok, "current_target": np.r_[np.inf, z[1:]]}) == (
        "target_current joint 1 = inf"
    )
    assert check_sample({"t": 1.0, "q": z, "qd": z}) == "actual_current missing"


def test_clock_jumps_both_ways_and_invalid_runs_are_spans(tmp_path):
    """Without a detector (a recording): a jump forward beyond the deadline and one back
    are clock jumps (spans, exit 3, a new part file when it went back); three invalid
    samples in a row are one span; every recording reads back."""
    from ursafe.live.monitor import run_live
    from ursafe.live.recorder import LogRecorder

    ts = np.r_[np.arange(0, 100) * 0.002, 5.0 + np.arange(100) * 0.002, np.arange(100) * 0.002]
    nan6 = np.full(6, np.nan)
    src = _Script(_samples(ts, s10=("current", nan6), s11=("current", nan6),
                           s12=("current", nan6)))  # fmt: skip
    res = run_live(
        src, period=0.002, record=lambda p, first: LogRecorder(p),
        record_path=tmp_path / "r.h5", idle_exit=0.2, stall_timeout=0.1,
    )  # fmt: skip
    assert res.exit_code == 3 and res.stop_reason == "idle"
    reasons = [s.reason for s in res.faults]
    assert reasons[0].startswith("invalid sample: actual_current joint 1 = nan")
    assert res.faults[0].count == 3 and res.faults[0].t_from == ts[10]
    assert res.faults[0].t_to == ts[12]
    assert reasons[1] == "time stamps jumped from 0.198 to 5.000 s"
    assert reasons[2] == "clock went back from 5.198 to 0.000 s"
    assert res.stats.invalid == 3 and res.stats.clock_jumps == 2 and res.stats.missed == 0
    assert res.evaluated == res.stats.received == 297
    recs = _check_recordings(res.recordings)
    assert [r.n_samples for r in recs] == [197, 100]
