"""End-to-end detection on the UR10e: real logs and simulated collisions (what the paper shows).

Prerequisites are checked, and a test is skipped cleanly when one is missing:

* the real logs in ``../shared`` (``real_data`` fixture of conftest.py);
* an identified ``model.json``: the ``identified`` fixture of conftest.py identifies the
  simulated UR10e (``ursafe identify``, short runs) once per session; the real-log tests
  also run with a *published* model (URDF inertials + the paper's Table 2 rotor inertia,
  friction and drive gains);
* ``ursafe.experiment`` (log reader, CSV importer, simulator) and ``ursafe.model``.

The detection times found on the real logs are written to the test's ``record_property``
(see ``pytest --junitxml``) and printed with ``pytest -s``.
"""

from __future__ import annotations

import importlib
import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

ROOT = Path(__file__).resolve().parents[2]
TRAJECTORY = ROOT / "trajectories" / "N12T30.json"


def _published_model(tmp_path: Path) -> Path:
    """The paper's Table 2 (drive gains, rotor inertia, friction) on the URDF inertials."""
    importlib.import_module("ursafe.model")
    from ursafe.testing.models import write_paper_model

    return write_paper_model(tmp_path / "published_model.json")


@pytest.fixture(params=["published", "identified"])
def model_json(request, tmp_path) -> Path:
    importlib.import_module("ursafe.experiment.importers")
    if request.param == "identified":
        return request.getfixturevalue("identified").model_path
    return _published_model(tmp_path)


def _run(args: list[str]) -> str:
    from ursafe.cli.main import main

    r = CliRunner().invoke(main, args)
    assert r.exit_code == 0, r.output
    return r.stdout


def _detect(model: Path, log: Path, th: Path) -> dict:
    from ursafe.cli.main import main

    r = CliRunner().invoke(
        main, ["detect", str(model), str(log), "--thresholds", str(th), "--json"]
    )
    rep = json.loads(r.stdout)
    # the exit-code table: 1 when a collision was found, 0 when the log is clear
    assert r.exit_code == (1 if rep["events"] else 0), r.output
    return rep


# ------------------------------------------------------------------------------------------
# real logs (no labels)
# ------------------------------------------------------------------------------------------
@pytest.mark.real
def test_real_logs(real_data, model_json, tmp_path, record_property):
    """Thresholds from collision_free.csv; no detection on it; detections in
    collision_wrist.csv and at the pushes of ur-20_01_22-push_pose_1.csv."""
    coll = real_data / "collision"
    th = tmp_path / "th.json"
    _run(["thresholds", str(model_json), str(coll / "collision_free.csv"), "-o", str(th)])
    free = _detect(model_json, coll / "collision_free.csv", th)
    assert free["events"] == []
    wrist = _detect(model_json, coll / "collision_wrist.csv", th)
    assert wrist["events"], "no collision detected in collision_wrist.csv"
    push = _detect(model_json, coll / "ur-20_01_22-push_pose_1.csv", th)
    assert push["events"], "no push detected in ur-20_01_22-push_pose_1.csv"
    summary = {
        "wrist": {
            "t_first": wrist["t_first"],
            "events": [(e["observer"], e["t_start"], e["joints"]) for e in wrist["events"]],
        },
        "push": {
            "t_first": push["t_first"],
            "events": [(e["observer"], e["t_start"], e["joints"]) for e in push["events"]],
            "baseline": push["baseline"],
        },
    }
    record_property("detections", json.dumps(summary))
    print(json.dumps(summary))


# ------------------------------------------------------------------------------------------
# simulated UR10e with injected collisions (ground truth)
# ------------------------------------------------------------------------------------------
HARD = "hard:t=8,link=4,force=120"
SOFT = "soft:t=14,link=6,force=60,duration=1.5"


@pytest.mark.slow  # two 20 s simulations through the CLI (~6 s)
def test_simulated_collisions(tmp_path, identified):
    """Every injected collision detected (hard <= 50 ms, soft <= 300 ms), no false positive
    on the collision-free run of the same trajectory, and the momentum observer's estimate
    follows the injected tau_ext (steady state within 5 %, model error removed by
    subtracting the collision-free run).

    Slow: the fast suite checks the same on the shared identification through ``ursafe
    run``'s detection stage (tests/workflows/test_run.py: the delays, no false positive on the
    check run, the momentum observer on a soft push's plateau within 5 %)."""
    importlib.import_module("ursafe.experiment.simulate")
    model = identified.model_path
    if not TRAJECTORY.is_file():
        pytest.skip(f"trajectory {TRAJECTORY} missing")
    free, coll = tmp_path / "free.h5", tmp_path / "coll.h5"
    common = [str(TRAJECTORY), "--duration", "20"]
    _run(["simulate", *common, "-o", str(free), "--seed", "1"])
    _run(
        [
            "simulate",
            *common,
            "-o",
            str(coll),
            "--seed",
            "1",
            "--collision",
            HARD,
            "--collision",
            SOFT,
        ]
    )
    th = tmp_path / "th.json"
    _run(["thresholds", str(model), str(free), "-o", str(th)])
    rep_free = _detect(model, free, th)
    assert rep_free["events"] == []
    rep = _detect(model, coll, th)
    gt = rep["ground_truth"]["combined"]
    assert gt["n_collisions"] == 2 and gt["missed"] == 0, gt
    assert gt["false_positives"] == 0, gt
    hard, soft = gt["collisions"]
    assert hard["delay"] <= 0.050
    assert soft["delay"] <= 0.300

    from ursafe.estimation.model_file import load_model
    from ursafe.experiment.log import read_log
    from ursafe.observers import make_observer, observer_defaults

    mf = load_model(model)
    dyn, gains = mf.dynamics(), mf.drive_gains
    obs = make_observer("momentum", dyn, **observer_defaults("momentum"))
    lf, lc = read_log(free), read_log(coll)
    ef = obs.replay(lf.t, lf.q, lf.qd, lf.current * gains)
    ec = obs.replay(lc.t, lc.q, lc.qd, lc.current * gains)
    ext = np.asarray(lc.tau_ext)
    hold = (lc.t > 14.0 + 0.7) & (lc.t < 14.0 + 1.0)  # the plateau of the soft push
    j = int(np.argmax(np.abs(ext[hold]).max(axis=0)))
    diff = (ec - ef)[hold, j]
    peak = np.abs(ext[hold, j]).max()
    np.testing.assert_allclose(diff, ext[hold, j], rtol=0.05, atol=0.05 * peak)
