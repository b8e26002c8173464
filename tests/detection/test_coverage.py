"""Fail-safe, second round, offline half: no silent "clear", no replaced input, no
robot command beyond the limits, bounded readers, honest messages and exit codes.

Each case is one of the holes of the fail-safe issue's second round: it must end
with the documented exit code (docs/formats.md, "Exit codes"), one ``error:`` line
naming the file and the problem (or a report saying what was not evaluated), no
traceback, and its inputs untouched.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from ursafe.cli.main import main
from ursafe.errors import EXIT_COLLISION, EXIT_NOT_EVALUATED, EXIT_OK
from ursafe.settings import Settings

ROOT = Path(__file__).resolve().parents[2]
PY = sys.executable


def run(*args: object):
    return CliRunner().invoke(main, [str(a) for a in args])


def digest(paths) -> dict[str, str]:
    return {str(p): hashlib.sha256(Path(p).read_bytes()).hexdigest() for p in paths}


def one_error(r, code: int, *fragments: str) -> str:
    """Exit ``code``, exactly one ``error:`` line holding ``fragments``, no traceback."""
    text = r.output
    assert r.exit_code == code, (r.exit_code, text)
    assert "Traceback" not in text
    assert r.exception is None or isinstance(r.exception, SystemExit), repr(r.exception)
    errors = [ln for ln in text.splitlines() if ln.startswith("error:")]
    assert len(errors) == 1, text
    for f in fragments:
        assert f in errors[0], (f, errors[0])
    return errors[0]


# --------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    """A truth model.json, a collision-free log, a 6 s log with a hard hit at t = 4 s,
    and thresholds files: momentum + the Eq. 38 baseline, and the baseline alone."""
    from ursafe.config import load_config
    from ursafe.experiment.collisions import parse_collision
    from ursafe.experiment.log import write_log
    from ursafe.experiment.simulate import SimulationSettings, simulate, truth_params
    from ursafe.io import write_json
    from ursafe.model import load_robot
    from ursafe.trajectory import load_trajectory

    out = tmp_path_factory.mktemp("offline")
    robot = load_robot()
    s = SimulationSettings.from_config(Settings.from_config(load_config()).simulation)
    traj = load_trajectory(ROOT / "trajectories" / "validation.json")
    free = simulate(traj.evaluate, 6.0, s.replace(seed=41), robot=robot)
    hit = parse_collision("hard:link=3,t=4,force=300")
    coll = simulate(traj.evaluate, 6.0, s.replace(seed=42), collisions=[hit], robot=robot)
    paths = {"free": out / "free.h5", "coll": out / "coll.h5"}
    write_log(paths["free"], free)
    write_log(paths["coll"], coll)
    model = out / "model.json"
    write_json(
        model,
        {
            "schema": "ursafe-model/1",
            "robot": "ur10e",
            "method": "truth",
            "pi": truth_params(robot, s),
            "drive_gains": list(s.drive_gains),
            "friction_eps": s.friction_eps,
            "urdf": None,
        },
    )
    th = out / "th.json"
    r = run("thresholds", model, paths["free"], "--observer", "momentum", "--observer", "ur",
            "-o", th)  # fmt: skip
    assert r.exit_code == 0, r.output
    th_ur = out / "th-ur.json"
    r = run("thresholds", model, paths["free"], "--observer", "ur", "-o", th_ur)
    assert r.exit_code == 0, r.output
    return {"dir": out, "model": model, "th": th, "th_ur": th_ur, **paths, "coll_log": coll}


def _write(log, path: Path) -> Path:
    from ursafe.experiment.log import write_log

    write_log(path, log)
    return path


def _no_target(log):
    import dataclasses

    return dataclasses.replace(log, current_target=None, torque_target=None)


# --------------------------------------------------------------------------- 1. coverage


def test_zero_detectors_is_never_covered(env, tmp_path):
    """Only the `ur` baseline, on a UR log without target currents: nothing ran, exit 3."""
    log = _write(_no_target(env["coll_log"]), tmp_path / "no-target.h5")
    before = digest([log, env["th_ur"]])
    r = run("detect", env["model"], log, "--thresholds", env["th_ur"])
    line = one_error(r, EXIT_NOT_EVALUATED, "no-target.h5", "no detector could run")
    assert "target current" in line and "'ur'" in line, line
    assert "100.0 %" not in r.output
    r = run("detect", env["model"], log, "--thresholds", env["th_ur"], "--json")
    one_error(r, EXIT_NOT_EVALUATED, "no detector could run")
    assert digest([log, env["th_ur"]]) == before


def test_zero_detectors_in_a_batch_is_not_evaluated(env, tmp_path):
    log = _write(_no_target(env["coll_log"]), tmp_path / "no-target.h5")
    r = run("detect", env["model"], log, env["free"], "--thresholds", env["th_ur"], "--json")
    assert r.exit_code == EXIT_NOT_EVALUATED, r.output
    entries = json.loads(r.stdout)
    assert entries[0]["exit_code"] == EXIT_NOT_EVALUATED
    assert "no detector could run" in entries[0]["error"]
    assert entries[1]["exit_code"] in (EXIT_OK, EXIT_COLLISION)


def test_coverage_is_of_the_whole_log_and_names_the_warmup(env):
    r = run("detect", env["model"], env["free"], "--thresholds", env["th"], "--json")
    assert r.exit_code in (EXIT_OK, EXIT_COLLISION), r.output
    cov = json.loads(r.stdout)["coverage"]
    # 6 s log, 1 s warm-up (the default): 5/6 of the whole log, all of the window
    assert cov["fraction"] == pytest.approx(5 / 6, abs=2e-3)
    assert cov["window_fraction"] == pytest.approx(1.0)
    assert cov["not_evaluated"][0] == {
        "t_from": 0.0, "t_to": pytest.approx(1.0), "reason": "warm-up", "detector": None,
    }  # fmt: skip
    assert set(cov["per_detector_fraction"]) == {"momentum", "ur"}
    assert all(f == pytest.approx(5 / 6, abs=2e-3) for f in cov["per_detector_fraction"].values())
    r = run("detect", env["model"], env["free"], "--thresholds", env["th"])
    assert "83.3 % coverage of the whole log (100.0 % after the warm-up)" in r.output, r.output
    assert "not evaluated: 0.000 .. 1.000 s (warm-up)" in r.output, r.output


def _cut(log, t_from: float, t_to: float):
    keep = (log.t >= t_from - 1e-9) & (log.t <= t_to + 1e-9)
    return log.select(keep)


@pytest.mark.parametrize(
    ("name", "t_from", "t_to"),
    [("starts-0.3s-before-hit", 3.7, 6.0), ("1.05s-with-hit", 3.5, 4.55)],
)
def test_a_hit_in_the_warmup_is_not_evaluated(env, tmp_path, name, t_from, t_to):
    """The hit at t = 4 s inside the warm-up: exit 3, not "0 and 100 % coverage"."""
    log = _write(_cut(env["coll_log"], t_from, t_to), tmp_path / f"{name}.h5")
    r = run("detect", env["model"], log, "--thresholds", env["th"])
    assert r.exit_code == EXIT_NOT_EVALUATED, r.output
    assert "Traceback" not in r.output
    assert "NOT EVALUATED: the labelled collision at t = 4.0" in r.output, r.output
    assert "warm-up" in r.output
    assert "100.0 % coverage of the whole log" not in r.output
    r = run("detect", env["model"], log, "--thresholds", env["th"], "--json")
    assert r.exit_code == EXIT_NOT_EVALUATED
    rep = json.loads(r.stdout)
    cov = rep["coverage"]
    span = t_to - t_from
    assert cov["fraction"] == pytest.approx((span - 1.0) / span, abs=5e-3)
    assert cov["fraction"] < 0.9
    (hidden,) = cov["unevaluated_collisions"]
    assert hidden["reason"] == "warm-up" and hidden["t_on"] == pytest.approx(4.0, abs=0.01)
    assert any("not evaluated" in w and "labelled collision" in w for w in rep["warnings"])


def test_a_hit_after_the_warmup_is_evaluated(env, tmp_path):
    """Control: the same cut starting 1.5 s before the hit sees it (exit 1)."""
    log = _write(_cut(env["coll_log"], 2.5, 6.0), tmp_path / "ok.h5")
    r = run("detect", env["model"], log, "--thresholds", env["th"], "--json")
    assert r.exit_code == EXIT_COLLISION, r.output
    rep = json.loads(r.stdout)
    assert rep["coverage"]["unevaluated_collisions"] == []
    assert rep["ground_truth"]["combined"]["n_detected"] == 1


def test_a_hit_in_a_gap_is_not_evaluated(env, tmp_path):
    log = env["coll_log"]
    keep = (log.t < 4.011) | (log.t > 4.15)  # the hit (4.0 .. 4.03 s) runs into the gap
    p = _write(log.select(keep), tmp_path / "gap.h5")
    r = run("detect", env["model"], p, "--thresholds", env["th"], "--json")
    assert r.exit_code == EXIT_NOT_EVALUATED, r.output
    cov = json.loads(r.stdout)["coverage"]
    assert [c["reason"] for c in cov["unevaluated_collisions"]] == ["gap"]
    assert [s["reason"] for s in cov["not_evaluated"]] == ["warm-up", "gap"]


def test_min_coverage_applies_after_the_warmup(env, tmp_path):
    """A 10 s log with a 1 s warm-up does not fail min_coverage = 0.95 by construction."""
    from ursafe.config import load_config
    from ursafe.experiment.simulate import SimulationSettings, simulate
    from ursafe.model import load_robot
    from ursafe.trajectory import load_trajectory

    s = SimulationSettings.from_config(Settings.from_config(load_config()).simulation)
    traj = load_trajectory(ROOT / "trajectories" / "validation.json")
    p = _write(simulate(traj.evaluate, 10.0, s.replace(seed=43), robot=load_robot()),
               tmp_path / "ten.h5")  # fmt: skip
    cfg = tmp_path / "c.toml"
    cfg.write_text("[detection]\nmin_coverage = 0.95\n")
    r = run("detect", env["model"], p, "--thresholds", env["th"], "-c", cfg, "--json")
    assert r.exit_code in (EXIT_OK, EXIT_COLLISION), r.output
    cov = json.loads(r.stdout)["coverage"]
    assert cov["fraction"] == pytest.approx(0.9, abs=2e-3)  # whole log: below 0.95
    assert cov["window_fraction"] == pytest.approx(1.0)


def test_coverage_unit_non_finite_detector_span():
    """Per detector: a detector whose estimate is NaN over a span has less coverage."""
    from types import SimpleNamespace

    from ursafe.detection.coverage import log_coverage, require_coverage
    from ursafe.errors import CoverageError

    t = np.arange(0, 10.0, 0.01)
    est_ok = np.zeros((t.size, 6))
    est_bad = est_ok.copy()
    est_bad[(t > 5) & (t < 7)] = np.nan
    lab = np.zeros(t.size, dtype=np.uint8)
    lab[(t > 6) & (t < 6.1)] = 1
    log = SimpleNamespace(t=t, collision=lab, attrs={})
    cov = log_coverage(log, {"a": est_ok, "b": est_bad}, 1.0)
    assert cov.per_detector_fraction["a"] == pytest.approx(8.99 / 9.99, abs=1e-3)
    assert cov.per_detector_fraction["b"] == pytest.approx(6.99 / 9.99, abs=3e-3)
    assert [s["detector"] for s in cov.not_evaluated] == [None, "b"]
    assert cov.unevaluated_collisions[0]["reason"] == "non-finite estimate"
    with pytest.raises(CoverageError, match="detector 'b' has non-finite"):
        require_coverage(cov, "x.h5", 0.9)
    require_coverage(cov, "x.h5", 0.7)
    cov = log_coverage(log, {}, 1.0, not_run={"ur": "no target currents"})
    with pytest.raises(CoverageError, match="no detector could run.*'ur': no target currents"):
        require_coverage(cov, "x.h5")


@pytest.mark.parametrize("seed", [3, 17])
def test_missed_samples_are_not_covered_and_the_stream_rule_is_the_same(seed):
    """Samples the time stamps say were sent and the log lacks: a short step of k
    periods covers one (its k - 1 missing are counted), a gap covers nothing; the
    sample-by-sample rule the monitor uses (step_cover) sums to detect's."""
    from types import SimpleNamespace

    from ursafe.detection.coverage import log_coverage, step_cover

    rng = np.random.default_rng(seed)
    t = np.arange(0, 6.0, 0.002) + rng.normal(0, 2e-5, 3000)  # jitter: no miss
    drop = rng.choice(np.arange(600, 2990), size=40, replace=False)
    keep = np.ones(t.size, dtype=bool)
    keep[drop] = False
    keep[2000:2010] = False  # a gap of 10 samples (> 5 periods)
    t = np.sort(t[keep])
    log = SimpleNamespace(t=t, attrs={})
    cov = log_coverage(log, {"a": np.zeros((t.size, 6))}, 1.0, max_gap_samples=5)
    lost = int((~keep[600:]).sum())
    assert cov.missed == lost
    assert len(cov.gaps) == 1 and cov.gaps[0]["missing"] >= 10
    nominal = float(np.median(np.diff(t)))
    start = t[0] + 1.0
    time_, missed = 0.0, 0
    for a, b in zip(t[:-1], t[1:], strict=True):
        if b > start:
            c, m = step_cover(b - a, b - max(a, start), nominal, 5)
            time_, missed = time_ + c, missed + m
    assert missed == cov.missed
    assert time_ == pytest.approx(cov.evaluated_time, rel=1e-12)
    # every missed sample costs one period of coverage (the gap its whole span)
    span = t[-1] - t[0]
    assert cov.fraction == pytest.approx(time_ / span, rel=1e-12)
    assert cov.fraction < (t[-1] - start) / span - (lost - 10) * nominal / span + 1e-9
