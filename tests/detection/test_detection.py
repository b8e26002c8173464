"""Collision detection (paper §2.3, §3.4): thresholds, events, evaluation, baseline, CLI.

The end-to-end tests here use a planar 2-link arm simulated in closed form with
injected hard and soft collisions (ground truth), so they do not depend on the
other stages; the UR10e end-to-end tests are in ``tests/cli/test_detection_e2e.py``.
"""

from __future__ import annotations

import importlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from ursafe.detection import (
    Event,
    collision_intervals,
    combine_events,
    compute_thresholds,
    crossing_mask,
    detect_events,
    evaluate,
    ur_baseline,
)
from ursafe.detection.engine import detect_log
from ursafe.detection.settings import DetectionSettings
from ursafe.detection.specs import parse_spec
from ursafe.detection.thresholds.file import read_thresholds
from ursafe.detection.thresholds.fit import build_thresholds
from ursafe.errors import InputError
from ursafe.estimation.model_file import load_model
from ursafe.io import write_json
from ursafe.observers import TwoLinkPlanar, make_observer


# ------------------------------------------------------------------------------------------
# thresholds
# ------------------------------------------------------------------------------------------
def test_thresholds_definition():
    s = np.array([[10.0, -2.0], [-5.0, -1.0], [3.0, -4.0]])
    th = compute_thresholds(s, margin=0.1)
    np.testing.assert_allclose(th.max, [10.0, -1.0])
    np.testing.assert_allclose(th.min, [-5.0, -4.0])
    np.testing.assert_allclose(th.upper, [11.0, -0.9])  # max + 0.1 |max|
    np.testing.assert_allclose(th.lower, [-5.5, -4.4])  # min - 0.1 |min|
    th2 = compute_thresholds(s, margin=0.0, abs_margin=0.5)
    np.testing.assert_allclose(th2.upper, [10.5, -0.5])
    np.testing.assert_allclose(th2.lower, [-5.5, -4.5])
    assert th.n_samples == 3


def test_thresholds_several_runs_and_warmup():
    t1 = np.arange(100) * 0.01
    t2 = 50.0 + np.arange(50) * 0.01
    a = np.zeros((100, 1))
    a[:10] = 100.0  # start-up transient, inside the warm-up
    a[50] = 2.0
    b = np.zeros((50, 1))
    b[40] = -3.0
    th = compute_thresholds([a, b], margin=0.1, times=[t1, t2], warmup=0.1)
    np.testing.assert_allclose(th.upper, [2.2])
    np.testing.assert_allclose(th.lower, [-3.3])
    assert th.n_samples == 90 + 40
    with pytest.raises(InputError, match="time stamps"):
        compute_thresholds([a], warmup=1.0)
    with pytest.raises(InputError, match="no sample"):
        compute_thresholds([a], times=[t1], warmup=5.0)
    with pytest.raises(InputError, match="margins"):
        compute_thresholds(a, margin=-0.1)
    with pytest.raises(InputError):
        compute_thresholds([a, np.zeros((5, 2))])


def test_thresholds_round_trip():
    th = compute_thresholds(np.array([[1.0, 2.0], [-1.0, 0.0]]))
    th.params = {"observer": "ndob", "params": {"beta": 30.0}}
    from ursafe.detection import Thresholds

    back = Thresholds.from_dict(th.to_dict())
    np.testing.assert_array_equal(back.lower, th.lower)
    assert back.params == th.params
    with pytest.raises(InputError, match="lower"):
        Thresholds.from_dict({"upper": [1.0]})
    with pytest.raises(InputError, match="above"):
        Thresholds.from_dict({"lower": [2.0], "upper": [1.0]})


# ------------------------------------------------------------------------------------------
# events on synthetic signals with known crossing times
# ------------------------------------------------------------------------------------------
def synthetic() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    t = 100.0 + np.arange(1000) * 0.01  # the log's own time base (not from 0)
    x = np.zeros((1000, 3))
    x[200:211, 1] = 5.0  # joint 2 above [t = 102.00 .. 102.10]
    x[205, 1] = 7.0  # its peak
    x[500:506, 0] = -4.0  # joint 1 below [105.00 .. 105.05]
    x[510:513, 0] = -6.0  # joint 1 again 0.05 s later [105.10 .. 105.12]: merges
    x[512, 2] = 3.0  # joint 3 too, at 105.12
    x[800, 2] = 2.5  # a one-sample blip at 108.00
    return t, x, np.full(3, -2.0), np.full(3, 2.0)


def test_detect_events_known_crossings():
    t, x, lo, hi = synthetic()
    ev = detect_events(t, x, lo, hi, observer="obs", merge_gap=0.1)
    assert len(ev) == 3
    e0, e1, e2 = ev
    assert (e0.t_start, e0.t_end, e0.joints) == (pytest.approx(102.0), pytest.approx(102.1), [2])
    assert e0.peak == 7.0 and e0.peak_joint == 2 and e0.observer == "obs"
    assert e1.t_start == pytest.approx(105.0) and e1.t_end == pytest.approx(105.12)
    assert e1.joints == [1, 3] and e1.peak == -6.0 and e1.peak_joint == 1
    assert e1.joint_t_start == {1: pytest.approx(105.0), 3: pytest.approx(105.12)}
    assert e2.t_start == pytest.approx(108.0) and e2.joints == [3]
    # no merging: the second joint-1 crossing is its own event
    assert len(detect_events(t, x, lo, hi, merge_gap=0.0)) == 4
    # min_samples drops the blip, warm-up drops what is before it
    assert len(detect_events(t, x, lo, hi, merge_gap=0.1, min_samples=2)) == 2
    assert [e.t_start for e in detect_events(t, x, lo, hi, merge_gap=0.1, warmup=4.0)] == [
        pytest.approx(105.0),
        pytest.approx(108.0),
    ]
    # on the bound is inside the band
    assert not crossing_mask(np.array([[2.0, -2.0, 0.0]]), lo, hi).any()
    d = e1.to_dict()
    assert set(d) >= {"t_start", "t_end", "joints", "observer", "peak"}
    json.dumps(d)


def test_detect_events_errors_and_empty():
    t, x, lo, hi = synthetic()
    assert detect_events(t, np.zeros_like(x), lo, hi) == []
    with pytest.raises(InputError):
        detect_events(t[:-1], x, lo, hi)
    with pytest.raises(InputError):
        detect_events(t, x, lo[:2], hi)


def test_combine_events():
    a = [Event(1.0, 1.2, [2], "fast", 5.0, 2, {2: 1.0}), Event(5.0, 5.1, [1], "fast", 3.0, 1)]
    b = [
        Event(0.9, 1.5, [2, 3], "slow", -6.0, 3, {2: 1.1, 3: 0.9}),
        Event(9.0, 9.1, [4], "slow", 1, 4),
    ]
    c = combine_events(a + b, merge_gap=0.0)
    assert [e.t_start for e in c] == [0.9, 5.0, 9.0]
    assert c[0].t_end == 1.5 and c[0].joints == [2, 3] and c[0].peak == -6.0
    assert c[0].joint_t_start == {2: 1.0, 3: 0.9}
    assert c[0].observer == "slow+fast"
    assert combine_events(a + b, label="x")[0].observer == "x"
    assert a[0].t_end == 1.2  # inputs untouched


def test_evaluate_against_labels():
    t = np.arange(0, 20, 0.01)
    coll = np.zeros(t.size, dtype=np.uint8)
    coll[(t >= 2.0) & (t < 2.3)] = 1
    coll[(t >= 10.0) & (t < 11.0)] = 1
    coll[(t >= 15.0) & (t < 15.1)] = 1  # never detected
    ext = np.zeros((t.size, 2))
    ext[coll == 1, 1] = 8.0
    ev = [
        Event(1.0, 1.05, [1], "o", 3.0, 1),  # before anything: false positive
        Event(2.03, 2.2, [2], "o", 9.0, 2),
        Event(2.25, 2.3, [2], "o", 9.0, 2),  # second crossing of the same collision
        Event(10.2, 10.9, [2], "o", 7.0, 2),
        Event(18.0, 18.1, [1], "o", 3.0, 1),  # false positive
    ]
    r = evaluate(ev, t, coll, tolerance=0.5, tau_ext=ext)
    assert r["n_collisions"] == 3 and r["n_detected"] == 2 and r["missed"] == 1
    assert r["false_positives"] == 2
    assert r["false_positive_events"] == [1.0, 18.0]
    assert r["collisions"][0]["delay"] == pytest.approx(0.03)
    assert r["collisions"][1]["delay"] == pytest.approx(0.2)
    assert r["collisions"][2]["detected"] is False and r["collisions"][2]["delay"] is None
    assert r["collisions"][0]["joints_true"] == [2]
    assert r["max_delay"] == pytest.approx(0.2)
    assert collision_intervals(t, coll)[1] == (pytest.approx(10.0), pytest.approx(10.99))
    json.dumps(r)


def test_ur_baseline_eq38():
    it = np.array([[1.0, 2.0], [0.5, -1.0]])
    ir = np.array([[0.5, 2.5], [0.5, 0.0]])
    np.testing.assert_allclose(ur_baseline(it, ir, [10.0, 8.0]), [[5.0, -4.0], [0.0, -8.0]])
    with pytest.raises(InputError):
        ur_baseline(it, ir[:1], [10.0, 8.0])
    with pytest.raises(InputError):
        ur_baseline(it, ir, [10.0])


def test_parse_spec():
    s = parse_spec("momentum:gain=[90,50,50,90,90,40],foo=bar")
    assert s.name == "momentum" and s.label == "momentum:gain=[90,50,50,90,90,40],foo=bar"
    assert s.overrides == {"gain": [90, 50, 50, 90, 90, 40], "foo": "bar"}
    assert parse_spec("ndob:beta=5").overrides == {"beta": 5}
    assert parse_spec("ur").name == "ur"
    with pytest.raises(InputError, match="unknown observer"):
        parse_spec("magic")
    with pytest.raises(InputError, match="key=value"):
        parse_spec("ndob:beta")


# ------------------------------------------------------------------------------------------
# model.json
# ------------------------------------------------------------------------------------------
def test_model_file(tmp_path):
    p = tmp_path / "model.json"
    good = {"pi": [0.1] * 84, "drive_gains": [10.0] * 6, "urdf": None, "extra_key": 1}
    write_json(p, good)
    mf = load_model(p)
    mf.resolved_urdf()
    assert mf.pi.shape == (84,) and mf.urdf is None and mf.friction_eps is None
    cases = [
        ({"drive_gains": [10.0] * 6}, "lacks 'pi'"),
        ({**good, "pi": [0.1] * 80}, "84"),
        ({**good, "drive_gains": [10.0, -1, 1, 1, 1, 1]}, "> 0"),
        ({**good, "pi": ["a"] * 84}, "numbers"),
        ({**good, "schema": "other/1"}, "schema"),
        ({**good, "urdf": "missing.urdf"}, "not found"),
        ({**good, "friction_eps": -1}, "friction_eps"),
        ([1, 2], "JSON object"),
    ]
    for content, msg in cases:
        write_json(p, content)
        with pytest.raises(InputError, match=msg):
            load_model(p).resolved_urdf()
    p.write_text("{not json")
    with pytest.raises(InputError, match="not a valid"):
        load_model(p).resolved_urdf()
    with pytest.raises(InputError, match="not found"):
        load_model(tmp_path / "nope.json").resolved_urdf()


def test_load_identified_model_ur10e(tmp_path):
    model_mod = importlib.import_module("ursafe.model")
    robot0 = model_mod.load_robot()
    p = tmp_path / "model.json"
    write_json(p, {"pi": robot0.pi_urdf, "drive_gains": [10.0] * 6, "urdf": None})
    m = load_model(p)
    robot, pi, gains = m.robot(), m.pi, m.drive_gains
    assert robot.n == 6 and pi.shape == (84,) and gains.shape == (6,)


# ------------------------------------------------------------------------------------------
# a simulated 2-link arm with injected collisions (ground truth)
# ------------------------------------------------------------------------------------------
@dataclass
class SimLog:
    """Duck-typed :class:`ursafe.experiment.log.Log` (the fields the detection stage uses)."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    current: np.ndarray
    current_target: np.ndarray | None = None
    tau_ext: np.ndarray | None = None
    collision: np.ndarray | None = None
    extras: dict = field(default_factory=dict)


GAINS = np.array([10.0, 8.0])  # drive gains K [N m/A]


def pulse(t: float, t_on: float, rise: float, hold: float) -> float:
    """Trapezoid 0 -> 1 -> 0 with linear ramps of ``rise`` seconds."""
    s = t - t_on
    if s <= 0 or s >= 2 * rise + hold:
        return 0.0
    if s < rise:
        return s / rise
    if s <= rise + hold:
        return 1.0
    return (2 * rise + hold - s) / rise


def simulate_arm(
    T: float = 14.0,
    collisions: tuple[tuple[float, float, float, tuple[float, float]], ...] = (),
    seed: int = 0,
    dt_log: float = 0.002,
    noise: bool = True,
) -> SimLog:
    """Computed-torque tracking of a periodic trajectory by a planar 2-link arm (RK4 at
    1 kHz, logged at 1/dt_log), external joint torques ``collisions = ((t_on, rise, hold,
    (tau1, tau2)), ...)``; currents = tau / K (+ noise), target current = the controller's
    torque without the feedback correction of the collision."""
    arm = TwoLinkPlanar()
    a, b, c = arm._a, arm._b, arm._c
    m1, m2 = arm.m
    g, l1, lc1, lc2 = arm.g, arm.l[0], arm.lc[0], arm.lc[1]
    fv1, fv2 = arm.fv
    kp, kd = 400.0, 40.0
    w1, w2 = 1.3, 2.1

    def ref(t):
        return (
            0.3 + 0.8 * math.sin(w1 * t),
            0.5 + 0.7 * math.sin(w2 * t),
            0.8 * w1 * math.cos(w1 * t),
            0.7 * w2 * math.cos(w2 * t),
            -0.8 * w1 * w1 * math.sin(w1 * t),
            -0.7 * w2 * w2 * math.sin(w2 * t),
        )

    def dyn(q1, q2, v1, v2):
        c2, s2 = math.cos(q2), math.sin(q2)
        M11, M12, M22 = a + 2 * b * c2, c + b * c2, c
        h = -b * s2
        cq1, cq2 = h * (2 * v1 * v2 + v2 * v2), -h * v1 * v1
        g2 = m2 * lc2 * g * math.cos(q1 + q2)
        g1 = (m1 * lc1 + m2 * l1) * g * math.cos(q1) + g2
        return M11, M12, M22, cq1 + g1 + fv1 * v1, cq2 + g2 + fv2 * v2

    def ext(t):
        e1 = e2 = 0.0
        for t_on, rise, hold, (x1, x2) in collisions:
            f = pulse(t, t_on, rise, hold)
            e1 += f * x1
            e2 += f * x2
        return e1, e2

    def control(t, q1, q2, v1, v2):
        r1, r2, rv1, rv2, ra1, ra2 = ref(t)
        M11, M12, M22, n1, n2 = dyn(q1, q2, v1, v2)
        u1 = ra1 + kp * (r1 - q1) + kd * (rv1 - v1)
        u2 = ra2 + kp * (r2 - q2) + kd * (rv2 - v2)
        return M11 * u1 + M12 * u2 + n1, M12 * u1 + M22 * u2 + n2

    def f(t, x, tau):
        q1, q2, v1, v2 = x
        M11, M12, M22, n1, n2 = dyn(q1, q2, v1, v2)
        e1, e2 = ext(t)
        r1, r2 = tau[0] + e1 - n1, tau[1] + e2 - n2
        det = M11 * M22 - M12 * M12
        return (v1, v2, (M22 * r1 - M12 * r2) / det, (M11 * r2 - M12 * r1) / det)

    h = 0.001
    every = int(round(dt_log / h))
    steps = int(round(T / h))
    r = ref(0.0)
    x = [r[0], r[1], r[2], r[3]]
    rows, exts, targets = [], [], []
    for k in range(steps + 1):
        t = k * h
        tau = control(t, *x)  # zero-order hold over the step (a 1 kHz controller)
        if k % every == 0:
            rows.append((t, *x, *tau))
            exts.append(ext(t))
            r1, r2, rv1, rv2, ra1, ra2 = ref(t)
            M11, M12, M22, n1, n2 = dyn(r1, r2, rv1, rv2)
            targets.append((M11 * ra1 + M12 * ra2 + n1, M12 * ra1 + M22 * ra2 + n2))
        k1 = f(t, x, tau)
        k2 = f(t + h / 2, [x[i] + h / 2 * k1[i] for i in range(4)], tau)
        k3 = f(t + h / 2, [x[i] + h / 2 * k2[i] for i in range(4)], tau)
        k4 = f(t + h, [x[i] + h * k3[i] for i in range(4)], tau)
        x = [x[i] + h / 6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]) for i in range(4)]
    arr = np.array(rows)
    rng = np.random.default_rng(seed)
    t = 37.0 + arr[:, 0]  # a log time base that does not start at 0
    q, qd, tau = arr[:, 1:3], arr[:, 3:5], arr[:, 5:7]
    tau_ext = np.array(exts)
    if noise:
        qd = qd + rng.normal(0.0, 2e-3, size=qd.shape)
        tau = tau + rng.normal(0.0, 0.05, size=tau.shape)
    return SimLog(
        t=t,
        q=q,
        qd=qd,
        current=tau / GAINS,
        current_target=np.array(targets) / GAINS,
        tau_ext=tau_ext,
        collision=(np.abs(tau_ext).max(axis=1) > 0).astype(np.uint8),
    )


def identified_arm() -> TwoLinkPlanar:
    """The 'identified' model: a few percent off (unmodelled dynamics in the estimates)."""
    return TwoLinkPlanar(m=(3.06, 1.96), lc=(0.3, 0.255), I=(0.088, 0.041), fv=(0.17, 0.12))


# (t_on [s from the start of the run], rise, hold, joint torques); the log's time is t + 37
HARD = (4.0, 0.004, 0.05, (6.0, 18.0))  # a brick: 4 ms rise
SOFT = (7.0, 0.3, 0.6, (2.0, 6.0))  # a person: 300 ms ramp
LONG = (10.0, 0.05, 1.5, (0.0, 8.0))  # a long constant push


@pytest.fixture(scope="module")
def sim_logs() -> dict[str, SimLog]:
    return {
        "free_a": simulate_arm(seed=1),
        "free_b": simulate_arm(seed=2),
        "collisions": simulate_arm(collisions=(HARD, SOFT, LONG), seed=3),
    }


#: the debounce detect_log took when none was given, before DetectionSettings
S1 = DetectionSettings(min_samples=1)
DETECTORS = ["ndob:beta=30,qd_max=[3,3]", "ndob:beta=5,qd_max=[3,3]", "momentum:gain=[40,40]"]


def test_simulated_collisions_detected(sim_logs):
    """Every injected collision detected, hard <= 50 ms and soft <= 300 ms; no false
    positive on the collision-free run of the same task the thresholds come from, nor on
    another one with other noise (task-specific thresholds; the absolute margin covers
    the noise of the slow observer's narrow band, where 10 % of it would not)."""
    model = identified_arm()
    specs = [parse_spec(s) for s in DETECTORS]
    free = [("free_a", sim_logs["free_a"])]
    settings = DetectionSettings(margin=0.1, abs_margin=0.1)
    doc = build_thresholds(model, GAINS, free, specs, settings, config_defaults=False)
    th = _parsed(doc)
    same = detect_log(model, GAINS, sim_logs["free_a"], th, S1)[0].to_dict()
    assert same["events"] == []
    rep, est = detect_log(model, GAINS, sim_logs["collisions"], th, S1.replace(merge_gap=0.2))
    report = rep.to_dict()
    gt = report["ground_truth"]["combined"]
    assert gt["n_collisions"] == 3 and gt["missed"] == 0, gt
    assert gt["false_positives"] == 0, gt
    hard, soft, long = gt["collisions"]
    assert 0 <= hard["delay"] <= 0.050
    assert 0 <= soft["delay"] <= 0.300
    assert long["delay"] <= 0.300
    for lab in DETECTORS:  # each detector alone detects them too
        assert report["ground_truth"]["per_detector"][lab]["missed"] == 0
    # times in the log's own time base
    assert report["events"][0]["t_start"] > 37.0
    free = detect_log(model, GAINS, sim_logs["free_b"], th, S1.replace(merge_gap=0.2))[0].to_dict()
    assert free["events"] == []
    assert free["ground_truth"]["combined"]["false_positives"] == 0
    # the Eq. 38 baseline is reported beside (no thresholds for it in this file)
    assert report["baseline"] is not None and report["baseline"]["thresholded"] is False
    assert "ur" in est


def test_momentum_converges_to_injected_torque(sim_logs):
    """With the exact model the momentum observer's steady state during a long push is the
    injected external torque (within 5 %)."""
    log = simulate_arm(T=12.0, collisions=(LONG,), seed=4, noise=False)
    obs = make_observer("momentum", TwoLinkPlanar(), gain=[40.0, 40.0])
    est = obs.replay(log.t, log.q, log.qd, log.current * GAINS)
    t_on = LONG[0] + 37.0
    s = (log.t > t_on + 0.3) & (log.t < t_on + LONG[1] + LONG[2])
    np.testing.assert_allclose(est[s, 1], log.tau_ext[s, 1], rtol=0.05)
    assert np.max(np.abs(est[s, 0] - log.tau_ext[s, 0])) < 0.05 * LONG[3][1]


def _parsed(doc: dict, tmp: Path | None = None) -> dict:
    from ursafe.detection import Thresholds

    out = dict(doc)
    out["detectors"] = {k: Thresholds.from_dict(v) for k, v in doc["detectors"].items()}
    return out


# ------------------------------------------------------------------------------------------
# CLI (model and log readers replaced by the simulated arm)
# ------------------------------------------------------------------------------------------
@pytest.fixture
def cli_env(tmp_path, monkeypatch, sim_logs):
    import ursafe.cli.detection_inputs as cli

    logs = {"free.h5": sim_logs["free_a"], "coll.h5": sim_logs["collisions"]}
    model_path = tmp_path / "model.json"
    write_json(model_path, {"pi": [0.0] * 28, "drive_gains": GAINS.tolist(), "urdf": None})
    monkeypatch.setattr(cli, "load_model", lambda p, eps: (identified_arm(), GAINS, None))
    monkeypatch.setattr(cli, "read_log", lambda p: logs[Path(p).name])
    cfg = tmp_path / "two_link.toml"
    cfg.write_text(
        "[trajectory]\nq_min = [-3.0, -3.0]\nq_max = [3.0, 3.0]\nqd_max = [3.0, 3.0]\n"
        "[observers.momentum]\ngain = [40.0, 40.0]\n"
        '[detection]\nobservers = ["ndob", "ndob:beta=5"]\n'
    )
    for name in logs:
        (tmp_path / name).write_bytes(b"")
    return tmp_path, model_path, cfg


def test_cli_thresholds_and_detect(cli_env):
    from ursafe.cli.main import main

    tmp, model_path, cfg = cli_env
    th = tmp / "th.json"
    runner = CliRunner()
    r = runner.invoke(
        main,
        ["thresholds", str(model_path), str(tmp / "free.h5"), "-o", str(th), "-c", str(cfg)],
    )
    assert r.exit_code == 0, r.output
    doc = json.loads(th.read_text())
    assert set(doc["detectors"]) == {"ndob", "ndob:beta=5", "ur"}  # + Eq. 38 baseline
    assert doc["detectors"]["ndob"]["params"]["beta"] == 30.0
    assert doc["detectors"]["ndob:beta=5"]["params"]["beta"] == 5
    png = tmp / "out.png"
    r = runner.invoke(
        main,
        [
            "detect",
            str(model_path),
            str(tmp / "coll.h5"),
            "--thresholds",
            str(th),
            "--json",
            "--plot",
            str(png),
            "-c",
            str(cfg),
        ],
    )
    assert r.exit_code == 1, r.output  # collisions found (exit-code table)
    rep = json.loads(r.stdout)
    assert rep["events"] and {"t_start", "t_end", "joints", "observer", "peak"} <= set(
        rep["events"][0]
    )
    assert rep["ground_truth"]["combined"]["missed"] == 0
    assert rep["baseline"]["thresholded"] is True
    assert png.stat().st_size > 1000
    # human summary, one observer only
    r = runner.invoke(
        main,
        [
            "detect",
            str(model_path),
            str(tmp / "coll.h5"),
            "--thresholds",
            str(th),
            "--observer",
            "ndob:beta=5",
            "-c",
            str(cfg),
        ],
    )
    assert r.exit_code == 1, r.output
    assert "ndob:beta=5" in r.stdout and "ground truth: 3 collision(s)" in r.stdout


def test_cli_prints_the_parameters_a_label_does_not_say(cli_env):
    """`thresholds` and `detect` print the default-tuned NDOB as ``ndob (beta=30)``; the
    file's and the JSON report's label keys stay ``ndob`` and ``ndob:beta=5``."""
    from ursafe.cli.main import main

    tmp, model_path, cfg = cli_env
    th = tmp / "th.json"
    runner = CliRunner()
    r = runner.invoke(
        main, ["thresholds", str(model_path), str(tmp / "free.h5"), "-o", str(th), "-c", str(cfg)]
    )
    assert r.exit_code == 0, r.output
    lines = r.stdout.splitlines()
    assert any(ln.startswith("ndob (beta=30): lower [") for ln in lines), r.stdout
    assert any(ln.startswith("ndob:beta=5: lower [") for ln in lines), r.stdout
    assert not any(ln.startswith("ndob: ") for ln in lines)
    assert set(json.loads(th.read_text())["detectors"]) == {"ndob", "ndob:beta=5", "ur"}
    args = ["detect", str(model_path), str(tmp / "coll.h5"), "--thresholds", str(th)]
    r = runner.invoke(main, [*args, "-c", str(cfg)])
    assert r.exit_code == 1, r.output
    assert "  ndob (beta=30): " in r.stdout and "  ndob:beta=5: " in r.stdout
    assert "    ndob (beta=30): t = " in r.stdout
    assert "  ndob: " not in r.stdout and "    ndob: t" not in r.stdout
    collision = next(ln for ln in r.stdout.splitlines() if "COLLISION at" in ln)
    assert "ndob (beta=30)" in collision
    rep = json.loads(runner.invoke(main, [*args, "--json", "-c", str(cfg)]).stdout)
    assert set(rep["detectors"]) == {"ndob", "ndob:beta=5"}
    assert {e["observer"] for e in rep["events"]} <= {"ndob", "ndob:beta=5"}


def test_cli_errors(cli_env):
    from ursafe.cli.main import main

    tmp, model_path, cfg = cli_env
    runner = CliRunner()
    bad = tmp / "bad.json"
    bad.write_text('{"schema": "nope"}')
    r = runner.invoke(
        main, ["detect", str(model_path), str(tmp / "coll.h5"), "--thresholds", str(bad)]
    )
    assert r.exit_code == 4 and "not a thresholds file" in r.output
    th = tmp / "th.json"
    r = runner.invoke(
        main,
        [
            "thresholds",
            str(model_path),
            str(tmp / "free.h5"),
            "-o",
            str(th),
            "-c",
            str(cfg),
            "--observer",
            "momentum",
        ],
    )
    assert r.exit_code == 0, r.output
    r = runner.invoke(
        main,
        [
            "detect",
            str(model_path),
            str(tmp / "coll.h5"),
            "--thresholds",
            str(th),
            "--observer",
            "kalman",
            "-c",
            str(cfg),
        ],
    )
    assert r.exit_code == 4 and "no thresholds for 'kalman'" in r.output
    r = runner.invoke(
        main,
        [
            "thresholds",
            str(model_path),
            str(tmp / "free.h5"),
            "-o",
            str(th),
            "--observer",
            "momentum:gain=[1,2,3]",
            "-c",
            str(cfg),
        ],
    )
    assert r.exit_code == 4 and "2 values" in r.output
    assert read_thresholds(th)["detectors"]["momentum"].n == 2  # the failed run wrote nothing


def test_min_samples_declares_causally():
    """With a debounce of k samples the event starts at the k-th consecutive crossing."""
    t = np.arange(0, 2, 0.01)
    x = np.zeros((t.size, 2))
    x[100:110, 1] = 5.0  # 10 samples out of band from t = 1.00
    x[150:152, 0] = 5.0  # 2 samples: dropped with k = 3
    ev = detect_events(t, x, np.full(2, -1.0), np.full(2, 1.0), min_samples=3)
    assert len(ev) == 1
    assert ev[0].t_start == pytest.approx(1.02) and ev[0].t_end == pytest.approx(1.09)


def test_friction_eps_precedence(tmp_path):
    """--friction-eps (0 = sign) > model.json's eps > [observers] friction_eps."""
    from ursafe.estimation.model_file import resolve_friction_eps
    from ursafe.io import write_json
    from ursafe.settings import Settings

    smooth, sign = tmp_path / "smooth.json", tmp_path / "sign.json"
    write_json(smooth, {"pi": [0.0] * 84, "drive_gains": [1.0] * 6, "friction_eps": 0.02})
    write_json(sign, {"pi": [0.0] * 84, "drive_gains": [1.0] * 6, "friction_eps": None})
    cfg = Settings.from_config({"observers": {"friction_eps": 0.01}})
    assert resolve_friction_eps(smooth, cfg, cli=0.0) is None  # None = sign
    assert resolve_friction_eps(smooth, cfg, cli=0.05) == 0.05
    assert resolve_friction_eps(smooth, cfg) == 0.02
    assert resolve_friction_eps(sign, cfg) == 0.01
    assert resolve_friction_eps(sign, None) is None
    assert (
        resolve_friction_eps(sign, Settings.from_config({"observers": {"friction_eps": 0}})) is None
    )
    with pytest.raises(InputError):
        resolve_friction_eps(sign, cfg, cli=-1.0)
