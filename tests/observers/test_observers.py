"""Disturbance observers (paper §2.2, §3.1): closed forms, streaming = batch, the model layer."""

from __future__ import annotations

import importlib
import math

import numpy as np
import pytest

from ursafe.errors import InputError
from ursafe.observers import (
    OBSERVERS,
    FilteredDynamicsObserver,
    InverseDynamicsModel,
    LogTerms,
    MomentumObserver,
    Pendulum1DoF,
    TwoLinkPlanar,
    make_observer,
    ndob_bounds,
    observer_defaults,
)
from ursafe.observers._recurrence import linear_recurrence
from ursafe.observers.filtered import bilinear_coefficients
from ursafe.observers.kalman import kalman_discretise

TUNING = {
    "momentum": {"gain": 30.0},
    "ndob": {"beta": 30.0, "qd_max": 2.0},
    "sliding": {"S1": 40.0},
    "kalman": {"Q_p": 1e-3, "Q_tau": 1e3, "R_qd": 1e-6},
    "filtered": {"cutoff": 30.0},
    "bandpass": {"low": 1.0, "high": 30.0},
}
# the band-pass observer removes DC by design (a detection signal, not a torque estimate:
# tests/detection/test_extensions.py): no steady state equal to a constant disturbance
ESTIMATORS = sorted(name for name in OBSERVERS if name != "bandpass")


# ------------------------------------------------------------------------------------------
# helpers: simulations in closed form
# ------------------------------------------------------------------------------------------
def simulate_pendulum(
    model: Pendulum1DoF,
    T: float,
    dt: float,
    tau_ext: float,
    t_on: float = 0.0,
    q0: float = 0.3,
    amp: float = 1.5,
) -> tuple[np.ndarray, ...]:
    """RK4 (1/10 of the sample time) of the pendulum driven by tau = amp sin(2t) + g(q);
    an external torque ``tau_ext`` acts from ``t_on``. Returns t, q, qd, tau, tau_ext."""
    m, g, l, In, fv = model.m, model.g, model.l, model.inertia, model.fv
    sub = 10
    h = dt / sub
    n = int(round(T / dt)) + 1
    t = np.arange(n) * dt
    q, qd = q0, 0.0
    Q, QD, TAU, EXT = (np.zeros(n) for _ in range(4))

    def torque(tt: float, qq: float) -> float:
        return amp * math.sin(2 * tt) + m * g * l * math.sin(qq)

    def f(tt: float, qq: float, vv: float) -> tuple[float, float]:
        e = tau_ext if tt >= t_on - 1e-12 else 0.0
        acc = (torque(tt, qq) + e - m * g * l * math.sin(qq) - fv * vv) / In
        return vv, acc

    for k in range(n):
        tk = t[k]
        Q[k], QD[k] = q, qd
        TAU[k] = torque(tk, q)
        EXT[k] = tau_ext if tk >= t_on - 1e-12 else 0.0
        for i in range(sub):
            s = tk + i * h
            k1 = f(s, q, qd)
            k2 = f(s + h / 2, q + h / 2 * k1[0], qd + h / 2 * k1[1])
            k3 = f(s + h / 2, q + h / 2 * k2[0], qd + h / 2 * k2[1])
            k4 = f(s + h, q + h * k3[0], qd + h * k3[1])
            q += h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            qd += h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    return t, Q[:, None], QD[:, None], TAU[:, None], EXT[:, None]


def random_log(model, N: int, rng: np.random.Generator, t0: float = 12.5):
    """A jittering-time log with smooth motion and noisy torques (no physics needed)."""
    n = model.n
    dt = rng.choice([0.002, 0.008, 0.01, 0.012, 0.014], size=N - 1)
    t = t0 + np.concatenate([[0.0], np.cumsum(dt)])
    w = np.arange(1, n + 1)
    q = 0.4 * np.sin(np.outer(t, w) * 0.7) + 0.2
    qd = 0.28 * w * np.cos(np.outer(t, w) * 0.7)
    tau = rng.normal(0.0, 2.0, size=(N, n)) + 3.0
    return t, q, qd, tau


def stream(obs, t, q, qd, tau) -> np.ndarray:
    obs.reset()
    out = np.empty_like(q)
    prev = t[0]
    for k in range(t.shape[0]):
        out[k] = obs.step(q[k], qd[k], tau[k], t[k] - prev)
        prev = t[k]
    return out


# ------------------------------------------------------------------------------------------
# closed forms on the pendulum
# ------------------------------------------------------------------------------------------
@pytest.fixture
def pendulum() -> Pendulum1DoF:
    return Pendulum1DoF(m=2.0, l=0.5, I=0.05, g=9.81, fv=0.1)


def static_log(model: Pendulum1DoF, tau_ext: float, N: int = 400, dt: float = 0.01):
    """Pendulum held still at q0 by tau = g(q0) - tau_ext: tau_d = tau_ext exactly."""
    q0 = 0.4
    t = np.arange(N) * dt
    q = np.full((N, 1), q0)
    qd = np.zeros((N, 1))
    tau = np.full((N, 1), model.m * model.g * model.l * math.sin(q0) - tau_ext)
    return t, q, qd, tau


def test_momentum_step_response_closed_form(pendulum):
    """Eq. 25 with a constant disturbance: the trapezoidal (Tustin) observer gives exactly
    tau_ext (1 - a^k), a = (1 - L dt/2)/(1 + L dt/2), i.e. 1 - exp(-L t) to O((L dt)^3)."""
    L, dt, ext = 20.0, 0.01, 7.5
    t, q, qd, tau = static_log(pendulum, ext, dt=dt)
    est = MomentumObserver(pendulum, gain=L).replay(t, q, qd, tau)[:, 0]
    a = (1 - L * dt / 2) / (1 + L * dt / 2)
    k = np.arange(t.size)
    np.testing.assert_allclose(est, ext * (1 - a**k), rtol=0, atol=1e-11)
    np.testing.assert_allclose(est, ext * (1 - np.exp(-L * t)), rtol=0, atol=2e-3 * ext)


def test_ndob_step_response_closed_form(pendulum):
    """Eq. 17-21 on the pendulum: M is constant, so xi = 0, sigma2 = M (times the safety
    factor), L = Y/M and implicit Euler gives tau_ext (1 - (1 + L dt)^-k)."""
    beta, dt, ext = 25.0, 0.01, -4.0
    obs = make_observer("ndob", pendulum, beta=beta, qd_max=3.0)
    assert obs.xi == pytest.approx(0.0, abs=1e-9)
    assert obs.sigma2 == pytest.approx(1.1 * pendulum.inertia, rel=1e-12)
    Lg = obs.y / pendulum.inertia
    assert Lg == pytest.approx(0.5 * (obs.xi + 2 * beta * obs.sigma2) / pendulum.inertia)
    t, q, qd, tau = static_log(pendulum, ext, dt=dt)
    est = obs.replay(t, q, qd, tau)[:, 0]
    k = np.arange(t.size)
    np.testing.assert_allclose(est, ext * (1 - (1 + Lg * dt) ** (-k)), rtol=0, atol=1e-11)


def test_filtered_starts_quasi_static(pendulum):
    """§3.1.5 initialisation: at rest the filters start in steady state, so the estimate
    is the disturbance from the first sample on."""
    t, q, qd, tau = static_log(pendulum, 3.0)
    est = FilteredDynamicsObserver(pendulum, cutoff=10.0).replay(t, q, qd, tau)
    np.testing.assert_allclose(est, 3.0, atol=1e-12)


@pytest.mark.parametrize("name", ESTIMATORS)
def test_static_disturbance_steady_state(pendulum, name):
    """Every observer's steady state equals a constant disturbance (held pendulum).

    The super-twisting observer without linear terms settles into a slowly decaying
    oscillation inside the tanh boundary layer (hence the looser tolerance)."""
    t, q, qd, tau = static_log(pendulum, 6.0, N=1500, dt=0.004)
    est = make_observer(name, pendulum, **TUNING[name]).replay(t, q, qd, tau)[:, 0]
    np.testing.assert_allclose(est[-100:], 6.0, rtol=5e-3 if name == "sliding" else 1e-4)


@pytest.mark.parametrize("name", ESTIMATORS)
def test_moving_pendulum_external_torque(pendulum, name):
    """A swinging pendulum hit by a constant external torque at t = 1 s: after a few time
    constants every estimate equals the torque (sign: positive = acting on the joint)."""
    ext = 2.5
    t, q, qd, tau, tau_ext = simulate_pendulum(pendulum, T=4.0, dt=0.002, tau_ext=ext, t_on=1.0)
    est = make_observer(name, pendulum, **TUNING[name]).replay(t, q, qd, tau)[:, 0]
    before = (t > 0.5) & (t < 0.99)
    after = t > 3.0
    assert np.max(np.abs(est[before])) < 0.02 * ext
    np.testing.assert_allclose(est[after], ext, rtol=0.01)


def test_momentum_moving_step_response(pendulum):
    """The momentum observer's response to a torque step while moving: 1 - exp(-L t)."""
    L, ext = 15.0, 2.0
    t, q, qd, tau, tau_ext = simulate_pendulum(pendulum, T=2.0, dt=0.001, tau_ext=ext, t_on=0.5)
    est = MomentumObserver(pendulum, gain=L).replay(t, q, qd, tau)[:, 0]
    s = t >= 0.5
    ideal = ext * (1 - np.exp(-L * (t[s] - 0.5)))
    assert np.max(np.abs(est[s] - ideal)) < 0.03 * ext


# ------------------------------------------------------------------------------------------
# streaming == batch
# ------------------------------------------------------------------------------------------
MODELS = {"pendulum": Pendulum1DoF, "two_link": TwoLinkPlanar}


@pytest.mark.parametrize("model_name", sorted(MODELS))
@pytest.mark.parametrize("name", sorted(OBSERVERS))
def test_streaming_equals_batch(model_name, name, rng):
    model = MODELS[model_name]()
    t, q, qd, tau = random_log(model, 700, rng)
    params = dict(TUNING[name])
    if name == "sliding":
        params.update(S2=5.0, T2=2.0)  # the linear terms of Eq. 30 too
    obs = make_observer(name, model, **params)
    batch = obs.replay(t, q, qd, tau)
    streamed = stream(obs, t, q, qd, tau)
    assert batch.shape == (t.size, model.n)
    np.testing.assert_allclose(streamed, batch, rtol=0, atol=1e-9)
    # a second streaming pass after reset() is identical
    np.testing.assert_array_equal(stream(obs, t, q, qd, tau), streamed)


@pytest.mark.parametrize("name", sorted(OBSERVERS))
def test_streaming_equals_batch_ur10e(name, rng):
    """The adapter of the generated UR10e model: scalar path (streaming) = batch path."""
    model_mod = importlib.import_module("ursafe.model")
    from ursafe.observers import RobotDynamics

    robot = model_mod.load_robot()
    pi = robot.pi_urdf.copy()
    for i in range(6):  # rotor inertia and friction as in the paper's Table 2
        pi[14 * i + 10 : 14 * i + 14] = [0.1 * i, 5.0 - 0.5 * i, 3.0, 0.1]
    model = RobotDynamics(robot, pi, friction_eps=0.02)
    t, q, qd, tau = random_log(model, 120, rng)
    params = {
        "momentum": {"gain": [90, 50, 50, 90, 90, 40]},
        "ndob": {"beta": 30.0, "xi": 20.0, "sigma2": 15.0},
        "sliding": {"S1": [20, 30, 20, 30, 20, 30]},
        "kalman": {},
        "filtered": {"cutoff": 20.0},
        "bandpass": {"low": [1, 2, 2, 1, 1, 2], "high": 60.0},
    }[name]
    obs = make_observer(name, model, **params)
    np.testing.assert_allclose(stream(obs, t, q, qd, tau), obs.replay(t, q, qd, tau), atol=1e-9)


def test_shared_terms_and_single_sample(rng):
    model = TwoLinkPlanar()
    t, q, qd, tau = random_log(model, 50, rng)
    terms = LogTerms(model, q, qd, tau)
    for name in OBSERVERS:
        obs = make_observer(name, model, **TUNING[name])
        np.testing.assert_array_equal(obs.replay(t, terms=terms), obs.replay(t, q, qd, tau))
        one = obs.replay(t[:1], q[:1], qd[:1], tau[:1])
        np.testing.assert_allclose(one, stream(obs, t[:1], q[:1], qd[:1], tau[:1]), atol=1e-12)


def test_filtered_equals_momentum_with_equal_gains(rng):
    """Van Damme et al.: the filtered-dynamics observer is the momentum observer with
    L = omega on every joint; with the bilinear filters the identity is exact, up to the
    initial value (quasi-static start) decaying as prod(k1)."""
    model = TwoLinkPlanar()
    t, q, qd, tau = random_log(model, 400, rng)
    w = 25.0
    fd = make_observer("filtered", model, cutoff=w).replay(t, q, qd, tau)
    mo = make_observer("momentum", model, gain=w).replay(t, q, qd, tau)
    k1 = np.concatenate([[1.0], np.cumprod(bilinear_coefficients(w, np.diff(t))[0])])
    x0 = -LogTerms(model, q, qd, tau).u[0]
    np.testing.assert_allclose(fd - mo, k1[:, None] * x0, atol=1e-10)


def test_linear_recurrence_matches_loop(rng):
    for shape in [(5000, 3), (5000, 4, 4), (20, 2), (1, 2)]:
        a = rng.uniform(-0.9, 0.9, size=shape)
        if len(shape) == 3:
            a *= 0.4
        b = rng.normal(size=shape[:2])
        x0 = rng.normal(size=shape[1])
        x = linear_recurrence(a, b, x0)
        ref = np.empty_like(b)
        ref[0] = x0
        for k in range(1, shape[0]):
            ref[k] = (a[k] @ ref[k - 1] if a.ndim == 3 else a[k] * ref[k - 1]) + b[k]
        np.testing.assert_allclose(x, ref, atol=1e-12)


def test_long_log_uses_segments(rng):
    """Longer than one segment of the batch kernel (memory bound): still exact."""
    model = Pendulum1DoF()
    t, q, qd, tau = random_log(model, 20000, rng)
    obs = make_observer("ndob", model, beta=10.0, qd_max=1.0)
    np.testing.assert_allclose(stream(obs, t, q, qd, tau), obs.replay(t, q, qd, tau), atol=1e-9)


# ------------------------------------------------------------------------------------------
# model layer: Eq. 36-37, bounds, discretisation
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("scheme", ["eq37", "directional"])
@pytest.mark.parametrize("central", [False, True])
@pytest.mark.parametrize("vectorized", [False, True])
def test_inverse_dynamics_model_two_link(scheme, central, vectorized, rng):
    """M, g, C qd and the finite-difference C^T qd (Eq. 37) from an RNEA-like function,
    against the closed form of a planar 2-link arm."""
    arm = TwoLinkPlanar()

    def rnea(q, qd, qdd):
        return arm.inverse_dynamics(q, qd, qdd)

    idm = InverseDynamicsModel(
        rnea,
        n=2,
        friction=arm.friction if vectorized else arm.friction_1,
        vectorized=vectorized,
        central=central,
        scheme=scheme,
        delta=1e-5 if central else 1e-7,
    )
    q = rng.uniform(-2, 2, size=(30, 2))
    qd = rng.uniform(-2, 2, size=(30, 2))
    tol = 1e-7 if central else 2e-5
    np.testing.assert_allclose(idm.mass_matrix(q), arm.mass_matrix(q), atol=1e-10)
    np.testing.assert_allclose(idm.gravity(q), arm.gravity(q), atol=1e-10)
    np.testing.assert_allclose(idm.coriolis(q, qd), arm.coriolis(q, qd), atol=1e-10)
    np.testing.assert_allclose(idm.friction(qd), arm.friction(qd), atol=1e-12)
    np.testing.assert_allclose(
        idm.coriolis_transpose(q, qd), arm.coriolis_transpose(q, qd), atol=tol
    )
    np.testing.assert_allclose(
        idm.coriolis_transpose_1(q[3], qd[3]), arm.coriolis_transpose_1(q[3], qd[3]), atol=tol
    )
    # M-dot = C + C^T: the defining property used by Eq. 36-37
    np.testing.assert_allclose(
        idm.coriolis_transpose(q, qd) + idm.coriolis(q, qd),
        np.einsum("nij,nj->ni", _mdot(arm, q, qd), qd),
        atol=tol,
    )


def _mdot(arm: TwoLinkPlanar, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    h = -arm._b * np.sin(q[:, 1]) * qd[:, 1]
    out = np.zeros((q.shape[0], 2, 2))
    out[:, 0, 0] = 2 * h
    out[:, 0, 1] = out[:, 1, 0] = h
    return out


def test_inverse_dynamics_model_pendulum_and_observers(pendulum, rng):
    """Pendulum: C^T qd = 0; observers on the RNEA-built model match the closed-form model."""
    idm = InverseDynamicsModel(pendulum.inverse_dynamics, n=1, friction=pendulum.friction_1)
    q = rng.uniform(-2, 2, size=(10, 1))
    qd = rng.uniform(-2, 2, size=(10, 1))
    np.testing.assert_allclose(idm.coriolis_transpose(q, qd), 0.0, atol=1e-7)  # rounding / delta
    np.testing.assert_allclose(idm.mass_matrix(q), pendulum.mass_matrix(q), atol=1e-12)
    t, q, qd, tau = random_log(pendulum, 200, rng)
    for name in ("momentum", "kalman"):
        a = make_observer(name, idm, **TUNING[name]).replay(t, q, qd, tau)
        b = make_observer(name, pendulum, **TUNING[name]).replay(t, q, qd, tau)
        np.testing.assert_allclose(a, b, atol=1e-6)


def test_inverse_dynamics_model_errors():
    with pytest.raises(InputError):
        InverseDynamicsModel(None, n=2)  # type: ignore[arg-type]
    with pytest.raises(InputError):
        InverseDynamicsModel(lambda q, qd, qdd: q, n=2, scheme="nope")  # type: ignore[arg-type]
    with pytest.raises(InputError):
        InverseDynamicsModel(lambda q, qd, qdd: q, n=2, delta=0.0)


def test_ndob_bounds_two_link(rng):
    arm = TwoLinkPlanar()
    lo, hi, vmax = np.array([-2.0, -2.5]), np.array([2.0, 2.5]), np.array([1.5, 2.0])
    xi, sigma2 = ndob_bounds(arm, lo, hi, vmax, samples=400, seed=1, safety=1.0)
    q = rng.uniform(lo, hi, size=(500, 2))
    qd = rng.uniform(-vmax, vmax, size=(500, 2))
    lam = np.linalg.eigvalsh(arm.mass_matrix(q))[:, -1]
    mdot = np.abs(np.linalg.eigvalsh(_mdot(arm, q, qd))).max(axis=1)
    # sampled bounds: close to the true sup over q (dense sampling in 2-D), rigorous in qd
    assert lam.max() <= sigma2 * 1.001
    assert mdot.max() <= xi * 1.001
    # deterministic for a seed
    assert ndob_bounds(arm, lo, hi, vmax, samples=400, seed=1, safety=1.0) == (xi, sigma2)
    with pytest.raises(InputError):
        ndob_bounds(arm, hi, lo, vmax)


def test_kalman_discretisation_is_the_matrix_exponential():
    """Phi = expm(A dt) and Van Loan's Qd (the exponential of the noise block matrix)."""
    from scipy.linalg import expm

    n = 3
    Qp, Qt = np.array([0.1, 0.2, 0.3]), np.array([5.0, 7.0, 11.0])
    A = np.zeros((2 * n, 2 * n))
    A[:n, n:] = np.eye(n)
    Qc = np.diag(np.concatenate([Qp, Qt]))
    for dt in (0.002, 0.01, 0.3):
        Phi, Qd = kalman_discretise(dt, Qp, Qt)
        np.testing.assert_allclose(Phi, expm(A * dt), atol=1e-14)
        vl = expm(np.block([[-A, Qc], [np.zeros_like(A), A.T]]) * dt)
        Qd_ref = vl[2 * n :, 2 * n :].T @ vl[: 2 * n, 2 * n :]
        np.testing.assert_allclose(Qd, Qd_ref, rtol=1e-9, atol=1e-15)


# ------------------------------------------------------------------------------------------
# registry, parameters, errors
# ------------------------------------------------------------------------------------------
def test_registry_and_params_round_trip(rng):
    model = TwoLinkPlanar()
    t, q, qd, tau = random_log(model, 100, rng)
    for name in OBSERVERS:
        obs = make_observer(name, model, **TUNING[name])
        assert obs.name == name
        again = make_observer(name, model, **obs.params)
        np.testing.assert_array_equal(again.replay(t, q, qd, tau), obs.replay(t, q, qd, tau))
        assert name in repr(obs) or type(obs).__name__ in repr(obs)
    with pytest.raises(InputError, match="unknown observer"):
        make_observer("luenberger", model)
    with pytest.raises(InputError, match="unknown parameter"):
        make_observer("momentum", model, gain=1.0, beta=3.0)
    with pytest.raises(InputError, match="2 values"):
        make_observer("momentum", model, gain=[1.0, 2.0, 3.0])
    with pytest.raises(InputError, match="> 0"):
        make_observer("filtered", model, cutoff=-1.0)
    with pytest.raises(InputError, match="xi"):
        make_observer("ndob", model, beta=3.0)


def test_sliding_default_tuning_follows_the_paper():
    obs = make_observer("sliding", TwoLinkPlanar(), S1=[16.0, 36.0])
    np.testing.assert_allclose(obs.T1, [6.0, 9.0])  # T = 1.5 sqrt(S)
    np.testing.assert_allclose(obs.T2, 0.0)


def test_config_defaults_build_ur10e_observers():
    importlib.import_module("ursafe.model")
    from ursafe.model import load_robot
    from ursafe.observers import RobotDynamics

    robot = load_robot()
    model = RobotDynamics(robot, robot.pi_urdf)
    for name in OBSERVERS:
        obs = make_observer(name, model, **observer_defaults(name))
        assert obs.n == 6
    ndob = make_observer("ndob", model, **observer_defaults("ndob"))
    assert ndob.xi > 0 and ndob.sigma2 > 0


def test_input_errors(rng):
    model = TwoLinkPlanar()
    t, q, qd, tau = random_log(model, 20, rng)
    obs = make_observer("momentum", model, gain=5.0)
    bad_t = t.copy()
    bad_t[5] = bad_t[4]
    with pytest.raises(InputError, match="strictly increasing"):
        obs.replay(bad_t, q, qd, tau)
    with pytest.raises(InputError, match="shape"):
        obs.replay(t, q[:, :1], qd, tau)
    nan = tau.copy()
    nan[3, 1] = np.nan
    with pytest.raises(InputError, match="non-finite"):
        obs.replay(t, q, qd, nan)
    with pytest.raises(InputError, match="samples"):
        obs.replay(t[:-1], q, qd, tau)
    obs.reset()
    obs.step(q[0], qd[0], tau[0], 0.0)
    with pytest.raises(InputError, match="dt"):
        obs.step(q[1], qd[1], tau[1], 0.0)
    with pytest.raises(InputError, match="DynamicsModel"):
        MomentumObserver(object())  # type: ignore[arg-type]


@pytest.mark.parametrize("name", sorted(OBSERVERS))
def test_nonlinear_friction_with_memory_streaming_equals_batch(name, rng):
    """A friction model whose direction is held at rest (state!) in every observer.

    Batch uses the whole-log series, streaming one tracker per observer; both must
    agree, and the friction must really be the nonlinear one (not the linear of pi).
    """
    from ursafe.model import load_robot
    from ursafe.model.friction import FrictionModel, JointFriction
    from ursafe.observers import LogTerms, RobotDynamics

    robot = load_robot()
    joints = [
        JointFriction(fv=3.0, fc=2.0 + 0.3 * j, f0=0.1, fs=1.0, vs=0.05, delta=2e-3, play=1e-3)
        for j in range(6)
    ]
    fm = FrictionModel(joints)
    model = RobotDynamics(robot, robot.pi_urdf, friction_eps=0.02, friction_model=fm)
    t, q, qd, tau = random_log(model, 150, rng)
    params = dict(TUNING[name])
    if name == "ndob":
        params = {"beta": 30.0, "xi": 20.0, "sigma2": 15.0}
    obs = make_observer(name, model, **params)
    batch = obs.replay(t, q, qd, tau)
    np.testing.assert_allclose(stream(obs, t, q, qd, tau), batch, atol=1e-9)
    terms = LogTerms(model, q, qd, tau, t)
    np.testing.assert_array_equal(terms.friction, fm.series(t, qd))
    lin_model = RobotDynamics(robot, robot.pi_urdf, friction_eps=0.02)
    linear = make_observer(name, lin_model, **params)
    assert np.max(np.abs(linear.replay(t, q, qd, tau) - batch)) > 0.1


def test_terms_read_before_replay_do_not_keep_a_memoryless_friction(rng):
    """LogTerms built without t, its u read first: replay must still use the series."""
    from ursafe.model import load_robot
    from ursafe.model.friction import FrictionModel, JointFriction
    from ursafe.observers import LogTerms, RobotDynamics

    robot = load_robot()
    fm = FrictionModel([JointFriction(fv=3.0, fc=2.0, f0=0.1, delta=2e-3, play=1e-3)] * 6)
    model = RobotDynamics(robot, robot.pi_urdf, friction_model=fm)
    t, q, qd, tau = random_log(model, 80, rng)
    obs = make_observer("momentum", model, **TUNING["momentum"])
    terms = LogTerms(model, q, qd, tau)
    _ = terms.u  # memoryless friction, t unknown yet
    np.testing.assert_allclose(obs.replay(t, terms=terms), stream(obs, t, q, qd, tau), atol=1e-9)
    with pytest.raises(InputError, match="samples"):
        LogTerms(model, q, qd, tau, t[:-1])


# ------------------------------------------------------------------------------------------
# settings and fit; the log terms are not changed by a replay
# ------------------------------------------------------------------------------------------
def test_ndob_init_stores_fit_computes(pendulum, rng):
    from ursafe.observers.ndob import NonlinearDisturbanceObserver

    # the constructor only stores: a bad box is found by fit(), not before
    bad = NonlinearDisturbanceObserver(pendulum, beta=5.0, q_min=[1.0], q_max=[0.0], qd_max=1.0)
    assert not bad.fitted and bad.Y is None and bad.xi is None
    assert "not fitted" in repr(bad)
    t, q, qd, tau = random_log(pendulum, 40, rng)
    for use in (lambda: bad.step(q[0], qd[0], tau[0], 0.0), lambda: bad.replay(t, q, qd, tau)):
        with pytest.raises(InputError, match="not fitted"):
            use()
    with pytest.raises(InputError, match="not fitted"):
        _ = bad.params
    with pytest.raises(InputError, match="q_max"):
        bad.fit()
    obs = NonlinearDisturbanceObserver(pendulum, **TUNING["ndob"])
    assert obs.fit() is obs and obs.fitted
    made = make_observer("ndob", pendulum, **TUNING["ndob"])
    assert obs.params == made.params
    np.testing.assert_array_equal(obs.replay(t, q, qd, tau), made.replay(t, q, qd, tau))
    np.testing.assert_array_equal(stream(obs, t, q, qd, tau), stream(made, t, q, qd, tau))
    # the other observers have nothing to fit
    assert all(make_observer(n, pendulum, **TUNING[n]).fitted for n in OBSERVERS)
    assert MomentumObserver(pendulum).fitted


class _PendulumWithMemory(Pendulum1DoF):
    """A pendulum whose friction depends on the time stamps (like a model with memory)."""

    def friction_series(self, t: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return self.friction(qd) + 0.05 * np.sin(np.asarray(t))[:, None]


def test_replay_does_not_change_the_terms_it_is_given(rng):
    model = _PendulumWithMemory()
    t, q, qd, tau = random_log(model, 60, rng)
    terms = LogTerms(model, q, qd, tau)
    u0, p0 = terms.u, terms.p  # memoryless friction: t unknown
    obs = make_observer("momentum", model, gain=20.0)
    est = obs.replay(t, terms=terms)
    assert terms.t is None  # not given the replay's time stamps
    assert terms.u is u0 and terms.p is p0  # nothing recomputed or dropped
    np.testing.assert_array_equal(est, obs.replay(t, terms=LogTerms(model, q, qd, tau, t)))
    np.testing.assert_array_equal(est, obs.replay(t, q, qd, tau))
    assert not np.array_equal(terms.with_times(t).friction, terms.friction)
    with pytest.raises(AttributeError):
        terms.t = t  # the inputs are read-only
    # a model without memory shares every term with the timed view
    plain = LogTerms(Pendulum1DoF(), q, qd, tau)
    assert plain.with_times(t).u is plain.u
    with pytest.raises(InputError, match="samples"):
        plain.with_times(t[:-1])
