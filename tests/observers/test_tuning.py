"""Observer tuning (paper §3.3.1, §3.3.2): Kalman covariances from single-joint logs and
the NDOB gain by the LMI of Eq. (20)."""

from __future__ import annotations

import importlib
import json
import math
import tomllib

import numpy as np
import pytest
from click.testing import CliRunner

from ursafe.errors import ExcitationError, InputError, SolverError
from ursafe.experiment.log import Log
from ursafe.observers import Pendulum1DoF, TwoLinkPlanar, make_observer, observer_defaults
from ursafe.observers.ndob import ndob_replay
from ursafe.observers.ndob_gain import eq20_min_eigenvalue, ndob_gain, ndob_lmi_gain
from ursafe.observers.tuning.kalman import tune_kalman
from ursafe.observers.tuning.segments import (
    KalmanTuningSettings,
    constant_velocity_segments,
    moving_joint,
)
from ursafe.observers.tuning.toml import kalman_toml

# ------------------------------------------------------------------------------------------
# synthetic single-joint logs with known noise
# ------------------------------------------------------------------------------------------


def _velocity_profile(t: np.ndarray, v: float, cruise: float, blend: float) -> tuple:
    """Back-and-forth motion: cosine-blended velocity steps 0 -> +v -> -v -> +v ...,
    cruising ``cruise`` s at +-v. Returns (q - q0, qd, qdd) in closed form."""
    qd = np.zeros_like(t)
    qdd = np.zeros_like(t)
    # the first blend goes 0 -> v, the later ones +-v -> -+v
    edges = [(0.5, 0.0, v)]
    t0, level = 0.5 + blend + cruise, v
    while t0 < t[-1]:
        edges.append((t0, level, -level))
        t0, level = t0 + blend + cruise, -level
    for start, a, b in edges:
        s = np.clip((t - start) / blend, 0.0, 1.0)
        inside = (t >= start) & (t <= start + blend)
        qd += np.where(t >= start, (b - a) * 0.5 * (1 - np.cos(np.pi * s)), 0.0)
        qdd += np.where(inside, (b - a) * 0.5 * np.pi / blend * np.sin(np.pi * s), 0.0)
    dt = np.diff(t)
    q = np.concatenate([[0.0], np.cumsum(0.5 * (qd[1:] + qd[:-1]) * dt)])
    return q, qd, qdd


def synthetic_log(model, K, joint, *, tau_um_std, qd_std, seed, duration=40.0, v=0.6, q0=None):
    """A single-joint log of ``model``: joint ``joint`` moves, the others hold still.

    Torque = rigid-body model + white tau_um of std ``tau_um_std`` (all joints); measured
    velocity = true + white noise of std ``qd_std``; current = torque / K. Time stamps
    jitter in 2 ms steps around 10 ms like the real UR logs.
    """
    rng = np.random.default_rng(seed)
    n = model.n
    dt = rng.choice([0.008, 0.010, 0.010, 0.010, 0.012], size=int(duration / 0.01))
    t = 100.0 + np.concatenate([[0.0], np.cumsum(dt)])
    q = np.tile(np.linspace(0.3, -0.4, n) if q0 is None else np.asarray(q0), (t.size, 1))
    qd = np.zeros((t.size, n))
    qdd = np.zeros((t.size, n))
    dq, qd[:, joint], qdd[:, joint] = _velocity_profile(t - t[0], v, cruise=2.0, blend=0.8)
    q[:, joint] += dq
    tau = (
        np.einsum("kij,kj->ki", model.mass_matrix(q), qdd)
        + model.coriolis(q, qd)
        + model.friction(qd)
        + model.gravity(q)
    )
    tau = tau + rng.standard_normal(tau.shape) * np.asarray(tau_um_std)
    qd_meas = qd + rng.standard_normal(qd.shape) * np.asarray(qd_std)
    return Log(t=t, q=q, qd=qd_meas, current=tau / np.asarray(K), source=f"synthetic joint {joint}")


TAU_UM = np.array([0.8, 0.3])
QD_STD = np.array([0.002, 0.004])
K2 = np.array([10.0, 8.0])


@pytest.fixture(scope="module")
def two_link_logs():
    model = TwoLinkPlanar()
    logs = [
        synthetic_log(model, K2, j, tau_um_std=TAU_UM, qd_std=QD_STD, seed=10 + j) for j in range(2)
    ]
    return model, logs


# ------------------------------------------------------------------------------------------
# Kalman tuning
# ------------------------------------------------------------------------------------------


def test_kalman_tuning_recovers_known_noise(two_link_logs):
    model, logs = two_link_logs
    res = tune_kalman(model, K2, logs)
    # unmodelled torque variance within 10 %, velocity noise variance within 15 %
    np.testing.assert_allclose(res.tau_um_var, TAU_UM**2, rtol=0.10)
    np.testing.assert_allclose(res.R_qd, QD_STD**2, rtol=0.15)
    assert res.tau_um_source == ["logs", "logs"]
    assert res.R_qd_source == ["segments", "segments"]
    # one cruise per 2.8 s of back-and-forth motion, only for the moving joint
    assert np.all(res.R_qd_segments >= 8)
    assert all(s.n >= 50 for s in res.segments)
    assert [d.joint for d in res.logs] == [0, 1]
    assert res.dt == pytest.approx(0.01)
    np.testing.assert_allclose(res.Q_p, res.tau_um_var * res.dt)
    # R_p = M R_qd M^T (the observer forms it): its median diagonal is reported
    M = model.mass_matrix(np.asarray(logs[0].q))
    rp = np.einsum("kij,j,kij->ki", M, res.R_qd, M)
    assert res.R_p_median[0] == pytest.approx(np.median(rp[:, 0]), rel=0.3)
    assert np.all(res.tau_um_samples > 3000)


def test_kalman_tuning_filtered_current_and_pooling(two_link_logs):
    model, logs = two_link_logs
    extra = synthetic_log(model, K2, 0, tau_um_std=TAU_UM, qd_std=QD_STD, seed=99)
    res = tune_kalman(model, K2, [*logs, extra])
    assert res.tau_um_samples[0] > 1.8 * res.tau_um_samples[1]  # two logs pooled
    assert any("pooled" in note for note in res.notes)
    np.testing.assert_allclose(res.tau_um_var, TAU_UM**2, rtol=0.10)
    # the filtered current removes most of the white tau_um: a much smaller variance
    filt = tune_kalman(model, K2, logs, settings=KalmanTuningSettings(current="filtered"))
    assert np.all(filt.tau_um_var < 0.6 * TAU_UM**2)


def test_kalman_toml_round_trip(two_link_logs, tmp_path):
    from ursafe.config import load_config
    from ursafe.io import write_text

    model, logs = two_link_logs
    res = tune_kalman(model, K2, logs)
    text = kalman_toml(res, model="model.json")
    doc = tomllib.loads(text)
    np.testing.assert_allclose(doc["observers"]["kalman"]["Q_p"], res.Q_p, rtol=1e-5)
    np.testing.assert_allclose(doc["observers"]["kalman"]["R_qd"], res.R_qd, rtol=1e-5)
    assert "Q_tau" not in doc["observers"]["kalman"]
    assert "one parameter left" in text
    path = tmp_path / "kalman.toml"
    write_text(path, kalman_toml(res, q_tau=500.0))
    cfg = load_config(path)  # a -c config: merged over the default
    params = observer_defaults("kalman", cfg)
    assert params["Q_tau"] == 500.0 and params["P0_tau"] == 1.0
    obs = make_observer("kalman", model, **params)
    np.testing.assert_allclose(obs.R_qd, res.R_qd, rtol=1e-5)
    with pytest.raises(InputError, match="Q_tau"):
        kalman_toml(res, q_tau=-1.0)


def test_segments_reject_sine_crests_and_find_cruises():
    t = np.arange(0, 30, 0.01)
    rng = np.random.default_rng(0)
    sine = np.sin(2 * np.pi * 0.1 * t)[:, None] + 0.003 * rng.standard_normal((t.size, 1))
    assert constant_velocity_segments(t, sine) == []  # slow crests are not constant
    _, qd, _ = _velocity_profile(t, 0.5, cruise=2.0, blend=0.8)
    segs = constant_velocity_segments(t, qd[:, None] + 0.003 * rng.standard_normal((t.size, 1)))
    assert len(segs) == 10
    assert all(abs(abs(s.mean) - 0.5) < 1e-3 and s.t1 - s.t0 > 1.2 for s in segs)
    strict = KalmanTuningSettings(min_duration=3.0)
    assert constant_velocity_segments(t, qd[:, None], strict) == []


def test_kalman_tuning_errors(two_link_logs):
    model, logs = two_link_logs
    with pytest.raises(InputError, match="joint\\(s\\) 2"):
        tune_kalman(model, K2, logs[:1])
    res = tune_kalman(model, K2, logs[:1], fallback={"Q_p": 0.01, "R_qd": 1e-4})
    assert res.tau_um_source == ["logs", "config"] and res.Q_p[1] == 0.01
    assert res.R_qd_source[1] == "pooled"  # joint 1's segments stand in
    # two joints moving together is not a single-joint log
    both = synthetic_log(model, K2, 0, tau_um_std=TAU_UM, qd_std=QD_STD, seed=3)
    both.qd[:, 1] = both.qd[:, 0]
    with pytest.raises(InputError, match="both move"):
        tune_kalman(model, K2, [both])
    with pytest.raises(InputError, match="at least one"):
        tune_kalman(model, K2, [])
    with pytest.raises(InputError, match="drive gains"):
        tune_kalman(model, [10.0], logs)
    with pytest.raises(InputError, match="current"):
        tune_kalman(model, K2, logs, settings=KalmanTuningSettings(current="median"))
    with pytest.raises(InputError, match="dominance"):
        KalmanTuningSettings(dominance=0.5).check()
    # sinusoidal motion only: no constant-velocity segment
    t = logs[0].t
    sine = Log(
        t=t,
        q=np.c_[np.sin(t), np.zeros_like(t)],
        qd=np.c_[np.cos(t), np.zeros_like(t)],
        current=np.ones((t.size, 2)),
    )
    with pytest.raises(ExcitationError, match="constant-velocity"):
        tune_kalman(model, K2, [sine], joints=[0], fallback={"Q_p": 0.01})
    with pytest.raises(InputError, match="no joint moves"):
        moving_joint(t, np.zeros((t.size, 2)))


# ------------------------------------------------------------------------------------------
# NDOB gain by the LMI of Eq. (20)
# ------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def ur10e():
    model_mod = importlib.import_module("ursafe.model")
    from ursafe.observers import RobotDynamics

    robot = model_mod.load_robot()
    pi = robot.pi_urdf.copy()
    for i in range(6):  # rotor inertia and friction (cf. the paper's Table 2)
        pi[14 * i + 10 : 14 * i + 14] = [0.1 * i + 0.05, 5.0 - 0.5 * i, 3.0, 0.1]
    d = observer_defaults("ndob")
    box = {k: d[k] for k in ("q_min", "q_max", "qd_max")}
    return RobotDynamics(robot, pi), box


def _schur_residuals(res, model, box, samples=256, seed=0):
    """min eigenvalue of 2Y - xi I - 2 s B^1/2 M_k B^1/2 over the LMI's samples."""
    from ursafe.observers.ndob_gain import _sample_inertia

    Ms = _sample_inertia(model, box["q_min"], box["q_max"], samples, seed)
    b = np.sqrt(res.beta)
    W = 2 * res.safety * b[None, :, None] * Ms * b[None, None, :]
    A = 2 * res.Y - res.xi * np.eye(6) - W
    return np.linalg.eigvalsh(A)[:, 0], Ms


@pytest.mark.parametrize("structure", ["diagonal", "full"])
def test_lmi_satisfies_eq20(ur10e, structure):
    model, box = ur10e
    beta = [30, 30, 30, 10, 10, 10]
    res = ndob_lmi_gain(model, beta, structure=structure, **box)
    assert res.status == "optimal"
    scale = float(np.max(np.abs(res.Y)))
    # Eq. (20) with the reported constant Gamma: the block matrix is PSD
    assert res.eq20_min_eig >= -1e-9 * scale
    assert eq20_min_eigenvalue(res.Y, res.xi, res.Gamma) == pytest.approx(res.eq20_min_eig)
    # and with the per-sample Gamma_k = 2 s Y^-1 B^1/2 M_k B^1/2 Y^-1 (the rate constraint)
    resid, Ms = _schur_residuals(res, model, box)
    assert resid.min() >= -1e-9 * scale
    Yi = np.linalg.inv(res.Y)
    b = np.sqrt(res.beta)
    for k in (0, 17, 200):
        Gk = 2 * res.safety * Yi @ (b[:, None] * Ms[k] * b[None, :]) @ Yi
        assert eq20_min_eigenvalue(res.Y, res.xi, Gk) >= -1e-9 * scale
    if structure == "diagonal":
        assert np.count_nonzero(res.Y - np.diag(np.diag(res.Y))) == 0
    assert res.rate_guaranteed >= 10.0  # min(beta), all errors
    assert np.all(np.linalg.eigvalsh(res.Y) > 0)


@pytest.mark.parametrize("structure", ["diagonal", "full"])
def test_lmi_reduces_to_eq21_for_identical_rates(ur10e, structure):
    model, box = ur10e
    res = ndob_lmi_gain(model, 30.0, structure=structure, inertia="bound", **box)
    y21 = ndob_gain(30.0, res.xi, res.sigma2)
    np.testing.assert_allclose(res.Y, y21 * np.eye(6), rtol=1e-6, atol=1e-6 * y21)
    np.testing.assert_allclose(res.y_analytic, y21)
    # with the sampled inertia (less conservative) Eq. (21) is feasible but not minimal
    smp = ndob_lmi_gain(model, 30.0, structure=structure, **box)
    assert np.trace(smp.Y) < 0.6 * np.trace(res.Y)
    from ursafe.observers.ndob_gain import _sample_inertia

    Ms = _sample_inertia(model, box["q_min"], box["q_max"], 256, 0)
    lhs = (2 * y21 - res.xi) * np.eye(6) - 2 * 1.1 * 30.0 * Ms
    assert np.linalg.eigvalsh(lhs)[:, 0].min() >= -1e-9 * y21  # Eq. 21 meets the LMI (tight)
    assert smp.rate_guaranteed == pytest.approx(1.1 * 30.0, rel=1e-4)


def test_lmi_per_joint_rates_differ_as_requested(ur10e):
    model, box = ur10e
    fast = ndob_lmi_gain(model, 30.0, **box)
    slow2 = ndob_lmi_gain(model, [30, 10, 30, 30, 30, 30], **box)
    y_f, y_s = np.diag(fast.Y), np.diag(slow2.Y)
    xi2 = fast.xi / 2
    # joint 2's gain above the xi/2 floor scales with its rate, the others barely move
    # (about 1/3; a little more as the coupling and the min-rate constraint also act)
    assert 1 / 3 <= (y_s[1] - xi2) / (y_f[1] - xi2) < 0.5
    # the others need no more gain (joints 3, 4, coupled to joint 2 in M, a little less)
    assert np.all(np.delete(y_s, 1) <= np.delete(y_f, 1) * 1.01)
    assert y_s[0] == pytest.approx(y_f[0], rel=0.01)
    assert slow2.rate_joint[1, 0] < 0.5 * fast.rate_joint[1, 0]


def _closed_loop(model, Y, q, h, e0):
    """Implicit Euler of the NDOB error dynamics de/dt = -Y M(q)^-1 e (Eq. 14, L = Y M^-1),
    as the observer integrates it: e_k = (I + hYM_k^-1)^-1 e_{k-1} = M_k (M_k + hY)^-1 e_{k-1}
    (decays no faster than the exact flow)."""
    M = model.mass_matrix(q)
    E = np.empty((q.shape[0], *e0.shape))
    E[0] = e0
    for k in range(1, q.shape[0]):
        E[k] = M[k] @ np.linalg.solve(M[k] + h * Y, E[k - 1])
    return E, M


@pytest.mark.parametrize(
    "structure",
    # slow: the full Y (its Eq. 20 guarantee is checked fast, test_lmi_satisfies_eq20)
    ["diagonal", pytest.param("full", marks=pytest.mark.slow)],
)
def test_lmi_closed_loop_converges_at_requested_rates(ur10e, structure):
    model, box = ur10e
    beta = np.array([30.0, 10.0, 30.0, 10.0, 5.0, 20.0])
    res = ndob_lmi_gain(model, beta, structure=structure, **box)
    h = 1e-4
    t = np.arange(0, 0.6, h)[:, None]
    A = np.array([1.0, 0.5, 0.6, 1.0, 0.8, 1.0])
    w = np.array([1.3, 2.1, 1.7, 2.9, 3.1, 2.3])  # |qd| = A w within qd_max
    assert np.all(A * w <= box["qd_max"])
    q = np.array([0.0, -1.2, 0.8, -1.5, 0.5, 0.3]) + A * np.sin(w * t)
    E, M = _closed_loop(model, res.Y, q, h, np.eye(6))  # column i: a step on joint i
    tt = t[:, 0]
    for i in range(6):
        k = int(round(1 / beta[i] / h))
        assert abs(E[k, i, i]) <= math.exp(-1), (structure, i)  # joint i at >= beta_i
    # Lyapunov: V = e^T Y^-1 M Y^-1 e decays at least at 2 min(beta)
    X = np.linalg.inv(res.Y)
    V = np.einsum("kia,ij,kjl,lm,kma->ka", E, X, M, X, E)
    bound = V[0] * np.exp(-2 * beta.min() * tt)[:, None]
    assert np.all(V[1:] <= bound[1:] * (1 + 1e-9))


def test_ndob_lmi_observer_pendulum_and_params_round_trip():
    pend = Pendulum1DoF()
    obs = make_observer("ndob", pend, gain="lmi", beta=20.0, xi=0.0)
    # one joint, constant inertia: y = s beta m (xi = 0), rate y/m = 1.1 beta
    assert obs.Y[0, 0] == pytest.approx(1.1 * 20.0 * pend.inertia, rel=1e-6)
    t = np.arange(0, 1.0, 0.001)
    q = np.zeros((t.size, 1))
    qd = np.zeros((t.size, 1))
    tau = -np.where(t >= 0.2, 1.0, 0.0)[:, None]  # tau_d = +1 N m from t = 0.2 s (Eq. 13)
    est = obs.replay(t, q, qd, tau)[:, 0]
    k = np.searchsorted(t, 0.2 + 1 / 20.0)
    assert est[k] >= 1 - math.exp(-1)
    again = make_observer("ndob", pend, **obs.params)
    assert again.lmi is None  # the solved Y is reused, no second solve
    np.testing.assert_array_equal(again.Y, obs.Y)
    np.testing.assert_allclose(again.replay(t, q, qd, tau)[:, 0], est)


@pytest.mark.parametrize("structure", ["diagonal", "full"])
def test_ndob_matrix_gain_streaming_equals_batch(structure, rng):
    model = TwoLinkPlanar()
    t = 12.5 + np.concatenate([[0.0], np.cumsum(rng.choice([0.002, 0.01, 0.014], size=79))])
    q = 0.4 * np.sin(np.outer(t, [0.7, 1.4])) + 0.2
    qd = 0.28 * np.array([1.0, 2.0]) * np.cos(np.outer(t, [0.7, 1.4]))
    tau = rng.normal(0.0, 2.0, size=(80, 2)) + 3.0

    def stream(obs, t, q, qd, tau):
        obs.reset()
        return np.array(
            [obs.step(q[k], qd[k], tau[k], t[k] - t[max(k - 1, 0)]) for k in range(t.size)]
        )

    obs = make_observer(
        "ndob", model, gain="lmi", beta=[30.0, 10.0], qd_max=2.0, structure=structure
    )
    np.testing.assert_allclose(stream(obs, t, q, qd, tau), obs.replay(t, q, qd, tau), atol=1e-9)
    # the matrix path with Y = y I equals the scalar (analytic) path
    ana = make_observer("ndob", model, beta=30.0, qd_max=2.0)
    M = model.mass_matrix(q)
    from ursafe.observers import LogTerms

    terms = LogTerms(model, q, qd, tau)
    np.testing.assert_allclose(
        ndob_replay(t, M, terms.v, qd, ana.y * np.eye(2)), ana.replay(t, q, qd, tau), atol=1e-10
    )


def test_ndob_lmi_detector_spec(ur10e):
    from ursafe.detection.estimates import make_detector
    from ursafe.detection.specs import parse_spec

    model, _ = ur10e
    spec = parse_spec("ndob:gain=lmi,beta=[30,30,30,10,10,10]")
    obs = make_detector(spec, model)
    direct = ndob_lmi_gain(
        model, [30, 30, 30, 10, 10, 10], xi=obs.xi, sigma2=obs.sigma2, **ur10e[1]
    )
    np.testing.assert_allclose(obs.Y, direct.Y, rtol=1e-6)
    assert obs.params["gain"] == "lmi" and len(obs.params["Y"]) == 6
    ana = make_detector(parse_spec("ndob"), model)  # default: the analytic Eq. (21)
    assert ana.gain == "analytic" and "gain" not in ana.params


def test_lmi_infeasible_is_a_solver_error(ur10e):
    model, box = ur10e
    res = ndob_lmi_gain(model, Gamma=0.5 / 35.0, xi=35.0, **box)  # gamma xi = 0.5 <= 1
    assert eq20_min_eigenvalue(res.Y, 35.0, res.Gamma) >= -1e-7 * np.max(res.Y)
    with pytest.raises(SolverError, match="Gamma too large"):
        ndob_lmi_gain(model, Gamma=2.0 / 35.0, xi=35.0, **box)  # gamma xi = 2 > 1
    with pytest.raises(SolverError, match="y_max"):
        ndob_lmi_gain(model, 30.0, y_max=50.0, **box)


def test_lmi_and_ndob_input_errors(ur10e):
    model, box = ur10e
    with pytest.raises(InputError, match="beta"):
        ndob_lmi_gain(model, [30, 30], **box)
    with pytest.raises(InputError, match="> 0"):
        ndob_lmi_gain(model, [30, 30, 30, -1, 10, 10], **box)
    with pytest.raises(InputError, match="either"):
        ndob_lmi_gain(model, 30.0, Gamma=1.0, **box)
    with pytest.raises(InputError, match="structure"):
        ndob_lmi_gain(model, 30.0, structure="banded", **box)
    with pytest.raises(InputError, match="positive definite"):
        ndob_lmi_gain(model, Gamma=[1, 1, 1, -1, 1, 1], **box)
    with pytest.raises(InputError, match="qd_max"):
        ndob_lmi_gain(model, 30.0)
    pend = Pendulum1DoF()
    with pytest.raises(InputError, match="gain"):
        make_observer("ndob", pend, gain="riccati", xi=0.0)
    with pytest.raises(InputError, match="gain=lmi"):
        make_observer("ndob", pend, beta=[10.0], xi=0.0)
    with pytest.raises(InputError, match="only used"):
        make_observer("ndob", pend, Y=[1.0], xi=0.0)
    with pytest.raises(InputError, match="symmetric"):
        make_observer("ndob", TwoLinkPlanar(), gain="lmi", Y=[[1, 2], [0, 1]], xi=0.0)
    with pytest.raises(InputError, match="positive definite"):
        make_observer("ndob", TwoLinkPlanar(), gain="lmi", Y=[1.0, -1.0], xi=0.0)


# ------------------------------------------------------------------------------------------
# CLI
# ------------------------------------------------------------------------------------------


def _paper_model_json(path):
    """model.json of the UR10e: CAD links + the paper's rotor inertia, friction, gains."""
    from ursafe.model import load_robot
    from ursafe.testing.models import PAPER_DRIVE_GAINS, paper_pi, write_paper_model

    robot = load_robot()
    write_paper_model(path, robot)
    return path, robot, paper_pi(robot), np.array(PAPER_DRIVE_GAINS)


@pytest.fixture(scope="module")
def cli_case(tmp_path_factory):
    importlib.import_module("ursafe.model")
    from ursafe.experiment.log import write_log
    from ursafe.observers import RobotDynamics

    d = tmp_path_factory.mktemp("tune")
    mpath, robot, pi, K = _paper_model_json(d / "model.json")
    model = RobotDynamics(robot, pi, friction_eps=0.01)
    std = np.array([1.0, 2.0, 1.0, 0.4, 0.3, 0.3])
    qd_std = np.full(6, 0.003)
    logs = []
    q0 = np.array([0.0, -1.2, 0.8, -1.5, 0.5, 0.3])
    for j in range(6):
        log = synthetic_log(
            model, K, j, tau_um_std=std, qd_std=qd_std, seed=j, duration=25.0, q0=q0
        )
        p = d / f"joint_{j + 1}.h5"
        write_log(p, Log(t=log.t, q=log.q, qd=log.qd, current=log.current, source=log.source))
        logs.append(p)
    return mpath, logs, std, qd_std


def _run(*args):
    from ursafe.cli.main import main

    return CliRunner().invoke(main, [str(a) for a in args])


def test_cli_tune_kalman(cli_case, tmp_path):
    mpath, logs, std, qd_std = cli_case
    out = tmp_path / "kalman.toml"
    r = _run("tune", "kalman", mpath, *logs, "-o", out, "--q-tau", "300")
    assert r.exit_code == 0, r.output
    assert "not identified: Q_tau" in r.output and "constant-velocity segment" in r.output
    doc = tomllib.loads(out.read_text())["observers"]["kalman"]
    assert doc["Q_tau"] == 300.0
    r = _run("tune", "kalman", mpath, *logs, "--json")
    assert r.exit_code == 0, r.output
    res = json.loads(r.stdout)
    # the synthetic torque is the model's own plus white noise: recovered within 15 %
    np.testing.assert_allclose(res["tau_um_std"], std, rtol=0.15)
    np.testing.assert_allclose(res["R_qd_std"], qd_std, rtol=0.15)
    assert all(n >= 4 for n in res["R_qd_segments"])
    np.testing.assert_allclose(res["params"]["Q_p"], doc["Q_p"], rtol=1e-5)


def test_cli_tune_ndob(cli_case):
    mpath = cli_case[0]
    r = _run("tune", "ndob", mpath, "--beta", "30,30,30,10,10,10")
    assert r.exit_code == 0, r.output
    assert "Y_ii" in r.output and "guaranteed rate" in r.output
    assert "ndob:gain=lmi,beta=[30,30,30,10,10,10]" in r.output
    r = _run("tune", "ndob", mpath, "--beta", "30", "--inertia", "bound", "--json")
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    y = np.array(doc["Y"])
    np.testing.assert_allclose(np.diag(y), doc["y_analytic"], rtol=1e-6)
    r = _run("tune", "ndob", mpath, "--beta", "20", "--structure", "full")
    assert r.exit_code == 0 and "Y =" in r.output


@pytest.mark.parametrize(
    "args, message",
    [
        (["kalman", "{model}", "missing.csv"], "missing.csv"),
        (["kalman", "nomodel.json", "{log1}"], "nomodel.json"),
        (["kalman", "{model}", "{log1}"], "joint(s) 2, 3, 4, 5, 6"),
        (["kalman", "{model}", "{log1}", "--q-tau", "a,b"], "--q-tau"),
        (["kalman", "{model}", "{log1}", "--min-duration", "-1"], "min_duration"),
        (["ndob", "{model}"], "--beta"),
        (["ndob", "{model}", "--beta", "30", "--gamma", "1"], "--beta"),
        (["ndob", "{model}", "--beta", "30,30"], "1 or 6 values"),
        (["ndob", "{model}", "--beta", "x"], "comma-separated"),
        (["ndob", "{model}", "--beta", "30", "--y-max", "10"], "y_max"),
        (["ndob", "{model}", "--gamma", "1", "--xi", "35"], "Gamma too large"),
    ],
)
def test_cli_errors_are_one_line(cli_case, args, message):
    mpath, logs, _, _ = cli_case
    args = [a.format(model=mpath, log1=logs[0]) for a in args]
    r = _run("tune", *args)
    assert r.exit_code == 4, r.output
    lines = r.stderr.strip().splitlines()
    assert lines[-1].startswith("error: ") and message in lines[-1]
    assert "Traceback" not in r.output


# ------------------------------------------------------------------------------------------
# real data
# ------------------------------------------------------------------------------------------


@pytest.mark.real
def test_real_jointwise_logs(real_data, tmp_path):
    """`tune kalman` on the six real single-joint runs (the paper's own data).

    The model here is the CAD links with the paper's published rotor inertia,
    friction and drive gains (no identification run): tau_um is larger than with an
    identified model, the velocity noise does not depend on the model.
    """
    importlib.import_module("ursafe.model")
    mpath = _paper_model_json(tmp_path / "model.json")[0]
    logs = sorted((real_data / "jointwise").glob("ur-20_01_22-joint_*.csv"))
    assert len(logs) == 6
    out = tmp_path / "kalman.toml"
    from ursafe.config import CONFIG_DIR

    real_cfg = CONFIG_DIR / "ur10e-real.toml"
    r = _run("tune", "kalman", mpath, *logs, "-c", real_cfg, "-o", out, "--json")
    assert r.exit_code == 0, r.output
    res = json.loads(r.stdout)
    assert [d["joint"] for d in res["logs"]] == [1, 2, 3, 4, 5, 6]
    # every joint has a constant-velocity segment (the multi-joint move opening joint 6's run)
    assert all(n >= 1 for n in res["R_qd_segments"]) and res["R_qd_source"] == ["segments"] * 6
    assert all(1e-3 < s < 6e-3 for s in res["R_qd_std"])  # rad/s
    assert all(0.1 < s < 10.0 for s in res["tau_um_std"])  # N m
    assert all(n > 4000 for n in res["tau_um_samples"])
    doc = tomllib.loads(out.read_text())["observers"]["kalman"]
    from ursafe.estimation.model_file import load_model
    from ursafe.experiment.importers import load_any_log

    mf = load_model(mpath)
    model, gains = mf.dynamics(), mf.drive_gains
    obs = make_observer("kalman", model, **doc)

    log = load_any_log(logs[3])[0].select(slice(0, 800))
    est = obs.replay(log.t, log.q, log.qd, log.current * gains)
    assert np.all(np.isfinite(est))
