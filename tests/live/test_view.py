"""The live view of ``ursafe monitor --view``: its state, its server, its page in a browser.

:class:`~ursafe.live.view.LiveView` is fed synthetic samples and decisions and its
snapshot checked value by value; the server is read with urllib (the page, the
script, one server-sent event); ``monitor --view`` is checked for its usage errors
(before anything connects) and for closing the port on its way out; and the page is
opened in headless Chromium (Selenium, the system's ``/usr/bin/chromium`` and
``/usr/bin/chromedriver``, never a download) while a monitor watches the fake
controller replay a collision: the page lists the event with its joints and counts
the missed samples the monitor counted.

``URSAFE_VIEW_SCREENSHOT=docs/img/monitor-view.png pytest tests/live/test_view.py``
writes the documentation's screenshot from the browser test.
"""

from __future__ import annotations

import json
import os
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
import tomllib
import tracemalloc
import urllib.error
import urllib.request
from fnmatch import fnmatch
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from ursafe.detection.events import Event
from ursafe.live.detector import Decision
from ursafe.live.events import Onset
from ursafe.live.monitor import Span
from ursafe.live.stats import StreamStats
from ursafe.live.view import LiveView, is_loopback, parse_address
from ursafe.live.view.server import static_file

ROOT = Path(__file__).resolve().parents[2]
PY = sys.executable
CHROMIUM = Path("/usr/bin/chromium")
CHROMEDRIVER = Path("/usr/bin/chromedriver")
#: the simulated hard collision [s] (conftest.LIVE_T_HIT: the hit of the shared live_sim run)
T_HIT = 3.0
#: the fake's stall before the hit: 0.05 s without samples (well under the 0.25 s stream
#: deadline), so the monitor counts missed samples and goes on; within the warm-up
STALL_AT, STALL_S = 150, 0.05


def _host(k: int) -> str:
    """A loopback address of this test process (apart from the other live tests')."""
    return f"127.{(os.getpid() % 200) + 20}.{(os.getpid() // 200) % 250 + 1}.{250 + k}"


def _cli(args: list[str]):
    from ursafe.cli.main import main

    return CliRunner().invoke(main, args)


def _decision(t: float, est: dict[str, np.ndarray], bounds: dict) -> Decision:
    return Decision(t, [], [], True, est, bounds)


def _feed(view: LiveView, stats: StreamStats, t: np.ndarray, est, lower, upper) -> None:
    """Samples at times ``t``; ``est(t)``, ``lower(t)``, ``upper(t)``: label -> (6,)."""
    for tk in map(float, t):
        e, lo, hi = est(tk), lower(tk), upper(tk)
        stats.see(tk, tk)
        view.on_sample({"t": tk}, _decision(tk, e, {k: (lo[k], hi[k]) for k in e}), stats)


# ------------------------------------------------------------------------------------------
# the state: snapshot and deltas
# ------------------------------------------------------------------------------------------
def _ramp_view():
    """Two detectors, a 1 s window of 10 bins (0.1 s), 0.5 s of samples at 2 ms: ``a``'s
    estimate is ``(j + 1) * t`` at joint j with the band +-0.5 (joints 1-6 leave it from t
    = 0.5 / (j + 1)), ``b``'s is -t in a band widening with t."""
    view = LiveView(["a", "b"], 6, window=1.0, bins=10)
    stats = StreamStats(period=0.002)
    t = np.arange(250) * 0.002
    gain = np.arange(1, 7, dtype=float)

    def est(tk):
        return {"a": gain * tk, "b": -np.full(6, tk)}

    def lower(tk):
        return {"a": np.full(6, -0.5), "b": -np.full(6, 0.1 + tk)}

    def upper(tk):
        return {"a": np.full(6, 0.5), "b": np.full(6, 0.1 + tk)}

    _feed(view, stats, t, est, lower, upper)
    return view, stats, t, gain


def test_snapshot_has_each_bins_extremes_band_and_crossings():
    view, stats, t, gain = _ramp_view()
    s = view.snapshot()
    assert s["type"] == "full" and s["labels"] == ["a", "b"] and s["joints"] == 6
    assert s["window"] == 1.0 and s["bin"] == pytest.approx(0.1) and s["samples"] == 250
    assert s["t"] == pytest.approx(t[-1])
    ser = s["series"]
    b = np.floor(t / 0.1).astype(int)
    assert s["bins"] == sorted(set(b.tolist())) == [0, 1, 2, 3, 4]
    assert s["t_last"] == pytest.approx(0.5)
    for k, bid in enumerate(s["bins"]):
        tb = t[b == bid]
        np.testing.assert_allclose(ser["a"]["min"][k], np.round(gain * tb[0], 3))
        np.testing.assert_allclose(ser["a"]["max"][k], np.round(gain * tb[-1], 3))
        assert ser["a"]["lower"][k] == [-0.5] * 6 and ser["a"]["upper"][k] == [0.5] * 6
        assert ser["a"]["out"][k] == [int(np.any(gain[j] * tb > 0.5)) for j in range(6)]
        # b: the band's outer bounds over the bin, never out
        np.testing.assert_allclose(ser["b"]["lower"][k], [round(-(0.1 + tb[-1]), 3)] * 6)
        np.testing.assert_allclose(ser["b"]["upper"][k], [round(0.1 + tb[-1], 3)] * 6)
        np.testing.assert_allclose(ser["b"]["max"][k], [round(-tb[0], 3)] * 6)
        assert ser["b"]["out"][k] == [0] * 6
    # joint 6 leaves the band after 0.5 / 6 s: bin 0; joint 1 never within 0.5 s
    assert [row[5] for row in ser["a"]["out"]] == [1, 1, 1, 1, 1]
    assert [row[0] for row in ser["a"]["out"]] == [0, 0, 0, 0, 0]
    assert s["stream"]["received"] == 250 and s["stream"]["missed"] == 0
    json.loads(view.encode(s))  # strict JSON


def test_window_keeps_its_bins_and_the_clock_going_back_starts_again():
    view, stats, _, _ = _ramp_view()
    t = 0.5 + np.arange(1000) * 0.002  # 2 s more: the 1 s window holds 10 bins
    zero = {"a": np.zeros(6), "b": np.zeros(6)}
    _feed(view, stats, t, *[lambda tk: zero] * 3)
    s = view.snapshot()
    assert s["bins"] == list(range(15, 25)) and s["gen"] == 0
    # the controller's clock goes back (a restart): a new generation, its bins only
    _feed(view, stats, np.arange(10) * 0.002, *[lambda tk: zero] * 3)
    s = view.snapshot()
    assert s["gen"] == 1 and s["bins"] == [0] and s["samples"] == 1260


def test_deltas_bring_new_bins_and_items_once():
    view, stats, t, _ = _ramp_view()
    first = view.delta()
    assert first["type"] == "delta" and first["bins"] == [0, 1, 2, 3, 4]
    again = view.delta()  # nothing new: the bin still filling is sent again
    assert again["bins"] == [4] and again["onsets"] == [] and again["events"] == []
    view.on_onset(Onset(0.51, [2, 3], "a", 1.5, 3), 0.0004)
    view.on_status("connected")
    zero = {"a": np.zeros(6), "b": np.zeros(6)}
    _feed(view, stats, 0.5 + np.arange(60) * 0.002, *[lambda tk: zero] * 3)
    d = view.delta()
    assert d["bins"] == [4, 5, 6]
    assert [o["joints"] for o in d["onsets"]] == [[2, 3]] and d["status"][0][
        "message"
    ] == "connected"
    d = view.delta()
    assert d["onsets"] == [] and d["status"] == [] and d["bins"] == [6]
    # a full snapshot has everything kept
    s = view.snapshot()
    assert len(s["onsets"]) == 1 and len(s["status"]) == 1 and s["bins"][0] == 0


def test_events_spans_payload_drift_and_missed_samples():
    class Report:
        def to_dict(self):
            return {"detector": "a", "findings": [{"kind": "friction", "joints": [2]}],
                    "theta": np.array([0.5, np.nan])}  # fmt: skip

    class Payload:
        def describe(self):
            return "5 kg at (0, 0, 0.05) m"

    class Detector:
        payload = None
        calls = 0

        def drift_reports(self, current=False):
            assert current
            Detector.calls += 1
            return [Report()]

    now = [0.0]
    det = Detector()
    view = LiveView(["a"], 6, window=2.0, detector=det, clock=lambda: now[0])
    stats = StreamStats(period=0.002)
    est = {"a": np.zeros(6)}
    bnd = {"a": (-np.ones(6), np.ones(6))}
    for k in range(1000):  # 2 s of samples in 0.5 s of wall clock: 1 Hz means 1 call
        now[0] = k * 0.0005
        stats.see(k * 0.002, k * 0.002)
        view.on_sample({"t": k * 0.002}, _decision(k * 0.002, est, bnd), stats)
    assert Detector.calls == 1
    det.payload = Payload()
    now[0] = 1.2
    stats.see(3.0, 3.0)  # 500 samples missed (from t = 1.998 s)
    view.on_sample({"t": 3.0}, _decision(3.0, est, bnd), stats)
    assert Detector.calls == 2
    iso, force = {"link": 4, "alternatives": [5]}, {"peak": 151.2, "valid": True}
    ev = Event(3.0, 3.1, [2, 3], "a", -42.5, 3, {2: 3.0, 3: 3.01}, isolation=iso, force=force)
    view.on_onset(Onset(3.0, [2, 3], "a", -42.5, 3), 0.00031)
    view.on_event(ev)
    view.on_event(Event(3.5, 3.6, [6], "a", 2.0, 6, force={"peak": 9.0, "valid": False}))
    span = Span("invalid sample: actual_current joint 1 = nan", 2.5, 2.5, 0.7)
    view.on_fault(span)
    span.count, span.t_to = 3, 2.504  # the monitor extends a span after reporting it
    s = view.snapshot()
    assert s["stream"]["missed"] == 500 and s["stream"]["received"] == 1001
    (o,) = s["onsets"]
    assert (o["t"], o["joints"], o["observer"], o["peak_joint"]) == (3.0, [2, 3], "a", 3)
    assert o["latency_ms"] == pytest.approx(0.31)
    e1, e2 = s["events"]
    assert (e1["joints"], e1["link"], e1["alternatives"], e1["force"]) == ([2, 3], 4, [5], 151.2)
    assert (e2["joints"], e2["link"], e2["force"]) == ([6], None, None)  # not valid: not shown
    (sp,) = s["spans"]
    assert sp["count"] == 3 and sp["t_to"] == 2.504 and sp["fault"]
    assert (
        sp["text"] == "2.500 s .. 2.504 s (invalid sample: actual_current joint 1 = nan, 3 samples)"
    )
    assert s["payload"] == "5 kg at (0, 0, 0.05) m"
    assert s["drift"] == [{"detector": "a", "findings": [{"kind": "friction", "joints": [2]}],
                           "theta": [0.5, None]}]  # fmt: skip
    json.loads(view.encode(s))


def test_a_non_finite_estimate_is_sent_as_null():
    view = LiveView(["a"], 6, window=1.0, bins=10)
    stats = StreamStats(period=0.002)
    e = np.array([np.nan, np.inf, 1.0, 0.0, 0.0, 0.0])
    view.on_sample({"t": 0.0}, _decision(0.0, {"a": e}, {"a": (-np.ones(6), np.ones(6))}), stats)
    view.on_sample({"t": 0.002}, None, stats)  # no detector: the time only
    s = json.loads(view.encode(view.snapshot()))
    assert s["series"]["a"]["min"][0][:3] == [None, None, 1.0]
    assert s["series"]["a"]["out"][0][:3] == [0, 1, 0]


def test_a_sample_the_view_cannot_take_never_stops_the_monitor():
    view = LiveView(["a"], 6, window=1.0, bins=10)
    stats = StreamStats(period=0.002)
    bad = _decision(0.0, {"a": np.zeros(5)}, {"a": (-np.ones(6), np.ones(6))})
    view.on_sample({"t": 0.0}, bad, stats)  # 5 values for 6 joints: counted, no raise
    view.on_sample({"t": 0.002}, _decision(0.002, {"a": np.zeros(6)}, bad.bounds), stats)
    s = view.snapshot()
    assert s["view_errors"] == 1 and s["samples"] == 1
    with pytest.raises(ValueError):
        LiveView(["a"], window=0.0)


def test_on_sample_is_constant_time_without_allocation():
    """What the monitor's loop pays: no growth in memory over many samples, and a few
    microseconds a sample (a generous bound: the machine is shared)."""
    view = LiveView(["a", "b"], 6, window=10.0)
    stats = StreamStats(period=0.002)
    d = _decision(0.0, {"a": np.zeros(6), "b": np.ones(6)},
                  {"a": (-np.ones(6), np.ones(6)), "b": (-np.ones(6), np.ones(6))})  # fmt: skip
    sample = {"t": 0.0}
    for k in range(2000):
        d.t = k * 0.002
        view.on_sample(sample, d, stats)
    tracemalloc.start()
    before = tracemalloc.take_snapshot()
    t0 = time.perf_counter()
    n = 20000
    for k in range(2000, 2000 + n):
        d.t = k * 0.002
        view.on_sample(sample, d, stats)
    per = (time.perf_counter() - t0) / n
    grown = sum(x.size_diff for x in tracemalloc.take_snapshot().compare_to(before, "filename"))
    tracemalloc.stop()
    assert grown < 20_000, grown
    assert per < 100e-6, per  # measured ~3 us (without tracemalloc ~2.5 us)


def test_addresses():
    assert parse_address("8080") == ("127.0.0.1", 8080)
    assert parse_address("0") == ("127.0.0.1", 0)
    assert parse_address("0.0.0.0:80") == ("0.0.0.0", 80)
    assert parse_address("[::1]:9000") == ("::1", 9000)
    for bad in ("", "x", "host:", ":80", "1:2:3", "70000", "[::1", "-1"):
        with pytest.raises(ValueError):
            parse_address(bad)
    assert is_loopback("127.0.0.1") and is_loopback("127.3.4.5") and is_loopback("localhost")
    assert is_loopback("::1") and is_loopback("[::1]")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.10")
    assert not is_loopback("example.org") and not is_loopback("")


def test_static_files_are_package_data():
    """Every file of the page is installed with the package (pyproject's package-data)."""
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())
    patterns = cfg["tool"]["setuptools"]["package-data"]["ursafe.live.view"]
    files = sorted(p.name for p in (ROOT / "ursafe" / "live" / "view" / "static").iterdir())
    assert {"index.html", "view.js", "view.css"} <= set(files)
    for name in files:
        assert any(fnmatch(f"static/{name}", pat) for pat in patterns), name
        assert static_file(name)
    js = static_file("view.js").decode()
    assert "http://" not in js and "https://" not in js  # nothing fetched from elsewhere
    html = static_file("index.html").decode()
    assert "https://" not in html and 'src="view.js"' in html


# ------------------------------------------------------------------------------------------
# the server
# ------------------------------------------------------------------------------------------
def _sse_message(resp) -> dict:
    """The next ``data:`` message of an event stream."""
    data = []
    while True:
        line = resp.readline()
        assert line, "the stream ended"
        if line == b"\n":
            if data:
                return json.loads(b"".join(data))
            continue
        if line.startswith(b"data: "):
            data.append(line[6:].rstrip(b"\n"))


def _status(req) -> int:
    """The HTTP status of a request (its response closed)."""
    try:
        with urllib.request.urlopen(req, timeout=5) as r:
            return int(r.status)
    except urllib.error.HTTPError as exc:
        exc.close()
        return int(exc.code)


def test_server_serves_page_script_and_event_stream():
    view, stats, _, _ = _ramp_view()
    url = view.start("127.0.0.1", 0)
    try:
        assert url.startswith("http://127.0.0.1:") and url.endswith("/") and view.url == url
        with urllib.request.urlopen(url, timeout=5) as r:
            assert r.headers["Content-Type"].startswith("text/html")
            assert b'<script src="view.js">' in r.read()
        with urllib.request.urlopen(url + "view.js", timeout=5) as r:
            assert r.headers["Content-Type"].startswith("text/javascript")
            assert b"EventSource" in r.read()
        with urllib.request.urlopen(url + "snapshot.json", timeout=5) as r:
            assert json.load(r)["bins"] == [0, 1, 2, 3, 4]
        assert _status(url + "nothing") == 404
        # a page of another site reaching 127.0.0.1 through its own DNS name: refused
        assert _status(urllib.request.Request(url, headers={"Host": "attacker.example:80"})) == 403
        assert _status(urllib.request.Request(url, headers={"Host": "localhost:8080"})) == 200
        # the stream: the snapshot, then deltas with what came since
        stream = urllib.request.urlopen(url + "events", timeout=5)
        assert stream.headers["Content-Type"] == "text/event-stream"
        first = _sse_message(stream)
        assert first["type"] == "full" and first["bins"] == [0, 1, 2, 3, 4]
        view.on_onset(Onset(0.5, [1], "a", 2.0, 1), 0.001)
        for _ in range(20):  # deltas at 4 Hz: the onset within a few
            d = _sse_message(stream)
            assert d["type"] == "delta"
            if d["onsets"]:
                break
        assert [o["joints"] for o in d["onsets"]] == [[1]]
    finally:
        view.close()
    assert stream.readline() == b""  # the stream ends with the server
    stream.close()
    with pytest.raises(urllib.error.URLError):
        urllib.request.urlopen(url, timeout=5)  # the port is closed
    view.close()  # twice is fine
    assert view.url is None


def test_a_port_in_use_cannot_be_bound():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        view = LiveView(["a"], 6)
        with pytest.raises(OSError):
            view.start("127.0.0.1", s.getsockname()[1])
        assert view.url is None


def _without_wall(doc: dict) -> dict:
    """A document without the fields that depend on when it was built."""
    return {k: v for k, v in doc.items() if k not in ("wall", "type")}


@pytest.mark.parametrize("process", [True, False], ids=["process", "threads"])
def test_the_served_documents_are_the_views_own(process):
    """Served from its own process (shared memory and a pipe) or from threads, the page
    gets the documents the monitor's view builds itself: the same bins, series, items
    and counters, before and after more samples, an onset, a span and a status line."""
    view, stats, t, gain = _ramp_view()
    view.on_onset(Onset(0.1, [2], "a", 1.5, 2), 0.002)
    url = view.start("127.0.0.1", 0, process=process)
    try:
        with urllib.request.urlopen(url + "snapshot.json", timeout=5) as r:
            served = json.load(r)
        assert _without_wall(served) == _without_wall(view.snapshot())
        # more samples, a span that opens then closes, a status line, an event
        t2 = 0.5 + np.arange(100) * 0.002
        span = Span("stream lost", 0.6, None, 1.0)
        view.on_fault(span)
        _feed(view, stats, t2, lambda tk: {"a": gain * tk, "b": -np.full(6, tk)},
              lambda tk: {"a": np.full(6, -0.5), "b": -np.full(6, 0.1 + tk)},
              lambda tk: {"a": np.full(6, 0.5), "b": np.full(6, 0.1 + tk)})  # fmt: skip
        span.t_to, span.wall_to = 0.65, 1.2  # the monitor fills its end in later
        view.on_status("MISSED 3 sample(s)")
        view._next_poll = -np.inf  # the next sample sends what changed at once
        _feed(view, stats, t2[-1:] + 0.002, lambda tk: {"a": gain * tk, "b": -np.full(6, tk)},
              lambda tk: {"a": np.full(6, -0.5), "b": -np.full(6, 0.1 + tk)},
              lambda tk: {"a": np.full(6, 0.5), "b": np.full(6, 0.1 + tk)})  # fmt: skip
        own = view.snapshot()
        for _ in range(100):  # the pipe is read within a few ms (a hang guard)
            with urllib.request.urlopen(url + "snapshot.json", timeout=5) as r:
                served = json.load(r)
            if _without_wall(served) == _without_wall(own):
                break
            time.sleep(0.05)
        assert _without_wall(served) == _without_wall(own)
        assert served["spans"][0]["t_to"] == 0.65 and served["status"][0]["message"].startswith(
            "MISSED"
        )
        assert served["samples"] == 351 and served["stream"]["received"] == 351
    finally:
        view.close()
    assert view.url is None
    assert view.snapshot()["samples"] == 351  # the view keeps its ring after the server


def test_a_server_process_that_does_not_read_never_holds_the_monitor():
    """The server's process stopped (SIGSTOP): the loop's writes to the pipe never
    wait; past the pending limit new items are counted as dropped, not queued."""
    from ursafe.live.view.process import MAX_PENDING

    view, stats, t, gain = _ramp_view()
    view.start("127.0.0.1", 0)
    server = view._server
    os.kill(server._proc.pid, signal.SIGSTOP)
    try:
        line = "x" * 200
        n = 2 * MAX_PENDING // 200
        for k in range(n):
            view.on_status(f"{k} {line}")
        assert server.dropped > 0
        assert len(server._out) <= MAX_PENDING + 400
    finally:
        os.kill(server._proc.pid, signal.SIGCONT)
        view.close()
    assert server._proc.poll() is not None  # the server's process ended


def test_the_server_process_outlives_a_ctrl_c_and_close_never_hangs():
    """A Ctrl-C reaches the monitor, not the server's process (its own session; it
    ignores SIGINT): the page keeps being served until the monitor closes it. And the
    monitor's close returns even when the server's process is stopped with items
    pending (it waits a moment for the pipe, then drops them)."""
    view, stats, t, gain = _ramp_view()
    url = view.start("127.0.0.1", 0)
    server = view._server
    assert os.getsid(server._proc.pid) != os.getsid(0)
    os.kill(server._proc.pid, signal.SIGINT)
    with urllib.request.urlopen(url + "snapshot.json", timeout=5) as r:
        assert json.load(r)["samples"] == 250  # still serving
    assert server._proc.poll() is None
    os.kill(server._proc.pid, signal.SIGSTOP)
    for k in range(5000):
        view.on_status(f"{k} " + "x" * 200)  # more than the pipe takes
    assert server._out  # pending
    closer = threading.Thread(target=view.close, daemon=True)
    closer.start()
    closer.join(30)  # a hang guard, not a timing assertion
    if server._proc.poll() is None:  # (close kills a server that does not end)
        os.kill(server._proc.pid, signal.SIGCONT)
    assert not closer.is_alive()
    assert server._proc.wait(10) is not None
    assert view.url is None


def test_the_counters_reach_the_page_without_samples():
    """While no sample comes (a lost stream) the counters still change: the page gets
    them with the status line and the span that say so."""
    view, stats, t, gain = _ramp_view()
    url = view.start("127.0.0.1", 0)
    try:
        stats.stream_lost += 1
        view.on_fault(Span("stream lost", 0.5, None, 1.0))
        view.on_status("STREAM LOST at t = 0.500 s")
        for _ in range(100):  # the pipe is read within a few ms (a hang guard)
            with urllib.request.urlopen(url + "snapshot.json", timeout=5) as r:
                doc = json.load(r)
            if doc["status"]:
                break
            time.sleep(0.05)
        assert doc["stream"]["stream_lost"] == 1 and doc["status"][0]["message"].startswith(
            "STREAM LOST"
        )
        assert doc["spans"][0]["reason"] == "stream lost"
    finally:
        view.close()


# ------------------------------------------------------------------------------------------
# ursafe monitor --view
# ------------------------------------------------------------------------------------------
def _monitor_args(sim, host: str, *extra: str) -> list[str]:
    return [
        "monitor", host, "--model", str(sim["model"]), "--thresholds", str(sim["th"]),
        "--no-robot-check", "--json", *extra,
    ]  # fmt: skip


@pytest.mark.parametrize("value", ["abc", "70000", "localhost:", "1:2:3"])
def test_bad_view_address_is_a_usage_error(live_sim, value):
    r = _cli(_monitor_args(live_sim, "127.0.0.1", "--view", value))
    assert r.exit_code == 2, r.output
    assert "--view" in r.output and "connect" not in r.output


def test_view_port_in_use_is_a_usage_error_before_connecting(live_sim):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        r = _cli(_monitor_args(live_sim, _host(0), "--view", f"127.0.0.1:{port}"))
    assert r.exit_code == 2, r.output
    err = [x for x in r.output.splitlines() if x.startswith("Error:")]
    assert len(err) == 1 and f"127.0.0.1:{port}" in err[0] and "--view" in err[0], r.output
    assert "monitoring" not in r.output and "connect" not in r.output  # nothing connected


@pytest.mark.parametrize(
    "value, host, warned", [("0", "127.0.0.1", False), ("0.0.0.0:0", "0.0.0.0", True)]
)
def test_view_url_warning_and_the_port_closed_at_exit(live_sim, value, host, warned):
    """The URL on stderr, a warning for a host that is not loopback, and the port closed
    when the monitor ends (here: nothing to connect to, exit 3)."""
    r = _cli(_monitor_args(live_sim, _host(1), "--view", value, "--reconnect-timeout", "0"))
    assert r.exit_code == 3, r.output
    lines = r.stderr.splitlines()
    (url,) = [x[len("view: ") :] for x in lines if x.startswith("view: http://")]
    assert url.startswith(f"http://{host}:")
    assert any("no authentication" in x for x in lines) == warned, lines
    port = int(url.rstrip("/").rsplit(":", 1)[1])
    with pytest.raises(OSError):
        socket.create_connection(("127.0.0.1", port), timeout=2).close()


# ------------------------------------------------------------------------------------------
# the page, in a browser, during a collision
# ------------------------------------------------------------------------------------------
@pytest.fixture
def browser(monkeypatch):
    """Headless Chromium through Selenium: the system's browser and driver only."""
    for path in (CHROMIUM, CHROMEDRIVER):
        if not path.is_file():
            pytest.skip(
                f"browser test: not installed: {path} (Debian packages chromium and "
                "chromium-driver; .ci/run installs them when it can)"
            )
    webdriver = pytest.importorskip("selenium.webdriver", reason="selenium not installed")
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = str(CHROMIUM)
    for arg in (
        "--headless=new",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-dev-shm-usage",
        "--window-size=1200,800",
        "--hide-scrollbars",
        "--force-device-scale-factor=1",
    ):
        opts.add_argument(arg)
    monkeypatch.setenv("SE_OFFLINE", "true")  # Selenium Manager: never a download
    driver = webdriver.Chrome(options=opts, service=Service(str(CHROMEDRIVER)))
    try:  # a 1200 x 800 page (the window's own frame added)
        iw, ih = driver.execute_script("return [window.innerWidth, window.innerHeight]")
        driver.set_window_size(2400 - iw, 1600 - ih)
        yield driver
    finally:
        driver.quit()


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _lines_of(stream, into: list[str], q: queue.Queue) -> None:
    for raw in iter(stream.readline, ""):
        into.append(raw.rstrip("\n"))
        q.put(raw.rstrip("\n"))


@pytest.fixture
def scenario(live_sim, tmp_path):
    """``(sim, t_hit)``: the shared live run (conftest's ``live_sim``, the hit at 3 s); for
    the documentation's screenshot a run filling the view's window: 12 s, the hit at 9
    s, thresholds from 14 s without a collision (no other event)."""
    if not os.environ.get("URSAFE_VIEW_SCREENSHOT"):
        return live_sim, T_HIT
    from ursafe.experiment.log import read_log

    traj = ROOT / "trajectories" / "N12T30.json"
    free, coll, th = tmp_path / "free.h5", tmp_path / "coll.h5", tmp_path / "th.json"
    hit = "hard:t=9.0,link=4,force=150,duration=0.03,dir=0,0,-1"
    for args in (
        ["simulate", str(traj), "-o", str(free), "--duration", "14", "--seed", "1"],
        ["simulate", str(traj), "-o", str(coll), "--duration", "12", "--seed", "2",
         "--collision", hit],
        ["thresholds", str(live_sim["model"]), str(free), "--observer", "momentum", "-o", str(th)],
    ):  # fmt: skip
        r = _cli(args)
        assert r.exit_code == 0, r.output
    return {"model": live_sim["model"], "th": th, "log": read_log(coll)}, 9.0


def _save_screenshot(browser, path: str) -> None:
    """The page as a small PNG (256 colours)."""
    from io import BytesIO

    from PIL import Image

    img = Image.open(BytesIO(browser.get_screenshot_as_png())).convert("RGB")
    img.quantize(colors=256, method=Image.Quantize.MEDIANCUT).save(path, optimize=True)


#: what the browser test reads from the page, in one script (a consistent state)
_READ_PAGE = """
const q = (s) => [...document.querySelectorAll(s)];
return {
  events: q("#events li.event").map((li) => ({observer: li.dataset.observer,
                                               joints: li.dataset.joints, text: li.textContent})),
  onsets: q("#onsets li.onset").map((li) => li.textContent),
  missed: document.getElementById("missed").textContent,
  received: document.getElementById("received").textContent,
  plots: q("#plots .plot canvas").length,
};
"""


def test_page_shows_the_collision_and_the_missed_samples(scenario, browser):
    """The monitor (its own process, --view 127.0.0.1:0) watches the fake replaying the
    hit, with a short stall before it (missed samples): the page lists the event with
    the joints the monitor printed, and the missed samples it counted."""
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    from ursafe.testing.fake_rtde import FakeController

    sim, t_hit = scenario
    t_start = time.monotonic()
    fake = FakeController(
        sim["log"], host=_host(2), dashboard=False,
        fault="stall", fault_at=STALL_AT, fault_seconds=STALL_S,
    )  # fmt: skip
    err: list[str] = []
    said: queue.Queue = queue.Queue()
    with fake:
        mon = subprocess.Popen(
            [PY, "-m", "ursafe.cli.main",
             *_monitor_args(sim, fake.host, "--view", "127.0.0.1:0", "--duration", "40")],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(),
        )  # fmt: skip
        reader = threading.Thread(target=_lines_of, args=(mon.stderr, err, said), daemon=True)
        reader.start()
        try:
            url = None
            while url is None:  # a hang guard, not a timing assertion
                line = said.get(timeout=30)
                if line.startswith("view: "):
                    url = line[len("view: ") :]
            assert url.startswith("http://127.0.0.1:")
            browser.get(url)
            wait = WebDriverWait(browser, 20, poll_frequency=0.1)
            wait.until(lambda d: d.find_elements(By.CSS_SELECTOR, "#events li.event"))
            time.sleep(0.5)  # one more update or two: the plots scrolled on past the hit
            shot = os.environ.get("URSAFE_VIEW_SCREENSHOT")
            if shot:
                _save_screenshot(browser, shot)
            page = browser.execute_script(_READ_PAGE)  # at once: the page redraws at 4 Hz
            shown = [(e["observer"], e["joints"], e["text"]) for e in page["events"]]
            onsets, missed, received = page["onsets"], page["missed"], int(page["received"])
            assert page["plots"] == 6
        finally:
            mon.send_signal(signal.SIGTERM)  # ends like Ctrl-C: the summary, the port closed
            mon.wait(timeout=30)
            out = mon.stdout.read()
            reader.join(5)
            mon.stdout.close()
            mon.stderr.close()
    lines = [json.loads(x) for x in out.splitlines() if x.startswith("{")]
    summary = lines[-1]
    assert summary["type"] == "summary", out
    events = [x for x in lines if x["type"] == "event"]
    hit = events[0]
    assert t_hit <= hit["t_start"] <= t_hit + 0.2, events
    # the page lists the hit with its joints, detector, time and contact link
    joints = ",".join(map(str, hit["joints"]))
    assert (hit["observer"], joints) in {(o, j) for o, j, _ in shown}, shown
    text = next(x for o, j, x in shown if j == joints)
    assert f"t = {hit['t_start']:.3f} .. {hit['t_end']:.3f} s" in text
    assert f"link {hit['isolation']['link']}" in text and f"joints {joints}" in text
    assert any(f"t = {hit['t_start']:.3f} s" in x for x in onsets), onsets
    # the missed samples the monitor counted (all of them during the stall, long before)
    assert summary["stats"]["missed"] >= 0.8 * STALL_S / 0.002
    assert int(missed) == summary["stats"]["missed"]
    assert 0 < received <= summary["stats"]["received"]
    # the server went away with the monitor: the page says so
    WebDriverWait(browser, 10, poll_frequency=0.1).until(
        lambda d: "disconnected" in d.find_element(By.ID, "connection").text
    )
    assert time.monotonic() - t_start < 60  # a hang guard (it takes about 8 s)
