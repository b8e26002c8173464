"""Live monitor: latency from receipt to decision at 500 Hz, and dropped samples.

A fake controller (``ursafe fake-robot``, a subprocess on its own loopback address)
replays a 500 Hz UR10e-like log over RTDE; the real ``ur_rtde`` client receives it and
:func:`ursafe.live.monitor.run_live` runs the thresholded streaming observers on every
new sample, for ``URSAFE_BENCH_MONITOR_S`` seconds (default 60) per configuration:
each observer alone, then two at once (the paper's fast and slow NDOB). The model is
the URDF inertials with the paper's Table 2 rotor inertia, friction and drive gains;
the thresholds come from the first seconds of the same log (timing does not depend
on the values).

Rows per configuration: latency p50 / p99 / max [ms] from the moment the poll saw a
new sample to the decision (observer step + thresholds + events), against the
target p99 <= 1 ms (``ratio`` = target / value, > 1: met), and the samples
missed (counted from the RTDE time stamps; target 0). One more row per observer: the
bare ``step()`` in the same run, the floor of the latency. Everything runs on the
same machine as the fake controller: on a shared 2-core machine the numbers are
pessimistic. Two configurations run again with ``--client socket`` (ursafe's in-order
RTDE reader): missed samples there are samples the TCP stream did not carry, so the
difference tells the latest-sample getters' misses from the machine's.
"""

from __future__ import annotations

import os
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
CONFIGS = [
    ["momentum"],
    ["ndob"],
    ["sliding"],
    ["kalman"],
    ["filtered"],
    ["bandpass"],
    ["ndob", "ndob:beta=5"],
]
#: the same with ursafe's in-order socket client (no latest-sample overwrites)
SOCKET_CONFIGS = [["ndob"], ["ndob", "ndob:beta=5"]]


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


def _wait(host: str) -> None:
    from ursafe.testing.fake_rtde import wait_listening

    wait_listening(host, 30.0)


def run() -> list[dict]:
    try:
        import rtde_receive  # noqa: F401
    except ImportError:
        return [{"name": "monitor", "value": float("nan"), "unit": "ms",
                 "note": "ur_rtde not installed (pip install 'ursafe[robot]')"}]  # fmt: skip
    from ursafe.detection.settings import DetectionSettings
    from ursafe.detection.specs import parse_spec
    from ursafe.detection.thresholds_file import read_thresholds
    from ursafe.detection.thresholds_fit import build_thresholds
    from ursafe.estimation.model_file import load_model
    from ursafe.experiment.log import write_log
    from ursafe.io import write_json
    from ursafe.live.detector import LiveDetector
    from ursafe.live.monitor import run_live
    from ursafe.live.rtde import RTDESource
    from ursafe.live.rtde_socket import SocketRTDESource

    rows: list[dict] = []
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        model_path = _model(d)
        mf = load_model(model_path)
        model, gains = mf.dynamics(), mf.drive_gains
        log = _log(DURATION + 8.0)
        log_path = d / "log.h5"
        write_log(log_path, log)
        free = log.select(slice(0, 2500))
        labels = sorted({lab for c in CONFIGS + SOCKET_CONFIGS for lab in c})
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
        env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
        runs = [(c, "ur_rtde") for c in CONFIGS] + [(c, "socket") for c in SOCKET_CONFIGS]
        for config, client in runs:
            label = " + ".join(config) + ("" if client == "ur_rtde" else " (socket client)")
            fake = subprocess.Popen(
                [sys.executable, "-m", "ursafe.cli.main", "fake-robot", str(log_path),
                 "--host", HOST, "--duration", str(DURATION + 20)],
                env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
            )  # fmt: skip
            try:
                _wait(HOST)
                det = LiveDetector(model, gains, th, labels=config, warmup=1.0, min_samples=3)
                src = RTDESource(HOST, 500.0) if client == "ur_rtde" else SocketRTDESource(HOST)
                res = run_live(src, period=0.002, detector=det,
                               duration=DURATION, reconnect=False)  # fmt: skip
            finally:
                fake.terminate()  # SIGTERM: it reports what it sent
                try:
                    _, err = fake.communicate(timeout=10)
                except subprocess.TimeoutExpired:
                    fake.kill()
                    _, err = fake.communicate()
            late = next((ln for ln in (err or "").splitlines() if ln.startswith("sent ")), "")
            lat = res.latency_summary()
            s = res.stats
            note = f"{s.received} samples in {DURATION:g} s over RTDE (fake controller, {client})"
            for key in ("p50_ms", "p99_ms", "max_ms"):
                row = {"name": f"monitor {label}: latency {key[:-3]}", "value": lat[key],
                       "unit": "ms", "note": note}  # fmt: skip
                if key == "p99_ms":
                    row.update(baseline=TARGET_P99_MS, baseline_unit="ms (target)",
                               ratio=TARGET_P99_MS / lat[key] if lat[key] else None)  # fmt: skip
                rows.append(row)
            rows.append({"name": f"monitor {label}: samples missed", "value": float(s.missed),
                         "unit": "samples", "baseline": 0.0, "baseline_unit": "(target)",
                         "note": f"{s.gaps} gaps, {s.late} late, of {s.received + s.missed}; "
                                 f"fake controller: {late or 'no report'}"})  # fmt: skip
    return rows


if __name__ == "__main__":  # pragma: no cover
    for r in run():
        print(r)
