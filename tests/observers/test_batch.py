"""Many logs at once: batch replay across logs equals single-log replay; detect_logs and
``ursafe detect`` over several logs; the segmented Kalman covariance recursion."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from ursafe.detection import Thresholds
from ursafe.detection.engine import detect_log, detect_logs
from ursafe.detection.settings import DetectionSettings
from ursafe.detection.specs import parse_spec
from ursafe.detection.thresholds.fit import build_thresholds
from ursafe.errors import InputError
from ursafe.io import write_json
from ursafe.observers import LogTerms, TwoLinkPlanar, make_observer
from ursafe.observers._recurrence import linear_recurrence, linear_recurrence_many
from ursafe.observers.batch import LogInput, replay_logs
from ursafe.observers.kalman import kalman_discretise
from ursafe.observers.riccati import kalman_gains

GAINS = np.array([10.0, 8.0])
PARAMS = {
    "momentum": {"gain": [40.0, 30.0]},
    "ndob": {"beta": 20.0, "xi": 1.0, "sigma2": 3.0},
    "sliding": {"S1": 30.0, "eps": 0.02},
    "sliding:linear": {"S1": 30.0, "S2": 5.0, "T2": 3.0},
    "kalman": {"Q_tau": 100.0},
    "filtered": {"cutoff": 15.0},
    "bandpass": {},
}

#: the debounce detect_log took when none was given, before DetectionSettings
S1 = DetectionSettings(min_samples=1)


def _observer(label: str, model):
    return make_observer(label.split(":")[0], model, **PARAMS[label])


def _motion(seed: int, n_samples: int, model, pushes=()) -> LogInput:
    """A smooth motion with jittering time stamps; tau from the model's inverse dynamics
    (+ noise), minus external torques ``pushes = ((t_on, t_off, (tau1, tau2)), ...)``."""
    rng = np.random.default_rng(seed)
    t = 3.0 + np.concatenate([[0.0], np.cumsum(rng.choice([0.0018, 0.002, 0.0022], n_samples - 1))])
    w = rng.uniform(0.5, 2.0, 2)
    ph = rng.uniform(0, 2 * np.pi, 2)
    q = 0.4 + 0.6 * np.sin(np.outer(t, w) + ph)
    qd = 0.6 * w * np.cos(np.outer(t, w) + ph)
    qdd = -0.6 * w * w * np.sin(np.outer(t, w) + ph)
    M = model.mass_matrix(q)
    tau = np.einsum("kij,kj->ki", M, qdd) + model.coriolis(q, qd) + model.gravity(q)
    tau += model.friction(qd) + rng.normal(0, 0.05, tau.shape)
    ext = np.zeros_like(tau)
    for t_on, t_off, x in pushes:
        ext[(t >= t_on) & (t < t_off)] = x
    return LogInput(t, q, qd + rng.normal(0, 1e-3, qd.shape), tau - ext)


def _same(a, b, rtol: float = 1e-12, path: str = "report") -> None:
    """Equal JSON-like structures, floats to ``rtol`` (the estimates' rounding)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and list(a) == list(b), path
        for k in a:
            _same(a[k], b[k], rtol, f"{path}.{k}")
    elif isinstance(a, list | tuple):
        assert isinstance(b, list | tuple) and len(a) == len(b), path
        for k, (x, y) in enumerate(zip(a, b, strict=True)):
            _same(x, y, rtol, f"{path}[{k}]")
    elif isinstance(a, float) and not isinstance(b, bool):
        assert b == pytest.approx(a, rel=rtol, abs=rtol), f"{path}: {a!r} != {b!r}"
    else:
        assert a == b, f"{path}: {a!r} != {b!r}"


def _close(a: np.ndarray, b: np.ndarray, rtol: float = 1e-12) -> None:
    assert a.shape == b.shape
    scale = max(1.0, float(np.abs(b).max()))
    err = float(np.abs(a - b).max())
    assert err <= rtol * scale, f"max |diff| = {err:.2e} (scale {scale:.1f})"


# ------------------------------------------------------------------------------------------
# the batch kernels
# ------------------------------------------------------------------------------------------
def test_linear_recurrence_many_matches_each(rng):
    lens = [1, 2, 37, 500, 1200]
    for dense in (False, True):
        a, b, x0 = [], [], []
        for N in lens:
            a.append(rng.uniform(-0.9, 0.9, (N, 3, 3)) / 3 if dense else rng.uniform(-1, 1, (N, 3)))
            b.append(rng.normal(size=(N, 3)))
            x0.append(rng.normal(size=3))
        many = linear_recurrence_many(a, b, x0)
        for ai, bi, xi, xm in zip(a, b, x0, many, strict=True):
            # the plain loop, independently of the chunked kernel
            x = np.empty_like(bi)
            x[0] = xi
            for k in range(1, bi.shape[0]):
                x[k] = (ai[k] @ x[k - 1] if dense else ai[k] * x[k - 1]) + bi[k]
            _close(xm, x, 1e-11)
            _close(xm, linear_recurrence(ai, bi, xi), 1e-11)
    assert linear_recurrence_many([], [], []) == []


def _riccati_loop(dt, R, P0, Q_p, Q_tau):
    """The streaming step's covariance recursion, one sample after the other."""
    n = Q_p.size
    Phi, Qd = kalman_discretise(dt, Q_p, Q_tau)
    P, out = P0, []
    for k in range(dt.size):
        Pp = Phi[k] @ P @ Phi[k].T + Qd[k]
        Kt = np.linalg.solve(Pp[:n, :n] + R[k], Pp[:n])
        P = Pp - Kt.T @ Pp[:n]
        P = 0.5 * (P + P.T)
        out.append(Kt)
    return np.array(out)


@pytest.mark.parametrize("segment", [1, 7, 64, 5000])
def test_kalman_gains_segments_equal_the_sequential_recursion(rng, segment):
    """Any segment length gives the sequential recursion (segment 1: one pass per step;
    a segment longer than the log: one pass); several logs at once give each log's own."""
    n = 2
    logs = []
    for N in (300, 41, 2):
        dt = rng.choice([0.008, 0.01, 0.012], N)
        X = rng.normal(size=(N, n, n)) * 0.3 + 2 * np.eye(n)
        R = 1e-3 * X @ X.transpose(0, 2, 1)
        P0 = np.zeros((2 * n, 2 * n))
        P0[:n, :n] = R[0]
        P0[n:, n:] = np.eye(n)
        logs.append((dt, R, P0))
    Q_p, Q_tau = np.full(n, 0.01), np.array([100.0, 30.0])
    gains, passes = kalman_gains(
        [x[0] for x in logs], [x[1] for x in logs], [x[2] for x in logs], Q_p, Q_tau, segment
    )
    for (dt, R, P0), g in zip(logs, gains, strict=True):
        _close(g, _riccati_loop(dt, R, P0, Q_p, Q_tau), 1e-11)
    n_seg = sum(-(-x[0].size // segment) for x in logs)
    assert 1 <= passes <= n_seg
    if segment >= 300:
        assert passes == 1
    with pytest.raises(InputError, match="segment"):
        kalman_gains([logs[0][0]], [logs[0][1]], [logs[0][2]], Q_p, Q_tau, segment=0)


# ------------------------------------------------------------------------------------------
# replay_many / replay_logs
# ------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def fleet():
    model = TwoLinkPlanar()
    # 26 logs of different lengths: enough columns for the sliding-mode batch path
    logs = [_motion(s, 150 + 37 * s, model) for s in range(26)]
    return model, logs


@pytest.mark.parametrize("label", list(PARAMS))
def test_replay_many_equals_replay(fleet, label):
    model, logs = fleet
    obs = _observer(label, model)
    ts = [lg.t for lg in logs]
    terms = [LogTerms(model, lg.q, lg.qd, lg.tau) for lg in logs]
    many = obs.replay_many(ts, terms)
    assert len(many) == len(logs)
    for lg, est in zip(logs, many, strict=True):
        _close(est, obs.replay(lg.t, lg.q, lg.qd, lg.tau))
    # and the first samples equal the streaming observer
    lg = logs[3]
    obs.reset()
    dts = np.concatenate([[0.0], np.diff(lg.t)])
    st = np.array([obs.step(lg.q[k], lg.qd[k], lg.tau[k], dts[k]) for k in range(60)])
    _close(many[3][:60], st, 1e-9)


def test_replay_logs_groups_and_workers_do_not_change_the_result(fleet):
    model, logs = fleet
    observers = {lab: _observer(lab, model) for lab in ("momentum", "kalman", "sliding")}
    ref = replay_logs(observers, logs)
    for kw in ({"group": 5}, {"workers": 2}, {"group": 1, "workers": 2}):
        other = replay_logs(observers, logs, **kw)
        for a, b in zip(ref, other, strict=True):
            assert set(a) == set(b) == set(observers)
            for lab in a:
                _close(b[lab], a[lab])
    assert replay_logs(observers, []) == []
    with pytest.raises(InputError, match="workers"):
        replay_logs(observers, logs, workers=0)
    bad = LogInput(logs[0].t[::-1].copy(), logs[0].q, logs[0].qd, logs[0].tau)
    with pytest.raises(InputError, match="log 1: t: time must be strictly increasing"):
        replay_logs(observers, [logs[0], bad])


# ------------------------------------------------------------------------------------------
# detect_logs and the CLI
# ------------------------------------------------------------------------------------------
@dataclass
class _Log:
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    current: np.ndarray
    current_target: np.ndarray | None = None
    tau_ext: np.ndarray | None = None
    collision: np.ndarray | None = field(default=None)


def _log(seed: int, n_samples: int, model, pushes=()) -> _Log:
    m = _motion(seed, n_samples, model, pushes)
    coll = np.zeros(m.t.size, dtype=np.uint8)
    for t_on, t_off, _ in pushes:
        coll[(m.t >= t_on) & (m.t < t_off)] = 1
    return _Log(m.t, m.q, m.qd, m.tau / GAINS, collision=coll if pushes else None)


@pytest.fixture(scope="module")
def detection_setup():
    model = TwoLinkPlanar()
    specs = [parse_spec(s) for s in ("momentum:gain=[40,40]", "kalman", "sliding")]
    free = [(f"free{s}", _log(100 + s, 3000, model)) for s in range(2)]
    settings = DetectionSettings(margin=0.3, abs_margin=0.5)
    doc = build_thresholds(model, GAINS, free, specs, settings, config_defaults=False)
    th = dict(doc)
    th["detectors"] = {k: Thresholds.from_dict(v) for k, v in doc["detectors"].items()}
    logs = {
        "free.h5": _log(7, 2500, model),
        "push.h5": _log(8, 3500, model, pushes=((5.0, 5.6, (15.0, 10.0)),)),
        "push2.h5": _log(9, 3000, model, pushes=((4.5, 4.9, (-12.0, 8.0)),)),
    }
    return model, doc, th, logs


def test_detect_logs_equals_detect_log(detection_setup):
    model, _, th, logs = detection_setup
    names = list(logs)
    many = detect_logs(
        model, GAINS, list(logs.values()), th, S1, log_names=names, with_estimates=True
    )
    many = [(r.to_dict(), e) for r, e in many]
    assert [r["log"] for r, _ in many] == names
    for (report, est), name in zip(many, names, strict=True):
        single, est1 = detect_log(model, GAINS, logs[name], th, S1, log_name=name)
        _same(report, single.to_dict())
        assert list(est) == list(est1)
        for lab in est1:
            _close(est[lab], est1[lab])
    # the pushes are found, the free log is clear: the comparison is not vacuous
    assert many[0][0]["first_detection"] is None
    assert many[1][0]["ground_truth"]["combined"]["missed"] == 0
    assert many[2][0]["first_detection"] is not None
    reports = detect_logs(model, GAINS, list(logs.values()), th, S1, log_names=names, workers=2)
    assert [r.to_dict() for r in reports] == [r for r, _ in many]


def test_detect_logs_reports_a_bad_log_and_goes_on(detection_setup):
    model, _, th, logs = detection_setup
    bad = _Log(logs["free.h5"].t, logs["free.h5"].q, logs["free.h5"].qd, np.zeros((5, 3)))
    seq = [logs["free.h5"], bad, logs["push.h5"]]
    with pytest.raises(InputError, match="b.h5: current has shape"):
        detect_logs(model, GAINS, seq, th, S1, log_names=["a.h5", "b.h5", "c.h5"])
    out = detect_logs(
        model, GAINS, seq, th, S1, log_names=["a.h5", "b.h5", "c.h5"], errors="report"
    )
    out = [r.to_dict() for r in out]
    assert out[1] == {"log": "b.h5", "error": out[1]["error"], "exit_code": 4}
    assert "current has shape (5, 3)" in out[1]["error"]
    _same(out[0], detect_log(model, GAINS, logs["free.h5"], th, S1, log_name="a.h5")[0].to_dict())
    assert out[2]["first_detection"] is not None


def test_cli_detect_several_logs(detection_setup, tmp_path, monkeypatch):
    import ursafe.cli.detection_inputs as cli
    from ursafe.cli.main import main

    model, doc, _, logs = detection_setup
    model_path = tmp_path / "model.json"
    write_json(model_path, {"pi": [0.0] * 28, "drive_gains": GAINS.tolist(), "urdf": None})
    th_path = tmp_path / "th.json"
    write_json(th_path, doc)
    monkeypatch.setattr(cli, "load_model", lambda p, eps: (model, GAINS, None))
    monkeypatch.setattr(
        cli, "read_log", lambda p: logs[Path(p).name] if Path(p).name in logs else cli_bad(p)
    )

    def cli_bad(p):
        raise InputError(f"{p}: not a log")

    paths = [str(tmp_path / n) for n in logs]
    runner = CliRunner()
    base = ["detect", str(model_path)]
    r = runner.invoke(main, [*base, *paths, "--thresholds", str(th_path), "--json"])
    assert r.exit_code == 1, r.output  # a collision in at least one log
    doc_out = json.loads(r.stdout)
    assert [d["file"] for d in doc_out] == paths
    for d in doc_out:  # each entry is the one-log command's report
        one = runner.invoke(main, [*base, d["file"], "--thresholds", str(th_path), "--json"])
        single = json.loads(one.stdout)
        _same(d["report"], single)
        assert d["exit_code"] == (0 if single["first_detection"] is None else 1)
    assert [d["exit_code"] for d in doc_out] == [0, 1, 1]
    # the free log alone, twice: evaluated and clear
    free = str(tmp_path / "free.h5")
    r = runner.invoke(main, [*base, free, free, "--thresholds", str(th_path)])
    assert r.exit_code == 0, r.output
    assert r.stdout.count("first detection: none") == 2
    # an unreadable log: the most severe code wins (4), the other logs are still reported
    r = runner.invoke(
        main, [*base, paths[1], str(tmp_path / "nope.h5"), "--thresholds", str(th_path), "--json"]
    )
    assert r.exit_code == 4, r.output
    out = json.loads(r.stdout)
    assert out[1]["exit_code"] == 4 and "not a log" in out[1]["error"]
    assert out[0]["exit_code"] == 1
    # --plot needs one log
    r = runner.invoke(main, [*base, *paths, "--thresholds", str(th_path), "--plot", "x.png"])
    assert r.exit_code == 2 and "one log" in r.output
