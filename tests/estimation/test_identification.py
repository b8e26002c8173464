"""Identification steps 5-7 on simulated data with known truth."""

from __future__ import annotations

import numpy as np
import pytest

from ursafe.errors import ExcitationError, InputError, SolverError
from ursafe.estimation.consistency import pseudo_inertia
from ursafe.estimation.drive_gains import _cluster_std, estimate_drive_gains, parse_fixed_gains
from ursafe.estimation.estimate import estimate
from ursafe.estimation.leastsquares import check_excitation
from ursafe.experiment.simulate import SimulationSettings, simulate, truth_params
from ursafe.model import load_robot
from ursafe.processing.filtering import (
    ProcessingConfig,
    Signals,
    central_difference,
    lowpass,
    process,
    signals,
)
from ursafe.trajectory.fourier import Trajectory
from ursafe.validation.validate import validate

Q0 = np.array([0.0, -np.pi / 2, 0.0, -np.pi / 2, 0.0, 0.0])
PAYLOAD = 2.805


@pytest.fixture(scope="module")
def robot():
    return load_robot()


def _traj(seed: int, period: float = 8.0, harmonics: int = 4, scale: float = 0.15):
    rng = np.random.default_rng(seed)
    return Trajectory(
        rng.normal(0, scale, (6, harmonics)), rng.normal(0, scale, (6, harmonics)), Q0, period
    )


def _clean(log) -> Signals:
    return Signals(log.t, log.q, log.qd, log.extras["qdd_true"], log.current, None)


@pytest.fixture(scope="module")
def clean_runs(robot):
    s = SimulationSettings().replace(noise_free=True)
    tr = _traj(1)
    u = simulate(tr.evaluate, tr.period, s, robot=robot)
    loaded = simulate(tr.evaluate, tr.period, s, payload_mass=PAYLOAD, robot=robot)
    v = simulate(_traj(2).evaluate, 8.0, s, robot=robot)
    return s, u, loaded, v


@pytest.fixture(scope="module")
def noisy_runs(robot):
    s = SimulationSettings(seed=3)
    tr = _traj(1, period=16.0, harmonics=5)
    u = simulate(tr.evaluate, 2 * tr.period, s, robot=robot)
    v = simulate(_traj(2).evaluate, 8.0, s.replace(seed=4), robot=robot)
    return s, u, v


def test_ols_recovers_truth_noise_free(robot, clean_runs) -> None:
    s, u, _, _ = clean_runs
    base = robot.base()
    model = estimate(robot, _clean(u), np.array(s.drive_gains), "ols", friction_eps=s.friction_eps)
    truth = base.to_base(truth_params(robot, s))
    err = np.abs(model.pi_b - truth)
    assert np.max(err) <= 1e-6 * np.max(np.abs(truth))
    assert np.all(err <= 1e-6 * np.maximum(np.abs(truth), 1e-2))


def _clean_gains(robot, clean_runs, **kw):
    s, u, loaded, _ = clean_runs
    return estimate_drive_gains(
        robot, robot.base(), _clean(u), _clean(loaded), PAYLOAD,
        friction_eps=s.friction_eps, pi_ref=robot.pi_urdf, **kw,
    )  # fmt: skip


def test_drive_gains_recovered_noise_free(robot, clean_runs) -> None:
    res = _clean_gains(robot, clean_runs)
    k = np.asarray(clean_runs[0].drive_gains)
    np.testing.assert_allclose(res.methods["ols"], k, rtol=1e-6)
    np.testing.assert_allclose(res.methods["tls"], k, rtol=1e-6)
    np.testing.assert_allclose(res.methods["sdp"], k, rtol=2e-3)
    # the output error starts from the SDP and reaches the exact gains
    np.testing.assert_allclose(res.methods["oe"], k, rtol=1e-5)
    np.testing.assert_allclose(res.gains, res.methods["oe"])  # the default
    assert np.all(res.std >= 0)
    # noise-free: every gain well determined, so no warning
    assert res.warnings == []
    assert np.all(res.signal_ratio[:5] > 3)


def test_fixed_drive_gain_is_kept_and_the_others_recovered(robot, clean_runs) -> None:
    k = np.asarray(clean_runs[0].drive_gains)
    res = _clean_gains(robot, clean_runs, fixed={0: float(k[0])})
    for m in ("ols", "tls", "sdp", "oe"):
        assert res.methods[m][0] == k[0]
    np.testing.assert_allclose(res.methods["oe"], k, rtol=1e-5)
    np.testing.assert_allclose(res.methods["ols"], k, rtol=1e-6)
    np.testing.assert_allclose(res.methods["sdp"], k, rtol=2e-3)
    assert res.std[0] == 0.0 and res.to_dict()["fixed"] == {"1": float(k[0])}
    with pytest.raises(InputError, match="joint 7 does not exist"):
        _clean_gains(robot, clean_runs, fixed={6: 1.0})
    with pytest.raises(InputError, match="positive"):
        _clean_gains(robot, clean_runs, fixed={1: -2.0})


def test_parse_fixed_gains() -> None:
    assert parse_fixed_gains(["1=10", "6=9.5"], "cli") == {0: 10.0, 5: 9.5}
    assert parse_fixed_gains({"2": 10.7}, "cfg") == {1: 10.7}
    assert parse_fixed_gains({}, "cfg") == {}
    for bad in (["1:10"], ["x=1"], ["0=1"]):
        with pytest.raises(InputError, match="cli"):
            parse_fixed_gains(bad, "cli")


def test_cluster_robust_std_matches_monte_carlo_with_correlated_noise() -> None:
    """Sandwich std over time blocks vs the spread of the estimate over many replicates.

    AR(1) noise (rho = 0.95, like the residuals of filtered 100 Hz signals): the iid
    formula understates the std several times, the cluster-robust one does not.
    """
    rng = np.random.default_rng(0)
    m, k, rho, reps = 2000, 3, 0.95, 300
    t = np.arange(m) * 0.01
    A = np.column_stack([np.sin(0.7 * t), np.cos(1.3 * t), np.ones(m)])
    XtXi = np.linalg.inv(A.T @ A)
    cid = np.floor(t / 1.0).astype(int)
    est, s_iid, s_cl = [], [], []
    for _ in range(reps):
        e = np.empty(m)
        e[0] = rng.normal()
        w = rng.normal(0, np.sqrt(1 - rho**2), m)
        for i in range(1, m):
            e[i] = rho * e[i - 1] + w[i]
        x = XtXi @ A.T @ e
        r = e - A @ x
        est.append(x)
        s_iid.append(np.sqrt(np.diag(XtXi) * (r @ r) / (m - k)))
        s_cl.append(_cluster_std(A, r, XtXi, cid))
    true_std = np.std(est, axis=0)
    assert np.all(np.mean(s_iid, axis=0) < 0.5 * true_std)
    np.testing.assert_allclose(np.mean(s_cl, axis=0), true_std, rtol=0.3)


def test_noisy_estimate_within_a_few_std(robot, clean_runs) -> None:
    """White current noise of known std: the OLS errors are within a few sigma (Eq. 6)."""
    s, u, _, _ = clean_runs
    rng = np.random.default_rng(7)
    noisy = u.current + rng.normal(0.0, 1.0, u.current.shape) * np.asarray(s.current_noise)
    sig = Signals(u.t, u.q, u.qd, u.extras["qdd_true"], noisy, None)
    model = estimate(robot, sig, np.array(s.drive_gains), "ols", friction_eps=s.friction_eps)
    truth = robot.base().to_base(truth_params(robot, s))
    z = np.abs(model.pi_b - truth) / model.pi_b_std
    assert 0.3 < np.median(z) < 1.2  # |N(0, 1)| has median 0.67
    assert np.all(z < 5.0)


def test_full_sensor_noise_estimate_close_to_truth(robot, noisy_runs) -> None:
    """Quantised, noisy q/qd/current, processed as usual: predictions close to the truth's."""
    s, u, v = noisy_runs
    sig, val = signals(process(u)), signals(process(v))
    model = estimate(robot, sig, np.array(s.drive_gains), "ols", friction_eps=s.friction_eps)
    pred = robot.inverse_dynamics(val.q, val.qd, val.qdd, model.pi, s.friction_eps)
    true = robot.inverse_dynamics(val.q, val.qd, val.qdd, truth_params(robot, s), s.friction_eps)
    rel = np.linalg.norm(pred - true, axis=0) / np.linalg.norm(true, axis=0)
    assert np.all(rel < 0.05)


def test_pc_estimate_is_consistent_and_predicts_as_well(robot, noisy_runs) -> None:
    s, u, v = noisy_runs
    cfg = ProcessingConfig(velocity_cutoff=20, current_cutoff=40)
    sig, val = signals(process(u, cfg)), signals(process(v, cfg))
    k = np.array(s.drive_gains)
    ols = estimate(robot, sig, k, "ols", friction_eps=s.friction_eps)
    pc = estimate(robot, sig, k, "pc", friction_eps=s.friction_eps)
    for i in range(6):
        b = 14 * i
        assert np.linalg.eigvalsh(pseudo_inertia(pc.pi[b : b + 10])).min() > -1e-9
        assert pc.pi[b + 10] >= -1e-9 and pc.pi[b + 11] >= -1e-9 and pc.pi[b + 12] >= -1e-9
    # the standard vector reproduces its own base parameters (bijection)
    np.testing.assert_allclose(robot.base().to_base(pc.pi), pc.pi_b, atol=1e-9)
    r_ols = validate(robot, ols, val).rms
    r_pc = validate(robot, pc, val).rms
    assert np.all(r_pc <= 1.05 * r_ols + 1e-3)


def test_wls_weights_are_joint_noise(robot, noisy_runs) -> None:
    s, u, _ = noisy_runs
    sig = signals(process(u))
    wls = estimate(robot, sig, np.array(s.drive_gains), "wls", friction_eps=s.friction_eps)
    assert wls.method == "wls" and np.all(np.isfinite(wls.pi_b_std))


def test_static_log_is_insufficient_excitation(robot) -> None:
    n = 400
    q = np.tile(Q0, (n, 1))
    sig = Signals(np.arange(n) * 0.01, q, np.zeros((n, 6)), np.zeros((n, 6)), np.ones((n, 6)), None)
    with pytest.raises(ExcitationError, match="insufficient excitation"):
        estimate(robot, sig, np.ones(6), "ols")


def test_one_joint_moving_is_insufficient_excitation(robot) -> None:
    t = np.linspace(0, 10, 1000)
    q = np.tile(Q0, (t.size, 1))
    q[:, 1] += 0.5 * np.sin(t)
    qd = np.zeros_like(q)
    qd[:, 1] = 0.5 * np.cos(t)
    qdd = np.zeros_like(q)
    qdd[:, 1] = -0.5 * np.sin(t)
    sig = Signals(t, q, qd, qdd, np.ones_like(q), None)
    with pytest.raises(ExcitationError, match=r"cond\(W_b\) ="):
        estimate(robot, sig, np.ones(6), "pc")


def test_check_excitation_returns_cond() -> None:
    rng = np.random.default_rng(0)
    W = rng.normal(size=(200, 5))
    c = check_excitation(W)
    s = np.linalg.svd(W, compute_uv=False)
    assert c == pytest.approx(s[0] / s[-1])


@pytest.mark.parametrize("seed", [3, 17])
def test_output_error_removes_the_pull_towards_zero(seed) -> None:
    """Eq. (10) with noise on the current side: least squares attenuates the gain by
    about 1 / (1 + var(noise) / var(payload signal)); the output error does not."""
    from ursafe.estimation.drive_gains import _output_error

    rng = np.random.default_rng(seed)
    n, N, p = 2, 3000, 4
    k_true = rng.uniform(5.0, 12.0, n)
    theta = rng.normal(0, 1, p)
    Wu = rng.normal(0, 1, (n * N, p))
    Wl = Wu + rng.normal(0, 0.05, (n * N, p))  # the same motion, slightly different samples
    pay = rng.normal(0, 1, n * N)  # the known payload's torque (loaded run's rows)
    joint = np.repeat(np.arange(n), N)
    noise = 0.5 / k_true[joint]  # model error in current units: signal ratio ~ 2
    Iu = (Wu @ theta) / k_true[joint] + noise * rng.standard_normal(n * N)
    Il = (Wl @ theta + pay) / k_true[joint] + noise * rng.standard_normal(n * N)

    def block(current):
        D = np.zeros((n * N, n))
        D[np.arange(n * N), joint] = current
        return D

    A = np.block([[Wu, -block(Iu)], [Wl, -block(Il)]])
    rhs = np.concatenate([np.zeros(n * N), -pay])
    x_ols = np.linalg.lstsq(A, rhs, rcond=None)[0]
    k_ols = x_ols[p:]
    clusters = np.arange(2 * n * N) // 100
    rows = np.concatenate([joint, joint])
    k_oe, std, std_iid = _output_error(A, rhs, p, rows, {}, x_ols, clusters)
    assert np.all(k_ols < 0.9 * k_true)  # the attenuation this setup is built to show
    np.testing.assert_allclose(k_oe, k_true, rtol=0.02)
    assert np.all(np.abs(k_oe - k_true) < 4 * std)
    assert np.all(std_iid > 0) and np.all(np.isfinite(std_iid))
    fixed_oe, fixed_std, _ = _output_error(A, rhs, p, rows, {0: float(k_true[0])}, x_ols, clusters)
    assert fixed_oe[0] == k_true[0] and fixed_std[0] == 0.0
    np.testing.assert_allclose(fixed_oe[1], k_true[1], rtol=0.02)


def test_infeasible_sdp_is_a_clear_error_with_ols_fallback(robot, clean_runs) -> None:
    s, u, _, _ = clean_runs
    bounds = [(1000.0, 1.0)] + [(None, None)] * 5
    with pytest.raises(SolverError, match="physically consistent") as info:
        estimate(robot, _clean(u), np.array(s.drive_gains), "pc", mass_bounds=bounds)
    assert info.value.fallback.method == "ols"  # type: ignore[attr-defined]


def test_unknown_method_and_bad_gains(robot, clean_runs) -> None:
    _, u, _, _ = clean_runs
    with pytest.raises(InputError, match="method"):
        estimate(robot, _clean(u), np.ones(6), "magic")
    with pytest.raises(InputError, match="drive gains"):
        estimate(robot, _clean(u), np.ones(3), "ols")
    with pytest.raises(InputError, match="payload"):
        estimate_drive_gains(robot, robot.base(), _clean(u), _clean(u), 0.0)


# ---------------------------------------------------------------- processing


def test_lowpass_is_zero_phase() -> None:
    fs = 100.0
    t = np.arange(0, 20, 1 / fs)
    x = np.sin(2 * np.pi * 0.5 * t)[:, None]
    y = lowpass(x + 0.1 * np.sin(2 * np.pi * 30 * t)[:, None], fs, 7.5, 5)
    mid = slice(200, -200)
    np.testing.assert_allclose(y[mid], x[mid], atol=2e-3)


def test_central_difference_nonuniform_exact_for_quadratics() -> None:
    rng = np.random.default_rng(0)
    t = np.cumsum(rng.choice([0.008, 0.010, 0.012], 300))
    x = (3 * t**2 - t)[:, None]
    np.testing.assert_allclose(central_difference(t, x)[:, 0], 6 * t - 1, atol=1e-9)


def test_process_trims_and_records_settings(robot, clean_runs) -> None:
    _, u, _, _ = clean_runs
    cfg = ProcessingConfig(trim_start=0.5, trim_end=0.25, trim_rest=False, decimate=2)
    p = process(u, cfg)
    assert p.t[0] >= u.t[0] + 0.5 - 1e-12 and p.t[-1] <= u.t[-1] - 0.25 + 1e-12
    assert np.allclose(np.diff(p.t), 2 * np.median(np.diff(u.t)))
    assert "qdd" in p.extras and "processed" in p.attrs
    # qdd of the filtered velocity matches the truth away from the ends


def test_process_qdd_of_smooth_motion_on_jittered_time() -> None:
    """Central differences on non-uniform stamps + zero-phase filtering recover qdd."""
    from ursafe.experiment.log import Log

    rng = np.random.default_rng(0)
    t = 100.0 + np.cumsum(rng.choice([0.008, 0.010, 0.012], 3000))
    w = 2 * np.pi * np.array([0.2, 0.3, 0.5, 0.7, 1.0, 1.3])
    qd = np.sin(w * t[:, None])
    log = Log(t=t, q=-np.cos(w * t[:, None]) / w, qd=qd, current=qd.copy())
    p = process(log)
    qdd_true = w * np.cos(w * p.t[:, None])
    err = np.sqrt(np.mean((p.extras["qdd"] - qdd_true) ** 2, axis=0)) / w
    assert np.all(err < 0.01)


def test_process_bad_settings(clean_runs) -> None:
    _, u, _, _ = clean_runs
    with pytest.raises(InputError, match="cut-off"):
        process(u, ProcessingConfig(velocity_cutoff=1000.0))
    with pytest.raises(InputError, match="unknown keys"):
        ProcessingConfig.from_dict({"cutof": 3})
    with pytest.raises(InputError, match="remain after trimming"):
        process(u, ProcessingConfig(trim_start=5, trim_end=5, trim_rest=False))
    static = u.select(slice(0, 200))
    static.qd[:] = 0.0
    with pytest.raises(ExcitationError, match="never moves"):
        process(static)
    with pytest.raises(InputError, match="not a processed log"):
        signals(u)
