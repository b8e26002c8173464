"""Nonlinear friction: models, fit, model-file block, validation hook, CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from ursafe.cli.main import main
from ursafe.errors import ExcitationError, InputError
from ursafe.estimation.friction import FitSettings, fit_friction, fit_joint, residual_torque
from ursafe.estimation.model_file import IdentifiedModel, load_model
from ursafe.experiment.log import Log, write_log
from ursafe.model import load_robot
from ursafe.model.friction import (
    FrictionModel,
    JointFriction,
    displacement,
    friction_torque,
    hold_state,
    play_operator,
    predict_torque,
    rigid_body_params,
)
from ursafe.processing.filtering import Signals
from ursafe.validation.friction import compare_friction, stand_still
from ursafe.validation.validate import validate

TRUE = dict(fv=8.0, fc=4.0, fs=2.0, vs=0.08, f0=0.3)


@pytest.fixture(scope="module")
def robot():
    return load_robot()


def _swing(duration=30.0, amp=1.0, period=6.0, dt=0.01, rest=0.0):
    """A joint swinging back and forth (plus optional stand-still at the end)."""
    t = np.arange(0.0, duration, dt)
    qd = amp * np.sin(2 * np.pi * t / period)
    if rest:
        tr = t[-1] + dt + np.arange(0.0, rest, dt)
        t = np.concatenate([t, tr])
        qd = np.concatenate([qd, np.zeros_like(tr)])
    return t, qd


def _params(jf: JointFriction) -> dict[str, float]:
    return {k: getattr(jf, k) for k in TRUE}


# --------------------------------------------------------------- closed form
def test_smooth_curve_recovered_noise_free() -> None:
    t, qd = _swing()
    truth = JointFriction(**TRUE, eps=0.01, transition="smooth")
    r = truth.torque(qd)
    fit = fit_joint(qd, r, t, FitSettings(transition="smooth", loss="linear"))
    got = fit.joint
    for k, v in TRUE.items():
        assert getattr(got, k) == pytest.approx(v, rel=1e-4, abs=1e-5), k
    assert got.eps == pytest.approx(0.01, rel=1e-3)
    assert fit.rms < 1e-6 < fit.rms_linear
    assert set(got.std) == {"fv", "fc", "fs", "vs", "f0", "eps"}


def test_hold_curve_recovered_with_noise(rng) -> None:
    t, qd = _swing(rest=5.0)
    truth = JointFriction(**TRUE, delta=3e-4, transition="hold")
    r = truth.series(t, qd) + rng.normal(0, 0.05, t.size)
    fit = fit_joint(qd, r, t, FitSettings(transition="hold"))
    got = fit.joint
    assert got.transition == "hold"
    for k, v in TRUE.items():
        assert abs(getattr(got, k) - v) < 5 * got.std[k] + 0.05 * abs(v), k
    assert got.delta == pytest.approx(3e-4, rel=0.1)
    assert fit.rms == pytest.approx(0.05, rel=0.1)
    # the memoryless form for callers without history is fitted too
    assert 1e-3 <= got.eps <= 0.25
    assert got.diagnostics["n_samples"] == t.size
    assert got.diagnostics["success"]


def test_outliers_robust_loss(rng) -> None:
    t, qd = _swing()
    truth = JointFriction(**TRUE, eps=0.01, transition="smooth")
    r = truth.torque(qd) + rng.normal(0, 0.05, t.size)
    bad = rng.choice(t.size, t.size // 50, replace=False)
    r[bad] += rng.choice([-20.0, 20.0], bad.size)
    robust = fit_joint(qd, r, t, FitSettings(transition="smooth")).joint
    plain = fit_joint(qd, r, t, FitSettings(transition="smooth", loss="linear")).joint
    assert abs(robust.fc + robust.fs - 6.0) < 0.1
    assert abs(robust.fv - 8.0) < 0.1
    assert abs(robust.f0 - 0.3) < abs(plain.f0 - 0.3) + 0.05


def test_several_series_pooled() -> None:
    t1, qd1 = _swing(30.0)
    t2, qd2 = _swing(30.0, amp=0.5, period=6.0)
    truth = JointFriction(**TRUE, delta=2e-4)
    fit = fit_joint(
        [qd1, qd2], [truth.series(t1, qd1), truth.series(t2, qd2)], [t1, t2], FitSettings()
    )
    assert fit.joint.diagnostics["n_series"] == 2
    assert fit.joint.delta == pytest.approx(2e-4, rel=1e-3)


# ------------------------------------------------------------ hold machinery
def test_hold_state_keeps_direction_at_rest_and_follows_creep() -> None:
    x = np.concatenate([np.linspace(0, -0.01, 100), np.full(100, -0.01)])
    c = hold_state(x, 1e-3, 0.0)
    assert c[99] == pytest.approx(-1.0, abs=1e-4)
    assert np.all(c[100:] == c[99])  # stand-still: held
    creep = np.linspace(0, 0.01, 1000)  # slow creep counts as motion
    assert hold_state(creep, 1e-3, -1.0)[-1] == pytest.approx(1.0, abs=1e-3)
    # exact Dahl solution along a monotone displacement: c = 1 - 2 exp(-x / delta)
    xs = np.linspace(0, 3e-3, 31)
    np.testing.assert_allclose(hold_state(xs, 1e-3, -1.0), 1 - 2 * np.exp(-xs / 1e-3), atol=1e-12)


def test_play_operator_ignores_small_back_and_forth() -> None:
    x = np.array([0.0, 1e-5, -1e-5, 1e-5, 5e-5, 4e-5])
    p = play_operator(x, 2e-5)
    np.testing.assert_allclose(p, [0, 0, 0, 0, 3e-5, 3e-5])
    np.testing.assert_allclose(play_operator(x, 0.0), x)


def test_tracker_matches_batch_series() -> None:
    t, qd = _swing(20.0, rest=3.0)
    fm = FrictionModel(
        [
            JointFriction(**TRUE, delta=3e-4, eps=0.02),
            JointFriction(fv=2.0, fc=1.0, f0=0.1, eps=0.01, transition="smooth"),
        ]
    )
    Q = np.column_stack([qd, 0.7 * qd])
    batch = fm.series(t, Q)
    tr = fm.tracker()
    stream = np.array(
        [tr.step(Q[0], 0.0)] + [tr.step(Q[k], t[k] - t[k - 1]) for k in range(1, t.size)]
    )
    np.testing.assert_allclose(stream, batch, atol=1e-9)
    np.testing.assert_allclose(fm.torque(Q)[:, 1], batch[:, 1])
    assert fm.torque(Q[5]).shape == (2,)


def test_stand_still_phases() -> None:
    t = np.arange(0, 3, 0.01)
    qd = np.where((t > 1) & (t < 2), 0.0, 0.5)
    qd[50] = 0.0  # a crossing, not a stand-still phase
    s = stand_still(qd, t, 0.01, 0.5)
    assert s.sum() == 99 and not s[50]


# --------------------------------------------------------------- bad input
def test_too_few_samples() -> None:
    t, qd = _swing(1.0)
    with pytest.raises(InputError, match="too few"):
        fit_joint(qd, qd, t)


def test_non_moving_joint() -> None:
    t = np.arange(0, 30, 0.01)
    qd = 0.001 * np.sin(t)
    with pytest.raises(ExcitationError, match="does not move"):
        fit_joint(qd, np.zeros_like(qd), t)
    one_way = np.full_like(t, 0.3)
    with pytest.raises(ExcitationError, match="does not move"):
        fit_joint(one_way, np.zeros_like(t), t)


def test_bad_arrays_and_settings() -> None:
    t, qd = _swing()
    r = np.zeros_like(qd)
    bad = qd.copy()
    bad[3] = np.nan
    with pytest.raises(InputError, match="non-finite"):
        fit_joint(bad, r, t)
    with pytest.raises(InputError, match="equal length"):
        fit_joint(qd, r[:-1], t)
    with pytest.raises(InputError, match="t must increase"):
        fit_joint(qd, r, t[::-1])
    with pytest.raises(InputError, match="loss"):
        fit_joint(qd, r, t, FitSettings(loss="l2"))
    with pytest.raises(InputError, match="transition"):
        fit_joint(qd, r, t, FitSettings(transition="dahl"))


def test_model_block_validation() -> None:
    with pytest.raises(InputError, match="kind"):
        FrictionModel.from_dict({"kind": "lugre", "joints": [{"fv": 1, "fc": 1, "f0": 0}]})
    with pytest.raises(InputError, match="lacks"):
        FrictionModel.from_dict({"joints": [{"fv": 1}]})
    with pytest.raises(InputError, match="delta > 0"):
        FrictionModel.from_dict({"joints": [{"fv": 1, "fc": 1, "f0": 0, "delta": 0}]})
    with pytest.raises(InputError, match="non-empty"):
        FrictionModel.from_dict({"joints": []})


# ------------------------------------------------ synthetic robot, model file
def _true_friction(n: int) -> FrictionModel:
    js = [JointFriction(fv=3.0 + j, fc=2.0, fs=1.0, vs=0.1, f0=0.1, delta=2e-4) for j in range(n)]
    return FrictionModel(js)


def _robot_log(robot, joint: int, fm: FrictionModel, gains, duration=40.0):
    """A noise-free processed single-joint run: ``joint`` swings, the others hold."""
    t = np.arange(0.0, duration, 0.01)
    q = np.tile([0.0, -1.2, 1.0, -1.4, 0.3, 0.0], (t.size, 1))
    w = 2 * np.pi / 8.0
    q[:, joint] += 0.8 * np.sin(w * t) / w
    qd = np.zeros_like(q)
    qd[:, joint] = 0.8 * np.cos(w * t)
    qdd = np.zeros_like(q)
    qdd[:, joint] = -0.8 * w * np.sin(w * t)
    pi = robot.pi_urdf.copy()
    tau = robot.inverse_dynamics(q, qd, qdd, pi) + fm.series(t, qd)
    cur = tau / gains
    return Log(
        t=t,
        q=q,
        qd=qd,
        current=cur,
        extras={"qdd": qdd, "qd_filtered": qd, "current_filtered": cur},
    )


def _model(robot, gains) -> IdentifiedModel:
    pi = robot.pi_urdf.copy().reshape(robot.n, 14)
    pi[:, 11:14] = [3.0, 2.5, 0.1]  # a linear friction (wrong on purpose)
    return IdentifiedModel(pi=pi.ravel(), drive_gains=np.asarray(gains, float), method="ols")


def _sig(log: Log) -> Signals:
    return Signals(log.t, log.q, log.extras["qd_filtered"], log.extras["qdd"], log.current, None)


def test_fit_friction_on_single_joint_runs(robot) -> None:
    gains = np.full(robot.n, 10.0)
    truth = _true_friction(robot.n)
    logs = [_robot_log(robot, j, truth, gains, 30.0) for j in (0, 5)]
    model = _model(robot, gains)
    res = fit_friction(robot, model, [_sig(g) for g in logs], ["j1", "j6"])
    fitted = [jf.fitted for jf in res.model.joints]
    assert fitted == [True, False, False, False, False, True]
    assert res.used[0] == ["j1"] and res.used[5] == ["j6"]
    for j in (0, 5):
        got = res.model.joints[j]
        for k in ("fv", "fc", "fs", "vs", "f0", "delta"):
            assert getattr(got, k) == pytest.approx(getattr(truth.joints[j], k), rel=1e-3), k
    # a joint not fitted keeps the model's linear friction exactly
    lin = res.model.joints[1]
    assert (lin.fv, lin.fc, lin.f0, lin.fs, lin.eps) == (3.0, 2.5, 0.1, 0.0, 0.0)
    assert "no log moves it" in res.skipped[1]
    with pytest.raises(ExcitationError, match="joint 2"):
        fit_friction(robot, model, [_sig(g) for g in logs], joints=[1])
    with pytest.raises(InputError, match="no logs"):
        fit_friction(robot, model, [])


def test_model_file_round_trip_and_prediction(robot, tmp_path) -> None:
    gains = np.full(robot.n, 10.0)
    truth = _true_friction(robot.n)
    model = _model(robot, gains)
    log = _robot_log(robot, 5, truth, gains, 20.0)
    sig = _sig(log)
    # without the block: exactly the linear model, everywhere
    assert model.friction_model is None
    np.testing.assert_array_equal(
        predict_torque(robot, model, sig.t, sig.q, sig.qd, sig.qdd),
        robot.inverse_dynamics(sig.q, sig.qd, sig.qdd, model.pi, model.friction_eps),
    )
    np.testing.assert_allclose(
        friction_torque(robot, model, sig.qd), robot.friction(sig.qd, model.pi, model.friction_eps)
    )
    nl = model.with_friction_model(truth)
    assert model.friction_model is None  # the original is untouched
    path = tmp_path / "model-nl.json"
    nl.save(path)
    back = load_model(path)
    fm = back.friction_model
    assert fm is not None and fm.transition == "hold"
    np.testing.assert_allclose(fm.series(sig.t, sig.qd), truth.series(sig.t, sig.qd))
    # the validation hook uses it: the truth friction predicts the log exactly
    v_nl = validate(robot, back, sig)
    v_lin = validate(robot, model, sig)
    assert np.all(v_nl.rms < 1e-9)
    assert v_lin.rms[5] > 0.1
    np.testing.assert_allclose(residual_torque(robot, back, sig), truth.series(sig.t, sig.qd))
    cmp = compare_friction(robot, {"lin": model, "nl": back}, sig)
    assert cmp["models"]["nl"]["rms"][5] < 1e-9 < cmp["models"]["lin"]["rms"][5]
    # the streaming drop-in for observers
    tr = fm.tracker()
    out = friction_torque(robot, back, sig.qd[0], tracker=tr, dt=0.0)
    assert out.shape == (robot.n,)
    with pytest.raises(InputError, match="dt"):
        friction_torque(robot, back, sig.qd[0], tracker=tr)
    assert rigid_body_params(model.pi, robot.n).reshape(robot.n, 14)[:, 11:14].sum() == 0
    # the detection stage (ursafe thresholds / detect) gives the observers this friction
    from ursafe.observers import LogTerms

    dyn = load_model(path).dynamics()
    assert dyn.friction_model is not None
    terms = LogTerms(dyn, sig.q, sig.qd, np.zeros_like(sig.q), sig.t)
    np.testing.assert_allclose(terms.friction, truth.series(sig.t, sig.qd))
    model.save(tmp_path / "model-lin.json")
    assert load_model(tmp_path / "model-lin.json").dynamics().friction_model is None


def test_displacement_trapezoid() -> None:
    t = np.array([0.0, 0.1, 0.3])
    np.testing.assert_allclose(displacement(t, np.array([1.0, 1.0, 2.0])), [0.0, 0.1, 0.4])


# ------------------------------------------------------------------- CLI
def test_cli_friction_end_to_end(robot, tmp_path) -> None:
    gains = np.full(robot.n, 10.0)
    truth = _true_friction(robot.n)
    _model(robot, gains).save(tmp_path / "model.json")
    write_log(tmp_path / "j6.h5", _robot_log(robot, 5, truth, gains, 30.0))
    write_log(tmp_path / "val.h5", _robot_log(robot, 5, truth, gains, 12.0))
    out = tmp_path / "nl.json"
    r = CliRunner().invoke(
        main,
        [
            "friction",
            str(tmp_path / "model.json"),
            str(tmp_path / "j6.h5"),
            "--validate",
            str(tmp_path / "val.h5"),
            "--rows",
            "101:1100",
            "-o",
            str(out),
        ],
    )
    assert r.exit_code == 0, r.output
    assert "linear friction kept" in r.output and "validation on" in r.output
    d = json.loads(out.read_text())
    block = d["extra"]["friction_model"]
    assert block["kind"] == "stribeck" and block["joints"][5]["fitted"]
    assert block["provenance"]["validation"]["samples"] == 1000
    r = CliRunner().invoke(main, ["validate", str(out), str(tmp_path / "val.h5")])
    assert r.exit_code == 0 and "0.000" in r.output.splitlines()[-1]


def test_cli_friction_bad_input(robot, tmp_path) -> None:
    gains = np.full(robot.n, 10.0)
    _model(robot, gains).save(tmp_path / "model.json")
    log = _robot_log(robot, 5, _true_friction(robot.n), gains, 10.0)
    still = Log(
        t=log.t,
        q=np.tile(log.q[0], (log.t.size, 1)),
        qd=np.zeros_like(log.qd),
        current=log.current,
        extras={"qdd": np.zeros_like(log.qd)},
    )
    write_log(tmp_path / "still.h5", still)
    run = CliRunner().invoke
    m = str(tmp_path / "model.json")
    r = run(main, ["friction", m, str(tmp_path / "still.h5"), "-o", str(tmp_path / "o.json")])
    assert r.exit_code == 4 and "no joint moves enough" in r.output
    assert not (tmp_path / "o.json").exists()
    still_h5, x = str(tmp_path / "still.h5"), str(tmp_path / "x.json")
    for opts, msg in [
        (["--joints", "9"], "--joints"),
        (["--play", "x"], "--play"),
        (["--rows", "5:1"], "--rows"),
        (["--rows", "1:5"], "--rows needs --validate"),
        (["--f-scale", "-1"], "--f-scale"),
    ]:
        r = run(main, ["friction", m, still_h5, *opts, "-o", x])
        assert r.exit_code == 4 and msg in r.output, (opts, r.output)
    (tmp_path / "bad.json").write_text("{}")
    r = run(main, ["friction", str(tmp_path / "bad.json"), still_h5, "-o", x])
    assert r.exit_code == 4 and "lacks" in r.output
    assert not (tmp_path / "x.json").exists()


# ---------------------------------------------------------------- real data
@pytest.mark.real
def test_real_jointwise_joint6(real_data, robot) -> None:
    """Joint 6's single-joint run: the fit beats the linear friction on its own data."""
    from ursafe.config import CONFIG_DIR, load_config
    from ursafe.experiment.importers import import_csv
    from ursafe.processing.filtering import ProcessingConfig, process, signals

    pcfg = ProcessingConfig.from_dict(load_config(CONFIG_DIR / "ur10e-real.toml")["processing"])
    log, _ = import_csv(real_data / "jointwise" / "ur-20_01_22-joint_6.csv")
    sig = signals(process(log, pcfg))
    # URDF inertials with the paper's drive gains, rotor inertias and linear friction
    pi = robot.pi_urdf.copy().reshape(robot.n, 14)
    pi[:, 10] = [0, 3.7434, 0, 0.0708, 0.2342, 0.4365]
    pi[:, 11:14] = [[21.256, 12.548, 0.196], [20.221, 13.266, -0.754], [10.378, 4.994, 0.198]] + [
        [3.575, 1.998, 0.055],
        [2.491, 2.690, -0.0096],
        [3.026, 2.298, 0.0425],
    ]
    k = np.array([10.0, 10.6956, 8.4566, 9.0029, 9.48, 10.1232])
    model = IdentifiedModel(pi=pi.ravel(), drive_gains=k, method="paper")
    res = fit_friction(robot, model, [sig])
    fitted = [jf.fitted for jf in res.model.joints]
    assert fitted[5] and not any(fitted[:5])  # joints 1-5 only move one way or not at all
    f6 = res.fits[5]
    assert f6.rms < 0.8 * f6.rms_linear
    jf = res.model.joints[5]
    assert 1.0 < jf.fc + jf.fs < 4.0 and 1.0 < jf.fv < 6.0 and jf.delta < 1e-2
    with pytest.raises(ExcitationError, match="joint 1"):
        fit_friction(robot, model, [sig], joints=[0])


@pytest.mark.real
@pytest.mark.slow
def test_real_validation_hold_friction_at_stand_still(real_data, robot, tmp_path) -> None:
    """docs/friction.md: identify, fit on the single-joint runs, validate on rows 700-4200."""
    from ursafe.config import CONFIG_DIR, load_config
    from ursafe.processing.filtering import ProcessingConfig
    from ursafe.processing.load import load_signals_rows
    from ursafe.workflows.identify import run_identify

    cfg = load_config(CONFIG_DIR / "ur10e-real.toml")
    res = run_identify(cfg, tmp_path / "id", lambda m: None, data_dir=real_data)
    model = load_model(res.model_path)
    pcfg = ProcessingConfig.from_dict(cfg["processing"])
    jw = [
        load_signals_rows(real_data / "jointwise" / f"ur-20_01_22-joint_{j}.csv", pcfg)
        for j in range(1, 7)
    ]
    fit = fit_friction(robot, model, jw)
    assert all(jf.fitted for jf in fit.model.joints)
    val = load_signals_rows(
        real_data / "validation" / "ur-20_01_17-ptp_10_points.csv", pcfg, (700, 4200)
    )
    c = compare_friction(robot, {"lin": model, "nl": model.with_friction_model(fit.model)}, val)
    lin, nl = c["models"]["lin"], c["models"]["nl"]
    # docs/friction.md: the hold model helps at stand-still on joint 5 (the chatter of
    # fc sign(qd) is gone); overall it is not a uniform gain over the linear friction
    # identified with the rigid body (whose Coulomb transition is now identified too), so
    # the earlier claims on joint 6 and on the mean ratio are no longer made or tested
    assert nl["rms_stand_still"][4] < 0.6 * lin["rms_stand_still"][4]
    assert nl["rms"][1] < lin["rms"][1]  # joint 2, the largest error, improves
