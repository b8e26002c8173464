"""The UR10e dynamic model against Pinocchio (an independent oracle) and closed forms.

Pinocchio reads the same ``configs/ur10e.urdf``. Its per-body dynamic parameters
are ordered ``[m, hx, hy, hz, Ixx, Ixy, Iyy, Ixz, Iyz, Izz]`` (inertia about the
body-frame origin); ours are ``[Ixx Ixy Ixz Iyy Iyz Izz hx hy hz m]`` followed by
``J fv fc f0`` (paper Eq. 3). Pinocchio's body frame i is our link frame i.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ursafe.config import DEFAULT_URDF
from ursafe.errors import InputError
from ursafe.model import load_robot, payload_params, stack_torque
from ursafe.model.symbolic import PARAMS_PER_LINK

pin = pytest.importorskip("pinocchio")

N_SAMPLES = 250
RTOL = 1e-9
#: our rigid-body order taken from Pinocchio's order: ours[k] = pin[PERM[k]]
PERM = [4, 5, 7, 6, 8, 9, 1, 2, 3, 0]


def rel_close(actual: np.ndarray, expected: np.ndarray, rtol: float = RTOL) -> None:
    """Entry-wise agreement relative to the largest magnitude of the reference."""
    actual, expected = np.asarray(actual), np.asarray(expected)
    assert actual.shape == expected.shape
    scale = max(np.abs(expected).max(), 1e-300)
    err = np.abs(actual - expected).max() / scale
    assert err < rtol, f"relative error {err:.3e} > {rtol:.0e}"


# --------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def robot():
    return load_robot()


@pytest.fixture(scope="module")
def pmodel():
    return pin.buildModelFromUrdf(str(DEFAULT_URDF))


@pytest.fixture(scope="module")
def samples():
    rng = np.random.default_rng(2024)
    q = rng.uniform(-np.pi, np.pi, (N_SAMPLES, 6))
    qd = rng.uniform(-2.5, 2.5, (N_SAMPLES, 6))
    qdd = rng.uniform(-6.0, 6.0, (N_SAMPLES, 6))
    return q, qd, qdd


def rigid_columns(n: int = 6) -> np.ndarray:
    """Indices of the 10 rigid-body columns of every link in our 14-per-link layout."""
    return np.array([PARAMS_PER_LINK * i + k for i in range(n) for k in range(10)])


def pin_columns(n: int = 6) -> np.ndarray:
    """Pinocchio's regressor columns reordered into our rigid-body order."""
    return np.array([10 * i + p for i in range(n) for p in PERM])


def random_bodies(robot, rng: np.random.Generator) -> np.ndarray:
    """A physically consistent random parameter vector (random J and friction too)."""
    pi = np.zeros(robot.n_params)
    for i in range(robot.n):
        m = rng.uniform(0.5, 8.0)
        c = rng.uniform(-0.3, 0.3, 3)
        A = rng.normal(size=(3, 3))
        i_c = 0.05 * (A @ A.T) + 0.01 * np.eye(3)
        i_o = i_c + m * (c @ c * np.eye(3) - np.outer(c, c))
        b = PARAMS_PER_LINK * i
        pi[b : b + 10] = [*i_o[np.triu_indices(3)], *(m * c), m]
        pi[b + 10 : b + 14] = [rng.uniform(0.0, 1.0), rng.uniform(0, 20), rng.uniform(0, 15), 0.3]
    return pi


def pin_with_params(pmodel, pi: np.ndarray):
    """A copy of the Pinocchio model whose body inertias are pi's rigid-body part."""
    model = pmodel.copy()
    for i in range(6):
        ours = pi[PARAMS_PER_LINK * i : PARAMS_PER_LINK * i + 10]
        dp = np.zeros(10)
        dp[PERM] = ours
        model.inertias[i + 1] = pin.Inertia.FromDynamicParameters(dp)
    return model


def pin_terms(model, q, qd, qdd):
    data = model.createData()
    tau, M, g, C = [], [], [], []
    for k in range(q.shape[0]):
        tau.append(pin.rnea(model, data, q[k], qd[k], qdd[k]).copy())
        m = pin.crba(model, data, q[k]).copy()
        M.append(np.triu(m) + np.triu(m, 1).T)
        g.append(pin.computeGeneralizedGravity(model, data, q[k]).copy())
        C.append(pin.computeCoriolisMatrix(model, data, q[k], qd[k]).copy())
    return np.array(tau), np.array(M), np.array(g), np.array(C)


# --------------------------------------------------------------------------- vs Pinocchio


def test_urdf_parameters_match_pinocchio(robot, pmodel) -> None:
    assert robot.n == pmodel.nq == 6
    assert robot.chain.joint_names == [pmodel.names[i] for i in range(1, 7)]
    for i in range(6):
        dp = pmodel.inertias[i + 1].toDynamicParameters()
        rel_close(robot.pi_urdf[PARAMS_PER_LINK * i : PARAMS_PER_LINK * i + 10], dp[PERM])
    assert np.all(robot.pi_urdf.reshape(6, 14)[:, 10:] == 0.0)
    np.testing.assert_allclose(robot.gravity_vector, pmodel.gravity.linear)
    masses = robot.pi_urdf.reshape(6, 14)[:, 9]
    assert masses.sum() == pytest.approx(29.104)


def test_regressor_times_urdf_params_equals_rnea(robot, pmodel, samples) -> None:
    q, qd, qdd = samples
    tau_p, *_ = pin_terms(pmodel, q, qd, qdd)
    Y = robot.regressor(q, qd, qdd)
    assert Y.shape == (N_SAMPLES, 6, 84)
    rel_close(Y @ robot.pi_urdf, tau_p)
    rel_close(robot.inverse_dynamics(q, qd, qdd, robot.pi_urdf), tau_p)


def test_model_terms_match_pinocchio(robot, pmodel, samples) -> None:
    q, qd, qdd = samples
    pi = robot.pi_urdf
    tau_p, M_p, g_p, C_p = pin_terms(pmodel, q, qd, qdd)
    rel_close(robot.mass_matrix(q, pi), M_p)
    rel_close(robot.gravity(q, pi), g_p)
    rel_close(robot.coriolis(q, qd, pi), np.einsum("nij,nj->ni", C_p, qd))
    rel_close(robot.coriolis_transpose(q, qd, pi), np.einsum("nji,nj->ni", C_p, qd))
    rel_close(robot.momentum(q, qd, pi), np.einsum("nij,nj->ni", M_p, qd))


def test_model_terms_match_pinocchio_for_other_parameters(robot, pmodel, samples) -> None:
    """The generated terms are functions of pi: check them for a random consistent pi."""
    q, qd, qdd = (x[:60] for x in samples)
    pi = random_bodies(robot, np.random.default_rng(7))
    pi_rigid = pi.copy()
    pi_rigid.reshape(6, 14)[:, 10:] = 0.0
    model = pin_with_params(pmodel, pi)
    tau_p, M_p, g_p, C_p = pin_terms(model, q, qd, qdd)
    rel_close(robot.inverse_dynamics(q, qd, qdd, pi_rigid), tau_p)
    rel_close(robot.mass_matrix(q, pi_rigid), M_p)
    rel_close(robot.gravity(q, pi), g_p)
    rel_close(robot.coriolis(q, qd, pi), np.einsum("nij,nj->ni", C_p, qd))
    rel_close(robot.coriolis_transpose(q, qd, pi), np.einsum("nji,nj->ni", C_p, qd))
    # rotor inertia adds J on the diagonal only
    J = pi.reshape(6, 14)[:, 10]
    rel_close(robot.mass_matrix(q, pi), M_p + np.diag(J))


def test_rigid_columns_match_pinocchio_regressor(robot, pmodel, samples) -> None:
    q, qd, qdd = (x[:N_SAMPLES] for x in samples)
    data = pmodel.createData()
    Yp = np.array(
        [
            pin.computeJointTorqueRegressor(pmodel, data, q[k], qd[k], qdd[k]).copy()
            for k in range(q.shape[0])
        ]
    )
    Y = robot.regressor(q, qd, qdd)
    rel_close(Y[:, :, rigid_columns()], Yp[:, :, pin_columns()])


def test_dynamics_decomposition_and_mdot(robot, samples) -> None:
    """Y pi = M qdd + C qd + g + F for any pi, and Mdot qd = C qd + C^T qd."""
    q, qd, qdd = (x[:50] for x in samples)
    pi = random_bodies(robot, np.random.default_rng(3))
    tau = robot.inverse_dynamics(q, qd, qdd, pi)
    M = robot.mass_matrix(q, pi)
    parts = (
        np.einsum("nij,nj->ni", M, qdd)
        + robot.coriolis(q, qd, pi)
        + robot.gravity(q, pi)
        + robot.friction(qd, pi)
    )
    rel_close(tau, parts)
    h = 1e-6
    Mdot = (robot.mass_matrix(q + h * qd, pi) - robot.mass_matrix(q - h * qd, pi)) / (2 * h)
    lhs = np.einsum("nij,nj->ni", Mdot, qd)
    rel_close(robot.coriolis(q, qd, pi) + robot.coriolis_transpose(q, qd, pi), lhs, 1e-7)
    # M symmetric positive definite for a consistent pi
    assert np.allclose(M, M.transpose(0, 2, 1), rtol=0, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(M) > 0)


# --------------------------------------------------------------------------- rotor and friction


def test_rotor_inertia_columns(robot, samples) -> None:
    q, qd, qdd = samples
    Y = robot.regressor(q, qd, qdd)
    for i in range(6):
        col = Y[:, :, PARAMS_PER_LINK * i + 10]
        expected = np.zeros((N_SAMPLES, 6))
        expected[:, i] = qdd[:, i]
        np.testing.assert_array_equal(col, expected)
    # M with only J nonzero is diag(J); no gravity, no Coriolis
    pi = np.zeros(84)
    J = np.arange(1.0, 7.0)
    pi[PARAMS_PER_LINK * np.arange(6) + 10] = J
    np.testing.assert_allclose(robot.mass_matrix(q[:5], pi), np.broadcast_to(np.diag(J), (5, 6, 6)))
    np.testing.assert_array_equal(robot.gravity(q[:5], pi), 0.0)
    np.testing.assert_allclose(robot.coriolis_transpose(q[:5], qd[:5], pi), 0.0, atol=1e-15)
    np.testing.assert_allclose(robot.momentum(q[:5], qd[:5], pi), J * qd[:5])


@pytest.mark.parametrize("sign_eps", [None, 0.0, 0.05])
def test_friction_columns(robot, samples, sign_eps) -> None:
    q, qd, qdd = samples
    qd = qd.copy()
    qd[0, 2] = 0.0  # sign(0) = 0 (tanh(0) = 0 too)
    Y = robot.regressor(q, qd, qdd, friction_eps=sign_eps)
    sg = np.sign(qd) if not sign_eps else np.tanh(qd / sign_eps)
    for i in range(6):
        b = PARAMS_PER_LINK * i
        for k, values in ((11, qd[:, i]), (12, sg[:, i]), (13, np.ones(N_SAMPLES))):
            expected = np.zeros((N_SAMPLES, 6))
            expected[:, i] = values
            np.testing.assert_array_equal(Y[:, :, b + k], expected)
    pi = random_bodies(robot, np.random.default_rng(1))
    f = pi.reshape(6, 14)
    F = f[:, 11] * qd + f[:, 12] * sg + f[:, 13]
    np.testing.assert_allclose(robot.friction(qd, pi, friction_eps=sign_eps), F, rtol=1e-14)
    for k in (0, 1, 7):
        np.testing.assert_allclose(robot.scalar.friction(qd[k], pi, friction_eps=sign_eps), F[k])
    # the smooth sign approaches sign(qd) for small eps
    if sign_eps:
        big = np.abs(qd) > 20 * sign_eps
        np.testing.assert_allclose(sg[big], np.sign(qd[big]), atol=1e-15)


# --------------------------------------------------------------------------- scalar, single sample


def test_scalar_equals_batch(robot, samples) -> None:
    q, qd, qdd = (x[:8] for x in samples)
    pi = random_bodies(robot, np.random.default_rng(5))
    P = robot.params_tuple(pi)
    M = robot.mass_matrix(q, pi)
    C = robot.coriolis(q, qd, pi)
    CT = robot.coriolis_transpose(q, qd, pi)
    g = robot.gravity(q, pi)
    p = robot.momentum(q, qd, pi)
    for k in range(q.shape[0]):
        for par in (pi, P):
            np.testing.assert_allclose(robot.scalar.mass_matrix(q[k], par), M[k], rtol=1e-13)
            np.testing.assert_allclose(robot.scalar.coriolis(q[k], qd[k], par), C[k], rtol=1e-12)
            np.testing.assert_allclose(
                robot.scalar.coriolis_transpose(q[k], qd[k], par), CT[k], rtol=1e-12, atol=1e-12
            )
            np.testing.assert_allclose(
                robot.scalar.gravity(q[k], par), g[k], rtol=1e-13, atol=1e-12
            )  # joint 1's gravity torque is exactly 0: only rounding there
            np.testing.assert_allclose(robot.scalar.momentum(q[k], qd[k], par), p[k], rtol=1e-13)
        sg = np.sign(qd[k])
        y1 = np.asarray(robot.gen.regressor_1(q[k], qd[k], qdd[k], sg))
        rows, cols = np.array(robot.gen.REGRESSOR_NONZERO).T
        np.testing.assert_allclose(y1, robot.regressor(q[k], qd[k], qdd[k])[rows, cols])


def test_single_sample_inputs(robot, samples) -> None:
    q, qd, qdd = (x[:3] for x in samples)
    pi = robot.pi_urdf
    Y = robot.regressor(q, qd, qdd)
    assert robot.regressor(q[1], qd[1], qdd[1]).shape == (6, 84)
    np.testing.assert_array_equal(robot.regressor(q[1], qd[1], qdd[1]), Y[1])
    assert robot.regressor_T(q[1], qd[1], qdd[1]).shape == (84, 6, 1)
    checks = [
        (robot.mass_matrix(q[1], pi), robot.mass_matrix(q, pi)[1], (6, 6)),
        (robot.gravity(q[1], pi), robot.gravity(q, pi)[1], (6,)),
        (robot.coriolis(q[1], qd[1], pi), robot.coriolis(q, qd, pi)[1], (6,)),
        (
            robot.coriolis_transpose(q[1], qd[1], pi),
            robot.coriolis_transpose(q, qd, pi)[1],
            (6,),
        ),
        (robot.momentum(q[1], qd[1], pi), robot.momentum(q, qd, pi)[1], (6,)),
        (robot.friction(qd[1], pi), robot.friction(qd, pi)[1], (6,)),
        (
            robot.inverse_dynamics(q[1], qd[1], qdd[1], pi),
            robot.inverse_dynamics(q, qd, qdd, pi)[1],
            (6,),
        ),
        (
            robot.point_jacobian(q[1], 6, [0, 0, 0.1]),
            robot.point_jacobian(q, 6, [0, 0, 0.1])[1],
            (3, 6),
        ),
    ]
    for single, batch, shape in checks:
        assert single.shape == shape
        np.testing.assert_allclose(single, batch, rtol=1e-14, atol=1e-14)
    R, p = robot.fk(q[1])
    assert R.shape == (7, 3, 3) and p.shape == (7, 3)


def test_chunked_batch_equals_unchunked(robot, monkeypatch) -> None:
    """Results do not depend on how the samples are split into kernel calls."""
    import ursafe.model.robot as robot_mod

    rng = np.random.default_rng(11)
    q, qd, qdd = (rng.uniform(-2, 2, (23, 6)) for _ in range(3))
    pi = robot.pi_urdf
    W = robot.observation_matrix(q, qd, qdd)
    M = robot.mass_matrix(q, pi)
    monkeypatch.setattr(robot_mod, "CHUNK", 5)
    np.testing.assert_array_equal(robot.observation_matrix(q, qd, qdd), W)
    np.testing.assert_array_equal(robot.mass_matrix(q, pi), M)


def test_observation_matrix_layout(robot, samples) -> None:
    q, qd, qdd = (x[:20] for x in samples)
    Y = robot.regressor(q, qd, qdd)
    W = robot.observation_matrix(q, qd, qdd)
    assert W.shape == (6 * 20, 84)
    for i in range(6):
        np.testing.assert_array_equal(W[i * 20 : (i + 1) * 20], Y[:, i, :])
    tau = Y @ robot.pi_urdf
    np.testing.assert_allclose(W @ robot.pi_urdf, stack_torque(tau), rtol=1e-13, atol=1e-12)
    cols = np.array([3, 17, 50])
    np.testing.assert_array_equal(robot.observation_matrix(q, qd, qdd, cols), W[:, cols])


# --------------------------------------------------------------------------- kinematics


def test_fk_matches_pinocchio(robot, pmodel, samples) -> None:
    q = samples[0][:40]
    data = pmodel.createData()
    R, p = robot.fk(q)
    assert R.shape == (40, 7, 3, 3) and p.shape == (40, 7, 3)
    tool = pmodel.getFrameId("tool0")
    for k in range(q.shape[0]):
        pin.forwardKinematics(pmodel, data, q[k])
        pin.updateFramePlacements(pmodel, data)
        for i in range(6):
            np.testing.assert_allclose(R[k, i], data.oMi[i + 1].rotation, atol=1e-14)
            np.testing.assert_allclose(p[k, i], data.oMi[i + 1].translation, atol=1e-14)
        np.testing.assert_allclose(R[k, 6], data.oMf[tool].rotation, atol=1e-14)
        np.testing.assert_allclose(p[k, 6], data.oMf[tool].translation, atol=1e-14)


@pytest.mark.parametrize("link", [1, 3, 6, 7])
def test_point_jacobian_matches_pinocchio(robot, pmodel, samples, link) -> None:
    q = samples[0][:20]
    point = np.array([0.05, -0.1, 0.2])
    model = pmodel.copy()
    if link <= 6:
        parent_joint, parent_frame = link, model.getFrameId(robot.chain.joints[link - 1].child)
        placement = pin.SE3(np.eye(3), point)
    else:
        parent_frame = model.getFrameId("tool0")
        parent_joint = model.frames[parent_frame].parentJoint
        placement = model.frames[parent_frame].placement * pin.SE3(np.eye(3), point)
    fid = model.addFrame(
        pin.Frame("probe", parent_joint, parent_frame, placement, pin.FrameType.OP_FRAME)
    )
    data = model.createData()
    J = robot.point_jacobian(q, link, point)
    assert J.shape == (20, 3, 6)
    for k in range(q.shape[0]):
        pin.computeJointJacobians(model, data, q[k])
        pin.updateFramePlacements(model, data)
        Jp = pin.getFrameJacobian(model, data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        np.testing.assert_allclose(J[k], Jp[:3], atol=1e-13)
    # J^T F is the joint torque of a force F at the point (virtual work)
    F = np.array([10.0, -5.0, 3.0])
    dq = 1e-7 * np.arange(1, 7)
    R0, p0 = robot.fk(q[0])
    R1, p1 = robot.fk(q[0] + dq)
    x0 = p0[link - 1] + R0[link - 1] @ point
    x1 = p1[link - 1] + R1[link - 1] @ point
    assert F @ (x1 - x0) == pytest.approx((J[0].T @ F) @ dq, rel=1e-5)


# --------------------------------------------------------------------------- payload


def test_payload_params_match_merged_urdf(robot, tmp_path: Path) -> None:
    """A payload link fixed to tool0 in the URDF gives the same dynamics in Pinocchio."""
    mass, com = 3.2, np.array([0.01, -0.02, 0.08])
    rpy = "0.3 -0.2 0.5"
    diag = (0.012, 0.009, 0.005)
    text = DEFAULT_URDF.read_text()
    extra = f"""
  <link name="payload">
    <inertial>
      <origin xyz="{com[0]} {com[1]} {com[2]}" rpy="{rpy}"/>
      <mass value="{mass}"/>
      <inertia ixx="{diag[0]}" ixy="0" ixz="0" iyy="{diag[1]}" iyz="0" izz="{diag[2]}"/>
    </inertial>
  </link>
  <joint name="tool0-payload" type="fixed">
    <parent link="tool0"/>
    <child link="payload"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
</robot>"""
    urdf = tmp_path / "ur10e_payload.urdf"
    urdf.write_text(text.replace("</robot>", extra))
    from ursafe.model.urdf import load_urdf, rpy_to_matrix

    Rr = rpy_to_matrix(np.array([float(v) for v in rpy.split()]))
    inertia_com = Rr @ np.diag(diag) @ Rr.T
    chain = robot.chain
    np.testing.assert_allclose(chain.tool_R, np.eye(3), atol=1e-15)
    pl = payload_params(mass, com, inertia_com, chain.tool_R, chain.tool_p)
    np.testing.assert_allclose(payload_params(mass, com, inertia_com), pl, atol=1e-15)
    assert pl[9] == mass
    np.testing.assert_allclose(pl[6:9], mass * com)
    pi = robot.pi_urdf.copy()
    pi[70:80] += pl
    # our URDF reader merges it into link 6 the same way
    merged = load_urdf(urdf)
    np.testing.assert_allclose(merged.inertials[5].params(), pi[70:80], rtol=1e-12, atol=1e-15)
    # Pinocchio merges the fixed link into body 6 on its own
    pm = pin.buildModelFromUrdf(str(urdf))
    rel_close(pm.inertias[6].toDynamicParameters()[PERM], pi[70:80], 1e-12)
    data = pm.createData()
    rng = np.random.default_rng(9)
    q, qd, qdd = (rng.uniform(-2, 2, (30, 6)) for _ in range(3))
    tau_p = np.array([pin.rnea(pm, data, q[k], qd[k], qdd[k]) for k in range(30)])
    rel_close(robot.inverse_dynamics(q, qd, qdd, pi), tau_p)
    # a point mass by default
    pm_only = payload_params(2.0, [0, 0, 0.1])
    np.testing.assert_allclose(pm_only[:6], [0.02, 0, 0, 0.02, 0, 0], atol=1e-15)


@pytest.mark.parametrize("mass", [-1.0, float("nan")])
def test_payload_params_bad_mass(mass) -> None:
    with pytest.raises(ValueError, match="payload mass"):
        payload_params(mass)


# --------------------------------------------------------------------------- closed-form pendulum

PENDULUM = """<?xml version="1.0"?>
<robot name="{name}">
  <link name="base"/>
  <link name="arm">
    <inertial>
      <origin xyz="{com}" rpy="{inertial_rpy}"/>
      <mass value="{m}"/>
      <inertia ixx="{ixx}" ixy="0" ixz="0" iyy="{iyy}" iyz="0" izz="{izz}"/>
    </inertial>
  </link>
  <joint name="hinge" type="revolute">
    <parent link="base"/>
    <child link="arm"/>
    <origin xyz="0.1 0.2 1.0" rpy="{joint_rpy}"/>
    <axis xyz="{axis}"/>
    <limit lower="-3.2" upper="3.2" effort="50" velocity="4"/>
  </joint>
</robot>
"""


@pytest.mark.parametrize("case", ["hanging_y", "rotated_z"])
def test_pendulum_closed_form(case: str, tmp_path: Path, monkeypatch) -> None:
    """A 1-DoF pendulum derived and generated from its URDF against closed forms.

    * ``hanging_y``: axis y, centre of mass at (0, 0, -l): g(q) = m g l sin q,
      M = Iyy_c + m l^2.
    * ``rotated_z``: joint frame rolled by +90 deg (its z axis is the base's -y),
      axis z, centre of mass at (l, 0, 0), inertial frame pitched by 90 deg so the
      tensor's x axis lies along the joint axis: g(q) = m g l cos q,
      M = Ixx_c + m l^2.
    """
    monkeypatch.setenv("URSAFE_CACHE", str(tmp_path / "cache"))
    m, l, grav = 2.5, 0.4, 9.81
    ixx, iyy, izz = 0.03, 0.05, 0.02
    if case == "hanging_y":
        fields = dict(com=f"0 0 {-l}", inertial_rpy="0 0 0", joint_rpy="0 0 0", axis="0 1 0")
        i_axis, g_of = iyy, (lambda q: m * grav * l * np.sin(q))
    else:
        fields = dict(
            com=f"{l} 0 0",
            inertial_rpy="0 1.5707963267948966 0",
            joint_rpy="1.5707963267948966 0 0",
            axis="0 0 1",
        )
        i_axis, g_of = ixx, (lambda q: m * grav * l * np.cos(q))
    urdf = tmp_path / f"{case}.urdf"
    urdf.write_text(
        PENDULUM.format(name=f"pendulum_{case}", m=m, ixx=ixx, iyy=iyy, izz=izz, **fields)
    )
    robot = load_robot(urdf)
    assert robot.n == 1 and robot.n_params == 14
    assert list((tmp_path / "cache").glob("model_*.py")), "generated into URSAFE_CACHE"
    assert robot.gen.URDF_SHA256 == robot.chain.sha256
    rng = np.random.default_rng(0)
    q = rng.uniform(-3, 3, (40, 1))
    qd = rng.uniform(-3, 3, (40, 1))
    qdd = rng.uniform(-3, 3, (40, 1))
    pi = robot.pi_urdf.copy()
    J, fv, fc, f0 = 0.7, 1.5, 0.8, -0.2
    pi[10:14] = [J, fv, fc, f0]
    inertia = i_axis + m * l * l
    g_expected = g_of(q)
    np.testing.assert_allclose(robot.gravity(q, pi), g_expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(robot.mass_matrix(q, pi), np.full((40, 1, 1), inertia + J))
    np.testing.assert_allclose(robot.coriolis(q, qd, pi), 0.0, atol=1e-12)
    np.testing.assert_allclose(robot.coriolis_transpose(q, qd, pi), 0.0, atol=1e-12)
    tau = (inertia + J) * qdd + g_expected + fv * qd + fc * np.sign(qd) + f0
    np.testing.assert_allclose(robot.inverse_dynamics(q, qd, qdd, pi), tau, rtol=1e-12)
    np.testing.assert_allclose(robot.momentum(q, qd, pi), (inertia + J) * qd, rtol=1e-12)
    # scalar path of the freshly generated module
    np.testing.assert_allclose(robot.scalar.gravity(q[0], pi), g_expected[0], rtol=1e-12)
    # one base parameter for the inertia about the axis + J, two for gravity, three friction
    base = robot.base(n_samples=40)
    assert base.n_base == 6 and base.n_base_rigid == 3
    # loading again hits the in-process cache
    assert load_robot(urdf) is robot


# --------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (
            lambda r, z: r.regressor(z[:, :5], z, z),
            r"q: expected shape \(N, 6\) or \(6,\), got \(4, 5\)",
        ),
        (lambda r, z: r.regressor(z, z[..., None], z), r"qd: expected shape .*got \(4, 6, 1\)"),
        (lambda r, z: r.regressor(z, z, z[0, 0]), r"qdd: expected shape .*got \(\)"),
        (lambda r, z: r.regressor(z, z[:3], z), r"qd: 3 samples, but the other inputs have 4"),
        (lambda r, z: r.observation_matrix(z, z, z[:2]), r"qdd: 2 samples, but the other"),
        (lambda r, z: r.mass_matrix(z[:, :4], r.pi_urdf), r"q: expected shape"),
        (
            lambda r, z: r.mass_matrix(z, r.pi_urdf[:80]),
            r"parameter vector: expected shape \(84,\)",
        ),
        (lambda r, z: r.gravity(z, np.full(84, np.nan)), r"parameter vector: non-finite"),
        (lambda r, z: r.coriolis_transpose(z, z[:1], r.pi_urdf), r"qd: 1 samples, but the other"),
        (lambda r, z: r.inverse_dynamics(z, z, z, np.zeros((84, 1))), r"parameter vector"),
        (lambda r, z: r.friction(z[:, :2], r.pi_urdf), r"qd: expected shape"),
        (lambda r, z: r.fk(z.ravel()), r"q: expected shape .*got \(24,\)"),
        (lambda r, z: r.point_jacobian(z, 0, [0, 0, 0]), r"link must be in 1\.\.7, got 0"),
        (lambda r, z: r.point_jacobian(z, 8, [0, 0, 0]), r"link must be in 1\.\.7, got 8"),
        (lambda r, z: r.params_tuple(np.zeros(14)), r"expected shape \(84,\), got \(14,\)"),
    ],
)
def test_bad_array_input(robot, call, match) -> None:
    from ursafe.errors import InputError

    z = np.zeros((4, 6))
    with pytest.raises(InputError, match=match):
        call(robot, z)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("arg", ["q", "qd", "qdd"])
def test_non_finite_input(robot, bad, arg) -> None:
    from ursafe.errors import InputError

    x = {k: np.zeros((5, 6)) for k in ("q", "qd", "qdd")}
    x[arg][3, 4] = bad
    with pytest.raises(InputError, match=rf"{arg}: non-finite value at sample 3, joint 5"):
        robot.regressor(x["q"], x["qd"], x["qdd"])
    if arg == "q":
        with pytest.raises(InputError, match=r"q: non-finite"):
            robot.mass_matrix(x["q"], robot.pi_urdf)
    if arg == "qd":
        with pytest.raises(InputError, match=r"qd: non-finite"):
            robot.momentum(x["q"], x["qd"], robot.pi_urdf)


def test_input_error_is_a_value_error(robot) -> None:
    """Callers catching ValueError (numpy-style) also catch our InputError."""
    with pytest.raises(ValueError):
        robot.gravity(np.zeros(5), robot.pi_urdf)


def test_empty_batch(robot) -> None:
    z = np.zeros((0, 6))
    assert robot.regressor(z, z, z).shape == (0, 6, 84)
    assert robot.mass_matrix(z, robot.pi_urdf).shape == (0, 6, 6)
    assert robot.observation_matrix(z, z, z).shape == (0, 84)


def test_regressor_into_a_reused_buffer_equals_fresh(robot, rng) -> None:
    """`out=`/`buffer=` reuse gives the same W, also when the buffer held garbage."""
    q, qd, qdd = (rng.uniform(-2, 2, (50, 6)) for _ in range(3))
    fresh = robot.observation_matrix(q, qd, qdd)
    buf = np.full((robot.n_params, robot.n, 50), 7.0)
    np.testing.assert_array_equal(robot.observation_matrix(q, qd, qdd, buffer=buf), fresh)
    with pytest.raises(InputError, match="out: expected"):
        robot.regressor_T(q, qd, qdd, out=np.zeros((84, 6, 49)))


def test_scalar_and_batch_kernels_round_identically(robot, samples) -> None:
    """The scalar flavour replays the batch program's operations in the same order, so
    a streaming observer and the batch replay see bit-identical model terms."""
    q, qd, qdd = (x[:20] for x in samples)
    pi = random_bodies(robot, np.random.default_rng(7))
    P = robot.params_tuple(pi)
    s = robot.scalar
    batch = {
        "mass_matrix": robot.mass_matrix(q, pi),
        "coriolis": robot.coriolis(q, qd, pi),
        "coriolis_transpose": robot.coriolis_transpose(q, qd, pi),
        "gravity": robot.gravity(q, pi),
        "momentum": robot.momentum(q, qd, pi),
    }
    for k in range(q.shape[0]):
        np.testing.assert_array_equal(s.mass_matrix(q[k], P), batch["mass_matrix"][k])
        np.testing.assert_array_equal(s.coriolis(q[k], qd[k], P), batch["coriolis"][k])
        np.testing.assert_array_equal(
            s.coriolis_transpose(q[k], qd[k], P), batch["coriolis_transpose"][k]
        )
        np.testing.assert_array_equal(s.gravity(q[k], P), batch["gravity"][k])
        np.testing.assert_array_equal(s.momentum(q[k], qd[k], P), batch["momentum"][k])
    rows, cols = np.array(robot.gen.REGRESSOR_NONZERO).T
    Y = robot.regressor(q, qd, qdd)
    for k in range(q.shape[0]):
        y1 = robot.gen.regressor_1(q[k], qd[k], qdd[k], np.sign(qd[k]))
        np.testing.assert_array_equal(y1, Y[k][rows, cols])


# --------------------------------------------------------------------------- observer kernels


def pin_with_rotors(pmodel, pi: np.ndarray):
    """:func:`pin_with_params` with the rotor inertia J as Pinocchio's armature."""
    model = pin_with_params(pmodel, pi)
    model.armature = pi.reshape(6, 14)[:, 10].copy()
    return model


@pytest.mark.parametrize("which", ["urdf", "random"])
def test_observer_kernels_match_pinocchio(robot, pmodel, samples, which) -> None:
    """The fused observer kernels (recursions over the links, one generated pass) against
    Pinocchio to 1e-12 relative, batch and scalar: M with the rotor inertia (Pinocchio's
    armature), C^T qd, g, p = M qd and, from observer_coriolis, C qd."""
    q, qd, _ = (x[:80] for x in samples)
    pi = robot.pi_urdf.copy()
    if which == "random":
        pi = random_bodies(robot, np.random.default_rng(13))
    model = pin_with_rotors(pmodel, pi)
    _, M_p, g_p, C_p = pin_terms(model, q, qd, np.zeros_like(q))
    ct_p = np.einsum("nji,nj->ni", C_p, qd)
    K = robot.observer_constants(pi)
    t = robot.observer_terms(q, qd, constants=K)
    assert t.M.shape == (80, 6, 6) and t.p.shape == (80, 6)
    rel_close(t.M, M_p, 1e-12)
    rel_close(t.ct, ct_p, 1e-12)
    rel_close(t.g, g_p, 1e-12)
    rel_close(t.p, np.einsum("nij,nj->ni", M_p, qd), 1e-12)
    np.testing.assert_array_equal(t.friction, robot.friction(qd, pi))
    C = robot.observer_coriolis(q, qd, constants=K)
    rel_close(C, np.einsum("nij,nj->ni", C_p, qd), 1e-12)
    Mi, gi = robot.observer_inertia(q, constants=K)
    rel_close(Mi, M_p, 1e-12)
    rel_close(gi, g_p, 1e-12)
    p, ctg, F = robot.observer_momentum(q, qd, pi, friction_eps=0.05)
    rel_close(p, t.p, 1e-12)
    rel_close(ctg, ct_p - g_p, 1e-12)
    np.testing.assert_array_equal(F, robot.friction(qd, pi, friction_eps=0.05))
    # the scalar flavours: the batch program on floats, so equal to the bit
    n = robot.n
    for k in range(0, 80, 7):
        sg = np.sign(qd[k]).tolist()
        one = robot.scalar.observer_terms(q[k].tolist(), qd[k].tolist(), sg, K)
        flat = np.concatenate([t.M[k].ravel(), t.p[k], t.ct[k], t.g[k], t.friction[k]])
        np.testing.assert_array_equal(one, flat)
        rel_close(np.reshape(one[: n * n], (n, n)), M_p[k], 1e-12)
        rel_close(one[n * n + n : n * n + 2 * n], ct_p[k], 1e-12)
        rel_close(one[n * n + 2 * n : n * n + 3 * n], g_p[k], 1e-12)
        c1 = robot.scalar.observer_coriolis(q[k].tolist(), qd[k].tolist(), K)
        np.testing.assert_array_equal(c1, C[k])
        m1 = robot.scalar.observer_momentum(q[k].tolist(), qd[k].tolist(), sg, K)
        np.testing.assert_array_equal(m1[: 2 * n], np.concatenate([p[k], ctg[k]]))
        i1 = robot.scalar.observer_inertia(q[k].tolist(), K)
        np.testing.assert_array_equal(i1, np.concatenate([Mi[k].ravel(), gi[k]]))
    # one (n,) sample drops the leading axis
    one = robot.observer_terms(q[3], qd[3], pi)
    assert one.M.shape == (6, 6) and one.g.shape == (6,)
    np.testing.assert_array_equal(one.M, t.M[3])


def test_observer_kernels_equal_the_separate_kernels(robot, samples) -> None:
    """The fused terms equal the expanded kernels' (mass_matrix, momentum, ...) to 1e-12
    relative, also chunked (chunks of any size give the same numbers)."""
    import ursafe.model.robot as robot_mod

    q, qd, _ = (x[:50] for x in samples)
    pi = random_bodies(robot, np.random.default_rng(21))
    t = robot.observer_terms(q, qd, pi, friction_eps=0.02)
    rel_close(t.M, robot.mass_matrix(q, pi), 1e-12)
    rel_close(t.p, robot.momentum(q, qd, pi), 1e-12)
    rel_close(t.ct, robot.coriolis_transpose(q, qd, pi), 1e-12)
    rel_close(t.g, robot.gravity(q, pi), 1e-12)
    rel_close(robot.observer_coriolis(q, qd, pi), robot.coriolis(q, qd, pi), 1e-12)
    old = robot_mod.OBSERVER_CHUNK
    try:
        robot_mod.OBSERVER_CHUNK = 7
        again = robot.observer_terms(q, qd, pi, friction_eps=0.02)
    finally:
        robot_mod.OBSERVER_CHUNK = old
    for a, b in zip(again, t, strict=True):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(InputError, match="parameter vector"):
        robot.observer_terms(q, qd)
    with pytest.raises(InputError, match="qd: expected shape"):
        robot.observer_terms(q, qd[:, :5], pi)


def test_robot_dynamics_reads_the_fused_kernels(robot, samples) -> None:
    """RobotDynamics and LogTerms take every term from the observer kernels (M and g from
    observer_inertia, p and C^T qd - g from observer_momentum, C qd from
    observer_coriolis): equal to the separate kernels to 1e-12 relative; the streaming
    *_1 terms are those kernels' scalar flavours, one call per kernel and sample, equal
    to the batch ones to the bit."""
    from ursafe.observers import LogTerms, RobotDynamics

    q, qd, qdd = (x[:40] for x in samples)
    pi = random_bodies(robot, np.random.default_rng(8))
    model = RobotDynamics(robot, pi, friction_eps=0.02)
    tau = robot.inverse_dynamics(q, qd, qdd, pi, friction_eps=0.02)
    M = robot.mass_matrix(q, pi)
    ct, g = robot.coriolis_transpose(q, qd, pi), robot.gravity(q, pi)
    F = robot.friction(qd, pi, friction_eps=0.02)
    u = tau + ct - g - F
    v = robot.coriolis(q, qd, pi) + F + g - tau
    terms = LogTerms(model, q, qd, tau)
    rel_close(terms.M, M, 1e-12)
    rel_close(terms.gravity, g, 1e-12)
    assert "_observer_inertia" in terms._static and "_observer_momentum" not in terms._static
    rel_close(terms.p, robot.momentum(q, qd, pi), 1e-12)
    rel_close(terms.u, u, 1e-12)
    rel_close(terms.v, v, 1e-12)
    np.testing.assert_array_equal(terms.friction, F)
    assert "M" not in terms._static  # no second pass for M
    for name, ref in (("mass_matrix", M), ("gravity", g)):
        rel_close(getattr(model, name)(q), ref, 1e-12)
    for name, ref in (("coriolis_transpose", ct), ("coriolis", v - F - g + tau)):
        rel_close(getattr(model, name)(q, qd), ref, 1e-12)
    full = model.observer_terms(q, qd)
    for name, ref in (("M", M), ("ct", ct), ("g", g), ("friction", F)):
        rel_close(full[name], ref, 1e-12)
    inertia, mom = model.observer_inertia(q), model.observer_momentum(q, qd)
    C = model.coriolis(q, qd)
    for k in range(0, 40, 5):
        np.testing.assert_array_equal(model.mass_matrix_1(q[k]), inertia["M"][k])
        np.testing.assert_array_equal(model.gravity_1(q[k]), inertia["g"][k])
        np.testing.assert_array_equal(model.momentum_1(q[k], qd[k]), mom["p"][k])
        np.testing.assert_array_equal(model.ctg_1(q[k], qd[k]), mom["ctg"][k])
        np.testing.assert_array_equal(model.coriolis_1(q[k], qd[k]), C[k])
        rel_close(model.coriolis_transpose_1(q[k], qd[k]), ct[k], 1e-12)
        rel_close(model.friction_1(qd[k]), F[k], 1e-15)
    # the scalar results are kept per sample: the same q (and qd) is not computed again
    model.mass_matrix_1(q[3])
    kept = model._memo_in
    model.gravity_1(q[3].copy())
    assert model._memo_in is kept
