"""Live monitor: latency from packet receipt to decision at 500 Hz, every sample counted.

A fake controller (:class:`ursafe.testing.fake_rtde.FakeController` in a subprocess,
pinned to the second CPU, on its own loopback address) replays a 500 Hz UR10e-like log
over RTDE; this process, pinned to the first CPU, runs the monitor with its default
client (ursafe's in-order socket reader) and :func:`ursafe.live.monitor.run_live` with
the thresholded streaming observers on every sample, for ``URSAFE_BENCH_MONITOR_S``
seconds (default 60) per configuration: each observer alone, then two at once (the
paper's fast and slow NDOB). The model is the URDF inertials with the paper's Table 2
rotor inertia, friction and drive gains; the thresholds come from the first seconds of
the same log (timing does not depend on the values); drift adaptation is on, as by
default.

Rows per configuration: the latency p50 / p99 / max [ms] from the packet's arrival (the
``recv`` that brought its last byte) to the decision (observer step + thresholds +
events + drift), over every sample, against the target p99 <= 1 ms; the latency from the
controller's send (the fake's ``time.perf_counter()`` at the send, the machine's
monotonic clock) to the decision, which adds the loopback and any queue; and the samples
missed (from the time stamps; target 0). One more row per observer: the bare ``step()``
in the same run, the floor of the latency. Then the live view: the NDOB alone in one stream
of twice the duration with ``--view`` started and a page client (another process)
reading its event stream, in one-second blocks, half of them open (the samples go to
the view) and half closed (they do not), in a seeded random order: p99 of the open
blocks against p99 of the closed ones, paired in time (target: at most 10 % more).
Then two informational rows: ``--realtime`` (SCHED_FIFO and a fixed CPU where permitted;
what was refused is in the note) and the optional ur_rtde client, whose latest-sample
getters miss samples on a loaded machine (docs/monitor.md).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
DURATION = float(os.environ.get("URSAFE_BENCH_MONITOR_S", "60"))
HOST = f"127.0.{os.getpid() % 200 + 30}.250"
TARGET_P99_MS = 1.0
#: the view may raise p99 by this factor at most
TARGET_VIEW = 1.10
#: the view's comparison: one stream of this many seconds, in blocks of VIEW_BLOCK_S
#: seconds each open or closed (half of each, in a seeded random order)
VIEW_S = 2 * DURATION
VIEW_BLOCK_S = 1.0
#: CPUs: the monitor on the first, the fake controller (and the page client) on the other
MONITOR_CPU, FAKE_CPU = 0, 1
CONFIGS = [
    ["momentum"],
    ["ndob"],
    ["sliding"],
    ["kalman"],
    ["filtered"],
    ["bandpass"],
    ["ndob", "ndob:beta=5"],
]

_FAKE = """
import json, os, signal, sys, threading
import numpy as np
cpu = int(sys.argv[4])
if cpu in os.sched_getaffinity(0):
    os.sched_setaffinity(0, {cpu})
from ursafe.experiment.log import read_log
from ursafe.testing.fake_rtde import FakeController
stop = threading.Event()
signal.signal(signal.SIGTERM, lambda *a: stop.set())
fake = FakeController(read_log(sys.argv[1]), host=sys.argv[2], dashboard=False,
                      record_sends=True)
with fake:
    print("ready", flush=True)
    stop.wait(float(sys.argv[5]))
np.save(sys.argv[3], np.asarray(fake.send_times, dtype=float).reshape(-1, 2))
print(json.dumps({"sent": fake.stats.samples_sent, "late": fake.stats.late_sends}), flush=True)
"""

_PAGE = """
import os, sys, urllib.request
cpu = int(sys.argv[2])
if cpu in os.sched_getaffinity(0):
    os.sched_setaffinity(0, {cpu})
n = 0
with urllib.request.urlopen(sys.argv[1], timeout=30) as r:
    for line in r:
        n += line.startswith(b"data:")
"""


def _env() -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))


def _pin(cpu: int | None) -> None:
    try:
        cpus = os.sched_getaffinity(0)
        os.sched_setaffinity(
            0, {cpu} if cpu is not None and cpu in cpus else range(os.cpu_count() or 1)
        )
    except (AttributeError, OSError):
        pass


def _model(d: Path) -> Path:
    from ursafe.testing.models import write_paper_model

    return write_paper_model(d / "model.json")


def _log(seconds: float, seed: int = 0) -> Any:
    """A smooth 500 Hz motion; currents = inverse dynamics / K plus noise."""
    from ursafe.experiment.log import Log
    from ursafe.model import load_robot
    from ursafe.testing.models import PAPER_DRIVE_GAINS

    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * 500)) * 0.002
    w = rng.uniform(0.3, 1.2, 6)
    a = rng.uniform(0.2, 0.6, 6)
    q0 = np.array([0.0, -np.pi / 2, 0.0, -np.pi / 2, 0.0, 0.0])
    q = q0 + a * np.sin(w * t[:, None])
    qd = a * w * np.cos(w * t[:, None])
    qdd = -a * w**2 * np.sin(w * t[:, None])
    robot = load_robot()
    Y = robot.regressor(q, qd, qdd)
    pi = np.array(robot.pi_urdf, dtype=float)
    tau = np.einsum("nij,j->ni", Y, pi)
    cur = tau / np.array(PAPER_DRIVE_GAINS) + rng.normal(0, 0.02, tau.shape)
    return Log(t=t, q=q, qd=qd, current=cur, current_target=cur + rng.normal(0, 0.02, cur.shape))


def _session(
    log_path: Path,
    model: Any,
    gains: Any,
    th: Any,
    config: list[str],
    d: Path,
    client: str = "socket",
    view: bool = False,
    realtime: bool = False,
    seconds: float = DURATION,
    blocks: np.ndarray | None = None,
) -> dict[str, Any]:
    """One monitored stream of ``seconds``: latencies, send-to-decision, stats.

    With ``view`` and ``blocks`` (one flag per block of :data:`VIEW_BLOCK_S` seconds of
    the stream's time), the samples of a block whose flag is False are not given to the
    view (it has nothing new to reduce, draw or send): ``"open"`` says, per decided
    sample, whether its block was open."""
    from ursafe.live.detector import LiveDetector
    from ursafe.live.monitor import run_live
    from ursafe.live.realtime import release_realtime, request_realtime
    from ursafe.live.rtde import RTDESource
    from ursafe.live.rtde_socket import SocketRTDESource

    sends = d / "sends.npy"
    fake = subprocess.Popen(
        [sys.executable, "-c", _FAKE, str(log_path), HOST, str(sends), str(FAKE_CPU),
         str(seconds + 30)],
        env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    page = None
    lv = None
    decided: list[tuple[float, float]] = []
    status = None
    try:
        assert fake.stdout is not None
        if fake.stdout.readline().strip() != "ready":
            raise RuntimeError(
                f"fake controller did not start: {fake.stderr.read() if fake.stderr else ''}"
            )
        det = LiveDetector(model, gains, th, labels=config, warmup=1.0, min_samples=3)
        src = RTDESource(HOST, 500.0) if client == "ur_rtde" else SocketRTDESource(HOST)
        callbacks: dict[str, Any] = {}
        if view:
            from ursafe.live.view import LiveView

            lv = LiveView(det.labels, detector=det)
            url = lv.start("127.0.0.1", 0)
            page = subprocess.Popen(
                [sys.executable, "-c", _PAGE, url.rstrip("/") + "/events", str(FAKE_CPU)],
                env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            )  # fmt: skip
            callbacks = {
                "on_sample": lv.on_sample,
                "on_onset": lv.on_onset,
                "on_event": lv.on_event,
                "on_fault": lv.on_fault,
                "on_status": lv.on_status,
            }

        on_view = callbacks.pop("on_sample", None)

        opened: list[bool] = []
        t_first: list[float] = []

        def on_sample(sample: dict[str, Any], dec: Any, stats: Any) -> None:
            t1 = time.perf_counter()
            if on_view is not None:
                if blocks is None:
                    on_view(sample, dec, stats)
                else:
                    if not t_first:
                        t_first.append(float(sample["t"]))
                    k = int((float(sample["t"]) - t_first[0]) / VIEW_BLOCK_S)
                    is_open = bool(blocks[min(k, blocks.size - 1)])
                    opened.append(is_open)
                    if is_open:
                        on_view(sample, dec, stats)
            decided.append((sample["t"], t1))

        _pin(MONITOR_CPU)
        if realtime:
            status = request_realtime(cpu=MONITOR_CPU, lock_memory=False)
        try:
            res = run_live(src, period=0.002, detector=det, duration=seconds,
                           reconnect=False, on_sample=on_sample, **callbacks)  # fmt: skip
        finally:
            if realtime:
                release_realtime()
            _pin(None)
    finally:
        if lv is not None:
            lv.close()
        if page is not None:
            page.kill()
            page.wait()
        fake.send_signal(signal.SIGTERM)
        try:
            out, _ = fake.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            fake.kill()
            out, _ = fake.communicate()
    report = json.loads(out.strip().splitlines()[-1]) if out and out.strip() else {}
    e2e = np.zeros(0)
    if sends.exists() and decided:
        st = np.load(sends)
        sent_at = dict(zip(np.round(st[:, 0], 6), st[:, 1], strict=True))
        e2e = np.array([t1 - sent_at[round(ts, 6)] for ts, t1 in decided
                        if round(ts, 6) in sent_at])  # fmt: skip
    return {"res": res, "e2e": e2e, "fake": report, "status": status,
            "open": np.asarray(opened, dtype=bool)}  # fmt: skip


def _p(x: np.ndarray, q: float) -> float | None:
    return float(np.percentile(x, q) * 1e3) if x.size else None


def _rows(label: str, out: dict[str, Any], client: str, target: bool = True) -> list[dict]:
    res, e2e, fake = out["res"], out["e2e"], out["fake"]
    lat = res.latency_summary()
    s = res.stats
    note = (f"{s.received} samples in {DURATION:g} s over RTDE (fake controller on CPU "
            f"{FAKE_CPU}, monitor on CPU {MONITOR_CPU}, {client} client)")  # fmt: skip
    rows = []
    for key in ("p50_ms", "p99_ms", "max_ms"):
        row: dict[str, Any] = {"name": f"monitor {label}: latency {key[:-3]}", "value": lat[key],
                               "unit": "ms", "note": note}  # fmt: skip
        if key == "p99_ms":
            v = lat[key]
            row.update(baseline=TARGET_P99_MS, baseline_unit="ms (target)",
                       ratio=TARGET_P99_MS / v if v else None)  # fmt: skip
            if target:
                big = res.latencies * 1e3
                slow = int((big > TARGET_P99_MS).sum())
                row["target"] = {
                    "goal": f"p99 <= {TARGET_P99_MS:g} ms",
                    "met": bool(v is not None and v <= TARGET_P99_MS),
                    "measured": f"{v:.3g} ms" if v is not None else "no sample",
                    "why": f"{slow} of {big.size} samples over {TARGET_P99_MS:g} ms "
                           f"(p50 {lat['p50_ms']:.3g} ms, max {lat['max_ms']:.3g} ms)",
                }  # fmt: skip
        rows.append(row)
    rows.append({"name": f"monitor {label}: send to decision p99", "value": _p(e2e, 99),
                 "unit": "ms", "note": f"p50 {_p(e2e, 50) or float('nan'):.3g} ms; from the "
                 "fake's send (same monotonic clock): the loopback and any queue too"})  # fmt: skip
    miss: dict[str, Any] = {"name": f"monitor {label}: samples missed", "value": float(s.missed),
            "unit": "samples", "baseline": 0.0, "baseline_unit": "(target)",
            "note": f"{s.gaps} gaps, {s.late} late, of {s.received + s.missed}; fake "
                    f"controller: sent {fake.get('sent')}, {fake.get('late')} more than one "
                    "period late"}  # fmt: skip
    if target:
        miss["target"] = {"goal": "0 missed", "met": s.missed == 0, "measured": f"{s.missed}",
                          "why": f"{s.gaps} gaps in the time stamps"}  # fmt: skip
    rows.append(miss)
    return rows


def run() -> list[dict]:
    from ursafe.detection.settings import DetectionSettings
    from ursafe.detection.specs import parse_spec
    from ursafe.detection.thresholds.file import read_thresholds
    from ursafe.detection.thresholds.fit import build_thresholds
    from ursafe.estimation.model_file import load_model
    from ursafe.experiment.log import write_log
    from ursafe.io import write_json
    from ursafe.live.detector import LiveDetector

    rows: list[dict] = []
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        model_path = _model(d)
        mf = load_model(model_path)
        model, gains = mf.dynamics(), mf.drive_gains
        log = _log(max(DURATION, VIEW_S) + 40.0)
        log_path = d / "log.h5"
        write_log(log_path, log)
        free = log.select(slice(0, 2500))
        labels = sorted({lab for c in CONFIGS for lab in c})
        doc = build_thresholds(
            model,
            gains,
            [("free", free)],
            [parse_spec(s) for s in labels],
            DetectionSettings(margin=0.5),
        )
        write_json(d / "th.json", doc)
        th = read_thresholds(d / "th.json")
        # the floor: bare observer steps, in this run
        tau = log.current * gains
        for name in labels:
            if ":" in name:
                continue
            det = LiveDetector(model, gains, th, labels=[name])
            obs = det.channels[0].observer
            obs.step(log.q[0], log.qd[0], tau[0], 0.0)
            ts = []
            for k in range(1, 501):
                t0 = time.perf_counter()
                obs.step(log.q[k], log.qd[k], tau[k], 0.002)
                ts.append(time.perf_counter() - t0)
            rows.append({"name": f"{name}: bare step() p50", "value": float(np.median(ts)) * 1e3,
                         "unit": "ms", "note": "in-process, no network (the floor)"})  # fmt: skip
        for config in CONFIGS:
            out = _session(log_path, model, gains, th, config, d)
            rows += _rows(" + ".join(config), out, "socket")
        rows += _view_rows(log_path, model, gains, th, d)
        out = _session(log_path, model, gains, th, ["ndob", "ndob:beta=5"], d, realtime=True)
        rt = out["status"]
        for r in _rows("ndob + ndob:beta=5 (--realtime)", out, "socket", target=False):
            r["note"] += f"; {rt.text() if rt is not None else 'realtime not asked'}"
            rows.append(r)
        try:
            import rtde_receive  # noqa: F401
        except ImportError:
            rows.append({"name": "monitor ndob (ur_rtde client)", "value": float("nan"),
                         "unit": "ms", "note": "ur_rtde not installed"})  # fmt: skip
        else:
            out = _session(log_path, model, gains, th, ["ndob"], d, client="ur_rtde")
            rows += _rows("ndob (ur_rtde client)", out, "ur_rtde", target=False)
    return rows


def _view_rows(log_path: Path, model: Any, gains: Any, th: Any, d: Path) -> list[dict]:
    """The NDOB with the view open and closed, in blocks of one stream.

    Two separate streams differ by more than the view costs (the machine's state drifts
    between runs: the p99 of one configuration varied by up to a factor of two between
    10 s runs on this machine). So the comparison is paired in time: one stream with the view
    started and a page client connected, in blocks of :data:`VIEW_BLOCK_S` s, each
    *open* (the samples go to the view, which reduces them, builds the page's deltas
    and sends them) or *closed* (the samples do not go to the view; its threads stay,
    with nothing new to reduce or send), half of each in a random order of a fixed
    seed. p99 of the open blocks' samples against p99 of the closed blocks'.
    """
    try:
        import ursafe.live.view  # noqa: F401
    except ImportError as exc:
        return [{"name": "monitor ndob: view open, p99", "value": float("nan"), "unit": "ms",
                 "note": f"no live view ({exc})"}]  # fmt: skip
    n_blocks = int(VIEW_S / VIEW_BLOCK_S) + 2
    blocks = np.random.default_rng(20261225).permutation(np.arange(n_blocks) % 2 == 0)
    out = _session(log_path, model, gains, th, ["ndob"], d, view=True, seconds=VIEW_S,
                   blocks=blocks)  # fmt: skip
    lat, opened = out["res"].latencies * 1e3, out["open"]
    if lat.size != opened.size:
        raise RuntimeError(f"{lat.size} latencies for {opened.size} decided samples")
    off = float(np.percentile(lat[~opened], 99)) if (~opened).any() else float("nan")
    on = float(np.percentile(lat[opened], 99)) if opened.any() else float("nan")
    ratio = on / off if off > 0 else float("nan")
    s = out["res"].stats
    note = (f"one {VIEW_S:g} s stream in {VIEW_BLOCK_S:g} s blocks, open or closed in a "
            f"seeded random order: {int(opened.sum())} samples open, {int((~opened).sum())} "
            f"closed; p50 {np.median(lat[opened]):.3g} / {np.median(lat[~opened]):.3g} ms; "
            f"missed {s.missed} of {s.received + s.missed}")  # fmt: skip
    return [
        {"name": "monitor ndob: latency p99, view closed", "value": off, "unit": "ms",
         "note": note},
        {"name": "monitor ndob: latency p99, view open", "value": on, "unit": "ms",
         "baseline": off, "baseline_unit": "ms (view closed, same stream)",
         "ratio": off / on if on > 0 else None, "note": note,
         "target": {"goal": f"p99 <= {TARGET_VIEW:g}x the view closed",
                    "met": bool(ratio <= TARGET_VIEW), "measured": f"{ratio:.2f}x",
                    "why": f"p99 {on:.3g} ms open against {off:.3g} ms closed"}},
    ]  # fmt: skip


if __name__ == "__main__":  # pragma: no cover
    for r in run():
        print(r)
