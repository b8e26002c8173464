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
