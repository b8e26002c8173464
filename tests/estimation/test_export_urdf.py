"""`ursafe export-urdf`: the identified model back into a URDF that Pinocchio loads."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from ursafe.config import CONFIG_DIR, PROJECT_DIR
from ursafe.errors import InputError
from ursafe.estimation.export_urdf import export_urdf, read_drive_extension
from ursafe.estimation.model_file import IdentifiedModel, load_model
from ursafe.model import load_robot
from ursafe.model.urdf import load_urdf

REAL_MODEL = PROJECT_DIR / "docs" / "results-real" / "identify" / "model.json"


def random_consistent(n: int, rng: np.random.Generator) -> np.ndarray:
    """A physically consistent parameter vector with rotor inertia and friction."""
    pi = np.zeros(14 * n)
    for i in range(n):
        m = rng.uniform(0.5, 8.0)
        c = rng.uniform(-0.3, 0.3, 3)
        # inertia of a real mass distribution: I_c = tr(S) 1 - S, S its second moment (PD)
        Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        S = m * Q @ np.diag(rng.uniform(0.001, 0.05, 3)) @ Q.T
        i_c = np.trace(S) * np.eye(3) - S
        i_o = i_c + m * (c @ c * np.eye(3) - np.outer(c, c))
        b = 14 * i
        pi[b : b + 10] = [*i_o[np.triu_indices(3)], *(m * c), m]
        pi[b + 10 : b + 14] = [rng.uniform(0, 1), rng.uniform(0, 20), rng.uniform(0, 15), 0.3]
    return pi


def save_model(path: Path, pi: np.ndarray, method: str = "pc", urdf: str = "ur10e.urdf") -> Path:
    n = pi.size // 14
    IdentifiedModel(
        pi=pi,
        drive_gains=np.linspace(9.0, 10.5, n),
        drive_gains_std=np.full(n, 0.05),
        method=method,
        friction_eps=0.02,
        urdf=urdf,
        robot_type=Path(urdf).stem,
    ).save(path)
    return path


def rigid(pi: np.ndarray) -> np.ndarray:
    out = np.array(pi, dtype=float)
    out.reshape(-1, 14)[:, 10:] = 0.0
    return out


def check_pinocchio_round_trip(urdf_out: Path, robot, pi: np.ndarray, seed: int) -> None:
    """Pinocchio's RNEA on the exported URDF = ursafe's rigid-body prediction, to 1e-9."""
    pin = pytest.importorskip("pinocchio")
    text = urdf_out.read_text().replace('type="continuous"', 'type="revolute"')
    pm = pin.buildModelFromXML(text)
    assert [pm.names[i] for i in range(1, pm.njoints)] == robot.chain.joint_names
    data = pm.createData()
    rng = np.random.default_rng(seed)
    N = 50
    q = rng.uniform(-np.pi, np.pi, (N, robot.n))
    qd = rng.uniform(-2, 2, (N, robot.n))
    qdd = rng.uniform(-5, 5, (N, robot.n))
    tau_p = np.array([pin.rnea(pm, data, q[k], qd[k], qdd[k]) for k in range(N)])
    tau = robot.inverse_dynamics(q, qd, qdd, rigid(pi))
    err = np.abs(tau - tau_p).max() / np.abs(tau_p).max()
    assert err <= 1e-9, f"relative error {err:.2e}"


def test_round_trip_through_pinocchio(tmp_path: Path) -> None:
    robot = load_robot()
    pi = random_consistent(6, np.random.default_rng(5))
    mp = save_model(tmp_path / "model.json", pi)
    res = export_urdf(mp, tmp_path / "robot.urdf")
    check_pinocchio_round_trip(res.output, robot, pi, seed=1)
    # ursafe reads back the same inertial parameters, frames and joints of the source URDF
    back, src = load_urdf(res.output), load_urdf(CONFIG_DIR / "ur10e.urdf")
    for i in range(6):
        np.testing.assert_allclose(back.inertials[i].params(), pi[14 * i : 14 * i + 10], atol=1e-12)
        np.testing.assert_array_equal(back.joints[i].R, src.joints[i].R)
        np.testing.assert_array_equal(back.joints[i].p, src.joints[i].p)
        assert back.joints[i].effort == src.joints[i].effort
    np.testing.assert_array_equal(back.tool_R, src.tool_R)
    assert back.tool_name == "tool0"
    # friction in <dynamics>, the rest in the extension
    root = ET.parse(res.output).getroot()
    dyn = {j.get("name"): j.find("dynamics") for j in root.findall("joint")}
    drives = read_drive_extension(res.output)
    for i, j in enumerate(robot.chain.joint_names):
        assert float(dyn[j].get("damping")) == pi[14 * i + 11]
        assert float(dyn[j].get("friction")) == pi[14 * i + 12]
        assert drives[j]["rotor_inertia"] == pi[14 * i + 10]
        assert drives[j]["friction_offset"] == pi[14 * i + 13]
        assert drives[j]["drive_gain"] == pytest.approx(np.linspace(9.0, 10.5, 6)[i], abs=0)
        assert drives[j]["friction_eps"] == 0.02 and drives[j]["drive_gain_std"] == 0.05


def test_real_data_model_exports_and_loads(tmp_path: Path) -> None:
    """The model identified from the real UR10e logs (committed results) round-trips."""
    if not REAL_MODEL.is_file():
        pytest.skip(f"{REAL_MODEL} not found")
    model = load_model(REAL_MODEL)
    assert model.method == "pc"
    out = tmp_path / "ur10e-identified.urdf"
    export_urdf(REAL_MODEL, out)
    check_pinocchio_round_trip(out, load_robot(), model.pi, seed=2)


def test_another_arm_exports_into_its_own_urdf(tmp_path: Path) -> None:
    robot = load_robot("ur5e")
    pi = random_consistent(6, np.random.default_rng(8))
    mp = save_model(tmp_path / "model.json", pi, urdf="ur5e.urdf")
    out = export_urdf(mp, tmp_path / "ur5e-identified.urdf").output
    assert ET.parse(out).getroot().get("name") == "ur5e"
    check_pinocchio_round_trip(out, robot, pi, seed=3)


def test_fixed_link_inertia_is_moved_into_the_estimate(tmp_path: Path) -> None:
    """A URDF with mass on a fixed tool link: its inertial goes (the estimate holds it)."""
    text = (
        (CONFIG_DIR / "ur10e.urdf")
        .read_text()
        .replace(
            '<link name="tool0"/>',
            '<link name="tool0"><inertial><origin xyz="0 0 0.05"/><mass value="1.2"/>'
            '<inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/>'
            "</inertial></link>",
        )
    )
    src = tmp_path / "ur10e-tool.urdf"
    src.write_text(text)
    pi = random_consistent(6, np.random.default_rng(9))
    mp = save_model(tmp_path / "model.json", pi, urdf=str(src))
    res = export_urdf(mp, tmp_path / "out.urdf")
    assert res.removed_inertials == ["tool0"]
    back = load_urdf(res.output)
    np.testing.assert_allclose(back.inertials[5].params(), pi[70:80], atol=1e-12)


def test_ols_model_is_refused_with_the_reason(tmp_path: Path) -> None:
    pi = random_consistent(6, np.random.default_rng(5))
    mp = save_model(tmp_path / "model-ols.json", pi, method="ols")
    out = tmp_path / "robot.urdf"
    with pytest.raises(InputError, match=r"OLS estimate is not physically consistent"):
        export_urdf(mp, out)
    assert not out.exists()


def test_inconsistent_parameters_are_refused_naming_the_link(tmp_path: Path) -> None:
    pi = random_consistent(6, np.random.default_rng(5))
    pi[14 * 2 + 9] = -0.5  # link 3: negative mass
    pi[14 * 4 + 0] = -1.0  # link 5: Ixx < 0 -> Eq. (8) indefinite
    mp = save_model(tmp_path / "model.json", pi)
    # the model reader refuses a "pc" file that is not consistent, naming every link
    with pytest.raises(InputError, match=r"physically consistent.*link 3 has .*; link 5 has "):
        export_urdf(mp, tmp_path / "robot.urdf")


def test_output_equal_to_an_input_is_refused(tmp_path: Path) -> None:
    src = tmp_path / "ur10e.urdf"
    src.write_text((CONFIG_DIR / "ur10e.urdf").read_text())
    mp = save_model(
        tmp_path / "model.json", random_consistent(6, np.random.default_rng(1)), urdf=str(src)
    )
    before = src.read_text()
    for target in (src, mp):
        with pytest.raises(InputError, match="would overwrite the input"):
            export_urdf(mp, target)
    assert src.read_text() == before


def test_cli(tmp_path: Path) -> None:
    import json

    from ursafe.cli.main import main

    pi = random_consistent(6, np.random.default_rng(4))
    mp = save_model(tmp_path / "model.json", pi)
    out = tmp_path / "robot.urdf"
    r = CliRunner().invoke(main, ["export-urdf", str(mp), "-o", str(out), "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert d["output"] == str(out) and len(d["links"]) == 6
    assert d["links"][1]["mass"] == pi[14 + 9]
    bad = save_model(tmp_path / "ols.json", pi, method="ols")
    r = CliRunner().invoke(main, ["export-urdf", str(bad), "-o", str(tmp_path / "x.urdf")])
    assert r.exit_code == 4
    lines = r.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "ols.json" in lines[0]


def _crba(pm, q: np.ndarray) -> np.ndarray:
    pin = pytest.importorskip("pinocchio")
    M = np.array(pin.crba(pm, pm.createData(), q))
    return np.triu(M) + np.triu(M, 1).T  # crba fills the upper triangle


def check_pinocchio_mass_matrix(urdf_out: Path, robot, pi: np.ndarray, seed: int) -> None:
    """load_pinocchio's M(q) = ursafe's (rotor inertia included) to 1e-9; the plain URDF
    reader's M(q) differs by exactly the rotor inertias on the diagonal."""
    pin = pytest.importorskip("pinocchio")
    from ursafe.estimation.export_urdf import load_pinocchio

    pm = load_pinocchio(urdf_out)
    plain = pin.buildModelFromXML(urdf_out.read_text().replace('"continuous"', '"revolute"'))
    J = pi.reshape(-1, 14)[:, 10]
    assert np.all(J > 0)
    np.testing.assert_array_equal(np.asarray(pm.armature), J)
    np.testing.assert_array_equal(np.asarray(plain.armature), np.zeros(robot.n))
    rng = np.random.default_rng(seed)
    for q in rng.uniform(-np.pi, np.pi, (20, robot.n)):
        M_ursafe = robot.mass_matrix(q[None], pi)[0]
        M = _crba(pm, q)
        assert np.abs(M - M_ursafe).max() <= 1e-9 * max(1.0, np.abs(M_ursafe).max())
        np.testing.assert_allclose(M_ursafe - _crba(plain, q), np.diag(J), atol=1e-9, rtol=0)
    # the torques too: rnea with the armature = ursafe's without friction
    no_friction = np.array(pi, dtype=float)
    no_friction.reshape(-1, 14)[:, 11:] = 0.0
    q, qd, qdd = (rng.uniform(-2, 2, (10, robot.n)) for _ in range(3))
    data = pm.createData()
    tau_p = np.array([pin.rnea(pm, data, q[k], qd[k], qdd[k]) for k in range(10)])
    tau = robot.inverse_dynamics(q, qd, qdd, no_friction)
    assert np.abs(tau - tau_p).max() <= 1e-9 * np.abs(tau).max()


def test_rotor_inertia_is_where_consumers_read_it(tmp_path: Path) -> None:
    """Per joint a <transmission> whose actuator has Drake's rotor-inertia tags (gear
    ratio 1: J is already the joint's), and Pinocchio built with load_pinocchio has it."""
    from ursafe.estimation.export_urdf import DRAKE_NS, reflected_rotor_inertia

    robot = load_robot()
    pi = random_consistent(6, np.random.default_rng(11))
    res = export_urdf(save_model(tmp_path / "model.json", pi), tmp_path / "robot.urdf")
    root = ET.parse(res.output).getroot()
    trans = {tr.find("joint").get("name"): tr for tr in root.findall("transmission")}
    assert list(trans) == robot.chain.joint_names
    for i, name in enumerate(robot.chain.joint_names):
        tr = trans[name]
        assert tr.findtext("type") == "transmission_interface/SimpleTransmission"
        (act,) = tr.findall("actuator")
        assert float(act.find(f"{{{DRAKE_NS}}}rotor_inertia").get("value")) == pi[14 * i + 10]
        assert float(act.find(f"{{{DRAKE_NS}}}gear_ratio").get("value")) == 1.0
    assert 'xmlns:drake="http://drake.mit.edu"' in res.output.read_text()
    assert reflected_rotor_inertia(res.output) == {
        name: pi[14 * i + 10] for i, name in enumerate(robot.chain.joint_names)
    }
    check_pinocchio_mass_matrix(res.output, robot, pi, seed=12)
    # exporting again into the exported file's frames replaces its transmissions
    again = export_urdf(save_model(tmp_path / "m2.json", pi, urdf=str(res.output)),
                        tmp_path / "again.urdf")  # fmt: skip
    assert len(ET.parse(again.output).getroot().findall("transmission")) == 6


def test_gear_ratio_scales_the_reflected_inertia_and_a_plain_urdf_is_refused(
    tmp_path: Path,
) -> None:
    from ursafe.estimation.export_urdf import load_pinocchio, reflected_rotor_inertia

    pi = random_consistent(6, np.random.default_rng(13))
    res = export_urdf(save_model(tmp_path / "model.json", pi), tmp_path / "robot.urdf")
    text = res.output.read_text().replace('<drake:gear_ratio value="1.0" />',
                                          '<drake:gear_ratio value="2.0" />', 1)  # fmt: skip
    geared = tmp_path / "geared.urdf"
    geared.write_text(text)
    assert reflected_rotor_inertia(geared)["shoulder_pan_joint"] == 4 * pi[10]
    pytest.importorskip("pinocchio")
    with pytest.raises(InputError, match=r"no rotor inertia for joint\(s\) shoulder_pan_joint"):
        load_pinocchio(CONFIG_DIR / "ur10e.urdf")


def test_real_data_model_mass_matrix_through_pinocchio(tmp_path: Path) -> None:
    """The real UR10e model's wrists: the plain reader's diagonal misses J, the loader's not."""
    if not REAL_MODEL.is_file():
        pytest.skip(f"{REAL_MODEL} not found")
    model = load_model(REAL_MODEL)
    out = export_urdf(REAL_MODEL, tmp_path / "ur10e-identified.urdf").output
    check_pinocchio_mass_matrix(out, load_robot(), model.pi, seed=14)
