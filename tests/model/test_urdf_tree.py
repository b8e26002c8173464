"""Real-world URDFs: fixed frames merged, leaf branches ignored, a chosen tip, the
paper authors' own UR10e description against Pinocchio with their published parameters."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from ursafe.errors import InputError
from ursafe.model.urdf import load_urdf

LINK = (
    '<link name="{n}"><inertial><mass value="1"/>'
    '<inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>'
)
JOINT = (
    '<joint name="{n}" type="{t}"><parent link="{p}"/><child link="{c}"/>'
    '<axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>'
)


def urdf(tmp_path: Path, body: str, name: str = "tree.urdf") -> Path:
    path = tmp_path / name
    path.write_text(f'<?xml version="1.0"?>\n<robot name="r">{body}</robot>\n')
    return path


#: ours[k] = pinocchio[PERM[k]]; Pinocchio: m hx hy hz Ixx Ixy Iyy Ixz Iyz Izz
PERM = [4, 5, 7, 6, 8, 9, 1, 2, 3, 0]


def fixed(n: str, p: str, c: str, xyz: str = "0 0 0", rpy: str = "0 0 0") -> str:
    return (
        f'<joint name="{n}" type="fixed"><parent link="{p}"/><child link="{c}"/>'
        f'<origin xyz="{xyz}" rpy="{rpy}"/></joint>'
    )


def tree_body() -> str:
    """world -> base -> j1 -> a -> j2 -> b, with fixed leaves off the base and off b."""
    return (
        '<link name="world"/><link name="base"/><link name="base_frame"/>'
        + LINK.format(n="a")
        + LINK.format(n="b")
        + '<link name="flange"/><link name="tool0"/><link name="camera">'
        '<inertial><origin xyz="0 0.1 0"/><mass value="0.5"/>'
        '<inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>'
        + fixed("w", "world", "base", "0 0 0.3")
        + fixed("bf", "base", "base_frame", rpy="0 0 3.141592653589793")
        + JOINT.format(n="j1", t="revolute", p="base", c="a")
        + JOINT.format(n="j2", t="revolute", p="a", c="b")
        + fixed("fl", "b", "flange", "0 0 0.1")
        + fixed("tl", "flange", "tool0", "0 0 0.05")
        + fixed("cam", "b", "camera", "0.2 0 0")
    )


def test_fixed_leaves_are_merged_and_their_frames_kept(tmp_path: Path) -> None:
    ch = load_urdf(urdf(tmp_path, tree_body()))
    assert ch.joint_names == ["j1", "j2"]
    np.testing.assert_array_equal(ch.joints[0].p, [0, 0, 0.3])  # world -> base folded in
    assert ch.tool_name == "tool0"
    np.testing.assert_allclose(ch.tool_p, [0, 0, 0.15])
    # the camera's 0.5 kg at (0.2, 0.1, 0) in b merges into b
    assert ch.inertials[1].mass == pytest.approx(1.5)
    np.testing.assert_allclose(ch.inertials[1].com, [0.5 * 0.2 / 1.5, 0.5 * 0.1 / 1.5, 0])
    assert ch.inertials[0].mass == 1.0
    owner, R, p = ch.frames["base_frame"]
    assert owner == 0 and p[2] == pytest.approx(0.3) and R[0, 0] == pytest.approx(-1)
    assert ch.frames["camera"][0] == 2 and ch.frames["flange"][0] == 2
    assert not ch.locked_joints


def test_two_moving_branches_are_refused_naming_both(tmp_path: Path) -> None:
    body = (
        tree_body()
        + LINK.format(n="finger")
        + JOINT.format(n="jf", t="revolute", p="a", c="finger")
    )
    path = urdf(tmp_path, body)
    with pytest.raises(InputError, match=r"'j2' \(moving joints \['j2'\]\) and 'jf'") as exc:
        load_urdf(path)
    assert str(path) in str(exc.value) and "--tip" in str(exc.value)


def test_tip_chooses_the_chain_and_locks_the_rest(tmp_path: Path) -> None:
    body = (
        tree_body()
        + LINK.format(n="finger")
        + JOINT.format(n="jf", t="revolute", p="a", c="finger")
    )
    path = urdf(tmp_path, body)
    ch = load_urdf(path, tip="tool0")
    assert ch.joint_names == ["j1", "j2"] and ch.locked_joints == ["jf"]
    assert ch.inertials[0].mass == 2.0  # the locked finger merges into a
    other = load_urdf(path, tip="finger")
    assert other.joint_names == ["j1", "jf"] and other.tool_name == "finger"
    assert other.sha256 != ch.sha256
    with pytest.raises(InputError, match=r"tip link 'nope' is not a link"):
        load_urdf(path, tip="nope")


def test_default_tip_given_explicitly_is_the_same_model(tmp_path: Path) -> None:
    path = urdf(tmp_path, tree_body())
    a, b = load_urdf(path), load_urdf(path, tip="tool0")
    assert a.sha256 == b.sha256
    c = load_urdf(path, tip="flange")
    assert c.sha256 != a.sha256 and c.tool_name == "flange"
    np.testing.assert_allclose(c.tool_p, [0, 0, 0.1])


def test_moving_link_without_any_inertia_is_refused(tmp_path: Path) -> None:
    body = '<link name="base"/><link name="a"/>' + JOINT.format(
        n="j1", t="revolute", p="base", c="a"
    )
    with pytest.raises(InputError, match=r"link name='a'.*moved by 'j1'.*has no <inertial>"):
        load_urdf(urdf(tmp_path, body))
    # a massless link frame carrying a fixed body with inertia is fine
    body += '<link name="m"><inertial><mass value="2"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>'  # noqa: E501
    body += fixed("am", "a", "m", "0.1 0 0")
    assert load_urdf(urdf(tmp_path, body)).inertials[0].mass == 2.0


# --------------------------------------------------------------------------- the authors' URDF


def read_calibration(path: Path) -> dict[str, np.ndarray]:
    """``name = [numbers]`` lines of the authors' published parameter file."""
    out = {}
    for m in re.finditer(r"^(\w+)\s*=\s*\[([^\]]*)\]", path.read_text(), re.M):
        out[m.group(1)] = np.array([float(v) for v in m.group(2).split()])
    return out


@pytest.fixture(scope="module")
def authors(reference_dir: Path):
    return reference_dir / "dynamic_calibration_ur10e.urdf", read_calibration(
        reference_dir / "dynamic_calibration_parameters.txt"
    )


def test_authors_urdf_loads_like_pinocchio(authors) -> None:
    pin = pytest.importorskip("pinocchio")
    path, _ = authors
    ch = load_urdf(path)
    pm = pin.buildModelFromUrdf(str(path))
    assert ch.joint_names == [pm.names[i] for i in range(1, 7)]
    assert ch.tool_name == "tool0"
    data = pm.createData()
    rng = np.random.default_rng(3)
    from ursafe.model.robot import Robot

    for _ in range(5):
        q = rng.uniform(-np.pi, np.pi, 6)
        pin.forwardKinematics(pm, data, q)
        pin.updateFramePlacements(pm, data)
        Rs, ps = Robot.fk(_FkOnly(ch), q)
        for i in range(6):
            np.testing.assert_allclose(ps[i], data.oMi[i + 1].translation, atol=1e-12)
            np.testing.assert_allclose(Rs[i], data.oMi[i + 1].rotation, atol=1e-12)
        tool = data.oMf[pm.getFrameId("tool0")]
        np.testing.assert_allclose(ps[-1], tool.translation, atol=1e-12)
        np.testing.assert_allclose(Rs[-1], tool.rotation, atol=1e-12)
    for i in range(6):
        ours = ch.inertials[i].params()
        np.testing.assert_allclose(ours, pm.inertias[i + 1].toDynamicParameters()[PERM], atol=1e-12)


class _FkOnly:
    """Just enough of a Robot for :meth:`Robot.fk` (no generated model needed)."""

    def __init__(self, chain) -> None:
        self.chain = chain
        self.n = chain.n

    def _inputs(self, *arrays):
        from ursafe.model.robot import _as_batch

        ((a, name),) = arrays
        b, single = _as_batch(a, self.n, name)
        return [b], single


@pytest.mark.slow
def test_authors_urdf_with_their_parameters_matches_pinocchio(authors) -> None:
    """M, C, g of ursafe on the authors' URDF with pi_rgd = Pinocchio's to 1e-9, and the
    friction of pi_frcn in closed form; the model is generated on first use."""
    pin = pytest.importorskip("pinocchio")
    from ursafe.model import load_robot

    path, par = authors
    rgd, drvs, frcn = par["pi_rgd"], par["pi_drvs"], par["pi_frcn"]
    assert rgd.size == 60 and drvs.size == 6 and frcn.size == 18
    robot = load_robot(path)
    pi = np.zeros(robot.n_params)
    P = pi.reshape(6, 14)
    P[:, :10] = rgd.reshape(6, 10)  # the paper's order, Eq. (3): Ixx Ixy Ixz Iyy Iyz Izz h m
    P[:, 10] = drvs
    P[:, 11:14] = frcn.reshape(6, 3)  # fv fc f0 per joint
    pm = pin.buildModelFromUrdf(str(path))
    for i in range(6):
        dp = np.zeros(10)
        dp[PERM] = rgd[10 * i : 10 * i + 10]
        pm.inertias[i + 1] = pin.Inertia.FromDynamicParameters(dp)
    data = pm.createData()
    rng = np.random.default_rng(11)
    N = 60
    q = rng.uniform(-np.pi, np.pi, (N, 6))
    qd = rng.uniform(-2, 2, (N, 6))
    M_p = np.zeros((N, 6, 6))
    g_p = np.zeros((N, 6))
    c_p = np.zeros((N, 6))
    for k in range(N):
        m = pin.crba(pm, data, q[k])
        M_p[k] = np.triu(m) + np.triu(m, 1).T
        g_p[k] = pin.computeGeneralizedGravity(pm, data, q[k])
        c_p[k] = pin.computeCoriolisMatrix(pm, data, q[k], qd[k]) @ qd[k]

    def close(a, b):
        assert np.abs(a - b).max() <= 1e-9 * np.abs(b).max()

    close(robot.mass_matrix(q, pi), M_p + np.diag(drvs))
    close(robot.gravity(q, pi), g_p)
    close(robot.coriolis(q, qd, pi), c_p)
    fv, fc, f0 = frcn.reshape(6, 3).T
    np.testing.assert_allclose(robot.friction(qd, pi), fv * qd + fc * np.sign(qd) + f0, rtol=1e-12)
