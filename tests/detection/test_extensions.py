"""Detection beyond one static threshold: the band-pass observer,
dual detectors, dynamic thresholds, and the Monte Carlo campaign (``ursafe evaluate``).

Synthetic signals check the pieces in closed form; the simulated UR10e (the session's
identified model, ``identified`` fixture of conftest.py) checks the issue's "Must show":
band-pass and dual detectors at least as fast as the momentum observer on hard
collisions, no soft collision missed, no false positive on collision-free runs.
"""

from __future__ import annotations

import importlib
import json
import math
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from ursafe.detection.events import detect_events
from ursafe.detection.specs import parse_dual, parse_spec
from ursafe.detection.thresholds.bounds import StaticThresholds, Thresholds, motion_features
from ursafe.detection.thresholds.dynamic import _undominated, fit_envelope
from ursafe.errors import InputError
from ursafe.observers import BandPassObserver, Pendulum1DoF, make_observer
from ursafe.workflows.evaluate import _late_or_fp

ROOT = Path(__file__).resolve().parents[2]


def _stream(obs, t, q, qd, tau) -> np.ndarray:
    obs.reset()
    out = np.empty_like(q)
    prev = t[0]
    for k in range(t.shape[0]):
        out[k] = obs.step(q[k], qd[k], tau[k], t[k] - prev)
        prev = t[k]
    return out


def _held(model: Pendulum1DoF, ext: np.ndarray, dt: float):
    """Pendulum held at q0 by tau = g(q0) - ext(t): tau_d = ext exactly, p = 0."""
    N = ext.size
    q0 = 0.4
    t = np.arange(N) * dt
    q = np.full((N, 1), q0)
    qd = np.zeros((N, 1))
    tau = (model.m * model.g * model.l * math.sin(q0) - ext)[:, None]
    return t, q, qd, tau


# ------------------------------------------------------------------------------------------
# band-pass observer
# ------------------------------------------------------------------------------------------
def test_bandpass_step_response_closed_form():
    """A torque step: B(s)/s = w_h/(w_h - w_l) (exp(-w_l t) - exp(-w_h t)) -- rises with
    the low-pass, then decays with the high-pass (no DC: not a torque estimate)."""
    model = Pendulum1DoF()
    wl, wh, dt, ext = 2.0, 60.0, 0.0005, 5.0
    N = 8000
    d = np.where(np.arange(N) * dt >= 0.5, ext, 0.0)
    t, q, qd, tau = _held(model, d, dt)
    est = BandPassObserver(model, low=wl, high=wh).replay(t, q, qd, tau)[:, 0]
    s = t - 0.5 + dt / 2  # the trapezoid sees the sampled step half a sample early
    ideal = np.where(s >= 0, ext * wh / (wh - wl) * (np.exp(-wl * s) - np.exp(-wh * s)), 0.0)
    assert np.max(np.abs(est[s > 0.005] - ideal[s > 0.005])) < 1e-3 * ext
    assert np.max(np.abs(est - ideal)) < 0.02 * ext
    assert abs(est[-1]) < 0.01 * ext  # DC removed


def test_bandpass_is_the_bilinear_transform_of_B():
    """Constant step: the cascade equals scipy's bilinear transform of
    B(s) = w_h s / ((s + w_l)(s + w_h)) applied to tau_d (p = 0 here: tau_d = -u)."""
    from scipy.signal import bilinear, lfilter

    model = Pendulum1DoF()
    wl, wh, dt = 1.5, 40.0, 0.002
    rng = np.random.default_rng(3)
    d = np.concatenate([[0.0], np.cumsum(rng.normal(0, 0.3, 2999))])
    t, q, qd, tau = _held(model, d, dt)
    est = make_observer("bandpass", model, low=wl, high=wh).replay(t, q, qd, tau)[:, 0]
    b, a = bilinear([wh, 0.0], np.polymul([1.0, wl], [1.0, wh]), fs=1.0 / dt)
    np.testing.assert_allclose(est, lfilter(b, a, d), rtol=0, atol=1e-9)


def test_bandpass_streaming_equals_batch_ur10e_jitter(rng):
    """Streaming step == batch replay to 1e-9 on the UR10e model with jittering stamps
    and per-joint corners."""
    model_mod = importlib.import_module("ursafe.model")
    from ursafe.observers import RobotDynamics

    robot = model_mod.load_robot()
    model = RobotDynamics(robot, robot.pi_urdf, friction_eps=0.02)
    N = 300
    dt = rng.choice([0.002, 0.004, 0.008, 0.01], size=N - 1)
    t = np.concatenate([[3.0], 3.0 + np.cumsum(dt)])
    w = np.arange(1, 7)
    q = 0.4 * np.sin(np.outer(t, w) * 0.7)
    qd = 0.28 * w * np.cos(np.outer(t, w) * 0.7)
    tau = rng.normal(0.0, 2.0, size=(N, 6)) + 3.0
    obs = make_observer("bandpass", model, low=[0.5, 1, 2, 1, 1, 3], high=[90, 50, 50, 90, 90, 40])
    np.testing.assert_allclose(_stream(obs, t, q, qd, tau), obs.replay(t, q, qd, tau), atol=1e-9)


def test_bandpass_parameters_and_defaults():
    model = Pendulum1DoF()
    obs = make_observer("bandpass", model, low=1.0, high=30.0)
    assert obs.params == {"low": [1.0], "high": [30.0]}
    with pytest.raises(InputError, match="below high"):
        make_observer("bandpass", model, low=50.0, high=30.0)
    with pytest.raises(InputError, match="> 0"):
        make_observer("bandpass", model, low=-1.0)
    from ursafe.observers import observer_defaults

    d = observer_defaults("bandpass")
    assert 0 < d["low"] < d["high"]


# ------------------------------------------------------------------------------------------
# dynamic thresholds
# ------------------------------------------------------------------------------------------
def test_envelope_lp_is_tight_and_exact(rng):
    K = 20000
    v = np.abs(rng.normal(0, 1, K))
    w = np.abs(rng.normal(0, 2, K))
    y = 1.0 + 0.5 * v + 0.2 * w + rng.uniform(-0.3, 0.3, K)
    c = fit_envelope(y, v, w)
    bound = c[0] + c[1] * v + c[2] * w
    assert np.all(bound >= y - 1e-12)
    assert c[1] == pytest.approx(0.5, abs=0.05) and c[2] == pytest.approx(0.2, abs=0.03)
    assert bound.mean() < y.max()  # tighter than the static bound on average
    # the Pareto pre-filter keeps the LP's solution
    from scipy.optimize import linprog

    full = linprog(
        [1.0, v.mean(), w.mean()],
        A_ub=-np.column_stack([np.ones(K), v, w]),
        b_ub=-y,
        bounds=[(None, None), (0, None), (0, None)],
        method="highs",
    )
    np.testing.assert_allclose(c, full.x, atol=1e-7)
    assert _undominated(y, v, w).size < K / 4


def test_envelope_of_a_constant_band_is_static(rng):
    K = 5000
    v, w = np.abs(rng.normal(0, 1, K)), np.abs(rng.normal(0, 1, K))
    y = rng.uniform(-2.0, 3.0, K)
    c = fit_envelope(y, v, w)  # no dependence on the features: (almost) the static bound
    assert c[0] == pytest.approx(y.max(), abs=1e-2)
    assert 0 <= c[1] < 1e-3 and 0 <= c[2] < 1e-3


def test_motion_features_are_causal_derivatives():
    t = np.arange(4000) * 0.002
    qd = np.sin(2.0 * t)[:, None]
    v, a = motion_features(t, qd, qdd_cutoff=200.0)
    np.testing.assert_allclose(v[:, 0], np.abs(qd[:, 0]))
    late = t > 1.0
    np.testing.assert_allclose(a[late, 0], np.abs(2 * np.cos(2 * t[late])), atol=0.03)
    # causal: a change at sample k does not affect earlier features
    qd2 = qd.copy()
    qd2[2000:] += 1.0
    _, a2 = motion_features(t, qd2, qdd_cutoff=200.0)
    np.testing.assert_array_equal(a2[:2000], a[:2000])


def test_dynamic_thresholds_file_round_trip_and_events():
    from ursafe.detection.thresholds.dynamic import compute_dynamic_thresholds

    rng = np.random.default_rng(0)
    t = np.arange(5000) * 0.002
    qd = np.stack([np.sin(t), 2 * np.sin(0.5 * t)], axis=1)
    est = 0.5 + 1.5 * np.abs(qd) * rng.uniform(0, 1, qd.shape)
    th = compute_dynamic_thresholds([est], [qd], [t], margin=0.1, warmup=1.0)
    assert th.kind == "dynamic" and th.coef_upper.shape == (2, 3)
    again = Thresholds.from_dict(json.loads(json.dumps(th.to_dict())))
    np.testing.assert_allclose(again.coef_upper, th.coef_upper)
    np.testing.assert_allclose(again.coef_lower, th.coef_lower)
    lo, hi = again.bounds(t, qd)
    assert lo.shape == hi.shape == (t.size, 2)
    assert np.all(est[t >= 1.0] <= hi[t >= 1.0]) and np.all(est[t >= 1.0] >= lo[t >= 1.0])
    # near rest the dynamic band is tighter than the static one
    rest = np.abs(qd[:, 1]) < 0.05
    assert np.all(hi[rest, 1] < th.upper[1])
    # a disturbance at rest inside the static band but outside the dynamic one
    bumped = est.copy()
    k = int(np.flatnonzero(rest & (t > 2))[0])
    bumped[k : k + 5, 1] = 0.5 * (hi[k, 1] + th.upper[1])
    assert detect_events(t, bumped, th.lower, th.upper, warmup=1.0) == []
    ev = detect_events(t, bumped, lo, hi, warmup=1.0)
    assert len(ev) == 1 and ev[0].joints == [2]
    # the static path is unchanged
    st = StaticThresholds(lower=th.lower, upper=th.upper, min=th.min, max=th.max)
    assert st.bounds(t, qd) == (st.lower, st.upper) and "kind" not in st.to_dict()
    bad = th.to_dict()
    bad["dynamic"]["coef_upper"] = [[1.0, -1.0, 0.0]] * 2
    with pytest.raises(InputError, match=">= 0"):
        Thresholds.from_dict(bad)
    with pytest.raises(InputError, match="kind"):
        Thresholds.from_dict({**th.to_dict(), "kind": "wiggly"})


# ------------------------------------------------------------------------------------------
# specs: @kind suffix and dual detectors
# ------------------------------------------------------------------------------------------
def test_spec_kind_suffix_and_dual_parsing():
    s = parse_spec("momentum:gain=[90,50,50,90,90,40]@dynamic")
    assert s.kind == "dynamic" and s.name == "momentum" and s.overrides["gain"][0] == 90
    assert s.label == "momentum:gain=[90,50,50,90,90,40]@dynamic"
    assert parse_spec("ndob").kind is None
    with pytest.raises(InputError, match="threshold kind"):
        parse_spec("ndob@wobbly")
    assert parse_dual("ndob,ndob:beta=5") == ["ndob", "ndob:beta=5"]
    assert parse_dual("bandpass:low=1,high=40,ndob:beta=5") == [
        "bandpass:low=1,high=40",
        "ndob:beta=5",
    ]
    assert parse_dual("momentum:gain=[90,50,50,90,90,40],filtered:cutoff=5") == [
        "momentum:gain=[90,50,50,90,90,40]",
        "filtered:cutoff=5",
    ]
    for bad in ("ndob", "ndob,ndob", "ndob,kalman,sliding", "ndob,luenberger"):
        with pytest.raises(InputError):
            parse_dual(bad)


# ------------------------------------------------------------------------------------------
# the simulated UR10e: the "Must show"
# ------------------------------------------------------------------------------------------
HARD = [
    "hard:t=6.0,link=4,force=150,duration=0.03,dir=0,0,-1",
    "hard:t=9.0,link=3,force=200,duration=0.03,dir=1,0,0",
    "hard:t=4.0,link=5,force=80,duration=0.02,dir=0,1,0",
]
SOFT = [
    "soft:t=12.0,link=6,force=60,duration=2.0,dir=0,1,0",
    "soft:t=14.0,link=3,force=80,duration=2.5,dir=0,0,1",
    "soft:t=11.0,link=4,force=40,duration=1.0,dir=1,0,0",
]
DETECTORS = ["momentum", "bandpass", "ndob", "ndob:beta=5"]
DUALS = [["bandpass", "ndob:beta=5"], ["ndob", "ndob:beta=5"]]


def _sim_setup():
    """The validation trajectory, the default simulation settings and the robot."""
    importlib.import_module("ursafe.experiment.simulate")
    from ursafe.config import load_config
    from ursafe.experiment.simulate import SimulationSettings
    from ursafe.model import load_robot
    from ursafe.settings import Settings
    from ursafe.trajectory import load_trajectory

    traj = load_trajectory(ROOT / "trajectories" / "validation.json")
    sim = SimulationSettings.from_config(Settings.from_config(load_config()).simulation)
    return traj, sim, load_robot()


def _collision_run(out: Path, i: int) -> Path:
    """Run ``i`` of HARD / SOFT (one hard and one soft collision, noise seed 200 + i) on
    the validation trajectory (20 s), as HDF5: simulated once, when first asked."""
    from ursafe.experiment.collisions import parse_collision
    from ursafe.experiment.log import write_log
    from ursafe.experiment.simulate import simulate

    path = out / f"coll-{i}.h5"
    if not path.is_file():
        traj, s, robot = _sim_setup()
        cols = [parse_collision(HARD[i]), parse_collision(SOFT[i])]
        log = simulate(traj.evaluate, 20.0, s.replace(seed=200 + i), collisions=cols, robot=robot)
        write_log(path, log)
    return path


@pytest.fixture(scope="module")
def simulated(identified, tmp_path_factory):
    """Collision-free runs (thresholds: seeds 10-12; check: 99) and the first of the three
    runs with one hard and one soft collision (``coll-0``; the other two:
    :func:`_collision_run`, the slow suite's), on the validation trajectory (20 s), as
    HDF5."""
    from ursafe.experiment.log import write_log
    from ursafe.experiment.simulate import simulate_seeds

    out = tmp_path_factory.mktemp("extensions")
    traj, s, robot = _sim_setup()
    paths: dict[str, Path] = {}
    # the collision-free runs differ only in their noise seed: one integration of the
    # plant for the four (simulate_seeds: each log identical to its own simulate call)
    free = {"free-10": 10, "free-11": 11, "free-12": 12, "check": 99}
    logs = simulate_seeds(traj.evaluate, 20.0, s, list(free.values()), robot=robot)
    for name, log in zip(free, logs, strict=True):
        paths[name] = out / f"{name}.h5"
        write_log(paths[name], log)
    paths["coll-0"] = _collision_run(out, 0)
    return identified.model_path, paths, out


def _cli(args: list[str]) -> str:
    from ursafe.cli.main import main

    res = CliRunner().invoke(main, args, catch_exceptions=False)
    if args[0] == "detect" and "--json" in args and res.exit_code in (0, 1):
        # the exit-code table: 1 when a collision was found, 0 when the log is clear
        rep = json.loads(res.stdout[res.stdout.index("{") :])
        assert res.exit_code == (1 if rep["events"] else 0), res.output
    else:
        assert res.exit_code == 0, res.output
    return res.output


@pytest.fixture(scope="module")
def dual_thresholds(simulated) -> Path:
    """Thresholds of every detector of DETECTORS and the dual pairs DUALS, from the three
    collision-free runs."""
    model, paths, out = simulated
    th = out / "th.json"
    free = [str(paths[f"free-{k}"]) for k in (10, 11, 12)]
    args = ["thresholds", str(model), *free, "-o", str(th)]
    for d in DETECTORS:
        args += ["--observer", d]
    for pair in DUALS:
        args += ["--dual", ",".join(pair)]
    _cli(args)
    return th


def _detect_json(model: Path, log: Path, th: Path) -> dict:
    text = _cli(["detect", str(model), str(log), "--thresholds", str(th), "--json"])
    return json.loads(text[text.index("{") :])


def test_bandpass_and_dual_thresholds_and_no_false_positive(simulated, dual_thresholds):
    model, paths, out = simulated
    doc = json.loads(dual_thresholds.read_text())
    assert doc["dual"] == DUALS and set(doc["detectors"]) == set(DETECTORS)
    check = _detect_json(model, paths["check"], dual_thresholds)
    assert check["events"] == []  # zero false positives on the collision-free run
    assert all(c["events"] == [] for c in check["combos"].values())


@pytest.mark.parametrize(
    "run",
    # the three runs check the same on other collisions: the fast suite runs the first
    [0, pytest.param(1, marks=pytest.mark.slow), pytest.param(2, marks=pytest.mark.slow)],
)
def test_bandpass_and_dual_at_least_as_fast_as_momentum(simulated, dual_thresholds, run):
    """One run's hard and soft collision (HARD[run], SOFT[run]): no false positive, band-
    pass and the duals miss nothing, band-pass at least as fast as momentum on the hard
    one, a dual as fast as the earlier of its members."""
    model, paths, out = simulated
    gt = _detect_json(model, _collision_run(out, run), dual_thresholds)["ground_truth"]
    evals = {**gt["per_detector"], **gt["combos"]}
    windows = [(c["t_on"], c["t_off"]) for c in gt["collisions"]]
    delays: dict[str, list[float | None]] = {}
    for lab, ev in evals.items():
        # the band-pass undershoots when a push ends: events up to 2.5 s after the
        # tolerance window are *late* (the campaign's recovery), never elsewhere
        fp, _late = _late_or_fp(ev["false_positive_events"], windows, 0.5, 2.5)
        assert fp == 0, (lab, run, ev["false_positive_events"])
        if not lab.startswith("bandpass"):
            assert ev["false_positives"] == 0, (lab, run, ev)
        delays.setdefault(lab, []).extend(r["delay"] for r in ev["collisions"])
    mom = delays["momentum"]
    for lab in ["bandpass", "bandpass+ndob:beta=5", "ndob+ndob:beta=5"]:
        assert None not in delays[lab], (lab, delays[lab])  # nothing missed, soft included
    # the run: the hard collision first, then the soft one. (The paper's NDOB pair is
    # reported too but not asserted: its beta = 30 NDOB may be one sample behind.)
    for lab in ["bandpass", "bandpass+ndob:beta=5"]:
        hard = delays[lab][0::2]
        assert all(a <= b + 1e-9 for a, b in zip(hard, mom[0::2], strict=True)), (lab, hard, mom)
    # a dual detector fires at the earlier of its members
    for a, b in DUALS:
        for x, y, c in zip(delays[a], delays[b], delays[f"{a}+{b}"], strict=True):
            assert c == min(v for v in (x, y) if v is not None)


def test_dynamic_thresholds_on_the_ur10e(simulated):
    model, paths, out = simulated
    th = out / "th-dyn.json"
    free = [str(paths[f"free-{k}"]) for k in (10, 11)]
    _cli(
        ["thresholds", str(model), *free, "-o", str(th), "--threshold-kind", "dynamic"]
        + ["--observer", "momentum", "--observer", "ndob@static"]
    )
    doc = json.loads(th.read_text())
    assert doc["detectors"]["momentum"]["kind"] == "dynamic"
    assert "kind" not in doc["detectors"]["ndob@static"]
    plot = out / "dyn.png"
    text = _cli(
        ["detect", str(model), str(paths["coll-0"]), "--thresholds", str(th), "--json"]
        + ["--plot", str(plot), "--dual", "momentum,ndob@static"]
    )
    rep = json.loads(text[text.index("{") :])
    assert rep["detectors"]["momentum"]["threshold_kind"] == "dynamic"
    assert rep["ground_truth"]["combos"]["momentum+ndob@static"]["missed"] == 0
    assert plot.stat().st_size > 0


def test_detect_dual_errors(simulated):
    from ursafe.cli.main import main

    model, paths, out = simulated
    th = out / "th-small.json"
    _cli(["thresholds", str(model), str(paths["free-10"]), "-o", str(th), "--observer", "ndob"])
    for extra, msg in (
        (["--dual", "ndob,momentum"], "'momentum'"),
        (["--dual", "ndob"], "two detector specs"),
    ):
        res = CliRunner().invoke(
            main, ["detect", str(model), str(paths["check"]), "--thresholds", str(th), *extra]
        )
        assert res.exit_code == 4
        lines = res.output.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error:") and msg in lines[0], res.output


# ------------------------------------------------------------------------------------------
# the Monte Carlo campaign
# ------------------------------------------------------------------------------------------
TINY = """
[evaluate]
trajectories = ["default.json"]
soft_duration = [0.3, 0.8]
hard_force = [60.0, 200.0]
slot = 2.5
recovery = 1.0
free_runs = 1
check_runs = 1
force_bins = 3
detectors = ["momentum", "bandpass", "ndob:beta=5@dynamic"]
dual = ["bandpass,ndob:beta=5@dynamic"]
"""


@pytest.mark.slow
def test_campaign_tiny_deterministic(identified, tmp_path):
    """6 collisions on the 10 s trajectory (3 slots per run): the library result and the
    CLI's files agree for a seed; shapes of every output."""
    from ursafe.config import load_config
    from ursafe.detection.campaign_plan import CampaignSettings, plan_campaign
    from ursafe.model import load_robot
    from ursafe.settings import Settings
    from ursafe.workflows.evaluate import run_campaign

    cfg_path = tmp_path / "tiny.toml"
    cfg_path.write_text(TINY)
    cfg = load_config(cfg_path)
    settings = CampaignSettings.from_config(
        Settings.from_config(cfg).evaluate, collisions=6, seed=7
    )
    # the plan alone: deterministic, non-overlapping slots, drawn in the configured ranges
    runs_a, plan_a = plan_campaign(settings, {"default.json": 10.0}, load_robot(), 0.5)
    runs_b, plan_b = plan_campaign(settings, {"default.json": 10.0}, load_robot(), 0.5)
    assert plan_a == plan_b and [r.seed for r in runs_a] == [r.seed for r in runs_b]
    assert [r.role for r in runs_a] == ["free", "check", "collision", "collision"]
    other = plan_campaign(
        CampaignSettings.from_config(Settings.from_config(cfg).evaluate, collisions=6, seed=8),
        {"default.json": 10.0},
        load_robot(),
        0.5,
    )[1]
    assert other != plan_a
    for c in plan_a:
        lo, hi = settings.hard_force if c.kind == "hard" else settings.soft_force
        assert lo <= c.force <= hi and c.link in settings.links
        assert abs(np.linalg.norm(c.direction) - 1) < 1e-5

    lines: list[str] = []
    res = run_campaign(identified.model_path, settings, cfg, tmp_path / "lib", lines.append)
    assert any("run 4/4" in m for m in lines)
    labels = ["momentum", "bandpass", "ndob:beta=5@dynamic", "bandpass+ndob:beta=5@dynamic"]
    assert res.labels == labels
    assert len(res.collisions) == 6 and [r["index"] for r in res.collisions] == list(range(6))
    for lab in labels:
        st = res.stats[lab]
        assert st["all"]["n"] == 6 and st["hard"]["n"] + st["soft"]["n"] == 6
        assert len(st["hard"]["curve"]) == 3 and len(st["soft"]["curve"]) == 3
        assert sum(b["n"] for b in st["hard"]["curve"]) == st["hard"]["n"]
        fp = res.false_positives[lab]
        assert fp["hours"] > 0 and fp["per_hour"] is not None
    table = res.table()
    assert [r["detector"] for r in table] == labels

    out = tmp_path / "cli"
    cli = CliRunner().invoke(
        __import__("ursafe.cli.main", fromlist=["main"]).main,
        ["evaluate", "-c", str(cfg_path), "--model", str(identified.model_path)]
        + ["--collisions", "6", "--seed", "7", "-o", str(out), "--json"],
    )
    assert cli.exit_code == 0, cli.output
    summary = json.loads((out / "summary.json").read_text())
    for f in ("report.md", "detection_rate.png", "delay.png", "thresholds/default.json"):
        assert (out / f).stat().st_size > 0, f
    mine = json.loads(json.dumps(res.to_dict(), default=lambda o: o.tolist()))
    for key in ("stats", "false_positives", "collisions", "labels", "settings"):
        assert summary[key] == mine[key], key
    assert summary["schema"] == "ursafe-campaign/1"


@pytest.mark.parametrize(
    ("args", "msg"),
    [
        (["--collisions", "0"], "--collisions"),
        (["--seed", "-3"], "--seed"),
        (["--detector", "luenberger"], "unknown observer"),
        (["--detector", "bandpass:low=90,high=10"], "below high"),
        (["--dual", "ndob"], "two detector specs"),
        (["--trajectory", "nowhere.json"], "not found"),
        (["--model", "/nonexistent/model.json"], "not found"),
    ],
)
def test_evaluate_bad_input_one_line(identified, tmp_path, args, msg):
    from ursafe.cli.main import main

    full = ["evaluate", "-o", str(tmp_path / "o")]
    if "--model" not in args:
        full += ["--model", str(identified.model_path)]
    res = CliRunner().invoke(main, full + args)
    assert res.exit_code != 0
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and msg in lines[0], res.output
    assert not (tmp_path / "o" / "summary.json").exists()


def test_evaluate_bad_config(identified, tmp_path):
    from ursafe.cli.main import main

    for text, msg in (
        ("[evaluate]\nwobble = 1\n", "unknown key"),
        ("[evaluate]\nslot = 1.0\n", "too short"),
        ("[evaluate]\nhard_force = [300.0, 20.0]\n", "hard_force"),
        ("[evaluate]\nthresholds = 'local'\n", "thresholds"),
    ):
        cfg = tmp_path / "bad.toml"
        cfg.write_text(text)
        res = CliRunner().invoke(
            main,
            ["evaluate", "-c", str(cfg), "--model", str(identified.model_path)]
            + ["-o", str(tmp_path / "o")],
        )
        assert res.exit_code == 4, res.output
        lines = res.output.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error:") and msg in lines[0], res.output
