"""The UR family as built-in robots: robot files from UR's description, one way to choose
the robot (--robot, [model] robot / urdf), each arm's model against Pinocchio."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import click
import numpy as np
import pytest
from click.testing import CliRunner

from tests.conftest import SHARED
from ursafe.config import BUILTIN_ROBOTS, CONFIG_DIR, load_config, robot_urdf, urdf_path
from ursafe.errors import InputError
from ursafe.model.urdf import load_urdf, rpy_to_matrix

ARMS = ["ur3e", "ur5e", "ur16e", "ur20", "ur30"]
UR_ARMS = SHARED / "reference" / "ur-arms"
LINKS = ["shoulder", "upper_arm", "forearm", "wrist_1", "wrist_2", "wrist_3"]
JOINTS = [
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
]
#: ours[k] = pinocchio[PERM[k]]; Pinocchio: m hx hy hz Ixx Ixy Iyy Ixz Iyz Izz
PERM = [4, 5, 7, 6, 8, 9, 1, 2, 3, 0]


def _yaml(path: Path):
    yaml = pytest.importorskip("yaml")

    class Loader(yaml.SafeLoader):
        pass

    Loader.add_constructor(
        "!degrees", lambda ld, node: math.radians(float(ld.construct_scalar(node)))
    )
    return yaml.load(path.read_text(), Loader)


@pytest.mark.parametrize("arm", ARMS)
def test_robot_file_holds_urs_published_values(arm: str) -> None:
    """Every number of configs/<arm>.urdf against UR's YAML (pi/2 and tiny offsets exact)."""
    ref = UR_ARMS / arm
    if not ref.is_dir():
        pytest.skip(f"UR's description of the {arm} not found at {ref}")
    kin = _yaml(ref / "default_kinematics.yaml")["kinematics"]
    phy = _yaml(ref / "physical_parameters.yaml")["inertia_parameters"]
    lim = _yaml(ref / "joint_limits.yaml")["joint_limits"]
    ch = load_urdf(robot_urdf(arm))
    assert ch.name == arm and ch.joint_names == JOINTS and ch.tool_name == "tool0"
    Rz = rpy_to_matrix(np.array([0, 0, np.pi]))  # base_link -> base_link_inertia
    for i, (link, jname) in enumerate(zip(LINKS, JOINTS, strict=True)):
        k = kin[link]
        R = rpy_to_matrix(np.array([k["roll"], k["pitch"], k["yaw"]]))
        p = np.array([k["x"], k["y"], k["z"]])
        if i == 0:
            R, p = Rz @ R, Rz @ p
        j = ch.joints[i]
        np.testing.assert_allclose(j.R, R, atol=1e-9)
        np.testing.assert_allclose(j.p, p, atol=1e-9)
        L = lim[jname]
        assert j.effort == L["max_effort"]
        assert j.velocity == pytest.approx(L["max_velocity"], rel=1e-12)
        if L.get("has_position_limits", True):
            assert j.upper == pytest.approx(L["max_position"], rel=1e-12)
            assert j.lower == pytest.approx(L["min_position"], rel=1e-12)
        else:
            assert j.upper == np.inf and j.lower == -np.inf
        inert = ch.inertials[i]
        c = phy["center_of_mass"][f"{link}_cog"]
        assert inert.mass == phy[f"{link}_mass"]
        np.testing.assert_allclose(inert.com, [c["x"], c["y"], c["z"]], atol=1e-15)
        r = phy["rotation"][link]
        Ri = rpy_to_matrix(np.array([r["roll"], r["pitch"], r["yaw"]]))
        t = phy["tensor"][link]
        T = np.array(
            [
                [t["ixx"], t["ixy"], t["ixz"]],
                [t["ixy"], t["iyy"], t["iyz"]],
                [t["ixz"], t["iyz"], t["izz"]],
            ]
        )
        np.testing.assert_allclose(inert.inertia_com, Ri @ T @ Ri.T, atol=1e-12)


@pytest.mark.parametrize("arm", ARMS)
def test_default_config_scales_the_drive_values_with_joint_size(arm: str) -> None:
    """configs/<arm>.toml: the UR10e's torque-valued drive values times effort ratio r."""
    cfg = load_config(robot=arm)
    ur10e = load_config()
    r = np.array([j.effort for j in load_urdf(robot_urdf(arm)).joints]) / np.array(
        [j.effort for j in load_urdf(robot_urdf("ur10e")).joints]
    )
    assert np.all(r > 0)
    for key in ("drive_gains", "rotor_inertia", "viscous", "coulomb", "offset", "kp", "kd", "ki"):
        np.testing.assert_allclose(
            cfg["simulation"][key], np.array(ur10e["simulation"][key]) * r, rtol=1e-3, err_msg=key
        )
    # sensor noise (amperes, radians) is not scaled
    assert cfg["simulation"]["current_noise"] == ur10e["simulation"]["current_noise"]
    rated = {"ur3e": 3, "ur5e": 5, "ur16e": 16, "ur20": 20, "ur30": 30}[arm]
    assert cfg["identify"]["payload_mass"] == 0.5 * rated  # half the rated payload
    assert urdf_path(cfg) == CONFIG_DIR / f"{arm}.urdf"


def test_the_ur10e_stays_the_default() -> None:
    cfg = load_config()
    assert cfg["model"]["robot"] == "ur10e"
    assert urdf_path(cfg) == CONFIG_DIR / "ur10e.urdf"
    assert tomllib.loads((CONFIG_DIR / "ur10e.toml").read_text())["model"]["robot"] == "ur10e"


def test_robot_and_urdf_precedence(tmp_path: Path) -> None:
    user = tmp_path / "u.toml"
    user.write_text('[model]\nrobot = "ur5e"\n[simulation]\nseed = 7\n')
    cfg = load_config(user)
    assert cfg["model"]["robot"] == "ur5e" and cfg["simulation"]["seed"] == 7
    assert (
        cfg["simulation"]["drive_gains"] == load_config(robot="ur5e")["simulation"]["drive_gains"]
    )
    # --robot wins over the file's robot and urdf
    other = tmp_path / "other.urdf"
    other.write_text(robot_urdf("ur3e").read_text())
    user.write_text(f'[model]\nrobot = "ur5e"\nurdf = "{other}"\n')
    assert urdf_path(load_config(user)) == other  # a URDF file beside the robot's defaults
    cfg = load_config(user, robot="ur20")
    assert cfg["model"]["robot"] == "ur20" and urdf_path(cfg) == CONFIG_DIR / "ur20.urdf"
    with pytest.raises(InputError, match=r"unknown robot 'ur99'.*ur3e, ur5e"):
        load_config(robot="ur99")
    user.write_text('[model]\nrobot = "ur99"\n')
    with pytest.raises(InputError, match=r"robot"):
        load_config(user)


def test_every_command_with_a_config_takes_robot() -> None:
    from ursafe.cli.main import main

    def commands(group, prefix=""):
        for name, cmd in group.commands.items():
            if isinstance(cmd, click.Group):
                yield from commands(cmd, f"{prefix}{name} ")
            else:
                yield f"{prefix}{name}", cmd

    seen = 0
    for name, cmd in commands(main):
        opts = {o for p in cmd.params for o in getattr(p, "opts", [])}
        if name in ("fleet", "simulate-fleet", "monitor", "record", "fake-robot"):
            # a fleet's robots are named by their model.json files; a live robot's type is
            # the controller's (asked from its Dashboard server and checked)
            continue
        if "--config" in opts or name in ("model", "base", "regressor"):
            seen += 1
            assert "--robot" in opts, f"`ursafe {name}` reads a robot but has no --robot"
    assert seen >= 10


def test_robot_option_reaches_the_config(tmp_path: Path) -> None:
    from ursafe.cli.common import load_cli_config, with_robot

    @click.command()
    @with_robot(click.option("-c", "--config", default=None))
    def show(config):
        cfg = load_cli_config(config)
        click.echo(f"{cfg['model']['robot']} {urdf_path(cfg).name}")

    r = CliRunner().invoke(show, ["--robot", "UR16e"])
    assert r.exit_code == 0 and r.output.strip() == "ur16e ur16e.urdf"
    assert CliRunner().invoke(show, []).output.strip() == "ur10e ur10e.urdf"
    r = CliRunner().invoke(show, ["--robot", "ur99"])
    assert r.exit_code == 2 and "ur99" in r.output


def test_load_robot_by_name_is_the_file() -> None:
    from ursafe.model.robot import resolve_robot_path

    assert resolve_robot_path("ur5e") == CONFIG_DIR / "ur5e.urdf"
    assert resolve_robot_path(None) == CONFIG_DIR / "ur10e.urdf"
    assert set(BUILTIN_ROBOTS) == {*ARMS, "ur10e"}


# --------------------------------------------------------------------------- vs Pinocchio


def pinocchio_model(pin, arm: str):
    """Pinocchio on the arm's URDF (a continuous joint as revolute: Pinocchio gives it nq=2)."""
    text = robot_urdf(arm).read_text()
    text = text.replace('type="continuous"', 'type="revolute"')
    text = text.replace("<limit effort=", '<limit lower="-1e9" upper="1e9" effort=')
    return pin.buildModelFromXML(text)


def check_against_pinocchio(arm: str) -> None:
    pin = pytest.importorskip("pinocchio")
    from ursafe.model import load_robot

    robot = load_robot(arm)
    pm = pinocchio_model(pin, arm)
    assert robot.chain.joint_names == [pm.names[i] for i in range(1, 7)]
    for i in range(6):
        dp = pm.inertias[i + 1].toDynamicParameters()
        np.testing.assert_allclose(robot.pi_urdf[14 * i : 14 * i + 10], dp[PERM], atol=1e-14)
    rng = np.random.default_rng(hash(arm) % 2**32)
    N = 80
    q = rng.uniform(-np.pi, np.pi, (N, 6))
    qd = rng.uniform(-2.5, 2.5, (N, 6))
    qdd = rng.uniform(-6, 6, (N, 6))
    data = pm.createData()
    tau_p, M_p, g_p, c_p, Y_p = [], [], [], [], []
    for k in range(N):
        tau_p.append(pin.rnea(pm, data, q[k], qd[k], qdd[k]).copy())
        m = pin.crba(pm, data, q[k])
        M_p.append(np.triu(m) + np.triu(m, 1).T)
        g_p.append(pin.computeGeneralizedGravity(pm, data, q[k]).copy())
        c_p.append(pin.computeCoriolisMatrix(pm, data, q[k], qd[k]) @ qd[k])
        Y_p.append(pin.computeJointTorqueRegressor(pm, data, q[k], qd[k], qdd[k]).copy())

    def close(a, b):
        b = np.asarray(b)
        err = np.abs(a - b).max() / np.abs(b).max()
        assert err <= 1e-9, f"{arm}: relative error {err:.2e}"

    pi = robot.pi_urdf
    close(robot.mass_matrix(q, pi), M_p)
    close(robot.gravity(q, pi), g_p)
    close(robot.coriolis(q, qd, pi), c_p)
    close(robot.inverse_dynamics(q, qd, qdd, pi), tau_p)
    rigid = np.array([14 * i + k for i in range(6) for k in range(10)])
    pcols = np.array([10 * i + p for i in range(6) for p in PERM])
    close(robot.regressor(q, qd, qdd)[:, :, rigid], np.array(Y_p)[:, :, pcols])


def test_ur5e_model_matches_pinocchio() -> None:
    """The generated model of one arm (generated on first use, ~10 s) vs Pinocchio."""
    check_against_pinocchio("ur5e")


@pytest.mark.slow
@pytest.mark.parametrize("arm", ["ur3e", "ur16e", "ur20", "ur30"])
def test_arm_model_matches_pinocchio(arm: str) -> None:
    check_against_pinocchio(arm)
