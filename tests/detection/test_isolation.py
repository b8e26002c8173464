"""Isolation, contact force and false-alarm-rate thresholds.

Independent checks: the force solve against Pinocchio's frame Jacobian (tau = J^T F
with a Jacobian we did not compute), isolation on exact J^T F signatures (a force on
link k leaves joints after k at zero; a line through an axis hides that joint), the
L-moment GEV fit against scipy's sampler with known parameters, and the stated rate of
calibrated bounds against counted alarms on fresh synthetic noise (known truth).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from ursafe.detection.force import estimate_force
from ursafe.detection.isolation import IsolationSettings, isolate
from ursafe.detection.thresholds.false_alarm import (
    block_maxima,
    calibrate_bounds,
    gev_fit,
    gev_quantile,
    gev_sf,
    parse_rate,
)
from ursafe.errors import InputError
from ursafe.model import load_robot

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def robot():
    return load_robot()


# --------------------------------------------------------------------------- force


def test_force_recovers_a_force_through_pinocchios_jacobian(robot):
    pin = pytest.importorskip("pinocchio")
    from ursafe.config import DEFAULT_URDF

    model = pin.buildModelFromUrdf(str(DEFAULT_URDF))
    tool = model.getFrameId("tool0")
    data = model.createData()
    rng = np.random.default_rng(5)
    q = rng.uniform(-2.5, 2.5, (12, 6))
    F = rng.normal(0, 40, (12, 3))
    tau = np.zeros((12, 6))
    for k in range(12):
        pin.computeJointJacobians(model, data, q[k])
        pin.updateFramePlacements(model, data)
        J = pin.getFrameJacobian(model, data, tool, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        tau[k] = J[:3].T @ F[k]
    est = estimate_force(robot, q, tau, link=7, point=(0, 0, 0))
    np.testing.assert_allclose(est.force, F, atol=1e-8)
    np.testing.assert_allclose(est.magnitude, np.linalg.norm(F, axis=1), atol=1e-8)
    assert np.all(np.isfinite(est.cond)) and np.all(est.cond >= 1)
    # weighting does not change an exact solution
    w = estimate_force(robot, q, tau, 7, (0, 0, 0), std=np.array([1, 1, 1, 0.3, 0.3, 0.3]))
    np.testing.assert_allclose(w.force, F, atol=1e-8)


def test_force_on_a_proximal_link_and_its_summary(robot):
    rng = np.random.default_rng(6)
    q = rng.uniform(-2, 2, (50, 6))
    point = np.array([0.1, 0.02, 0.05])
    F = np.array([0.0, 30.0, -20.0])
    J = robot.point_jacobian(q, 3, point)
    tau = np.einsum("nij,i->nj", J, F)
    assert np.allclose(tau[:, 3:], 0)  # joints after the contact link feel nothing
    est = estimate_force(robot, q, tau, link=3, point=point, t=np.arange(50) * 0.002)
    np.testing.assert_allclose(est.force, np.broadcast_to(F, (50, 3)), atol=1e-8)
    assert est.joints == 3
    s = est.summary(smooth=0.01)
    assert abs(s["peak"] - np.linalg.norm(F)) < 1e-6 and s["smooth"] == 0.01
    # one joint, three unknowns: under-determined, reported as an infinite condition
    one = estimate_force(robot, q[:2], tau[:2], link=1)
    assert np.all(np.isinf(one.cond))
    with pytest.raises(InputError):
        estimate_force(robot, q, tau[:, :5])


# --------------------------------------------------------------------------- isolation


def _signature(robot, q, link, point, F, noise, rng, n=200):
    tau = robot.point_jacobian(q, link, np.asarray(point)).T @ np.asarray(F)
    prof = np.sin(np.linspace(0, np.pi, n))[:, None]
    return prof * tau + rng.normal(0, noise, (n, 6))


@pytest.mark.parametrize("link", [2, 3, 4, 5, 6])
def test_isolation_names_the_contact_link(robot, link):
    rng = np.random.default_rng(10 + link)
    q = np.array([0.3, -1.2, 1.4, -1.6, -1.4, 0.5])
    sd = np.full(6, 0.2)
    # a point off every axis of the link: every joint up to `link` is loaded
    x = _signature(robot, q, link, [0.06, 0.08, 0.07], [30.0, -40.0, 25.0], 0.2, rng)
    out = isolate(x, np.zeros(6), sd, IsolationSettings(), robot, q)
    assert out["link"] == link
    assert out["loaded"][-1] == link and all(s <= 3 for s in out["significance"][link:])


def test_isolation_through_an_axis_is_stated_as_ambiguous(robot):
    rng = np.random.default_rng(3)
    q = np.array([0.3, -1.2, 1.4, -1.6, -1.4, 0.5])
    # a force at the origin of link 5's frame, which lies on joint 5's axis: tau_5 = 0
    x = _signature(robot, q, 5, [0, 0, 0], [20.0, 35.0, -30.0], 0.05, rng)
    out = isolate(x, np.zeros(6), np.full(6, 0.05), IsolationSettings(), robot, q)
    assert out["link"] == 4
    assert 5 in out["alternatives"] and any("axis" in a for a in out["ambiguity"])
    # a weak wrist signal (2.5 sigma on joint 6) is reported, not counted
    y = np.zeros((10, 6))
    y[:, 1], y[:, 5] = 10.0, 2.5
    weak = isolate(y, np.zeros(6), np.ones(6), IsolationSettings(z=3, weak_z=2))
    assert weak["link"] == 2 and weak["weak"] == [6] and 6 in weak["alternatives"]
    # nothing significant: no link
    none = isolate(np.ones((5, 6)), np.zeros(6), np.ones(6))
    assert none["link"] is None and none["ambiguity"]


def _known_disturbance_log(model, tau_d_of_t, seconds=3.0, dt=0.002):
    """Torques from the model itself (backward-difference acceleration, the NDOB step's
    own) for a smooth motion and a known disturbance: tau_d = model torque - tau."""
    from ursafe.observers import LogTerms

    t = np.arange(0.0, seconds, dt)
    n = model.n
    q = np.stack([0.3 * np.sin(2 * np.pi * t / (2 + i)) + 0.2 * i for i in range(n)], axis=1)
    qd = np.stack(
        [0.3 * 2 * np.pi / (2 + i) * np.cos(2 * np.pi * t / (2 + i)) for i in range(n)], axis=1
    )
    qdd = np.zeros_like(qd)
    qdd[1:] = np.diff(qd, axis=0) / dt
    terms = LogTerms(model, q, qd, np.zeros_like(q), t)
    tau_d = tau_d_of_t(t)
    tau = terms.v + np.einsum("kij,kj->ki", terms.M, qdd) - tau_d
    return t, q, qd, tau, tau_d


def test_decoupled_ndob_estimate_leaves_the_joints_after_the_contact_at_zero(identified):
    """Known truth: a disturbance on joints 1-2 only. The NDOB's coupled gain L = Y M^-1
    moves joint 3's estimate during the transient; Eq. (14) inverted gives back the
    disturbance exactly (for Y = yI it is the step's own input), and the per-joint refilter
    leaves joints 3-6 at zero."""
    from ursafe.detection.isolation import decoupled_estimate, per_joint_filter
    from ursafe.estimation.model_file import load_model
    from ursafe.observers import LogTerms, make_observer, observer_defaults

    model = load_model(identified.model_path).dynamics(None)

    def tau_d_of_t(t):
        prof = np.clip((t - 1.0) / 0.3, 0.0, 1.0) * (t < 2.0)
        out = np.zeros((t.size, model.n))
        out[:, 0], out[:, 1] = -8.0 * prof, 20.0 * prof
        return out

    t, q, qd, tau, tau_d = _known_disturbance_log(model, tau_d_of_t)
    params = observer_defaults("ndob", None)
    for beta in (5.0, 30.0):
        obs = make_observer("ndob", model, **{**params, "beta": beta})
        terms = LogTerms(model, q, qd, tau, t)
        est = obs.replay(t, terms=terms)
        r = obs.unfiltered(t, est, terms.M)
        assert np.max(np.abs(r[1:] - tau_d[1:])) < 1e-6 * np.max(np.abs(tau_d))
        for rate in (5.0, 30.0):
            rho = decoupled_estimate(obs, model, t, q, est, rate)
            assert rho is not None
            ref = per_joint_filter(t, r, np.full(model.n, rate))
            np.testing.assert_allclose(rho, ref, atol=1e-12)
            assert np.max(np.abs(rho[:, 2:])) < 1e-6
            # it follows each loaded joint at its own rate (first order: 1 - exp(-rate t))
            k = np.searchsorted(t, 1.9)
            assert abs(rho[k, 1] - 20.0) < 20.0 * np.exp(-rate * 0.55) + 1e-6
        # the coupled estimate leaks (this is what made the slow NDOB's isolation fail)
        assert np.max(np.abs(est[:, 2])) > 0.3
        # Eq. (14) applied again to r: with the observer's own gain the estimate comes back;
        # with the gain of another rate, that NDOB's own replay of the log
        from ursafe.observers.ndob import ndob_refiltered

        np.testing.assert_allclose(ndob_refiltered(t, r, terms.M, obs.Y, est[0]), est, atol=1e-8)
        other = make_observer("ndob", model, **{**params, "beta": 35.0 - beta})
        np.testing.assert_allclose(
            ndob_refiltered(t, r, terms.M, obs.gain_for(35.0 - beta), est[0]),
            other.replay(t, terms=terms),
            atol=1e-8,
        )
    # the inversion and its reapplication with a full matrix gain (an LMI's): exact
    from ursafe.observers.ndob import ndob_refiltered, ndob_replay, ndob_unfiltered

    rng = np.random.default_rng(7)
    A = rng.normal(size=(model.n, model.n))
    Yfull = 300.0 * np.eye(model.n) + 40.0 * (A @ A.T) / model.n
    tm = LogTerms(model, q, qd, tau, t)
    est_m = ndob_replay(t, tm.M, tm.v, tm.qd, Yfull)
    r_m = ndob_unfiltered(t, est_m, tm.M, Yfull)
    assert np.max(np.abs(r_m[1:] - tau_d[1:])) < 1e-6 * np.max(np.abs(tau_d))
    np.testing.assert_allclose(ndob_refiltered(t, r_m, tm.M, Yfull, est_m[0]), est_m, atol=1e-8)
    # the first-order filter against its closed form: a step reaches 1 - (1 + h rate)^-k
    tt = np.arange(0.0, 0.2, 0.002)
    step = per_joint_filter(
        tt, np.column_stack([np.r_[0.0, np.ones(tt.size - 1)]]), np.array([30.0])
    )
    k = np.arange(tt.size)
    np.testing.assert_allclose(step[:, 0], 1 - (1 + 0.002 * 30.0) ** (-k.astype(float)), atol=1e-12)
    mo = make_observer("momentum", model)
    assert mo.unfiltered(t, est, terms.M) is None and not mo.coupled
    assert decoupled_estimate(mo, model, t, q, est, 30.0) is None
    assert decoupled_estimate(None, model, t, q, est, 30.0) is None


def test_force_uses_the_models_own_kinematics():
    """A UR5e model's events are solved with the UR5e's Jacobian, not the UR10e's."""
    from ursafe.detection.isolation import model_kinematics
    from ursafe.model import load_robot
    from ursafe.observers import RobotDynamics

    ur5 = load_robot("ur5e")
    assert model_kinematics(RobotDynamics(ur5, np.zeros(int(ur5.n_params)))) is ur5
    fallback = model_kinematics(object())  # a model without kinematics: the UR10e's
    q = np.full(6, 0.3)
    J5 = np.asarray(ur5.point_jacobian(q, 7, np.zeros(3)))
    J10 = np.asarray(fallback.point_jacobian(q, 7, np.zeros(3)))
    assert J10.shape == J5.shape and not np.allclose(J10, J5, atol=1e-3)


def test_isolation_statistics_in_the_thresholds_file_are_checked():
    from ursafe.detection.thresholds.bounds import Thresholds

    base = {"lower": [-1.0, -1.0], "upper": [1.0, 1.0]}
    ok = {"signal": "decoupled", "rate": 30.0, "mean": [0, 0], "std": [1, 2]}
    ok.update({"min": [-3, -4], "max": [3, 4]})
    th = Thresholds.from_dict({**base, "isolation": ok})
    assert th.isolation is not None and th.isolation["std"].tolist() == [1.0, 2.0]
    assert Thresholds.from_dict(th.to_dict()).isolation["max"].tolist() == [3.0, 4.0]
    assert Thresholds.from_dict(base).isolation is None
    for bad, msg in (
        ({**ok, "signal": "raw"}, "signal 'decoupled'"),
        ({**ok, "rate": 0.0}, "isolation.rate must be a number >= 5"),
        ({k: v for k, v in ok.items() if k != "rate"}, "isolation.rate"),
        ({**ok, "std": [1.0]}, "isolation.std must be 2"),
        ({**ok, "std": [1.0, -1.0]}, "isolation.std must be >= 0"),
        ({**ok, "mean": [0.0, float("nan")]}, "isolation.mean"),
        ("decoupled", "must be an object"),
    ):
        with pytest.raises(InputError, match=msg):
            Thresholds.from_dict({**base, "isolation": bad}, where="th.json: d")


def test_isolation_settings_validation():
    from ursafe.settings.detection import IsolationSection

    assert (
        IsolationSettings.from_config(
            IsolationSection.from_mapping({"z": 4, "contact_point": [0, 0, 0.1]})
        ).z
        == 4
    )
    assert IsolationSettings().signal == "decoupled" and IsolationSettings().rate == 30.0
    assert (
        IsolationSettings.from_config(IsolationSection.from_mapping({"signal": "estimate"})).signal
        == "estimate"
    )
    for bad in (
        {"z": -1},
        {"weak_z": 5},
        {"contact_link": 9},
        {"zz": 1},
        {"signal": "raw"},
        {"rate": 0},
    ):
        with pytest.raises(InputError):
            IsolationSettings.from_config(IsolationSection.from_mapping(bad))


# --------------------------------------------------------------------------- false alarms


def test_parse_rate():
    assert parse_rate("1/10h") == pytest.approx(0.1)
    assert parse_rate("1/10min") == pytest.approx(6.0)
    assert parse_rate("0.5/h") == pytest.approx(0.5)
    assert parse_rate("1/600s") == pytest.approx(6.0)
    assert parse_rate("3/d") == pytest.approx(0.125)
    assert parse_rate(2.0) == 2.0
    for bad in ("", "often", "1/0h", "-1/h", "nan"):
        with pytest.raises(InputError):
            parse_rate(bad)


@pytest.mark.parametrize("k", [-0.2, 0.0, 0.2])
def test_gev_fit_recovers_known_parameters(k):
    from scipy.stats import genextreme

    x = genextreme.rvs(k, loc=3.0, scale=0.5, size=20000, random_state=7)
    xi, alpha, kk = gev_fit(x)
    assert abs(xi - 3.0) < 0.03 and abs(alpha - 0.5) < 0.03 and abs(kk - k) < 0.04
    p = gev_fit(x)
    for level in (3.5, 4.5):
        assert gev_sf(level, p) == pytest.approx(genextreme.sf(level, k, 3, 0.5), rel=0.15)
    assert gev_quantile(gev_sf(4.2, p), p) == pytest.approx(4.2, abs=1e-9)
    g = gev_fit(x, "gumbel")
    assert g[2] == 0.0


def test_calibrated_bounds_give_the_stated_rate_on_fresh_noise():
    """Stationary AR(1) noise at 100 Hz (known truth): bounds for 12 alarms/h fitted on
    60 blocks of 10 s; counted on 10 h of fresh noise (120 expected) within a factor 2,
    for the Gumbel default (conservative: Gaussian maxima have a lighter tail than
    Gumbel's, measured 0.6x) and the fitted GEV shape (1.5x)."""
    from scipy.signal import lfilter

    from ursafe.detection.events import detect_events

    rng = np.random.default_rng(42)
    dt, phi = 0.01, 0.9

    def noise(n):
        e = rng.standard_normal((n, 2)) * np.sqrt(1 - phi**2)
        return lfilter([1.0], [1.0, -phi], e, axis=0)

    calib = noise(60_001)  # 600 s: 60 blocks of 10 s
    t = np.arange(calib.shape[0]) * dt
    fit = calibrate_bounds([calib], [t], 12.0, block=10.0, min_samples=2, bootstrap=100)
    gev = calibrate_bounds([calib], [t], 12.0, 10.0, min_samples=2, bootstrap=0, shape="gev")
    assert fit.n_blocks == 60 and fit.expected_per_hour == pytest.approx(12.0)
    lo, hi = fit.ci90_per_hour
    assert lo < 12.0 < hi
    assert np.all(fit.upper > 0) and np.all(fit.lower < 0)
    events = {"gumbel": 0, "gev": 0}
    hours = 0.0
    for _ in range(10):
        x = noise(360_000)
        tt = np.arange(x.shape[0]) * dt
        hours += tt[-1] / 3600
        for name, f in (("gumbel", fit), ("gev", gev)):
            events[name] += len(detect_events(tt, x, f.lower, f.upper, min_samples=2))
    for name, n_ev in events.items():
        assert 12.0 / 2 < n_ev / hours < 12.0 * 2, (name, n_ev, hours)
    assert events["gumbel"] < events["gev"]  # the Gumbel tail is the conservative one


def test_combined_fit_models_the_detectors_debounce_over_all_joints():
    """Six channels of white noise at 500 Hz (like the fast NDOB's estimate, whose
    values change sign from one sample to the next) and a debounce of 3 samples. The
    detector declares an event when *some* joint is out of band on 3 consecutive
    samples, not necessarily the same one, so per-channel maxima (``union``) see far
    fewer alarms than the detector makes; the combined statistic is the detector's own,
    and its stated rate holds within a factor 2 on fresh noise (known truth), where the
    union's is exceeded many times over (measured: 1.2x and 53x)."""
    from ursafe.detection.events import detect_events
    from ursafe.detection.thresholds.false_alarm import combined_statistic

    rng = np.random.default_rng(7)
    dt, n = 0.002, 6
    calib = rng.standard_normal((300_001, n))  # 600 s: 60 blocks of 10 s
    t = np.arange(calib.shape[0]) * dt
    fits = {m: calibrate_bounds([calib], [t], 12.0, 10.0, min_samples=3, bootstrap=0,
                                method=m) for m in ("combined", "union")}  # fmt: skip
    comb = fits["combined"]
    assert comb.method == "combined" and comb.to_dict()["kind"] == "combined"
    # the bounds are the standardised level z on every channel
    np.testing.assert_allclose(comb.upper, comb.params[:n, 0] + comb.z * comb.params[:n, 1])
    # the statistic is beyond z exactly where the detector's debounced mask is set
    both = np.concatenate([calib, -calib], axis=1)
    y = combined_statistic(both, comb.params, 3)
    out = ((calib > comb.upper) | (calib < comb.lower)).any(axis=1)
    run3 = out[:-2] & out[1:-1] & out[2:]
    np.testing.assert_array_equal(y > comb.z, run3)
    events = {"combined": 0, "union": 0}
    hours = 0.0
    for _ in range(3):
        x = rng.standard_normal((900_000, n))
        tt = np.arange(x.shape[0]) * dt
        hours += tt[-1] / 3600
        for name, f in fits.items():
            events[name] += len(
                detect_events(tt, x, f.lower, f.upper, merge_gap=0.2, min_samples=3)
            )
    rate = {k: v / hours for k, v in events.items()}
    assert 12.0 / 2 < rate["combined"] < 12.0 * 2, rate
    assert rate["union"] > 5 * 12.0, rate


def test_calibration_needs_enough_blocks_and_a_sane_rate():
    rng = np.random.default_rng(1)
    x = rng.standard_normal((2000, 2))
    t = np.arange(2000) * 0.01
    with pytest.raises(InputError, match="at least 10 blocks"):
        calibrate_bounds([x], [t], 1.0)  # one block per log
    with pytest.raises(InputError, match="too high"):
        calibrate_bounds([x], [t], 20000.0, block=1.0)
    mx, b = block_maxima([x], [t], 1.0, warmup=2.0, min_samples=3)
    assert mx.shape == (17, 4) and b == 1.0
    # the debounced maximum is at most the raw one
    raw, _ = block_maxima([x], [t], 1.0, warmup=2.0)
    assert np.all(mx <= raw + 1e-12)


def test_simulate_seeds_equals_simulate():
    from ursafe.experiment.simulate import SimulationSettings, simulate, simulate_seeds
    from ursafe.trajectory import load_trajectory

    traj = load_trajectory(ROOT / "trajectories" / "validation.json")
    s = SimulationSettings()
    a = simulate(traj.evaluate, 0.5, s.replace(seed=3))
    b = list(simulate_seeds(traj.evaluate, 0.5, s, [4, 3]))
    for key in ("t", "q", "qd", "current", "current_target", "tau_ext"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b[1], key))
    assert not np.array_equal(b[0].qd, b[1].qd)


# --------------------------------------------------------------------------- CLI


def _invoke(args):
    from ursafe.cli.main import main

    return CliRunner().invoke(main, args)


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """Collision-free runs (12 s) and one run with a soft push on tool0, as HDF5."""
    from ursafe.experiment.collisions import parse_collision
    from ursafe.experiment.log import write_log
    from ursafe.experiment.simulate import SimulationSettings, simulate_seeds
    from ursafe.trajectory import load_trajectory

    out = tmp_path_factory.mktemp("iso")
    traj = load_trajectory(ROOT / "trajectories" / "validation.json")
    s = SimulationSettings()
    paths = {}
    for seed, log in zip((10, 11), simulate_seeds(traj.evaluate, 12.0, s, [10, 11]), strict=True):
        paths[f"free-{seed}"] = out / f"free-{seed}.h5"
        write_log(paths[f"free-{seed}"], log)
    push = parse_collision("soft:t=5,link=7,force=40,duration=1.5,dir=1,0,0,point=0.03,0,0")
    (log,) = simulate_seeds(traj.evaluate, 12.0, s, [200], collisions=[push])
    paths["push"] = out / "push.h5"
    write_log(paths["push"], log)
    return out, paths


def test_thresholds_false_alarm_rate_and_detect_fields(identified, logs):
    out, paths = logs
    model = str(identified.model_path)
    free = [str(paths["free-10"]), str(paths["free-11"])]
    th = out / "th.json"
    res = _invoke(["thresholds", model, *free, "-o", str(th), "--observer", "ndob:beta=5"])
    assert res.exit_code == 0, res.output
    doc = json.loads(th.read_text())
    d = doc["detectors"]["ndob:beta=5"]
    assert len(d["noise_std"]) == 6 and all(v > 0 for v in d["noise_std"])
    # the NDOB's decoupled estimate has its own statistics (the isolation test's)
    assert d["isolation"]["signal"] == "decoupled" and d["isolation"]["rate"] == 30.0
    assert all(v > 0 for v in d["isolation"]["std"]) and len(d["isolation"]["max"]) == 6
    # a stated rate: blocks of 1 s, the statement is in the file
    fa = out / "fa.json"
    res = _invoke(
        ["thresholds", model, *free, "-o", str(fa), "--observer", "ndob:beta=5"]
        + ["--false-alarm-rate", "1/h", "--block", "1"]
    )
    assert res.exit_code == 0, res.output
    f = json.loads(fa.read_text())["detectors"]["ndob:beta=5"]["false_alarm"]
    assert f["requested_per_hour"] == 1.0 and f["n_blocks"] == 22  # 2 x 11 s after the warm-up
    assert f["expected_per_hour"] == pytest.approx(1.0)
    assert f["ci90_per_hour"][0] < f["ci90_per_hour"][1]
    assert "expected false alarms" in res.output
    # too few blocks, a bad rate: one line, exit 4, no file
    for extra, msg in (
        (["--false-alarm-rate", "1/h"], "at least 10 blocks"),
        (["--false-alarm-rate", "sometimes"], "false-alarm rate"),
    ):
        bad = out / "bad.json"
        r = _invoke(["thresholds", model, *free, "-o", str(bad), *extra])
        assert r.exit_code == 4 and msg in r.output and not bad.exists(), r.output
        assert len([ln for ln in r.output.splitlines() if ln.startswith("error:")]) == 1
    # detect: the push on tool0 is isolated on the last link with a force estimate
    res = _invoke(["detect", model, str(paths["push"]), "--thresholds", str(th), "--json"])
    assert res.exit_code in (0, 1), res.output
    rep = json.loads(res.output[res.output.index("{") :])
    ev = rep["combined"][0]
    assert ev["isolation"]["link"] == 6 and len(ev["isolation"]["significance"]) == 6
    assert ev["isolation"]["signal"] == "decoupled"
    assert ev["force"]["valid"] and abs(ev["force"]["peak"] - 40.0) < 0.15 * 40.0
    assert np.isfinite(ev["force"]["cond_at_peak"])
    # the text summary and the plot say it too
    png = out / "push.png"
    res = _invoke(
        ["detect", model, str(paths["push"]), "--thresholds", str(th), "--plot", str(png)]
    )
    assert res.exit_code in (0, 1), res.output
    assert "contact on link 6" in res.output and "|F|" in res.output
    assert png.stat().st_size > 0


def test_campaign_identification_stats_count_what_they_say():
    from ursafe.workflows.evaluate_report import identification_stats as _identification_stats

    def row(kind, true_link, iso, excl, force, est, detected=True):
        return {
            "kind": kind,
            "true_link": true_link,
            "force": force,
            "delay": {"d": 0.01 if detected else None},
            "isolated_link": {"d": iso},
            "isolation_excluded": {"d": excl},
            "force_estimate": {"d": est},
            "force_estimate_true_point": {"d": force * 1.1},
            "force_at_assumed_point": {"d": est * 2.0},
        }

    rows = [
        row("soft", 6, 6, False, 40.0, 42.0),  # right, ratio 1.05
        row("soft", 6, 5, True, 50.0, 40.0),  # excluded, ratio 0.8
        row("soft", 3, 2, False, 30.0, 10.0),  # wrong; not on the last link
        row("hard", 6, 6, False, 100.0, 40.0),  # right, hard ratio 0.4
        row("hard", 4, 4, False, 80.0, 30.0, detected=False),  # missed: not scored
    ]
    st = _identification_stats(rows, "d", 6)
    assert (st["isolation_scored"], st["isolation_correct"], st["isolation_excluded"]) == (3, 2, 1)
    assert st["isolation_rate"] == pytest.approx(2 / 3, abs=1e-4)
    assert st["force_soft"]["n"] == 2 and st["force_soft"]["within_15pct"] == 1
    assert st["force_soft"]["ratio_min"] == pytest.approx(0.8)
    assert st["force_hard"]["n"] == 1 and st["force_hard"]["ratio_median"] == pytest.approx(0.4)
    tp, pe = st["force_soft_true_point"], st["force_soft_point_error"]
    assert tp["n"] == 2 and tp["within_15pct"] == 2 and tp["ratio_max"] == pytest.approx(1.1)
    assert pe["n"] == 2 and pe["within_15pct"] == 0 and pe["ratio_min"] == pytest.approx(1.6)


@pytest.mark.slow
def test_false_alarm_check_on_the_simulator(identified):
    """The simulator check end to end, short: bounds for three rates and the margin rule,
    counted on unseen runs; a hard collision is detected with every set of bounds."""
    from ursafe.detection.thresholds.false_alarm_check import check_false_alarm_rates

    res = check_false_alarm_rates(
        identified.model_path,
        trajectory="default.json",
        detectors=["ndob:beta=5"],
        calib_periods=12,
        run_periods=12,
        max_hours=0.05,
        collisions=["hard:t=6.0,link=4,force=150,duration=0.03,dir=0,0,-1"],
    )
    bounds = [r["bounds"] for r in res.rows]
    assert bounds == ["1/10min", "1/h", "1/10h", "margin rule"]
    uppers = [np.asarray(r["upper"]) for r in res.rows[:3]]
    assert np.all(uppers[0] < uppers[1]) and np.all(uppers[1] < uppers[2])  # rarer: wider
    assert all(r["hours"] > 0.04 and not r["asserted"] for r in res.rows)
    (c,) = res.collisions
    assert all(d["ndob:beta=5"] is not None for d in c["delay_ms"].values())
    assert "stated" in res.markdown()


def test_phase_resolved_bounds_on_a_periodic_residual():
    """A repeated task: a periodic model error (period 10 s, peaks of different height)
    plus AR(1) noise. One fit per phase (5 phases of 2 s) from 60 periods: the fit
    states the rate asked for, and the rate counted on 10 h of fresh runs is not above
    it (Gumbel tails on Gaussian-like maxima are conservative: here ~0.05x, against
    ~0.3x for one fit per channel; docs/observers.md)."""
    from scipy.signal import lfilter

    from ursafe.detection.events import detect_events

    rng = np.random.default_rng(8)
    dt, phi = 0.01, 0.9

    def run(n):
        tt = np.arange(n) * dt
        d = np.stack([np.sin(2 * np.pi * tt / 10) * 2, np.cos(4 * np.pi * tt / 10)], axis=1)
        e = rng.standard_normal((n, 2)) * np.sqrt(1 - phi**2) * 0.5
        return tt, d + lfilter([1.0], [1.0, -phi], e, axis=0)

    t, x = run(60_001)
    fit = calibrate_bounds([x], [t], 12.0, block=10.0, min_samples=2, bootstrap=50, phases=5)
    assert fit.n_blocks == 60 and fit.params.shape == (5, 4, 3)
    assert fit.expected_per_hour == pytest.approx(12.0, rel=1e-6)
    events, hours = 0, 0.0
    for _ in range(10):
        tt, xx = run(360_001)
        events += len(detect_events(tt, xx, fit.lower, fit.upper, min_samples=2))
        hours += tt[-1] / 3600
    pooled = calibrate_bounds([x], [t], 12.0, block=10.0, min_samples=2, bootstrap=0)
    assert np.all(fit.upper >= pooled.upper - 0.05)  # phase-resolved is not laxer here
    assert events / hours < 12.0, (events, hours)
    with pytest.raises(InputError, match="phases"):
        calibrate_bounds([x], [t], 12.0, phases=5)


def test_campaign_at_a_false_alarm_rate(identified, tmp_path):
    """`ursafe evaluate --false-alarm-rate`: thresholds for the rate from 10 one-period
    free runs, the statement in the summary, the new per-collision and summary fields."""
    cfg_path = tmp_path / "fa.toml"
    cfg_path.write_text(
        '[evaluate]\ntrajectories = ["default.json"]\nsoft_duration = [0.5, 0.8]\n'
        "slot = 2.8\nrecovery = 1.0\nfree_runs = 10\ncheck_runs = 0\nforce_bins = 2\n"
        'detectors = ["ndob:beta=5"]\ndual = []\n'
    )
    out = tmp_path / "out"
    res = _invoke(
        ["evaluate", "-c", str(cfg_path), "--model", str(identified.model_path)]
        + ["--collisions", "3", "--seed", "2", "--false-alarm-rate", "1/h", "-o", str(out)]
        + ["--json"]
    )
    assert res.exit_code == 0, res.output
    summary = json.loads((out / "summary.json").read_text())
    fa = summary["false_alarm"]["default.json"]["ndob:beta=5"]
    assert fa["requested_per_hour"] == 1.0 and fa["n_blocks"] == 10
    st = summary["stats"]["ndob:beta=5"]
    assert "min_detected_force" in st["hard"] and "identification" in st
    for row in summary["collisions"]:
        assert row["true_link"] == min(row["link"], 6)
        assert set(row["isolated_link"]) == {"ndob:beta=5"}
        assert set(row["force_estimate_true_point"]) == {"ndob:beta=5"}
        assert set(row["force_at_assumed_point"]) == {"ndob:beta=5"}
    report = (out / "report.md").read_text()
    assert "false-alarm rate of 1/h" in report and "Isolation and contact force" in report
