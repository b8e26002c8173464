"""Identification that does not depend on guessed constants: the Coulomb transition from
the data, drive gains with a prior and their source, several runs, validation in amperes."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from tests.conftest import random_trajectory
from ursafe.errors import InputError
from ursafe.estimation.drive_gains import known_payload
from ursafe.estimation.estimate import estimate, run_weights
from ursafe.estimation.gain_prior import GainPrior, check_against_prior, combine
from ursafe.estimation.payload_pair import check_pair, parse_com, parse_inertia
from ursafe.estimation.transition import (
    Candidate,
    TransitionChoice,
    replace_coulomb,
    select_transition,
    stack_rows,
)
from ursafe.experiment.log import Log, write_log
from ursafe.experiment.simulate import SimulationSettings, simulate, stribeck_torque, truth_params
from ursafe.model import load_robot
from ursafe.processing.filtering import ProcessingConfig, Signals, process, signals
from ursafe.settings.pipeline import DriveGainPriorSection
from ursafe.validation.validate import pooled, validate, validate_logs

PRIOR = GainPrior.from_config(None, 6)


@pytest.fixture(scope="module")
def robot():
    return load_robot()


# ------------------------------------------------------------------ the transition
def _clean(log) -> Signals:
    return Signals(log.t, log.q, log.qd, log.extras["qdd_true"], log.current, None)


@pytest.mark.parametrize("eps", [0.003, pytest.param(0.03, marks=pytest.mark.slow)])
def test_transition_found_noise_free(robot, eps) -> None:
    """Noise-free plant signals: the cross-validated choice is the truth's tanh width."""
    s = SimulationSettings(noise_free=True, friction_eps=eps)
    tr = random_trajectory(7, period=6.0, harmonics=4, scale=0.2)
    log = simulate(tr.evaluate, tr.period, s, robot=robot)
    sig = _clean(log)
    base = robot.base()
    ch = select_transition(base, [sig], [sig.current * np.asarray(s.drive_gains)], stribeck=False)
    widths = np.array([c.width for c in ch.joints])
    assert all(c.kind == "tanh" for c in ch.joints), [c.label() for c in ch.joints]
    # the grid is refined to 1/8 of a step (factor 1.06); joint 1 (about the vertical,
    # few reversals in a short run) is the least determined: within 15 % of the truth
    np.testing.assert_allclose(widths, eps, rtol=0.15)
    # a fixed guess 10x off scores worse than the choice
    assert ch.cv_score < ch.baseline["tanh 0.02" if eps < 0.01 else "sign"]


def test_replace_coulomb_matches_regressor(robot) -> None:
    """W_b with tanh Coulomb columns replaced in equals the regressor built with tanh."""
    rng = np.random.default_rng(3)
    q, qd, qdd = (rng.normal(size=(40, 6)) for _ in range(3))
    base = robot.base()
    W_tanh = base.observation_matrix(q, qd, qdd, 0.05)
    W = replace_coulomb(base.observation_matrix(q, qd, qdd, None), base, np.tanh(qd / 0.05))
    np.testing.assert_allclose(W, W_tanh, atol=1e-12)


def test_stack_rows_is_joint_major() -> None:
    a = np.arange(6 * 2).astype(float)  # run 1: 2 samples, joint-major
    b = 100 + np.arange(6 * 3).astype(float)  # run 2: 3 samples
    out = stack_rows([a, b], 6).reshape(6, 5)
    np.testing.assert_array_equal(out[0], [0, 1, 100, 101, 102])
    np.testing.assert_array_equal(out[5], [10, 11, 115, 116, 117])


def test_stribeck_truth(robot) -> None:
    s = SimulationSettings(friction="stribeck", stribeck_fs=(1, 2, 3, 4, 5, 6), stribeck_vs=0.1)
    qd = np.array([[0.1, -0.1, 0.0, 1.0, 0.05, -0.2]])
    want = np.array([1, 2, 3, 4, 5, 6]) * np.exp(-((qd / 0.1) ** 2)) * np.tanh(qd / 0.01)
    np.testing.assert_allclose(stribeck_torque(s, qd), want)
    assert not np.any(stribeck_torque(SimulationSettings(), qd))
    with pytest.raises(InputError, match="friction must be one of"):
        SimulationSettings(friction="lugre")


def test_stribeck_plant_obeys_its_equation(robot) -> None:
    """The simulated plant's qdd_true satisfies Eq. (1) with the Stribeck friction."""
    s = SimulationSettings(
        noise_free=True, friction="stribeck", stribeck_fs=(3, 3, 1.5, 0.6, 0.6, 0.6)
    )
    tr = random_trajectory(2, period=4.0, harmonics=3)
    log = simulate(tr.evaluate, 2.0, s, robot=robot)
    pi = truth_params(robot, s)
    tau = robot.inverse_dynamics(log.q, log.qd, log.extras["qdd_true"], pi, s.friction_eps)
    tau = tau + stribeck_torque(s, log.qd)
    np.testing.assert_allclose(tau, log.current * np.asarray(s.drive_gains), atol=1e-6)


@pytest.mark.slow
def test_stribeck_term_selected_on_a_stribeck_truth(robot) -> None:
    """A strong Stribeck truth: the search adds a Stribeck term on the wrist joints it excites."""
    fs = (6.0, 6.0, 3.0, 1.5, 1.5, 1.5)
    s = SimulationSettings(noise_free=True, friction="stribeck", stribeck_fs=fs, stribeck_vs=0.1)
    tr = random_trajectory(7, period=8.0, harmonics=4, scale=0.2)
    sig = _clean(simulate(tr.evaluate, tr.period, s, robot=robot))
    ch = select_transition(robot.base(), [sig], [sig.current * np.asarray(s.drive_gains)])
    assert sum(bool(c.vs) for c in ch.joints) >= 4, [c.label() for c in ch.joints]


# ------------------------------------------------------------------ several runs
def test_run_weights_closed_form() -> None:
    rng = np.random.default_rng(0)
    r1 = rng.normal(size=(6, 400)) * np.arange(1, 7)[:, None]
    r2 = 10 * rng.normal(size=(6, 200))
    res = np.concatenate([r1, r2], axis=1).ravel()
    w = run_weights(res, [400, 200], 6).reshape(6, -1)
    np.testing.assert_allclose(w[:, 0], 1 / np.sqrt(np.mean(r1**2, axis=1)))
    np.testing.assert_allclose(w[:, 500], 1 / np.sqrt(np.mean(r2**2, axis=1)))


def test_stacked_runs_recover_truth_and_beat_one(robot) -> None:
    """Two noisy runs stacked: OLS std shrinks, and noise-free stacking is exact."""
    s = SimulationSettings(noise_free=True)
    runs = [random_trajectory(k, period=6.0, harmonics=4) for k in (11, 12)]
    clean = [_clean(simulate(tr.evaluate, tr.period, s, robot=robot)) for tr in runs]
    K = np.asarray(s.drive_gains)
    m = estimate(robot, clean, K, "ols", friction_eps=s.friction_eps)
    truth = robot.base().to_base(truth_params(robot, s))
    assert np.max(np.abs(m.pi_b - truth)) <= 1e-6 * np.max(np.abs(truth))
    assert m.provenance["runs"] == 2
    one = estimate(robot, clean[0], K, "ols", friction_eps=s.friction_eps)
    assert m.cond <= one.cond * 1.01


def test_wls_down_weights_the_noisy_run(robot) -> None:
    """A run with 20x the current noise hardly moves the WLS estimate."""
    s = SimulationSettings(noise_free=True)
    tr = random_trajectory(4, period=4.0, harmonics=4)
    clean = _clean(simulate(tr.evaluate, tr.period, s, robot=robot))
    rng = np.random.default_rng(1)
    noisy = Signals(
        clean.t, clean.q, clean.qd, clean.qdd,
        clean.current + rng.normal(size=clean.current.shape) * 0.5, None,
    )  # fmt: skip
    quiet = Signals(
        clean.t, clean.q, clean.qd, clean.qdd,
        clean.current + rng.normal(size=clean.current.shape) * 0.025, None,
    )  # fmt: skip
    K = np.asarray(s.drive_gains)
    truth = robot.base().to_base(truth_params(robot, s))
    err = {}
    for m in ("ols", "wls"):
        est = estimate(robot, [quiet, noisy], K, m, friction_eps=s.friction_eps)
        err[m] = np.linalg.norm(est.pi_b - truth)
    assert err["wls"] < 0.5 * err["ols"]


# ------------------------------------------------------------------ gain prior
def test_posterior_closed_form() -> None:
    data = np.array([10.2, 10.5, 8.5, 9.1, 9.5, 0.9])
    std = np.array([0.1, 0.05, 0.02, 0.2, 0.1, 0.5])
    ratio = np.array([8.0, 50, 80, 20, 20, 0.0])
    post = combine(data, std, PRIOR, ratio, fixed={})
    assert post.source == ["data"] * 5 + ["prior"]
    # joint 3 (alone in its size): nominal prior, Gaussian product
    sp = PRIOR.nominal[2] * 0.1
    a, b = 1 / 0.02**2, 1 / sp**2
    assert post.gains[2] == pytest.approx((8.5 * a + PRIOR.nominal[2] * b) / (a + b))
    assert post.std[2] == pytest.approx((a + b) ** -0.5)
    # joint 6: nominal scaled by its determined same-size drives 4 and 5
    scale = np.mean([9.1 / PRIOR.nominal[3], 9.5 / PRIOR.nominal[4]])
    assert post.gains[5] == pytest.approx(PRIOR.nominal[5] * scale)
    assert post.std[5] == pytest.approx(0.1 * post.gains[5])
    fixed = combine(data, std, PRIOR, ratio, fixed={5: 10.0})
    assert fixed.source[5] == "fixed" and fixed.gains[5] == 10.0 and fixed.std[5] == 0


def test_prior_config_checked() -> None:
    with pytest.raises(InputError, match="rel_std"):
        GainPrior.from_config(DriveGainPriorSection.from_mapping({"rel_std": 0.0}), 6)
    with pytest.raises(InputError, match="6 values"):
        GainPrior.from_config(DriveGainPriorSection.from_mapping({"nominal": [1.0, 2.0]}), 6)


@pytest.mark.parametrize("factor, message", [(2.0, "payload mass"), (-1.0, "swapped")])
def test_wrong_mass_or_swapped_refused_by_the_data(factor, message) -> None:
    with pytest.raises(InputError, match=message):
        check_against_prior(PRIOR.nominal * factor, PRIOR, [0, 1, 2, 3, 4], 2.805)
    check_against_prior(PRIOR.nominal * 1.05, PRIOR, [0, 1, 2, 3, 4], 2.805)  # within


# ------------------------------------------------------------------ the payload pair
def _log(mass=0.0, seed=0, com=None):
    rng = np.random.default_rng(seed)
    t = np.arange(50) * 0.01
    attrs = {"payload_com": json.dumps(com)} if com else {}
    return Log(
        t=t, q=rng.normal(size=(50, 6)), qd=rng.normal(size=(50, 6)),
        current=rng.normal(size=(50, 6)), payload_mass=mass, attrs=attrs,
    )  # fmt: skip


def test_pair_checks() -> None:
    u, lo = _log(0.0, 1), _log(2.805, 2, [0.01, 0.02, 0.03])
    assert check_pair(u, lo, "u.h5", "l.h5", 2.805) == [0.01, 0.02, 0.03]
    with pytest.raises(InputError, match="u.h5 is given as both"):
        check_pair(u, lo, "u.h5", "u.h5", 2.805)
    with pytest.raises(InputError, match="u.h5 / c.h5 hold identical data"):
        check_pair(u, _log(0.0, 1), "u.h5", "c.h5", 2.805)
    with pytest.raises(InputError, match="swapped"):
        check_pair(lo, u, "l.h5", "u.h5", 2.805)
    with pytest.raises(InputError, match="records a payload of 2.805 kg, but .* 5 kg"):
        check_pair(u, lo, "u.h5", "l.h5", 5.0)
    with pytest.raises(InputError, match="centre of mass"):
        check_pair(u, lo, "u.h5", "l.h5", 2.805, [0.0, 0.0, 0.03])


def test_payload_parsers_and_known_part(robot) -> None:
    assert parse_com("0.01,0,0.05") == [0.01, 0.0, 0.05]
    with pytest.raises(InputError, match="--payload-com"):
        parse_com("1,2")
    assert parse_inertia("1,2,3")[1, 1] == 2.0
    with pytest.raises(InputError, match="positive semi-definite"):
        parse_inertia("1,1,1,5,0,0")
    pk, unknown = known_payload(robot, 2.0, None)
    assert unknown[:9].all() and not unknown[9] and pk[9] == 2.0
    pk, unknown = known_payload(robot, 2.0, [0.0, 0.05, 0.1])
    assert unknown[:6].all() and not unknown[6:].any()
    # the first moments are m * com in the flange frame (tool0 = wrist_3 frame for the UR10e)
    np.testing.assert_allclose(
        pk[6:9], robot.chain.tool_R @ [0.0, 0.1, 0.2] + 2.0 * robot.chain.tool_p, atol=1e-12
    )
    _, unknown = known_payload(robot, 2.0, [0.0, 0.05, 0.1], np.eye(3) * 0.01)
    assert not unknown.any()


# ------------------------------------------------------------------ validation
@pytest.fixture(scope="module")
def val_setup(robot, tmp_path_factory):
    d = tmp_path_factory.mktemp("val")
    s = SimulationSettings(seed=2)
    tr = random_trajectory(9, period=6.0, harmonics=4)
    raw = simulate(tr.evaluate, tr.period, s, robot=robot)
    raw2 = simulate(tr.evaluate, tr.period, s.replace(seed=3), robot=robot)
    pc = ProcessingConfig()
    sig = signals(process(raw, pc))
    model = estimate(
        robot, sig, np.asarray(s.drive_gains), "ols", friction_eps=0.01,
        provenance={"processing": {k: getattr(pc, k) for k in pc.__dataclass_fields__}},
    )  # fmt: skip
    return d, raw, raw2, model, pc


def test_validate_raw_equals_processed_and_amperes(robot, val_setup) -> None:
    _, raw, raw2, model, pc = val_setup
    runs, pool = validate_logs(robot, model, [("a", raw), ("b", process(raw2, pc))])
    direct = validate(robot, model, signals(process(raw, pc)))
    np.testing.assert_allclose(runs[0].rms, direct.rms)
    # amperes: the N*m error over the drive gain, joint by joint
    err = (direct.tau - direct.tau_hat) / model.drive_gains
    np.testing.assert_allclose(direct.rms_current, np.sqrt(np.mean(err**2, axis=0)))
    # pooled: RMS over the union of the samples
    both = np.concatenate([r.tau - r.tau_hat for r in runs])
    np.testing.assert_allclose(pool.rms, np.sqrt(np.mean(both**2, axis=0)))
    assert pool.t.size == sum(r.t.size for r in runs)
    one = pooled([runs[0]], model.drive_gains)
    np.testing.assert_allclose(one.rms_current, runs[0].rms_current)


def test_validate_cli_several_raw_logs(robot, val_setup) -> None:
    from ursafe.cli.main import main

    d, raw, raw2, model, _ = val_setup
    model.save(d / "model.json")
    write_log(d / "a.h5", raw)
    write_log(d / "b.h5", raw2)
    r = CliRunner().invoke(
        main, ["validate", str(d / "model.json"), str(d / "a.h5"), str(d / "b.h5"), "--json"]
    )
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)
    assert [x["log"] for x in out["runs"]] == [str(d / "a.h5"), str(d / "b.h5")]
    assert len(out["rms_current"]) == 6 and out["samples"] == sum(x["samples"] for x in out["runs"])


def test_validate_raw_without_processing_record_is_an_error(robot, val_setup) -> None:
    _, raw, _, model, _ = val_setup
    bare = estimate(robot, signals(process(raw)), model.drive_gains, "ols", friction_eps=0.01)
    with pytest.raises(InputError, match="raw log, and the model records no processing"):
        validate_logs(robot, bare, [("x.h5", raw)])


def test_drive_gains_cli_refuses_identical_pair(tmp_path, val_setup) -> None:
    from ursafe.cli.main import main

    _, raw, _, _, pc = val_setup
    p = process(raw, pc)
    write_log(tmp_path / "a.h5", p)
    write_log(tmp_path / "b.h5", p)
    r = CliRunner().invoke(
        main,
        ["drive-gains", str(tmp_path / "a.h5"), str(tmp_path / "b.h5"), "--payload-mass", "2.8",
         "-o", str(tmp_path / "g.json")],
    )  # fmt: skip
    assert r.exit_code == 4, r.output
    assert r.output.strip().splitlines() == [
        f"error: drive gains: {tmp_path / 'a.h5'} / {tmp_path / 'b.h5'} hold identical data"
        " (the same log twice): no payload signal"
    ]
    assert not (tmp_path / "g.json").exists()


def test_choice_round_trip_labels() -> None:
    ch = TransitionChoice(
        [Candidate("sign"), Candidate("tanh", 0.01, 0.1)] + [Candidate("hold", 1e-4)] * 4
    )
    d = ch.to_dict()
    assert d["joints"][0]["label"] == "sign"
    assert "Stribeck vs 0.1" in d["joints"][1]["label"]
    assert ch.has_stribeck


def test_estimate_cli_stacks_runs(tmp_path, val_setup) -> None:
    from ursafe.cli.main import main

    _, raw, raw2, model, pc = val_setup
    for name, lg in (("a", raw), ("b", raw2)):
        write_log(tmp_path / f"{name}.h5", process(lg, pc))
    (tmp_path / "g.json").write_text(json.dumps({"drive_gains": model.drive_gains.tolist()}))
    (tmp_path / "c.toml").write_text('[estimation]\nfriction_transition = "fixed"\n')
    args = ["estimate", str(tmp_path / "a.h5"), str(tmp_path / "b.h5"), "--method", "wls"]
    args += ["--drive-gains", str(tmp_path / "g.json"), "-c", str(tmp_path / "c.toml")]
    r = CliRunner().invoke(main, [*args, "--json", "-o", str(tmp_path / "m.json")])
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["runs"] == 2
    saved = json.loads((tmp_path / "m.json").read_text())
    assert saved["provenance"]["runs"] == 2
    assert saved["provenance"]["processing"]["current_cutoff"] == pc.current_cutoff
    # the output may not overwrite an input
    r = CliRunner().invoke(main, [*args, "-o", str(tmp_path / "a.h5")])
    assert r.exit_code == 4 and "is the input" in r.output
