"""The simulated UR10e experiment: consistency with the truth model, tracking,
collision ground truth, sensors, determinism and the CLI."""

from __future__ import annotations

import importlib
import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from ursafe.cli.main import main
from ursafe.config import load_config
from ursafe.errors import InputError
from ursafe.experiment.collisions import (
    Collision,
    collision_labels,
    make_collision,
    parse_collision,
)
from ursafe.experiment.log import read_log, write_log
from ursafe.experiment.simulate import SimulationSettings, simulate, truth_params
from ursafe.model import load_robot, payload_params
from ursafe.settings import Settings
from ursafe.settings.pipeline import SimulationSection

Q0 = np.array([0.0, -1.5708, 0.3, -1.5708, 0.2, 0.0])
AMP = np.array([0.8, 0.5, 0.6, 0.8, 0.9, 1.0])
W = np.array([1.0, 1.4, 1.8, 2.2, 2.6, 3.0])


def reference(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Smooth motion starting at rest: q = q0 + A (1 - cos w t) / 2."""
    t = np.asarray(t, dtype=float)[:, None]
    q = Q0 + 0.5 * AMP * (1 - np.cos(W * t))
    qd = 0.5 * AMP * W * np.sin(W * t)
    qdd = 0.5 * AMP * W**2 * np.cos(W * t)
    return q, qd, qdd


@pytest.fixture(scope="module")
def robot():
    return load_robot()


HARD = "hard:t=0.8,link=4,force=80,dir=1,0,0"
SOFT = "soft:t=1.2,link=6,force=40,duration=0.9,dir=0,1,-1,point=0,0,0.1"


@pytest.fixture(scope="module")
def clean_run(robot):
    """Noise-free 2.5 s run with a payload and two collisions."""
    settings = SimulationSettings(noise_free=True)
    cols = [parse_collision(HARD), parse_collision(SOFT)]
    log = simulate(reference, 2.5, settings, payload_mass=2.805, collisions=cols, robot=robot)
    return log, settings, cols


def test_default_settings_match_config() -> None:
    section = Settings.from_config(load_config()).simulation
    assert SimulationSettings.from_config(section) == SimulationSettings()


def test_truth_params(robot) -> None:
    s = SimulationSettings()
    pi = truth_params(robot, s, payload_mass=2.0).reshape(6, 14)
    np.testing.assert_array_equal(pi[:, 10], s.rotor_inertia)
    np.testing.assert_array_equal(pi[:, 11:14].T, [s.viscous, s.coulomb, s.offset])
    np.testing.assert_array_equal(pi[:5, :10], robot.pi_urdf.reshape(6, 14)[:5, :10])
    inertia = 0.4 * 2.0 * s.payload_radius**2 * np.eye(3)
    extra = payload_params(2.0, np.array(s.payload_com), inertia)  # tool0 ~ wrist_3 frame
    np.testing.assert_allclose(
        pi[5, :10], robot.pi_urdf.reshape(6, 14)[5, :10] + extra, rtol=1e-12, atol=1e-15
    )


def test_current_is_truth_inverse_dynamics(clean_run, robot) -> None:
    """Noise-free: K x current = truth inverse dynamics (Eq. 1) on the logged motion."""
    log, s, _ = clean_run
    pi_truth = np.array(json.loads(log.attrs["simulation"])["pi_truth"])
    np.testing.assert_array_equal(pi_truth, truth_params(robot, s, 2.805))
    tau_id = robot.inverse_dynamics(
        log.q, log.qd, log.extras["qdd_true"], pi_truth, friction_eps=s.friction_eps
    )
    K = np.asarray(s.drive_gains)
    lhs = K * log.current + log.tau_ext  # tau + tau_ext = M qdd + C qd + g + F
    scale = np.abs(tau_id).max()
    assert scale > 50
    np.testing.assert_allclose(lhs, tau_id, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(log.current_target * K, log.torque_target, rtol=1e-12)
    # the controller's target: the manufacturer's (truth) model along the reference
    tau_target = robot.inverse_dynamics(
        log.extras["q_ref"],
        log.extras["qd_ref"],
        log.extras["qdd_ref"],
        pi_truth,
        friction_eps=s.friction_eps,
    )
    np.testing.assert_allclose(log.torque_target, tau_target, rtol=0, atol=1e-9 * scale)


def test_logged_motion_follows_the_dynamics(robot) -> None:
    """Finite differences of the logged velocity reproduce qdd_true (integrator check)."""
    s = SimulationSettings(noise_free=True, log_rate=1000.0)
    log = simulate(reference, 1.5, s, robot=robot)
    qdd = log.extras["qdd_true"]
    fd = np.diff(log.qd, axis=0) / np.diff(log.t)[:, None]
    mid = 0.5 * (qdd[1:] + qdd[:-1])
    err = np.abs(fd - mid)
    # away from the stiff velocity reversals of the smooth Coulomb term
    moving = (np.abs(log.qd[1:]) > 0.05) & (np.abs(log.qd[:-1]) > 0.05)
    assert np.median(err[moving]) < 2e-3 * np.abs(qdd).max()
    np.testing.assert_allclose(np.diff(log.q, axis=0), 1e-3 * log.qd[1:], atol=1e-12)


def test_tracking_error_small(clean_run) -> None:
    log, _, _ = clean_run
    quiet = log.collision == 0
    err = log.extras["q_ref"] - log.q
    assert np.abs(err[0]).max() == 0.0  # starts on the reference
    assert np.abs(err[quiet]).max() < 0.01  # rad
    assert np.sqrt(np.mean(err[quiet] ** 2)) < 2e-3
    np.testing.assert_array_equal(log.extras["q_ref"], reference(log.t)[0])


def test_labels_match_injected_windows(clean_run) -> None:
    log, _, cols = clean_run
    t = log.t
    expected = np.zeros(len(t), dtype=np.uint8)
    for c in cols:
        expected[(t > c.t) & (t < c.t + c.duration)] = 1
    np.testing.assert_array_equal(log.collision, expected)
    assert log.collision.dtype == np.uint8
    hard, soft = cols
    assert 13 <= int(((t > hard.t) & (t < hard.t_end)).sum()) <= 15  # 30 ms at 500 Hz
    assert np.all(log.tau_ext[expected == 0] == 0)
    assert np.all(np.abs(log.tau_ext[expected == 1]).max(axis=1) > 0)


def test_tau_ext_is_jacobian_transpose_force(clean_run, robot) -> None:
    log, _, cols = clean_run
    hard, soft = cols
    expected = np.zeros_like(log.tau_ext)
    for c in cols:
        for k in np.flatnonzero((log.t > c.t) & (log.t < c.t_end)):
            J = robot.point_jacobian(log.q[k], c.link, np.array(c.point))
            tau = log.t[k] - c.t
            if c.kind == "hard":
                mag = c.force * np.sin(np.pi * tau / c.duration)
            else:
                r = c.rise
                mag = c.force * min(
                    0.5 * (1 - np.cos(np.pi * min(tau, r) / r)),
                    0.5 * (1 - np.cos(np.pi * min(c.duration - tau, r) / r)),
                )
            expected[k] += J.T @ (mag * np.asarray(c.direction))
    np.testing.assert_allclose(log.tau_ext, expected, rtol=0, atol=1e-10)
    # the soft push holds its full force in the middle; the hard pulse peaks at 80 N
    assert np.isclose(soft.profile(soft.t + soft.duration / 2), 40.0)
    assert np.isclose(hard.profile(hard.t + hard.duration / 2), 80.0)
    np.testing.assert_allclose(np.linalg.norm(soft.direction), 1.0)


def test_collision_moves_the_robot_away(clean_run, robot) -> None:
    """The force is felt: the tracking error grows during the soft push."""
    log, _, cols = clean_run
    err = np.abs(log.extras["q_ref"] - log.q).max(axis=1)
    soft = cols[1]
    during = (log.t > soft.t + 0.2) & (log.t < soft.t_end - 0.2)
    before = (log.t > 0.2) & (log.t < cols[0].t)
    assert err[during].max() > 2 * err[before].max()


def test_sensors_noise_quantisation_and_determinism(robot) -> None:
    s = SimulationSettings(seed=7)
    a = simulate(reference, 0.6, s, robot=robot)
    b = simulate(reference, 0.6, s, robot=robot)
    c = simulate(reference, 0.6, s.replace(seed=8), robot=robot)
    for name, value in a.datasets().items():
        np.testing.assert_array_equal(value, b.datasets()[name], err_msg=name)
    assert a.attrs == b.attrs
    assert not np.array_equal(a.current, c.current)
    res = 2 * np.pi / 2**s.encoder_bits
    np.testing.assert_allclose(a.q / res, np.round(a.q / res), atol=1e-6)
    clean = simulate(reference, 0.6, s.replace(noise_free=True), robot=robot)
    noise = a.current - clean.current
    std = noise.std(axis=0)
    assert np.all(std > 0.6 * np.asarray(s.current_noise))
    assert np.all(std < 1.4 * np.asarray(s.current_noise))
    assert np.all(np.abs(a.q - a.extras["q_ref"]).max(axis=0) < 0.02)
    assert np.allclose(np.diff(a.t), 0.002)


def test_rate_and_jitter(robot) -> None:
    s = SimulationSettings(log_rate=100.0, jitter_step=0.002, jitter_probability=0.5, seed=1)
    log = simulate(reference, 2.0, s, robot=robot)
    dt = np.diff(log.t)
    assert np.all(dt > 0)
    assert np.isclose(np.median(dt), 0.01)
    steps = np.unique(np.round(dt / 0.002).astype(int))
    assert set(steps) <= {3, 4, 5, 6, 7} and len(steps) >= 3
    assert 195 <= log.n_samples <= 201
    plain = simulate(reference, 1.0, SimulationSettings(log_rate=250.0), robot=robot)
    np.testing.assert_allclose(np.diff(plain.t), 0.004)
    assert plain.n_samples == 251


def test_rk4_agrees_with_semi_implicit(robot) -> None:
    base = SimulationSettings(noise_free=True)
    cols = [parse_collision("hard:t=0.5,link=3,force=60,dir=0,1,0")]
    a = simulate(reference, 1.0, base, collisions=cols, robot=robot)
    b = simulate(reference, 1.0, base.replace(integrator="rk4"), collisions=cols, robot=robot)
    assert np.abs(a.q - b.q).max() < 2e-4
    assert np.abs(a.current - b.current).max() < 0.05 * np.abs(a.current).max()


def test_simulated_log_round_trip(clean_run, tmp_path: Path) -> None:
    log, _, _ = clean_run
    path = tmp_path / "sim.h5"
    write_log(path, log)
    back = read_log(path)
    for name, value in log.datasets().items():
        np.testing.assert_array_equal(value, back.datasets()[name], err_msg=name)
    meta = json.loads(back.attrs["simulation"])
    assert meta["collision_specs"][0].startswith("hard:t=0.8,link=4,force=80")
    assert back.payload_mass == 2.805


# --------------------------------------------------------------------------- specs


def test_parse_collision_specs() -> None:
    c = parse_collision("hard:t=12.0,link=4,force=80")
    assert (c.kind, c.t, c.link, c.force, c.duration) == ("hard", 12.0, 4, 80.0, 0.03)
    assert c.direction == (0.0, 0.0, -1.0) and c.point == (0.0, 0.0, 0.0)
    s = parse_collision(" soft:t=20, link=6, force=40, duration=1.5, dir=3,0,-4, rise=0.4 ")
    assert s.direction == pytest.approx((0.6, 0.0, -0.8)) and s.rise == 0.4
    d = parse_collision("soft:t=1")
    assert d.force == 40.0 and d.duration == 1.5 and d.rise == pytest.approx(0.5)
    for x in (c, s, d):
        assert parse_collision(x.spec()) == x
    assert isinstance(make_collision("hard", 1.0), Collision)
    np.testing.assert_array_equal(collision_labels([c], np.array([12.0, 12.01, 12.03])), [0, 1, 0])


@pytest.mark.parametrize(
    "spec, message",
    [
        ("bump:t=1", "expected 'hard:...' or 'soft:...'"),
        ("hard", "expected 'hard:...'"),
        ("hard:link=3", "missing the start time"),
        ("hard:t=1,lnk=3", "unknown key 'lnk'"),
        ("hard:t=1,link=9", "link must be 1..6"),
        ("hard:t=1,link=x", "not an integer"),
        ("hard:t=1,force=-5", "force must be > 0"),
        ("hard:t=1,force=abc", "not a number"),
        ("hard:t=1,dir=0,0", "dir needs 3"),
        ("hard:t=1,dir=0,0,0", "non-zero"),
        ("hard:t=1,t=2", "given twice"),
        ("hard:t=1,rise=0.1", "soft collisions only"),
        ("soft:t=1,duration=1,rise=0.8", "rise must be"),
        ("soft:t=-1", "t must be"),
        ("hard:t=1,stray", "cannot parse 'stray'"),
    ],
)
def test_bad_collision_specs(spec: str, message: str) -> None:
    with pytest.raises(InputError, match=message) as exc:
        parse_collision(spec)
    assert spec.strip() in str(exc.value) or "collision" in str(exc.value)


def test_bad_settings_and_inputs(robot) -> None:
    with pytest.raises(InputError, match="unknown key"):
        SimulationSettings.from_config(SimulationSection(), drive_gain=[1] * 6)
    with pytest.raises(InputError, match="kp: expected 6"):
        SimulationSettings(kp=(1.0, 2.0))
    with pytest.raises(InputError, match="integration_rate"):
        SimulationSettings(integration_rate=500.0)
    with pytest.raises(InputError, match="integrator"):
        SimulationSettings(integrator="euler")
    with pytest.raises(InputError, match="jitter_step"):
        SimulationSettings(log_rate=100.0, jitter_step=0.006)
    with pytest.raises(InputError, match="duration"):
        simulate(reference, 0.0, robot=robot)
    with pytest.raises(InputError, match="after the end of the run"):
        simulate(reference, 1.0, collisions=[parse_collision("hard:t=2")], robot=robot)
    with pytest.raises(InputError, match="reference q: expected shape"):
        simulate(lambda t: (np.zeros((len(t), 5)),) * 3, 0.1, robot=robot)
    with pytest.raises(InputError, match="payload"):
        simulate(reference, 0.1, payload_mass=-1.0, robot=robot)


# --------------------------------------------------------------------------- CLI


@pytest.fixture
def trajectory_file(tmp_path: Path) -> Path:
    fileformat = importlib.import_module("ursafe.trajectory.fileformat")
    from ursafe.trajectory.fourier import Trajectory

    rng = np.random.default_rng(0)
    a = 0.05 * rng.standard_normal((6, 3))
    b = 0.05 * rng.standard_normal((6, 3))
    traj = Trajectory(a, b, Q0, 10.0)
    path = tmp_path / "traj.json"
    fileformat.save_trajectory(path, traj)
    return path


def test_cli_simulate(trajectory_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "run.h5"
    args = ["simulate", str(trajectory_file), "-o", str(out), "--duration", "1.0"]
    args += ["--rate", "250", "--seed", "3", "--payload-mass", "1.5"]
    args += ["--collision", "hard:t=0.5,link=3,force=50", "--collision", "soft:t=0.2,duration=0.6"]
    res = CliRunner().invoke(main, args)
    assert res.exit_code == 0, res.output
    assert "2 collision(s)" in res.output
    log = read_log(out)
    assert log.n_samples == 251 and log.payload_mass == 1.5
    assert log.collision.sum() > 0
    assert json.loads(log.attrs["simulation"])["settings"]["seed"] == 3


def test_cli_simulate_errors(trajectory_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "run.h5"
    for extra in (["--collision", "hard:t=1,link=12"], ["--rate", "5000"]):
        res = CliRunner().invoke(main, ["simulate", str(trajectory_file), "-o", str(out), *extra])
        assert res.exit_code == 4, res.output
        assert res.output.startswith("error: ") and res.output.count("\n") == 1
        assert "Traceback" not in res.output
    res = CliRunner().invoke(main, ["simulate", str(tmp_path / "none.json"), "-o", str(out)])
    assert res.exit_code == 4 and "not found" in res.output
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[simulation]\nkp = [1, 2]\n")
    res = CliRunner().invoke(
        main, ["simulate", str(trajectory_file), "-o", str(out), "-c", str(cfg)]
    )
    assert res.exit_code == 4 and "kp" in res.output
    assert not out.exists()
