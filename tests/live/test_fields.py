"""What the monitor records when the controller has it, and its start-up options.

RTDE's setup reply answers ``NOT_FOUND`` for a variable a controller lacks: the monitor
records UR's own allowed current deviation (``actual_current_window``) and the current as
torque (``actual_current_as_torque``) only when offered, and never invents them. The
removed ``--protective-stop`` is a usage error naming the register reaction;
``--realtime`` says what it got and what was refused, and is never fatal.
"""

from __future__ import annotations

import dataclasses
import json
import os

import numpy as np
import pytest
from click.testing import CliRunner


def _host(k: int) -> str:
    return f"127.{(os.getpid() % 200) + 20}.{(os.getpid() // 200) % 250 + 1}.{200 + k}"


def _cli(args: list[str]):
    from ursafe.cli.main import main

    return CliRunner().invoke(main, args)


def _first_seconds(log):
    """The log's first 1.5 s (no collision yet): what these tests stream. The fields and
    the start-up options they check do not need the rest, which the fake would replay in
    real time. The stream is never lost: a 0.5 s idle exit ends it."""
    return log.select(log.t <= log.t[0] + 1.5)


def _monitor(sim, host, rec, *extra):
    return _cli(
        [
            "monitor", host, "--model", str(sim["model"]), "--thresholds", str(sim["th"]),
            "--record", str(rec), "--no-robot-check", "--idle-exit", "0.5", "--json", *extra,
        ]
    )  # fmt: skip


@pytest.mark.parametrize("offered", [True, False], ids=["offered", "not-found"])
def test_current_window_recorded_when_the_controller_has_it(live_sim, tmp_path, offered):
    from ursafe.experiment.log import read_log
    from ursafe.testing.fake_rtde import FakeController

    log = _first_seconds(live_sim["log"])
    rng = np.random.default_rng(5)
    window = np.abs(rng.normal(2.0, 0.3, (log.n_samples, 6)))
    if offered:
        log = dataclasses.replace(log, extras={**log.extras, "actual_current_window": window})
    host = _host(1 if offered else 2)
    rec = tmp_path / "rec.h5"
    with FakeController(log, host=host, speed=2.0, dashboard=False):
        r = _monitor(live_sim, host, rec)
    assert r.exit_code in (0, 1), r.output
    got = read_log(rec)
    assert "extra/actual_current_as_torque" not in got.extras  # this controller lacks it
    if not offered:
        assert "extra/actual_current_window" not in got.extras
        return
    w = got.extras["extra/actual_current_window"]
    assert w.shape == (got.n_samples, 6)
    idx = np.searchsorted(log.t, got.t)  # the samples the recording holds, by time stamp
    np.testing.assert_array_equal(w, window[idx])


def test_protective_stop_is_removed_and_says_what_to_use(live_sim, tmp_path):
    r = _monitor(live_sim, _host(3), tmp_path / "rec.h5", "--protective-stop")
    assert r.exit_code == 2, r.output
    assert "--on-collision-register" in r.output and "removed" in r.output
    assert "connect" not in r.output.lower().replace("control script", "")
    assert not (tmp_path / "rec.h5").exists()


def test_realtime_says_what_it_got(live_sim, tmp_path):
    from ursafe.live.realtime import RealtimeStatus, release_realtime, request_realtime
    from ursafe.testing.fake_rtde import FakeController

    host = _host(4)
    try:
        log = _first_seconds(live_sim["log"])
        with FakeController(log, host=host, speed=2.0, dashboard=False):
            r = _monitor(live_sim, host, tmp_path / "rec.h5", "--realtime")
    finally:
        release_realtime()  # the test process goes on as an ordinary one
    assert r.exit_code in (0, 1), r.output  # never fatal
    line = next(x for x in r.output.splitlines() if x.startswith("realtime: "))
    assert "pinned to CPU" in line or "refused" in line
    s = json.loads([x for x in r.stdout.splitlines() if x.startswith("{")][-1])
    assert s["type"] == "summary" and s["stats"]["received"] > 0
    # a refusal is a line, not an exception
    st = request_realtime(cpu=10_000, lock_memory=False)
    release_realtime()
    assert isinstance(st, RealtimeStatus) and st.cpu is None
    assert any("CPU affinity 10000" in x for x in st.refused), st.refused
    with pytest.raises(ValueError, match="1..99"):
        request_realtime(priority=0)
