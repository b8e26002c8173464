"""Live monitoring over RTDE: the fake controller, ur_rtde unchanged, the monitor, the recorder.

The network tests start ``ursafe fake-robot`` in a subprocess (ur_rtde holds the GIL
while it connects, so a server thread of the same process could not answer) on a
loopback address of its own (ur_rtde always uses port 30004), and the real
``ur_rtde`` client (``--client ur_rtde``) or ursafe's default in-order client
connects to it. Those that need ur_rtde skip when it is not installed.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from ursafe.detection.events import detect_events
from ursafe.live.events import StreamingEvents
from ursafe.live.stats import StreamStats

ROOT = Path(__file__).resolve().parents[2]
TRAJECTORY = ROOT / "trajectories" / "N12T30.json"
PY = sys.executable


def _host(k: int) -> str:
    """A loopback address of this test process (parallel runs do not collide)."""
    return f"127.{(os.getpid() % 200) + 20}.{(os.getpid() // 200) % 250 + 1}.{k}"


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _cli(args: list[str]):
    from ursafe.cli.main import main

    return CliRunner().invoke(main, args)


# ------------------------------------------------------------------------------------------
# pure parts: streaming events == batch events, stream statistics
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize(
    "min_samples,merge_gap,warmup", [(1, 0.0, 0.0), (3, 0.05, 0.1), (2, 0.2, 0.0)]
)
def test_streaming_events_equal_batch(seed, min_samples, merge_gap, warmup):
    rng = np.random.default_rng(seed)
    N, n = 2000, 3
    t = np.cumsum(rng.uniform(0.001, 0.003, N))
    from scipy.signal import lfilter

    x = lfilter([1.0], [1.0, -0.95], rng.normal(0, 0.2, (N, n)), axis=0)  # AR(1) noise
    x += np.where(rng.random((N, 1)) < 0.01, rng.normal(0, 3, (N, n)), 0.0)  # spikes
    lower, upper = np.full(n, -1.0), np.full(n, 1.2)
    batch = detect_events(t, x, lower, upper, "o", merge_gap, warmup, min_samples)
    se = StreamingEvents("o", merge_gap, warmup, min_samples)
    onsets, closed = [], []
    for k in range(N):
        o, c = se.update(t[k], x[k], lower, upper)
        if o:
            onsets.append(o)
        if c:
            closed.append(c)
    last = se.finish()
    if last:
        closed.append(last)
    assert len(batch) >= 3  # the data does cross
    assert [e.to_dict() for e in closed] == [e.to_dict() for e in batch]
    assert [o.t for o in onsets] == [e.t_start for e in batch]


def test_stream_stats_counts():
    s = StreamStats(period=0.002)
    wall = 10.0
    seen = []
    for ts in [1.000, 1.002, 1.002, 1.004, 1.010, 1.012, 1.011]:
        seen.append(s.see(ts, wall + (ts - 1.0)))
    assert seen == ["new", "new", "repeated", "new", "new", "new", "old"]
    assert (s.received, s.repeated, s.missed, s.gaps, s.late) == (5, 1, 2, 1, 0)
    assert s.see(1.014, wall + 0.014 + 0.01) == "new" and s.late == 1  # 10 ms behind
    # a controller clock 100 ppm slow over 100 s is drift, not lateness
    d = StreamStats(period=0.002)
    for k in range(50_000):
        d.see(k * 0.002, 5.0 + k * 0.002 * (1 + 1e-4))
    assert d.late == 0 and d.received == 50_000 and d.missed == 0


def test_recording_survives_a_crash_up_to_its_last_flush(tmp_path):
    """A copy of the file taken while it is open for writing (what a crash leaves)
    is a valid log with every flushed sample."""
    import shutil

    from ursafe.experiment.log import read_log
    from ursafe.live.recorder import LogRecorder

    rng = np.random.default_rng(7)
    rec = LogRecorder(tmp_path / "r.h5", fields=["current_target"], flush_every=3600)
    rows = [
        {"t": 0.002 * k, "q": rng.normal(size=6), "qd": rng.normal(size=6),
         "current": rng.normal(size=6), "current_target": rng.normal(size=6)}
        for k in range(700)
    ]  # fmt: skip
    for r in rows[:500]:
        rec.append(r)
    rec.flush()
    for r in rows[500:]:
        rec.append(r)  # buffered, not flushed: lost by a crash
    shutil.copy(tmp_path / "r.h5", tmp_path / "crash.h5")
    crashed = read_log(tmp_path / "crash.h5")
    assert crashed.attrs["recording"] == "open" and crashed.n_samples == 500
    np.testing.assert_array_equal(crashed.q, np.array([r["q"] for r in rows[:500]]))
    rec.close()
    done = read_log(tmp_path / "r.h5")
    assert done.attrs["recording"] == "complete" and done.n_samples == 700
    np.testing.assert_array_equal(done.current_target[-1], rows[-1]["current_target"])


def test_missing_ur_rtde_names_the_extra(monkeypatch):
    from ursafe.errors import InputError
    from ursafe.live.rtde import require_ur_rtde

    monkeypatch.setitem(sys.modules, "rtde_receive", None)
    with pytest.raises(InputError, match=r"pip install 'ursafe\[robot\]'"):
        require_ur_rtde()


def test_default_client_is_the_in_order_socket_reader(monkeypatch):
    """Without --client the monitor and the recorder read with ursafe's own in-order
    client (no ur_rtde needed); --client ur_rtde still needs the extra."""
    from ursafe.cli.live import _client, _source
    from ursafe.errors import InputError
    from ursafe.live.rtde_socket import SocketRTDESource
    from ursafe.settings import load_settings
    from ursafe.settings.runs import LiveSection

    lcfg = load_settings().live
    assert lcfg.client == "socket"
    monkeypatch.setitem(sys.modules, "rtde_receive", None)  # ur_rtde not installed
    for cfg in (lcfg, LiveSection()):
        assert _client(None, cfg) == "socket"
        assert isinstance(_source(_client(None, cfg), "127.0.0.1", None, cfg), SocketRTDESource)
    for given, cfg in (("ur_rtde", lcfg), (None, LiveSection(client="ur_rtde"))):
        with pytest.raises(InputError, match=r"pip install 'ursafe\[robot\]'"):
            _client(given, cfg)


# ------------------------------------------------------------------------------------------
# a simulated UR10e with collisions (published parameters: no identification needed)
# ------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    from tests.cli.test_detection_e2e import _published_model

    d = tmp_path_factory.mktemp("live")
    model = _published_model(d)
    free, coll, th = d / "free.h5", d / "coll.h5", d / "th.json"
    r = _cli(["simulate", str(TRAJECTORY), "-o", str(free), "--duration", "3", "--seed", "1"])
    assert r.exit_code == 0, r.output
    r = _cli(
        [
            "simulate", str(TRAJECTORY), "-o", str(coll), "--duration", "5", "--seed", "2",
            "--collision", "hard:t=2.0,link=4,force=150,duration=0.03,dir=0,0,-1",
            "--collision", "soft:t=3.3,link=3,force=80,duration=0.8,dir=0,0,1",
        ]
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    r = _cli(["thresholds", str(model), str(free), "--observer", "momentum", "--observer",
              "ndob", "--observer", "ur", "-o", str(th)])  # fmt: skip
    assert r.exit_code == 0, r.output
    return {"dir": d, "model": model, "free": free, "coll": coll, "th": th}


@pytest.mark.parametrize(
    "prepare",
    # slow: step alone; the fast step+prepare compares the same detector (prepared) with
    # detect_log and its drift, to the bit, with the detector stepped alone
    [pytest.param(False, marks=pytest.mark.slow), True],
    ids=["step", "step+prepare"],
)
def test_live_detector_equals_detect_log(sim, prepare):
    """Without the network: the streaming detector on a log == ``detect_log`` on it
    (static, dynamic thresholds and the Eq. 38 baseline, drift adaptation on); also
    with the drift learning moved after each decision (:meth:`LiveDetector.prepare`,
    what the monitor does)."""
    from ursafe.detection.engine import detect_log
    from ursafe.detection.settings import DetectionSettings
    from ursafe.detection.specs import parse_spec
    from ursafe.detection.thresholds.file import read_thresholds
    from ursafe.detection.thresholds.fit import build_thresholds
    from ursafe.estimation.model_file import load_model
    from ursafe.experiment.log import read_log
    from ursafe.io import write_json
    from ursafe.live.detector import LiveDetector

    mf = load_model(sim["model"])
    model, gains = mf.dynamics(), mf.drive_gains
    free, log = read_log(sim["free"]), read_log(sim["coll"])
    specs = [parse_spec(s) for s in ("momentum@dynamic", "filtered", "ndob", "ur")]
    doc = build_thresholds(
        model, gains, [("free", free)], specs, DetectionSettings(margin=0.05), pi=mf.pi
    )
    p = sim["dir"] / "th_dyn.json"
    write_json(p, doc)
    th = read_thresholds(p)
    labels = ["momentum@dynamic", "filtered", "ndob", "ur"]
    settings = DetectionSettings(merge_gap=0.2, warmup=1.0, min_samples=3)
    report = detect_log(model, gains, log, th, settings, labels=labels)[0].to_dict()
    det = LiveDetector(model, gains, th, labels=labels, merge_gap=0.2, warmup=1.0, min_samples=3)
    assert det._adapt  # the drift adaptation is part of what is compared
    period = float(np.median(np.diff(log.t)))
    plain = LiveDetector(model, gains, th, labels=labels, merge_gap=0.2, warmup=1.0, min_samples=3)
    for k in range(log.n_samples):
        det.step(log.t[k], log.q[k], log.qd[k], log.current[k], log.current_target[k])
        if prepare:
            det.prepare(period)
            plain.step(log.t[k], log.q[k], log.qd[k], log.current[k], log.current_target[k])
    det.finish()
    theta = det.drift_reports()[0].theta
    np.testing.assert_allclose(theta, report["drift"][0]["theta"], rtol=1e-9, atol=1e-12)
    if prepare:  # learning after the decision changes nothing, to the bit
        assert theta == plain.drift_reports()[0].theta
    ours = [e.to_dict() for e in det.events() if e.observer != "ur"]
    base = [e.to_dict() for e in det.events() if e.observer == "ur"]
    assert len(ours) >= 2
    _same_events(ours, report["events"])
    _same_events(base, report["baseline"]["events"])
    # each closed event also says where and how hard, as detect does (the NDOB's on its
    # decoupled estimate, from the samples the live detector keeps)
    key = lambda e: (e["t_start"], e["observer"])  # noqa: E731
    for x, y in zip(sorted(ours, key=key), sorted(report["events"], key=key), strict=True):
        assert x["isolation"]["link"] == y["isolation"]["link"]
        assert x["isolation"]["signal"] == y["isolation"]["signal"]
        np.testing.assert_allclose(
            x["isolation"]["significance"], y["isolation"]["significance"], rtol=1e-6, atol=1e-3
        )
        assert np.isclose(x["force"]["peak"], y["force"]["peak"], rtol=1e-6)
    assert any(e["observer"] == "ndob" and e["isolation"]["signal"] == "decoupled" for e in ours)


def _same_events(a: list[dict], b: list[dict]) -> None:
    key = lambda e: (e["t_start"], e["observer"])  # noqa: E731
    a, b = sorted(a, key=key), sorted(b, key=key)
    assert [(e["observer"], e["t_start"], e["t_end"], e["joints"]) for e in a] == [
        (e["observer"], e["t_start"], e["t_end"], e["joints"]) for e in b
    ]
    for x, y in zip(a, b, strict=True):
        assert x["joint_t_start"] == y["joint_t_start"]
        assert x["peak_joint"] == y["peak_joint"]
        assert np.isclose(x["peak"], y["peak"], rtol=1e-8, atol=1e-9)


# ------------------------------------------------------------------------------------------
# over the network: fake controller <- ursafe's client or ur_rtde (unchanged) <- ursafe monitor
# ------------------------------------------------------------------------------------------
def _fake(log: Path, host: str, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [PY, "-m", "ursafe.cli.main", "fake-robot", str(log), "--host", host, *extra],
        env=_env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )


def _wait_listening(host: str) -> None:
    from ursafe.testing.fake_rtde import wait_listening

    wait_listening(host, 20.0)


def _monitor_args(sim, host: str, rec: Path, *extra: str) -> list[str]:
    return [
        "monitor", host, "--model", str(sim["model"]), "--thresholds", str(sim["th"]),
        "--record", str(rec), "--idle-exit", "1.0", "--json", *extra,
    ]  # fmt: skip


@pytest.fixture
def ur_rtde():
    return pytest.importorskip("rtde_receive")


def _lines(text: str) -> list[dict]:
    return [json.loads(line) for line in text.splitlines() if line.startswith("{")]


@pytest.mark.slow  # a real-time 500 Hz stream: on a loaded machine ur_rtde misses samples
@pytest.mark.parametrize("client", ["default", "ur_rtde"])
def test_monitor_through_fake_equals_detect_on_recording(sim, tmp_path, client):
    """The Done-when test: replay through the fake, monitor --record, detect the
    recording; with the default client (ursafe's in-order reader) and with ur_rtde."""
    from ursafe.detection.events import collision_intervals
    from ursafe.experiment.log import read_log

    if client == "ur_rtde":
        pytest.importorskip("rtde_receive")
    chosen = [] if client == "default" else ["--client", client]
    host = _host(1 if client == "ur_rtde" else 9)
    rec = tmp_path / "rec.h5"
    hits = tmp_path / "hits"
    hits.mkdir()
    script = (
        f'printf "%s %s" "$URSAFE_JOINTS" "$URSAFE_OBSERVER" > {hits}/$URSAFE_T@$URSAFE_OBSERVER'
    )
    action = f"sh -c '{script}'"
    fake = _fake(sim["coll"], host)
    try:
        _wait_listening(host)
        r = _cli(_monitor_args(sim, host, rec, "--on-collision", action, *chosen))
    finally:
        fake.kill()
        fake.wait()
    out = _lines(r.stdout)
    summary = out[-1]
    # collisions found (1); ur_rtde may also miss samples under load: a fault, exit 3
    assert r.exit_code == (3 if summary["stats"]["missed"] else 1), r.output
    assert client == "ur_rtde" or summary["stats"]["missed"] == 0
    assert summary["type"] == "summary" and summary["stop_reason"] == "idle"
    onsets = [o for o in out if o["type"] == "collision"]
    events = [o for o in out if o["type"] == "event"]
    assert all(o["latency_ms"] > 0 for o in onsets)
    # the monitor's events == ursafe detect on the monitor's own recording
    d = _cli(["detect", str(sim["model"]), str(rec), "--thresholds", str(sim["th"]), "--json"])
    report = json.loads(d.stdout)
    assert d.exit_code == (1 if report["events"] else 0), d.output  # the exit-code table
    mine = [e for e in events if e["observer"] != "ur"]
    _same_events(mine, report["events"])
    _same_events([e for e in events if e["observer"] == "ur"], report["baseline"]["events"])
    assert sorted(o["t"] for o in onsets if o["observer"] != "ur") == sorted(
        e["t_start"] for e in report["events"]
    )
    # every collision of the source log is caught (by some observer, within 0.5 s)
    src = read_log(sim["coll"])
    for t_on, t_off in collision_intervals(src.t, src.collision):
        assert any(t_on <= o["t"] <= t_off + 0.5 for o in onsets if o["observer"] != "ur"), (
            t_on,
            onsets,
        )
    # --on-collision ran once per declared collision, with its details
    t0 = time.monotonic()
    while len(list(hits.iterdir())) < len(onsets) and time.monotonic() - t0 < 20:
        time.sleep(0.1)
    done = {p.name: p.read_text() for p in hits.iterdir()}
    assert set(done) == {f"{o['t']!r}@{o['observer']}" for o in onsets}
    for o in onsets:
        joints = ",".join(map(str, o["joints"]))
        assert done[f"{o['t']!r}@{o['observer']}"] == f"{joints} {o['observer']}"
    # the recording == the source except the samples the monitor counted as missed
    got = read_log(rec)
    assert got.attrs["recording"] == "complete"
    idx = np.searchsorted(src.t, got.t)
    assert np.array_equal(src.t[idx], got.t)
    span = (src.t >= got.t[0]) & (src.t <= got.t[-1])
    assert int(span.sum()) - got.n_samples == summary["stats"]["missed"]
    assert summary["stats"]["received"] == got.n_samples
    for name in ("q", "qd", "current", "current_target", "torque_target"):
        assert np.array_equal(getattr(src, name)[idx], getattr(got, name)), name
    assert np.all(got.extras["extra/robot_mode"] == 7)
    if client == "default":  # in order: every sample of the span, none missed
        assert summary["stats"]["missed"] == 0
        assert np.array_equal(np.diff(idx), np.ones(idx.size - 1, dtype=int))


@pytest.mark.slow
def test_monitor_survives_killed_controller(sim, ur_rtde, tmp_path):
    """Kill the fake mid-stream: reported, the recording is a valid file with every
    sample received so far, and the monitor reconnects when the fake comes back."""
    from ursafe.experiment.log import read_log

    host = _host(2)
    rec = tmp_path / "rec.h5"
    fake = _fake(sim["coll"], host)
    _wait_listening(host)
    args = _monitor_args(sim, host, rec, "--idle-exit", "1.5", "--client", "ur_rtde")
    mon = subprocess.Popen(
        [PY, "-m", "ursafe.cli.main", *args],
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    fake2 = None
    try:
        t0 = time.monotonic()
        while not rec.exists() and time.monotonic() - t0 < 30:  # the first sample came
            time.sleep(0.05)
        time.sleep(1.0)
        fake.kill()  # mid-stream, no goodbye
        fake.wait()
        # the recording is closed while the monitor waits: a valid, complete file
        t0, mid, why = time.monotonic(), None, ""
        while time.monotonic() - t0 < 10:
            try:
                mid = read_log(rec)
                if mid.attrs.get("recording") == "complete":
                    break
            except Exception as exc:  # noqa: BLE001 - still open for writing
                why = str(exc)
            time.sleep(0.2)
        assert mid is not None, why
        assert mid.attrs["recording"] == "complete" and mid.n_samples > 100
        fake2 = _fake(sim["coll"], host, "--start", str(mid.n_samples + 400))
        out, err = mon.communicate(timeout=60)
    finally:
        for p in (fake, fake2, mon):
            if p is not None and p.poll() is None:
                p.kill()
                p.communicate()
    assert "STREAM LOST after t = " in err, err
    assert "observers reset, warm-up 1 s" in err.split("stream back at t = ")[1], err
    lost_t = float(err.split("STREAM LOST after t = ")[1].split(" s")[0])
    n_before = int(err.split("STREAM LOST after t = ")[1].split("(")[1].split(" samples")[0])
    got = read_log(rec)
    assert got.attrs["recording"] == "complete"
    assert int(np.sum(got.t <= lost_t)) == n_before == mid.n_samples
    np.testing.assert_array_equal(got.t[:n_before], mid.t)
    after = got.t[got.t > lost_t]
    assert after.size > 100 and after[0] >= read_log(sim["coll"]).t[mid.n_samples + 400]
    summary = _lines(out)[-1]
    assert summary["recordings"] == [str(rec)]
    # the kill is a lost stream (exit 3, from the last sample before to the first after);
    # the silence at the end of the second replay is its end (--idle-exit), not a loss
    assert mon.returncode == 3 and summary["exit_code"] == 3
    assert summary["stats"]["stream_lost"] == 1 and summary["stats"]["reconnects"] >= 1
    lost = [x for x in summary["not_evaluated"] if x["fault"]]
    assert len(lost) == 1 and lost[0]["t_from"] == lost_t
    assert lost[0]["t_to"] == after[0]


def test_monitor_refuses_another_robot_type(sim, ur_rtde, tmp_path):
    host = _host(3)
    fake = _fake(sim["coll"], host, "--robot-model", "UR5")
    try:
        _wait_listening(host)
        r = _cli(_monitor_args(sim, host, tmp_path / "rec.h5"))
    finally:
        fake.kill()
        fake.wait()
    assert r.exit_code == 4
    assert "is a UR5, the model is for ur10e" in r.output
    assert not (tmp_path / "rec.h5").exists()


def test_monitor_says_robot_type_not_checked_without_dashboard(sim, ur_rtde, tmp_path):
    """Nothing listens: the check says so, then the connection fails (exit 3)."""
    r = _cli(_monitor_args(sim, _host(4), tmp_path / "rec.h5", "--reconnect-timeout", "0"))
    assert r.exit_code == 3, r.output
    assert "robot type NOT checked" in r.output
    assert "could not connect" in r.output.splitlines()[-1]


@pytest.mark.parametrize("client", ["ur_rtde", "socket"])
def test_record_command_and_bad_outputs(sim, ur_rtde, tmp_path, client):
    from ursafe.experiment.log import read_log

    host = _host(5 if client == "ur_rtde" else 6)
    out = tmp_path / "log.h5"
    fake = _fake(sim["coll"], host)
    try:
        _wait_listening(host)
        r = _cli(["record", host, "-o", str(out), "--duration", "1.5", "--json",
                  "--client", client])  # fmt: skip
    finally:
        fake.kill()
        fake.wait()
    summary = _lines(r.stdout)[-1]
    # ur_rtde's latest-sample getters may miss samples on a loaded machine: each missed
    # run is a fault said at once (exit 3); with none missed the recording is clean
    missed = summary["stats"]["missed"]
    assert r.exit_code == (3 if missed else 0), r.output
    spans = [x for x in summary["not_evaluated"] if x["reason"] == "missed samples"]
    assert sum(x["count"] for x in spans) == missed
    log = read_log(out)
    assert log.n_samples == summary["stats"]["received"] > 300
    assert log.current_target is not None and log.torque_target is not None
    src = read_log(sim["coll"])
    idx = np.searchsorted(src.t, log.t)
    assert np.array_equal(src.t[idx], log.t) and np.array_equal(src.q[idx], log.q)
    if client == "socket":  # in order: every sample of the span, none missed
        assert summary["stats"]["missed"] == 0
        assert np.array_equal(np.diff(idx), np.ones(idx.size - 1, dtype=int))
    # an output equal to an input, a missing folder: one line, exit 4, inputs untouched
    before = sim["th"].read_bytes()
    r = _cli(_monitor_args(sim, host, sim["th"]))
    assert r.exit_code == 4 and "is the input" in r.output
    assert sim["th"].read_bytes() == before
    r = _cli(["record", host, "-o", str(tmp_path / "nope" / "x.h5")])
    assert r.exit_code == 4 and len(r.output.strip().splitlines()) == 1


@pytest.mark.slow
@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_record_stops_cleanly_on_ctrl_c_and_sigterm(sim, tmp_path, sig):
    """Ctrl-C (SIGINT) or SIGTERM: exit 0, the recording closed and complete."""
    import signal

    from ursafe.experiment.log import read_log

    host = _host(7 if sig == "SIGINT" else 8)
    out = tmp_path / "log.h5"
    fake = _fake(sim["coll"], host, "--loop")
    _wait_listening(host)
    rec = subprocess.Popen(
        [PY, "-m", "ursafe.cli.main", "record", host, "-o", str(out), "--client", "socket",
         "--json"],
        env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        t0 = time.monotonic()
        while not out.exists() and time.monotonic() - t0 < 30:
            time.sleep(0.05)
        time.sleep(1.0)
        rec.send_signal(getattr(signal, sig))
        stdout, stderr = rec.communicate(timeout=30)
    finally:
        for p in (fake, rec):
            if p.poll() is None:
                p.kill()
            p.communicate()
    assert rec.returncode == 0, stderr
    summary = _lines(stdout)[-1]
    assert summary["stop_reason"] == "interrupted"
    log = read_log(out)
    assert log.attrs["recording"] == "complete"
    assert log.n_samples == summary["stats"]["received"] > 100
