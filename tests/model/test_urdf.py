"""The URDF reader: the UR10e chain, inertial bookkeeping, and clear errors on bad files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ursafe.config import DEFAULT_URDF
from ursafe.errors import InputError
from ursafe.model.urdf import Inertial, load_urdf, rpy_to_matrix

HALF_PI = np.pi / 2


@pytest.fixture(scope="module")
def chain():
    return load_urdf(DEFAULT_URDF)


def test_ur10e_chain(chain) -> None:
    assert chain.name == "ur10e"
    assert chain.n == 6
    assert chain.joint_names == [
        "shoulder_pan_joint",
        "shoulder_lift_joint",
        "elbow_joint",
        "wrist_1_joint",
        "wrist_2_joint",
        "wrist_3_joint",
    ]
    assert [j.child for j in chain.joints] == [
        "shoulder_link",
        "upper_arm_link",
        "forearm_link",
        "wrist_1_link",
        "wrist_2_link",
        "wrist_3_link",
    ]
    for j in chain.joints:
        np.testing.assert_array_equal(j.axis, [0, 0, 1])
    # the fixed base_link -> base_link_inertia rotation (yaw pi) is folded into joint 1
    np.testing.assert_allclose(chain.joints[0].R, rpy_to_matrix(np.array([0, 0, np.pi])))
    np.testing.assert_array_equal(chain.joints[0].p, [0, 0, 0.1807])
    # UR's DH lengths: d1 a2 a3 d4 d5 d6
    np.testing.assert_array_equal(chain.joints[2].p, [-0.6127, 0, 0])
    np.testing.assert_array_equal(chain.joints[3].p, [-0.57155, 0, 0.17415])
    np.testing.assert_array_equal(chain.joints[4].p, [0, -0.11985, 0])
    np.testing.assert_array_equal(chain.joints[5].p, [0, 0.11655, 0])
    np.testing.assert_allclose([j.effort for j in chain.joints], [330, 330, 150, 54, 54, 54])
    np.testing.assert_allclose(
        [j.velocity for j in chain.joints], np.deg2rad([120, 120, 180, 180, 180, 180])
    )
    np.testing.assert_allclose(
        [j.upper for j in chain.joints], np.deg2rad([360, 360, 180] + [360] * 3)
    )
    np.testing.assert_allclose(
        [j.lower for j in chain.joints], -np.array([j.upper for j in chain.joints])
    )
    masses = [i.mass for i in chain.inertials]
    assert masses == [7.369, 13.051, 3.989, 2.1, 1.98, 0.615]
    np.testing.assert_array_equal(chain.inertials[1].com, [-0.2327, 0.0, 0.158])
    # tool0 coincides with the wrist_3_link frame
    assert chain.tool_name == "tool0"
    np.testing.assert_allclose(chain.tool_R, np.eye(3), atol=1e-15)
    np.testing.assert_array_equal(chain.tool_p, 0.0)
    assert len(chain.sha256) == 64 and chain.source == str(DEFAULT_URDF)


def test_rotated_inertial_frame(chain) -> None:
    """The shoulder tensor is given in a frame rolled by +90 deg: I = R I' R^T."""
    i_prime = np.array(
        [[0.03408, 0.00002, -0.00425], [0.00002, 0.03529, 0.00008], [-0.00425, 0.00008, 0.02156]]
    )
    R = rpy_to_matrix(np.array([HALF_PI, 0, 0]))
    np.testing.assert_allclose(chain.inertials[0].inertia_com, R @ i_prime @ R.T, atol=1e-17)
    # roll +90 deg swaps y and z: Iyy = Izz', Izz = Iyy'
    assert chain.inertials[0].inertia_com[1, 1] == pytest.approx(0.02156)
    assert chain.inertials[0].inertia_com[2, 2] == pytest.approx(0.03529)


def test_rpy_matches_pinocchio() -> None:
    pin = pytest.importorskip("pinocchio")
    rng = np.random.default_rng(0)
    for _ in range(20):
        rpy = rng.uniform(-np.pi, np.pi, 3)
        np.testing.assert_allclose(rpy_to_matrix(rpy), pin.rpy.rpyToMatrix(rpy), atol=1e-15)


def test_inertial_algebra() -> None:
    rng = np.random.default_rng(1)
    A = rng.normal(size=(3, 3))
    a = Inertial(2.0, np.array([0.1, -0.2, 0.3]), A @ A.T)
    B = rng.normal(size=(3, 3))
    b = Inertial(0.5, np.array([-0.4, 0.0, 0.1]), B @ B.T)
    s = a + b
    assert s.mass == 2.5
    np.testing.assert_allclose(s.about_origin(), a.about_origin() + b.about_origin())
    np.testing.assert_allclose(s.params(), a.params() + b.params())
    assert (Inertial.zero() + Inertial.zero()).mass == 0.0
    # params order: Ixx Ixy Ixz Iyy Iyz Izz hx hy hz m
    io = a.about_origin()
    np.testing.assert_allclose(
        a.params(), [io[0, 0], io[0, 1], io[0, 2], io[1, 1], io[1, 2], io[2, 2], 0.2, -0.4, 0.6, 2]
    )
    # expressing in a parent frame: com and tensor rotate, parameters transform consistently
    R = rpy_to_matrix(np.array([0.3, -0.5, 1.1]))
    p = np.array([0.2, 0.1, -0.3])
    t = a.transformed(R, p)
    np.testing.assert_allclose(t.com, R @ a.com + p)
    np.testing.assert_allclose(t.inertia_com, R @ a.inertia_com @ R.T)


# --------------------------------------------------------------------------- bad files

LINK = '<link name="{n}"><inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>'  # noqa: E501
JOINT = (
    '<joint name="{n}" type="{t}"><parent link="{p}"/><child link="{c}"/>'
    '<axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>'
)


def urdf(tmp_path: Path, body: str, name: str = "bad.urdf") -> Path:
    path = tmp_path / name
    path.write_text(f'<?xml version="1.0"?>\n<robot name="r">{body}</robot>\n')
    return path


def good_body() -> str:
    return (
        '<link name="base"/>'
        + LINK.format(n="a")
        + LINK.format(n="b")
        + JOINT.format(n="j1", t="revolute", p="base", c="a")
        + JOINT.format(n="j2", t="continuous", p="a", c="b")
    )


def test_minimal_chain_parses(tmp_path: Path) -> None:
    ch = load_urdf(urdf(tmp_path, good_body()))
    assert ch.n == 2 and ch.joint_names == ["j1", "j2"]
    assert ch.joints[1].lower == -1.0
    no_limit = good_body().replace(
        '<axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>',
        '<axis xyz="0 0 1"/></joint>',
    )
    ch = load_urdf(urdf(tmp_path, no_limit.replace('type="revolute"', 'type="continuous"')))
    assert ch.joints[1].lower == -np.inf and ch.joints[1].effort == np.inf  # continuous
    assert ch.tool_name == "b"


@pytest.mark.parametrize(
    ("body", "match"),
    [
        # branching: two chains of moving joints leave link "a"
        (
            good_body() + LINK.format(n="c") + JOINT.format(n="j3", t="revolute", p="a", c="c"),
            r"link name='a'.* branches into two chains of moving joints: 'j2' .* and 'j3' .*--tip",
        ),
        (
            good_body().replace('name="j2" type="continuous"', 'name="j2" type="prismatic"'),
            r"joint name='j2'.*type 'prismatic' is not supported",
        ),
        (
            '<link name="base"/><link name="a"/>'
            + JOINT.format(n="j1", t="revolute", p="base", c="a"),
            r"link name='a'.*moved by 'j1'.*has no <inertial>",
        ),
        (
            good_body().replace('<child link="b"/>', '<child link="zz"/>'),
            r"joint name='j2'.*unknown link 'zz'",
        ),
        (
            good_body().replace(
                '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint><joint name="j2"',
                '</joint><joint name="j2"',
            ),
            r"joint name='j1'.*revolute joint without <limit>",
        ),
        (
            good_body().replace('<mass value="1"/>', '<mass value="heavy"/>', 1),
            r"link name='a'.*<mass>.*value='heavy' is not a number",
        ),
        (
            good_body().replace('<mass value="1"/>', '<mass value="-2"/>', 1),
            r"link name='a'.*negative mass",
        ),
        (
            good_body().replace('<axis xyz="0 0 1"/>', '<axis xyz="0 0"/>', 1),
            r"joint name='j1'.*<axis xyz>: expected 3 finite numbers",
        ),
        (
            good_body().replace('<axis xyz="0 0 1"/>', '<axis xyz="0 0 0"/>', 1),
            r"joint name='j1'.*zero axis",
        ),
        (
            good_body().replace('lower="-1" upper="1"', 'lower="1" upper="-1"', 1),
            r"joint name='j1'.*lower 1.0 > upper -1.0",
        ),
        (
            good_body().replace(' ixz="0" iyy="1"', ' iyy="1"', 1),
            r"link name='a'.*<inertia>: missing attribute 'ixz'",
        ),
        ('<link name="base"/>' + LINK.format(n="a"), r"expected one root link"),
        ('<link name="base"/>', r"no revolute joints"),
        ("", r"no <link> elements"),
        (LINK.format(n="a") + LINK.format(n="a"), r"duplicate <link name='a'>"),
    ],
)
def test_bad_urdf_names_the_element(tmp_path: Path, body: str, match: str) -> None:
    path = urdf(tmp_path, body)
    with pytest.raises(InputError, match=match) as exc:
        load_urdf(path)
    assert str(path) in str(exc.value)
    assert "\n" not in str(exc.value)


def test_malformed_xml(tmp_path: Path) -> None:
    path = tmp_path / "broken.urdf"
    path.write_text('<robot name="r"><link name="a"></robot>')
    with pytest.raises(
        InputError, match=r"broken\.urdf: malformed URDF \(XML error: mismatched tag"
    ):
        load_urdf(path)


def test_not_a_robot(tmp_path: Path) -> None:
    path = tmp_path / "x.urdf"
    path.write_text("<sdf/>")
    with pytest.raises(InputError, match=r"root element is <sdf>, expected <robot>"):
        load_urdf(path)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"nope\.urdf: URDF file not found"):
        load_urdf(tmp_path / "nope.urdf")


def test_fixed_links_after_the_chain_are_merged(tmp_path: Path) -> None:
    """A fixed child with inertia merges into the last moving link; one before it is dropped."""
    body = (
        '<link name="world"/>'
        + LINK.format(n="base")  # before the first revolute joint: does not move
        + '<joint name="w" type="fixed"><parent link="world"/><child link="base"/>'
        '<origin xyz="0 0 0.5" rpy="0 0 0"/></joint>'
        + LINK.format(n="a")
        + JOINT.format(n="j1", t="revolute", p="base", c="a")
        + '<link name="tip"><inertial><origin xyz="0 0 0.2"/><mass value="2"/>'
        '<inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>'
        + '<joint name="t" type="fixed"><parent link="a"/><child link="tip"/>'
        '<origin xyz="0.1 0 0" rpy="0 0 0"/></joint>'
    )
    ch = load_urdf(urdf(tmp_path, body))
    assert ch.n == 1
    np.testing.assert_array_equal(ch.joints[0].p, [0, 0, 0.5])
    inert = ch.inertials[0]
    assert inert.mass == 3.0
    np.testing.assert_allclose(inert.com, [2 * 0.1 / 3, 0, 2 * 0.2 / 3])
    np.testing.assert_allclose(ch.tool_p, [0.1, 0, 0])
    assert ch.tool_name == "tip"
