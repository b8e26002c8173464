"""Identification of every built-in arm end to end in simulation (`ursafe identify --robot`).

Per arm: the committed excitation trajectories checked against the arm's limits, the
simulated runs with the arm's nominal drive values (configs/<arm>.toml), drive gains
from a loaded run with a payload suited to the arm's size, estimation and validation
on another trajectory. The identified model's validation error, in current units, is
compared with the true model's on the same run (the noise floor).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from ursafe.config import TRAJECTORY_DIR, load_config, robot_urdf
from ursafe.errors import InputError
from ursafe.model.urdf import load_urdf
from ursafe.trajectory import load_trajectory
from ursafe.trajectory.fourier import Trajectory
from ursafe.trajectory.limits import require_robot_limits

ARMS = ["ur3e", "ur5e", "ur10e", "ur16e", "ur20", "ur30"]
#: rated payloads [kg] (UR's data sheets)
RATED = {"ur3e": 3.0, "ur5e": 5.0, "ur10e": 10.0, "ur16e": 16.0, "ur20": 20.0, "ur30": 30.0}
#: identification runs long enough for the estimate's variance to be small against the
#: noise floor (six periods of the committed 20 s trajectory)
PERIODS = 6
#: identified validation current RMS <= RATIO x the true model's, every joint (the
#: issue's target; docs/robots.md quotes the measured ratios)
RATIO = 1.10


@pytest.mark.parametrize("arm", ARMS)
def test_committed_trajectories_are_within_every_arms_limits(arm: str) -> None:
    chain = load_urdf(robot_urdf(arm))
    for name in ("default.json", "validation.json"):
        require_robot_limits(load_trajectory(TRAJECTORY_DIR / name), chain, name)


def test_a_trajectory_beyond_the_arms_limits_is_refused() -> None:
    tr = load_trajectory(TRAJECTORY_DIR / "default.json")
    fast = Trajectory(3 * tr.a, 3 * tr.b, tr.q0, tr.period)
    with pytest.raises(InputError, match=r"fast\.json: joint \d \(\w+\) (leaves|exceeds) ur20's"):
        require_robot_limits(fast, load_urdf(robot_urdf("ur20")), "fast.json")


def arm_config(arm: str) -> dict:
    cfg = load_config(robot=arm)
    # the default pipeline: the Coulomb transition is identified from the data
    # ([estimation] friction_transition = "auto"), not set to the simulator's
    assert cfg["estimation"]["friction_transition"] == "auto"
    cfg["identify"]["periods"] = PERIODS
    # the same payload rule for every arm, the UR10e included: half the rated payload (its
    # own default, the paper's 2.805 kg, leaves joint 3 at 1.48 x the noise floor)
    cfg["identify"]["payload_mass"] = 0.5 * RATED[arm]
    return cfg


@pytest.mark.slow
@pytest.mark.parametrize("arm", ARMS)
def test_identify_each_arm_end_to_end(arm: str, tmp_path: Path) -> None:
    from ursafe.experiment.log import read_log
    from ursafe.workflows.identify import run_identify

    cfg = arm_config(arm)
    res = run_identify(cfg, tmp_path, lambda m: None)
    model = json.loads(res.model_path.read_text())
    assert model["robot"] == arm and model["urdf"] == f"{arm}.urdf"
    # the simulated torques stay within the arm's effort limits
    chain = load_urdf(robot_urdf(arm))
    effort = np.array([j.effort for j in chain.joints])
    k_true = np.asarray(res.truth["drive_gains"])
    for run in ("identification", "loaded", "validation"):
        log = read_log(tmp_path / "raw" / f"{run}.h5")
        assert np.all(np.abs(log.current * k_true).max(axis=0) <= effort), run
    np.testing.assert_allclose(res.gains, k_true, rtol=0.3)
    pc = np.asarray(res.rms_current["pc"])
    floor = np.asarray(res.rms_current["truth"])
    assert np.all(pc <= RATIO * floor), f"{arm}: pc / truth = {np.round(pc / floor, 3)}"


@pytest.mark.slow
def test_identify_cli_runs_the_chosen_robot(tmp_path: Path) -> None:
    """`ursafe identify --robot ur5e` end to end on short runs (a smoke test)."""
    from click.testing import CliRunner

    from tests.conftest import random_trajectory
    from ursafe.cli.main import main
    from ursafe.trajectory.fileformat import save_trajectory

    for name, seed in (("id.json", 1), ("val.json", 2)):
        save_trajectory(tmp_path / name, random_trajectory(seed, period=6.0, harmonics=4))
    cfg = tmp_path / "short.toml"
    cfg.write_text(
        f'[identify]\ntrajectory = "{tmp_path / "id.json"}"\n'
        f'validation_trajectory = "{tmp_path / "val.json"}"\n'
        "[simulation]\nintegration_rate = 1000.0\n"
    )
    out = tmp_path / "out"
    r = CliRunner().invoke(main, ["identify", "--robot", "ur5e", "-c", str(cfg), "-o", str(out)])
    assert r.exit_code == 0, r.output
    model = json.loads((out / "model.json").read_text())
    assert model["robot"] == "ur5e" and len(model["drive_gains"]) == 6
    val = json.loads((out / "validation.json").read_text())
    assert set(val["rms_current"]) >= {"ols", "wls", "pc", "truth"}
    # the UR5e's nominal drive gains were the truth of the simulation
    gains = load_config(robot="ur5e")["simulation"]["drive_gains"]
    np.testing.assert_allclose(model["drive_gains"], gains, rtol=0.5)
