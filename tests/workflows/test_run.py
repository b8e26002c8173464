"""The whole road on the simulated UR10e, shortened.

``ursafe run``'s library function on short random trajectories: identification,
thresholds from collision-free runs, detection of injected hard and soft
collisions with ground truth.
"""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from ursafe.settings import Settings
from ursafe.workflows.run import run_detection
from ursafe.workflows.run_report import run_report


@pytest.fixture(scope="module")
def detection(quick_config, identified, tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    det = run_detection(quick_config, out, identified.model_path, lambda m: None)
    return out, det


def test_identify_artefacts(identified, quick_config) -> None:
    out = identified.outdir
    for name in (
        "base.json",
        "gains.json",
        "model.json",
        "model-ols.json",
        "validation.json",
        "validation.png",
        "report.md",
        "raw/identification.h5",
        "processed/loaded.h5",
        "raw/identification-slow.h5",
        "processed/identification-slow.h5",
    ):
        assert (out / name).is_file(), name
    # the slow run is the identification trajectory [identify] slow_run times slower
    from ursafe.experiment.log import read_log

    fast, slow = (
        read_log(out / "raw/identification.h5"),
        read_log(out / "raw/identification-slow.h5"),
    )
    k = quick_config["identify"]["slow_run"]
    assert k > 1
    assert slow.duration == pytest.approx(k * fast.duration, rel=0.01)
    assert np.max(np.abs(slow.qd)) == pytest.approx(np.max(np.abs(fast.qd)) / k, rel=0.05)
    truth = np.asarray(identified.truth["drive_gains"])
    np.testing.assert_allclose(identified.gains, truth, rtol=0.08)


def test_identify_report_numbers_trace_to_artefacts(identified) -> None:
    text = (identified.outdir / "report.md").read_text()
    val = json.loads((identified.outdir / "validation.json").read_text())
    # the torque table: ols, wls, pc, then the alternatives (pc+linear, ...) and the paper's
    text = text.split("## Validation RMS of torque prediction", 1)[1].split("\n## ", 1)[0]
    rows = re.findall(
        r"^\| (\d) \| ([\d.]+) \| ([\d.]+) \| ([\d.]+) \|(?: [\d.]+ \|)+$", text, re.M
    )
    assert len(rows) == 6
    for j, ols, wls, pc in rows:
        k = int(j) - 1
        assert float(ols) == pytest.approx(val["rms"]["ols"][k], abs=6e-4)
        assert float(wls) == pytest.approx(val["rms"]["wls"][k], abs=6e-4)
        assert float(pc) == pytest.approx(val["rms"]["pc"][k], abs=6e-4)
    gains = json.loads((identified.outdir / "gains.json").read_text())["drive_gains"]
    report = (identified.outdir / "report.md").read_text()
    for k, g in enumerate(gains):
        assert f"| {k + 1} | {g:.3f} |" in report


def test_every_collision_detected_in_time_without_false_positives(detection) -> None:
    out, det = detection
    free = det.reports["free-check"]
    assert free["combined"] == [], "false positives on the collision-free run"
    ours = [
        r
        for r in det.summary
        if r["detector"] == "combined" and r["run"] not in ("free-check", "identify-loaded")
    ]
    assert len(ours) == 2
    # the identification's payload run (declared payload, another motion): no event
    assert det.reports["identify-loaded"]["combined"] == []
    for r in ours:
        assert r["detected"] == r["collisions"] == 1 and r["false_positives"] == 0
    hard = next(r for r in ours if "hard" in r["run"])
    soft = next(r for r in ours if "soft" in r["run"])
    assert hard["delay_ms"][0] <= 50.0
    assert soft["delay_ms"][0] <= 300.0
    assert (out / "detect" / "thresholds.json").is_file()
    assert (out / "detect" / f"{hard['run']}.png").stat().st_size > 1000


def test_run_report_tables_are_computed(identified, detection) -> None:
    _, det = detection
    text = run_report(identified, det)
    for r in det.summary:
        delays = ", ".join(f"{d:.0f}" for d in r["delay_ms"]) or "–"
        row = (
            f"| {r['run']} | {r['detector']} | {r['collisions']} | {r['detected']} |"
            f" {r['missed']} | {r['false_positives']} | {delays} |"
        )
        assert row in text


def test_momentum_observer_converges_to_tau_ext(quick_config, identified, tmp_path) -> None:
    """Soft push: the momentum observer's estimate minus the same run without the push
    equals the injected tau_ext on the push's plateau (steady state within 5 %).

    The identified model gives M, C^T qd, g and friction; the joint torque is the
    simulator's current times its true drive gains, so that the check measures the
    observer and the dynamic model, not the drive-gain estimate (tested apart)."""
    from ursafe.estimation.model_file import load_model
    from ursafe.experiment.collisions import parse_collision
    from ursafe.experiment.simulate import SimulationSettings, simulate
    from ursafe.observers import make_observer, observer_defaults
    from ursafe.trajectory import load_trajectory
    from ursafe.workflows.common import resolve_path

    traj = load_trajectory(resolve_path(quick_config["run"]["task_trajectory"]))
    sim = Settings.from_config(quick_config).simulation
    s = SimulationSettings.from_config(sim).replace(seed=5)
    push = parse_collision("soft:t=5.0,link=6,force=60,duration=2.0,dir=0,1,0")
    free = simulate(traj.evaluate, 8.0, s)
    coll = simulate(traj.evaluate, 8.0, s, collisions=[push])
    dyn = load_model(identified.model_path).dynamics(friction_eps=0.02)
    gains = np.asarray(s.drive_gains)
    obs = make_observer("momentum", dyn, **observer_defaults("momentum"))
    ef = obs.replay(free.t, free.q, free.qd, free.current * gains)
    ec = obs.replay(coll.t, coll.q, coll.qd, coll.current * gains)
    ext = np.asarray(coll.tau_ext)
    hold = (coll.t > 5.0 + 0.9) & (coll.t < 5.0 + 1.3)  # the plateau of the push
    peak = np.abs(ext[hold]).max()
    for j in np.flatnonzero(np.abs(ext[hold]).max(axis=0) > 0.2 * peak):
        np.testing.assert_allclose((ec - ef)[hold, j], ext[hold, j], rtol=0, atol=0.05 * peak)
