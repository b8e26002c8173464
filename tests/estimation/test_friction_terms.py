"""Friction terms chosen per joint by held-out runs (ursafe.estimation.friction_terms).

A simulated arm with a known load-dependent Coulomb friction on one joint: the term is
chosen there and its coefficient recovered; the same arm without it: the term is chosen
nowhere. The posture-dependent friction model: file round trip, the model's own
prediction, and every observer's streaming replay equal to its batch replay.
"""

from __future__ import annotations

import numpy as np
import pytest

from ursafe.errors import InputError
from ursafe.estimation.friction_terms import (
    estimate_with_terms,
    friction_terms_mode,
    select_terms,
)
from ursafe.estimation.transition import fixed_choice
from ursafe.model import load_robot
from ursafe.model.friction import FrictionModel, JointFriction, rigid_body_params
from ursafe.processing.filtering import Signals
from ursafe.settings.pipeline import EstimationSection

EPS = 0.01  # the simulated Coulomb transition (tanh width, rad/s)
LOAD_JOINT = 2  # joint 3 (0-based 2): a large gravity torque on the UR10e
FL_TRUE = 0.08


@pytest.fixture(scope="module")
def robot():
    return load_robot()


def _pi_true(robot) -> np.ndarray:
    pi = robot.pi_urdf.copy()
    for j in range(robot.n):  # rotor inertia, fv, fc, f0
        pi[14 * j + 10 : 14 * j + 14] = [0.05, 4.0 - 0.4 * j, 2.5 - 0.3 * j, 0.05]
    return pi


def _runs(robot, fl: float, seed: int, n_runs: int = 3, N: int = 900) -> list[Signals]:
    """Seeded multi-sine runs on the UR10e with torque = Y pi + fl |g_j| tanh(qd_j / eps)
    on joint LOAD_JOINT + white noise; the torque is the 'current' (gains 1)."""
    rng = np.random.default_rng(seed)
    pi = _pi_true(robot)
    out = []
    for _ in range(n_runs):
        t = np.arange(N) * 0.01
        q = np.zeros((N, robot.n))
        qd = np.zeros_like(q)
        qdd = np.zeros_like(q)
        for k in range(3):
            w = 2 * np.pi * rng.uniform(0.1, 0.5, robot.n)
            a = rng.uniform(0.2, 0.6, robot.n) / (k + 1)
            ph = rng.uniform(0, 2 * np.pi, robot.n)
            q += a * np.sin(np.outer(t, w) + ph)
            qd += a * w * np.cos(np.outer(t, w) + ph)
            qdd -= a * w**2 * np.sin(np.outer(t, w) + ph)
        q += rng.uniform(-1.0, 1.0, robot.n)
        tau = robot.inverse_dynamics(q, qd, qdd, pi, EPS)
        g = robot.gravity(q, rigid_body_params(pi, robot.n))
        tau[:, LOAD_JOINT] += fl * np.abs(g[:, LOAD_JOINT]) * np.tanh(qd[:, LOAD_JOINT] / EPS)
        tau += rng.normal(0.0, 0.05, tau.shape)
        out.append(Signals(t, q, qd, qdd, tau, None))
    return out


def _select(robot, sigs):
    base = robot.base(0, 50)
    ch = fixed_choice(robot.n, EPS)
    terms = select_terms(base, sigs, [s.current for s in sigs], ch, terms=("load", "quadratic"))
    return base, ch, terms


def test_load_term_chosen_and_recovered_where_the_truth_has_it(robot) -> None:
    sigs = _runs(robot, FL_TRUE, seed=3)
    _, ch, terms = _select(robot, sigs)
    assert "load" in terms.joints[LOAD_JOINT]
    s = terms.scores[LOAD_JOINT]
    assert s["+load"] < 0.5 * s["transition only"]  # the held-out evidence
    model = estimate_with_terms(robot, sigs, np.ones(robot.n), "ols", ch, terms)
    fl = model.friction_model.joints[LOAD_JOINT].fl
    assert fl == pytest.approx(FL_TRUE, rel=0.1)
    assert model.extra["friction_terms"]["joints"][LOAD_JOINT]["terms"] == list(
        terms.joints[LOAD_JOINT]
    )


def test_load_term_not_chosen_without_it_in_the_truth(robot) -> None:
    sigs = _runs(robot, 0.0, seed=4)
    _, _, terms = _select(robot, sigs)
    assert not any("load" in js for js in terms.joints), terms.joints


def test_single_run_is_held_out_in_pieces(robot) -> None:
    sigs = _runs(robot, FL_TRUE, seed=5, n_runs=1, N=2000)
    _, _, terms = _select(robot, sigs)
    assert "pieces" in terms.source
    assert "load" in terms.joints[LOAD_JOINT]


def test_mode_setting() -> None:
    assert friction_terms_mode(EstimationSection()) == "auto"
    ec = EstimationSection.from_mapping({"friction_terms": "linear"})
    assert friction_terms_mode(ec) == "linear"
    with pytest.raises(
        InputError, match=r"\[estimation\] friction_terms = 'cubic': must be one of"
    ):
        EstimationSection.from_mapping({"friction_terms": "cubic"})


def _posture_model() -> FrictionModel:
    joints = [
        JointFriction(
            fv=3.0,
            fc=2.0,
            f0=0.1,
            fs=0.5,
            vs=0.05,
            eps=0.01,
            delta=2e-3,
            transition="hold" if j % 2 else "smooth",
            fl=0.05 * (j + 1),
            fq=0.3,
            fp=(0.2, -0.1, 0.05, 0.02),
        )
        for j in range(6)
    ]
    return FrictionModel(joints, transition="smooth")


def test_posture_friction_round_trip_and_needs_q() -> None:
    fm = _posture_model()
    back = FrictionModel.from_dict(fm.to_dict())
    assert back.joints[3].fl == fm.joints[3].fl and back.joints[3].fp == fm.joints[3].fp
    assert back.needs_posture
    qd = np.full((4, 6), 0.1)
    with pytest.raises(InputError, match="posture"):
        fm.torque(qd)
    q, g = np.full((4, 6), 0.3), np.full((4, 6), -20.0)
    f = fm.torque(qd, q, g)
    jf = fm.joints[0]
    want = (
        jf.fv * 0.1
        + (jf.fc + jf.fs * np.exp(-((0.1 / jf.vs) ** 2)) + jf.fl * 20.0) * np.tanh(0.1 / jf.eps)
        + jf.fq * 0.01
        + jf.f0
        + 0.2 * np.sin(0.3)
        - 0.1 * np.cos(0.3)
        + 0.05 * np.sin(0.6)
        + 0.02 * np.cos(0.6)
    )
    np.testing.assert_allclose(f[:, 0], want, rtol=1e-12)


def test_prediction_uses_the_models_gravity(robot) -> None:
    from ursafe.estimation.model_file import IdentifiedModel
    from ursafe.model.friction import predict_torque

    pi = _pi_true(robot)
    model = IdentifiedModel(pi=pi, drive_gains=np.ones(6), method="ols")
    model = model.with_friction_model(_posture_model())
    rng = np.random.default_rng(7)
    q = rng.uniform(-1, 1, (30, 6))
    qd = rng.uniform(-0.5, 0.5, (30, 6))
    qdd = rng.uniform(-1, 1, (30, 6))
    t = np.arange(30) * 0.01
    tau = predict_torque(robot, model, t, q, qd, qdd)
    g = robot.gravity(q, rigid_body_params(pi, 6))
    rb = robot.inverse_dynamics(q, qd, qdd, rigid_body_params(pi, 6))
    np.testing.assert_allclose(tau, rb + model.friction_model.series(t, qd, q, g), atol=1e-9)


def _log(n: int, N: int, rng: np.random.Generator):
    dt = rng.choice([0.002, 0.008, 0.01, 0.012], size=N - 1)
    t = 3.0 + np.concatenate([[0.0], np.cumsum(dt)])
    w = np.arange(1, n + 1)
    q = 0.4 * np.sin(np.outer(t, w) * 0.7) + 0.2
    qd = 0.28 * w * np.cos(np.outer(t, w) * 0.7)
    tau = rng.normal(0.0, 2.0, size=(N, n)) + 3.0
    return t, q, qd, tau


def _stream(obs, t, q, qd, tau) -> np.ndarray:
    obs.reset()
    out = np.empty_like(q)
    prev = t[0]
    for k in range(t.size):
        out[k] = obs.step(q[k], qd[k], tau[k], t[k] - prev)
        prev = t[k]
    return out


_PARAMS = {
    "momentum": {"gain": [90, 50, 50, 90, 90, 40]},
    "ndob": {"beta": 30.0, "xi": 20.0, "sigma2": 15.0},
    "sliding": {"S1": [20, 30, 20, 30, 20, 30]},
    "kalman": {},
    "filtered": {"cutoff": 20.0},
    "bandpass": {"low": [1, 2, 2, 1, 1, 2], "high": 60.0},
}


@pytest.mark.parametrize("name", sorted(_PARAMS))
def test_posture_friction_streaming_equals_batch(robot, name) -> None:
    from ursafe.observers import LogTerms, RobotDynamics, make_observer

    fm = _posture_model()
    model = RobotDynamics(robot, robot.pi_urdf, friction_eps=0.02, friction_model=fm)
    assert model.friction_needs_q
    t, q, qd, tau = _log(6, 120, np.random.default_rng(11))
    obs = make_observer(name, model, **_PARAMS[name])
    batch = obs.replay(t, q, qd, tau)
    np.testing.assert_allclose(_stream(obs, t, q, qd, tau), batch, atol=1e-9)
    terms = LogTerms(model, q, qd, tau, t)
    np.testing.assert_allclose(terms.friction, fm.series(t, qd, q, model.gravity(q)), atol=1e-12)
    # the posture terms matter: without them the estimate differs
    plain = FrictionModel.from_dict(fm.to_dict())
    for jf in plain.joints:
        jf.fl, jf.fp = 0.0, ()
    other = make_observer(
        name, RobotDynamics(robot, robot.pi_urdf, 0.02, plain), **_PARAMS[name]
    ).replay(t, q, qd, tau)
    assert np.max(np.abs(other - batch)) > 0.1


def test_drift_columns_with_a_posture_friction(robot) -> None:
    """The detection's drift columns (batch and one sample) evaluate the posture friction."""
    from ursafe.detection.drift.columns import (
        StreamingColumns,
        _friction_constants,
        drift_regressor,
    )
    from ursafe.observers import RobotDynamics

    model = RobotDynamics(robot, robot.pi_urdf, 0.02, _posture_model())
    t, q, qd, _ = _log(6, 20, np.random.default_rng(12))
    phi, _, names = drift_regressor(model, q, qd, payload=False)
    total = model.friction(qd, q=q)
    f0 = _friction_constants(model)[1]
    np.testing.assert_allclose(phi[:, np.arange(6), 2 * np.arange(6)], total - f0, atol=1e-9)
    cols = StreamingColumns(model, False, np.ones(6))
    one, _ = cols.raw(q[3], qd[3])
    np.testing.assert_allclose(one, phi[3], atol=1e-9)
