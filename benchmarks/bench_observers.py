"""Observers against the paper authors' C++ library, built and timed in the same run.

The baseline is the paper authors' C++ library (``reference/ext_observer`` of the
shared folder, MIT): the benchmark copies it to a temporary folder, installs Eigen
with apt-get if its headers are missing, builds ``ur/compare`` with -O2 and runs it on
its own UR log (``ur-static.csv``, 4259 samples at 100 Hz); compare.cpp's own timer
(``clock()``, CPU time) gives the time of one step of each observer, model terms
included. ursafe runs on the same log converted to an ``ursafe-log/1`` HDF5 file and
read back, with compare.cpp's drive gains and tunings, and is timed with the CPU-time
clock too (``time.process_time``). Every round runs the C++ program once and then each
ursafe contender once (interleaved repetitions: both see the same load); a row's value
and baseline are the medians over the rounds, ``ratio`` = baseline / value (> 1: ursafe
is faster). When the library cannot be built, its rows say why and have no baseline.

The model is the generated UR10e model with the URDF inertials and the paper's Table 2
rotor inertia and friction (the timing does not depend on the values); without
``ursafe.model`` a 6-joint chain of closed-form pendulums stands in.

Rows per observer: ``streaming step`` (``step(q, qd, tau, dt)`` with its single-sample
model terms), ``batch replay`` (``replay(t, q, qd, tau)`` per sample, model terms
included: the like-for-like comparison with the C++ step) and ``batch recursion only``
(model terms precomputed). Then the fleet: 100 logs of 60 s at 500 Hz (set
``URSAFE_BENCH_FLEET=logs,seconds,hz`` for another size) replayed together through
``ursafe.observers.batch.replay_logs`` (a batch axis over logs), per sample, against the
same C++ step; and all five observers over the fleet at once (model terms shared),
single-threaded and with two threads for the model terms (that row is wall-clock time,
against the sum of the five C++ steps). Streaming equals batch to 1e-9 and the fleet's
estimates equal single-log replay to 1e-12 (relative), or the module fails.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from _cpp_baseline import CPP_K, CPP_TUNING, Build, build, read_cpp_log
from _cpp_baseline import run as run_cpp
from _timing import Measured, interleaved, load_note, median

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
REPEATS = 5
FLEET_REPEATS = 3
STREAM_STEPS = 400
OBSERVERS = ("momentum", "ndob", "sliding", "kalman", "filtered")


def _model() -> tuple[Any, str]:
    """(DynamicsModel, description)."""
    try:
        from ursafe.model import load_robot
    except ImportError:
        from ursafe.observers import Pendulum1DoF

        return _PendulumChain(Pendulum1DoF()), "6 closed-form pendulums"
    from ursafe.observers import RobotDynamics
    from ursafe.testing.models import PAPER_FRICTION_EPS, paper_pi

    robot = load_robot()
    pi = paper_pi(robot)
    return RobotDynamics(robot, pi, friction_eps=PAPER_FRICTION_EPS), "UR10e, URDF + Table 2"


class _PendulumChain:
    """Six independent pendulums as one 6-DoF model (fallback without ursafe.model)."""

    n = 6

    def __init__(self, p: Any) -> None:
        self.p = p

    def mass_matrix(self, q):
        return np.eye(6)[None] * self.p.inertia + 0 * q[:, :, None]

    def coriolis(self, q, qd):
        return np.zeros_like(q)

    coriolis_transpose = coriolis

    def gravity(self, q):
        return self.p.m * self.p.g * self.p.l * np.sin(q)

    def friction(self, qd):
        return self.p.fv * qd

    def mass_matrix_1(self, q):
        return np.eye(6) * self.p.inertia

    def coriolis_1(self, q, qd):
        return np.zeros(6)

    coriolis_transpose_1 = coriolis_1

    def gravity_1(self, q):
        return self.p.m * self.p.g * self.p.l * np.sin(q)

    def friction_1(self, qd):
        return self.p.fv * qd


def _converted_log(b: Build) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, str]:
    """(t, q, qd, tau, description): the C++ program's log as an ursafe log, read back."""
    if b.log is None:
        rng = np.random.default_rng(0)
        N = 4259
        t = 333.0 + np.concatenate([[0.0], np.cumsum(rng.choice([0.008, 0.01, 0.012], N - 1))])
        w = 0.3 + 0.1 * np.arange(6)
        q = -0.5 + 0.6 * np.sin(np.outer(t, w))
        qd = 0.6 * w * np.cos(np.outer(t, w))
        cur = 2.0 * np.sin(np.outer(t, w + 0.05)) + rng.normal(0, 0.05, (N, 6))
        return t, q, qd, cur * CPP_K, f"synthetic ({N} samples, 100 Hz; no C++ log)"
    from ursafe.experiment.importers import load_any_log
    from ursafe.experiment.log import Log, write_log

    t, q, qd, cur = read_cpp_log(b.log)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "ur-static.h5"
        write_log(path, Log(t=t, q=q, qd=qd, current=cur, source=f"converted from {b.log.name}"))
        log, _ = load_any_log(path)
    return (
        log.t,
        log.q,
        log.qd,
        log.current * CPP_K,
        f"{b.log.name} converted to ursafe-log/1 ({log.t.size} samples)",
    )


def _fleet_size() -> tuple[int, float, float]:
    env = os.environ.get("URSAFE_BENCH_FLEET", "")
    if env:
        a, b, c = (float(x) for x in env.split(","))
        return int(a), b, c
    return 100, 60.0, 500.0


def _fleet(model: Any, n_logs: int, seconds: float, hz: float) -> list[Any]:
    """``n_logs`` logs of a smooth 6-joint motion (seeded), each a different circular time
    shift of one base log with its own noise; tau = M qdd + C qd + g + F (the model's
    inverse dynamics) minus noise."""
    from ursafe.observers.batch import LogInput

    rng = np.random.default_rng(2026)
    N = int(round(seconds * hz))
    dt = 1.0 / hz
    t = np.arange(N) * dt
    w = 2 * np.pi * rng.uniform(0.05, 0.3, (3, 6))
    a = rng.uniform(0.1, 0.4, (3, 6))
    q = np.array([0.0, -1.57, 0.0, -1.57, 0.0, 0.0]) + np.einsum(
        "hj,nhj->nj", a, np.sin(t[:, None, None] * w)
    )
    qd = np.einsum("hj,nhj->nj", a * w, np.cos(t[:, None, None] * w))
    qdd = -np.einsum("hj,nhj->nj", a * w * w, np.sin(t[:, None, None] * w))
    M = model.mass_matrix(q)
    tau = (
        np.einsum("nij,nj->ni", M, qdd)
        + model.coriolis(q, qd)
        + model.gravity(q)
        + model.friction(qd)
    )
    logs = []
    for _ in range(n_logs):
        s = int(rng.integers(N))
        jitter = np.concatenate([[0.0], np.cumsum(dt + rng.uniform(-1e-4, 1e-4, N - 1))])
        logs.append(
            LogInput(
                100.0 + jitter,
                np.roll(q, s, axis=0),
                np.roll(qd, s, axis=0) + rng.normal(0, 1e-3, (N, 6)),
                np.roll(tau, s, axis=0) + rng.normal(0, 0.3, (N, 6)),
            )
        )
    return logs


def _cpp_round(b: Build):
    """One run of the C++ program as an interleaved contender (its own per-step timer)."""

    def fn() -> Measured:
        steps = run_cpp(b)
        return Measured(sum(steps.values()), steps)

    return fn


def _cpp_medians(b: Build, samples: list[dict[str, float]]) -> dict[str, float]:
    return {name: median([s[name] for s in samples]) for name in OBSERVERS} if b.program else {}


def _target(goal: str, value_s: float, base_s: float | None, need: float, why: str) -> dict:
    """The ``target`` entry of a row (none without a baseline: nothing to compare)."""
    if base_s is None:
        return {}
    return {"target": {"goal": goal, "met": base_s / value_s >= need, "why": why}}


def _replay_why(name: str, full_s: float, rec_s: float, cpp_s: float | None) -> str:
    """Why a batch replay is slower than the C++ step, from this run's own rows: how the
    time splits between the model terms and the observer's recursion."""
    if cpp_s is None:
        return ""
    terms = max(full_s - rec_s, 0.0)
    parts = [
        f"{1 / (cpp_s / full_s):.2f}x the C++ time per sample: the model terms take "
        f"{terms * 1e3:.4f} ms/sample ({terms / cpp_s:.2f}x the whole C++ step by "
        f"themselves), the recursion {rec_s * 1e3:.4f} ms/sample ({rec_s / cpp_s:.2f}x)"
    ]
    if rec_s > 0.5 * cpp_s:
        parts.append(
            {
                "kalman": "the Kalman gains come from the 12-state covariance (Riccati) "
                "recursion, whose measurement noise depends on M(q) (no exact steady "
                "state): solved in segments at once, each after a warm-up of about 200 "
                "steps verified to join the segment before, which leaves a few hundred "
                "Python-level steps of batched 6 x 6 / 12 x 12 NumPy calls (the 6 x 6 "
                "inverse alone is most of a C++ step); the state update is solved in "
                "chunks",
                "sliding": "the sliding-mode recursion is nonlinear (sign and square root "
                "of the error), not a linear recurrence that can be solved in chunks, so "
                "it runs as a per-sample Python loop",
            }.get(name, "the recursion runs sample by sample in Python over vectors of 6")
        )
    else:
        parts.append(
            "the generated NumPy model terms (M, C^T qd, g, friction per sample, through "
            "temporaries) cost about as much as Eigen's whole fixed-size step"
        )
    return "; ".join(parts)


def _row(name, value_s, unit_scale, unit, base_s, base_unit, note, why=""):
    row = {"name": name, "value": value_s * unit_scale, "unit": unit, "note": note}
    if base_s is not None:
        row |= {
            "baseline": base_s * unit_scale,
            "baseline_unit": base_unit,
            "ratio": base_s / value_s,
        }
    elif why:
        row["note"] = f"{note}; no C++ baseline: {why}"
    return row


def run() -> list[dict]:
    from ursafe.observers import LogTerms, make_observer
    from ursafe.observers.batch import replay_logs

    b = build()
    model, model_desc = _model()
    t, q, qd, tau, log_desc = _converted_log(b)
    N = t.shape[0]
    params = {k: dict(v) for k, v in CPP_TUNING.items()}
    if isinstance(model, _PendulumChain):
        params["ndob"] = {"beta": 30.0, "xi": 0.0, "sigma2": model.p.inertia}
    obs = {name: make_observer(name, model, **params[name]) for name in OBSERVERS}
    dts = np.concatenate([[0.0], np.diff(t)])
    K = min(STREAM_STEPS, N)
    load_before = load_note()

    def all_terms() -> LogTerms:
        terms = LogTerms(model, q, qd, tau, t)
        _ = terms.M, terms.p, terms.u, terms.v
        return terms

    terms = all_terms()
    fns: dict[str, Any] = {}
    if b.program is not None:
        fns["cpp"] = _cpp_round(b)
    fns["terms"] = all_terms
    for name, o in obs.items():
        fns[f"{name}/full"] = lambda o=o: o.replay(t, q, qd, tau)
        fns[f"{name}/rec"] = lambda o=o: o.replay(t, terms=terms)

        def streaming(o=o) -> np.ndarray:
            o.reset()
            out = np.empty((K, model.n))
            for k in range(K):
                out[k] = o.step(q[k], qd[k], tau[k], dts[k])
            return out

        fns[f"{name}/stream"] = streaming
    times, last, measured = interleaved(fns, REPEATS, clock=time.process_time)
    cpp = _cpp_medians(b, measured.get("cpp", []))
    why = b.reason if b.program is None else ""
    rows: list[dict] = []
    cpp_desc = "C++ -O2, same run (compare.cpp on ur-static.csv)"
    rows.append(
        _row(
            "model terms M, p, C^T qd, C qd, g, F (batch)",
            median(times["terms"]) / N,
            1e3,
            "ms/sample",
            None,
            "",
            f"{model_desc}; {log_desc}",
        )
    )
    for name in OBSERVERS:
        est = last[f"{name}/full"]
        streamed = last[f"{name}/stream"]
        err = float(np.max(np.abs(streamed - est[:K])))
        if not err < 1e-9 or not np.allclose(est, last[f"{name}/rec"], atol=1e-9):
            raise AssertionError(f"{name}: streaming and batch differ by {err:.2e}")
        c = cpp.get(name)
        full_s = median(times[f"{name}/full"]) / N
        rec_s = median(times[f"{name}/rec"]) / N
        rows += [
            _row(
                f"{name}: streaming step",
                median(times[f"{name}/stream"]) / K,
                1e3,
                "ms/step",
                c,
                f"ms/step ({cpp_desc})",
                f"one step with its model terms; max |stream - batch| = {err:.1e}",
                why,
            ),
            _row(
                f"{name}: batch replay (model terms included)",
                median(times[f"{name}/full"]) / N,
                1e3,
                "ms/sample",
                c,
                f"ms/step ({cpp_desc})",
                "target: ratio >= 1",
                why,
            )
            | _target("ratio >= 1", full_s, c, 1.0, _replay_why(name, full_s, rec_s, c)),
            _row(
                f"{name}: batch recursion only",
                median(times[f"{name}/rec"]) / N,
                1e3,
                "ms/sample",
                c,
                f"ms/step ({cpp_desc})",
                "model terms precomputed once for all observers",
                why,
            ),
        ]
    single = {name: median(times[f"{name}/full"]) / N for name in OBSERVERS}
    rows += _fleet_rows(b, model, obs, replay_logs, cpp_desc, why, single)
    rows += _kalman_floor_rows(N, cpp.get("kalman"), cpp_desc)
    if b.program is not None:
        rows.append(
            {
                "name": "C++ library build (copy, make compare -O2)",
                "value": b.seconds,
                "unit": "s",
                "note": f"{b.reason + '; ' if b.reason else ''}load before the observer rounds: "
                f"{load_before}; after: {load_note()}",
            }
        )
    return rows


def _fleet_rows(b, model, obs, replay_logs, cpp_desc, why, single=None) -> list[dict]:
    n_logs, seconds, hz = _fleet_size()
    logs = _fleet(model, n_logs, seconds, hz)
    S = sum(lg.t.size for lg in logs)
    fns: dict[str, Any] = {}
    if b.program is not None:
        fns["cpp"] = _cpp_round(b)
    for name, o in obs.items():
        fns[name] = lambda o=o, name=name: replay_logs({name: o}, logs)
    fns["all"] = lambda: replay_logs(obs, logs)
    fns["all/2"] = lambda: _wall(lambda: replay_logs(obs, logs, workers=2))
    times, last, measured = interleaved(fns, FLEET_REPEATS, clock=time.process_time)
    cpp = _cpp_medians(b, measured.get("cpp", []))
    # the fleet's results are single-log replay's
    for k in (0, len(logs) // 2, len(logs) - 1):
        lg = logs[k]
        for name, o in obs.items():
            one = o.replay(lg.t, lg.q, lg.qd, lg.tau)
            got = last[name][k][name]
            err = float(np.abs(got - one).max() / max(1.0, np.abs(one).max()))
            if not err <= 1e-12:
                raise AssertionError(f"{name}: fleet and single-log replay differ by {err:.1e}")
            err = float(np.abs(last["all"][k][name] - got).max() / max(1.0, np.abs(got).max()))
            if not err <= 1e-12:  # p is M qd or the fused kernel's, as the terms come
                raise AssertionError(f"{name}: replay_logs of one and of all observers differ")
    desc = f"{n_logs} logs x {seconds:g} s at {hz:g} Hz ({S} samples)"
    rows = []
    for name in OBSERVERS:
        rows.append(
            _row(
                f"{name}: fleet replay, {n_logs} logs at once (model terms included)",
                median(times[name]) / S,
                1e3,
                "ms/sample",
                cpp.get(name),
                f"ms/step ({cpp_desc})",
                f"{desc}; target: ratio >= 2",
                why,
            )
            | _target(
                "ratio >= 2",
                median(times[name]) / S,
                cpp.get(name),
                2.0,
                _fleet_why(
                    name, median(times[name]) / S, cpp.get(name), n_logs, (single or {}).get(name)
                ),
            ),
        )
    total = sum(cpp.values()) if cpp else None
    rows += [
        _row(
            "all five observers: fleet replay (model terms shared), 1 thread",
            median(times["all"]) / S,
            1e3,
            "ms/sample",
            total,
            "ms/step (sum of the five C++ steps, same run)",
            desc,
            why,
        ),
        _row(
            "all five observers: fleet replay, 2 threads for the model terms (wall clock)",
            median(times["all/2"]) / S,
            1e3,
            "ms/sample",
            total,
            "ms/step (sum of the five C++ steps, same run; CPU time)",
            f"{desc}; wall-clock time, so it includes any wait for a core on a shared machine",
            why,
        ),
    ]
    return rows


def _riccati_step_time(C: int, steps: int = 300, rounds: int = 5) -> float:
    """CPU seconds of one step of the segmented covariance recursion for ``C`` segments
    at once: its NumPy calls on preallocated arrays in a bare loop (no gathers, no
    checkpoints, no windows)."""
    from ursafe.observers.riccati import _singular_raises, _stepper

    n = 6
    m = 2 * n
    P = np.tile(np.eye(m) * 1e-2, (C, 1, 1))
    step = _stepper(P, n)
    h = np.full((C, 1, 1), 0.002)
    c = np.full((C, n), 1e-4)
    qdiag = np.full((C, m), 1e-6)
    R = np.tile(np.eye(n) * 1e-2, (C, 1, 1))
    Kt = np.empty((C, n, m))
    out = []
    with _singular_raises():
        for _ in range(rounds):
            t0 = time.process_time()
            for _ in range(steps):
                step(h, c, qdiag, R, Kt)
            out.append((time.process_time() - t0) / steps)
    return median(out)


def _kalman_floor_rows(N: int, cpp_s: float | None, cpp_desc: str) -> list[dict]:
    """The floor of the segmented Riccati recursion, measured in this run: its step's
    NumPy calls in a bare loop for 1, 16 and 256 segments give the time of a step as
    ``c0 + C c1`` (Python and call overhead, arithmetic per segment); a log of ``N``
    steps cut in segments of ``L`` costs ``(W + L)(c0 + c1 N / L)`` (``W`` the warm-up),
    least at ``L = sqrt(W N c1 / c0)``; a fleet (many segments of many steps) costs
    ``(c0 / C + c1)(1 + W / L)`` per step."""
    from ursafe.observers.riccati import MAX_SEGMENTS, SEGMENT, WARMUP

    t1, t16, t256 = (_riccati_step_time(C) for C in (1, 16, MAX_SEGMENTS))
    c1 = max((t256 - t16) / (MAX_SEGMENTS - 16), 1e-12)
    c0 = max(t16 - 16 * c1, 1e-12)
    W = WARMUP
    L = max(1.0, float(np.sqrt(W * N * c1 / c0)))
    best = (W + L) * (c0 + c1 * N / L) / N
    n_logs, seconds, hz = _fleet_size()
    L_fleet = max(SEGMENT, int(n_logs * seconds * hz) // MAX_SEGMENTS)
    fleet = (c0 / MAX_SEGMENTS + c1) * (1 + W / L_fleet)
    note = (
        f"bare-loop step of the covariance recursion: {t1 * 1e6:.1f} us for 1 segment, "
        f"{t16 * 1e6:.1f} us for 16, {t256 * 1e6:.1f} us for {MAX_SEGMENTS} (c0 = "
        f"{c0 * 1e6:.1f} us per step, c1 = {c1 * 1e6:.2f} us per segment-step); warm-up "
        f"W = {W} steps"
    )
    rows = [
        _row(
            f"kalman: floor of the covariance recursion, one log of {N} steps",
            best,
            1e3,
            "ms/sample",
            cpp_s,
            f"ms/step ({cpp_desc})",
            f"{note}; the least cost over the segment length (L = {L:.0f}), before the "
            "model terms and the state update",
        ),
        _row(
            "kalman: floor of the covariance recursion, a fleet (many segments)",
            fleet,
            1e3,
            "ms/sample",
            cpp_s,
            f"ms/step ({cpp_desc})",
            f"{note}; segments of {L_fleet} steps ({MAX_SEGMENTS} at a time), before the "
            "model terms and the state update; the fleet's goal is half the C++ step",
        ),
    ]
    return rows


def _fleet_why(
    name: str, value_s: float, cpp_s: float | None, n_logs: int, single_s: float | None = None
) -> str:
    if cpp_s is None:
        return ""
    alone = (
        f"; per sample {value_s * 1e3:.4f} ms against {single_s * 1e3:.4f} ms for one log "
        "replayed alone (same run)"
        if single_s
        else ""
    )
    return (
        f"{cpp_s / value_s:.2f}x of the 2x goal ({value_s / cpp_s * 2:.2f}x too slow for it): "
        f"the batch axis over {n_logs} logs pays the per-step Python overhead once for all "
        "logs, but each sample's arithmetic (the model terms, and for "
        f"{name} its recursion) is still NumPy array work of about the C++ step's cost"
        f"{alone}"
    )


def _wall(fn) -> Measured:
    """``fn()`` timed by the wall clock (its result not kept for every round)."""
    t0 = time.perf_counter()
    out = fn()
    return Measured(time.perf_counter() - t0, out, keep=False)


if __name__ == "__main__":  # pragma: no cover
    for r in run():
        extra = (
            f"  (baseline {r['baseline']:.5f}, ratio {r['ratio']:.2f})" if "baseline" in r else ""
        )
        print(f"{r['name']:72s} {r['value']:.5f} {r['unit']}{extra}")
