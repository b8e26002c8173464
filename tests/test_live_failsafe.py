"""The monitor's fail-safe rule against a faulty controller (issue 27, the live half).

"It evaluates every sample it is given, or says at once and loudly that it does not"
(docs/monitor.md): each fault mode of :class:`ursafe.testing.fake_rtde.FakeController`
(stall, mid-packet, clock jump, NaN / inf / implausible sample, malformed size,
garbage) is a test: the monitor's exit code is not 0, its last line (text and
``--json``) says what was not evaluated from when to when, its recording is a valid
file, and a collision after the fault it recovered from is still reported. The RTDE
packet reader is fuzzed: it returns or raises a documented error, without hanging.

The fake runs in this process for ursafe's own socket client (``--client socket``:
pure Python); for ur_rtde it runs in a subprocess (ur_rtde holds the GIL while it
connects). Timeouts here are hang guards, never timing assertions.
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
import time
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as hs

ROOT = Path(__file__).resolve().parents[1]
TRAJECTORY = ROOT / "trajectories" / "N12T30.json"
PY = sys.executable
#: the replay speed of the in-process fake (4 s of log in 2 s)
SPEED = 2.0
#: the simulated hard collision (after every fault's recovery and warm-up)
T_HIT = 3.0


def _host(k: int) -> str:
    """A loopback address of this test process (parallel runs do not collide)."""
    return f"127.{(os.getpid() % 200) + 20}.{(os.getpid() // 200) % 250 + 1}.{100 + k}"


def _cli(args: list[str]):
    from ursafe.cli.main import main

    return CliRunner().invoke(main, args)


def _lines(text: str) -> list[dict]:
    return [json.loads(line) for line in text.splitlines() if line.startswith("{")]


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    from ursafe.experiment.log import read_log
    from ursafe.testing.models import write_paper_model

    d = tmp_path_factory.mktemp("failsafe")
    model = write_paper_model(d / "model.json")
    free, coll, th = d / "free.h5", d / "coll.h5", d / "th.json"
    r = _cli(["simulate", str(TRAJECTORY), "-o", str(free), "--duration", "3", "--seed", "1"])
    assert r.exit_code == 0, r.output
    r = _cli(
        [
            "simulate", str(TRAJECTORY), "-o", str(coll), "--duration", "4", "--seed", "2",
            "--collision", f"hard:t={T_HIT},link=4,force=150,duration=0.03,dir=0,0,-1",
        ]
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    r = _cli(["thresholds", str(model), str(free), "--observer", "momentum", "-o", str(th)])
    assert r.exit_code == 0, r.output
    return {"dir": d, "model": model, "coll": coll, "th": th, "log": read_log(coll)}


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
    fake = FakeController(sim["log"], host=host, speed=SPEED, fault=fault, dashboard=False, **kw)
    with fake:
        r = _monitor(sim, host, rec, "--idle-exit", "1.0", "--duration", "30", *extra)
    return r, rec, fake


def _check_recordings(paths):
    from ursafe.experiment.log import read_log

    for p in paths:
        log = read_log(p)
        assert log.attrs["recording"] == "complete", p
        assert np.all(np.diff(log.t) > 0), p
    return [read_log(p) for p in paths]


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


@pytest.mark.parametrize("fault", list(FAULTS))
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
