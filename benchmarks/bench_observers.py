"""Observers: streaming step and batch replay per sample, against the paper's C++ library.

One log for every observer: the real ``collision/collision_free.csv`` (UR10e, 100 Hz,
jittering time stamps) when ``../shared`` is present, else a synthetic smooth 6-DoF
motion of the same length and rate. The model is the generated UR10e model with the
identified ``out/identify/model.json`` when it exists, else the URDF inertials with the
paper's Table 2 rotor inertia and friction (timing does not depend on the values);
without ``ursafe.model`` a 6-joint chain of closed-form pendulums stands in.

Rows per observer:

* ``streaming step``: one ``step(q, qd, tau, dt)`` including the single-sample model
  terms, against the paper's Table 3 (C++ library, 2.3 GHz laptop); the issue's
  target is <= 0.2 ms (a tenth of the UR's 2 ms cycle);
* ``batch replay``: ``replay(t, q, qd, tau)`` per sample, model terms included, against
  the same C++ code built with -O2 on this machine class (the issue's target: no
  slower);
* ``batch recursion``: the same without the model terms (precomputed once).

``ratio`` = baseline / value (> 1: faster than the reference). Timings are the best of
a few repetitions (the machine is shared). Streaming and batch are also checked to
agree to 1e-9.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
REAL_LOG = ROOT.parent / "shared" / "data" / "ur10e-real" / "collision" / "collision_free.csv"
MODEL_JSON = ROOT / "out" / "identify" / "model.json"

#: Table 3 of the paper [ms per step]: momentum, NDOB, sliding, Kalman, filtered.
TABLE3_MS = {"momentum": 0.028, "ndob": 0.146, "sliding": 0.032, "kalman": 0.294, "filtered": 0.028}
#: The same C++ code built with -O2 on this machine class [ms per step].
CPP_O2_MS = {
    "momentum": 0.0029,
    "ndob": 0.0045,
    "sliding": 0.0033,
    "kalman": 0.0105,
    "filtered": 0.0032,
}
STREAM_STEPS = 400
REPEATS = 5

PAPER_J = [0.0, 3.7434, 0.0, 0.0708, 0.2342, 0.4365]
PAPER_F = [
    [21.256, 12.548, 0.196],
    [20.221, 13.266, -0.754],
    [10.378, 4.994, 0.198],
    [3.575, 1.998, 0.055],
    [2.491, 2.690, -0.0096],
    [3.026, 2.298, 0.0425],
]
PAPER_K = np.array([10.0, 10.6956, 8.4566, 9.0029, 9.48, 10.1232])


def best(fn: Callable[[], Any], repeats: int = REPEATS) -> tuple[float, Any]:
    t_best, out = np.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        t_best = min(t_best, time.perf_counter() - t0)
    return t_best, out


def _model() -> tuple[Any, np.ndarray, str]:
    """(DynamicsModel, drive gains, description)."""
    try:
        from ursafe.model import load_robot
    except ImportError:
        from ursafe.observers import Pendulum1DoF

        return _PendulumChain(Pendulum1DoF()), PAPER_K, "6 closed-form pendulums"
    from ursafe.observers import RobotDynamics

    if MODEL_JSON.is_file():
        from ursafe.detection.modelfile import model_dynamics

        dyn, gains, _ = model_dynamics(MODEL_JSON)
        return dyn, gains, f"UR10e, {MODEL_JSON.relative_to(ROOT)}"
    robot = load_robot()
    pi = np.array(robot.pi_urdf, dtype=float)
    for i in range(6):
        pi[14 * i + 10] = PAPER_J[i]
        pi[14 * i + 11 : 14 * i + 14] = PAPER_F[i]
    return RobotDynamics(robot, pi, friction_eps=0.01), PAPER_K, "UR10e, URDF + Table 2"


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


def _log(gains: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, str]:
    """(t, q, qd, tau, description)."""
    if REAL_LOG.is_file():
        try:
            from ursafe.experiment.importers import import_csv

            log, _ = import_csv(REAL_LOG)
            tau = log.current * gains
            return log.t, log.q, log.qd, tau, f"{REAL_LOG.name} ({log.n_samples} samples)"
        except ImportError:
            pass
    rng = np.random.default_rng(0)
    N = 1800
    t = np.concatenate([[0.0], np.cumsum(rng.choice([0.008, 0.010, 0.012], N - 1))])
    w = 0.3 + 0.1 * np.arange(6)
    q = -0.5 + 0.6 * np.sin(np.outer(t, w))
    qd = 0.6 * w * np.cos(np.outer(t, w))
    tau = 20.0 * np.sin(np.outer(t, w + 0.05)) + rng.normal(0, 0.5, (N, 6))
    return t, q, qd, tau, f"synthetic ({N} samples, 100 Hz)"


def _params() -> dict[str, dict[str, Any]]:
    from ursafe.observers import observer_defaults

    return {name: observer_defaults(name) for name in CPP_O2_MS}


def run() -> list[dict]:
    from ursafe.observers import LogTerms, make_observer

    model, gains, model_desc = _model()
    t, q, qd, tau, log_desc = _log(gains)
    N = t.shape[0]
    rows: list[dict] = []
    params = _params()
    if isinstance(model, _PendulumChain):
        params["ndob"] = {"beta": 30.0, "xi": 0.0, "sigma2": model.p.inertia}

    def all_terms() -> LogTerms:
        terms = LogTerms(model, q, qd, tau)
        _ = terms.M, terms.p, terms.u, terms.v
        return terms

    t_terms, terms = best(all_terms)
    rows.append(
        {
            "name": "model terms M, p, C^T qd, C qd, g, F (batch)",
            "value": t_terms / N * 1e3,
            "unit": "ms/sample",
            "note": f"{model_desc}; {log_desc}",
        }
    )
    dts = np.concatenate([[0.0], np.diff(t)])
    for name in ("momentum", "ndob", "sliding", "kalman", "filtered"):
        obs = make_observer(name, model, **params[name])

        # batch replay with the model terms this observer needs
        def replay_full(obs=obs) -> np.ndarray:
            return obs.replay(t, q, qd, tau)

        t_full, est = best(replay_full)
        t_rec, est2 = best(lambda obs=obs: obs.replay(t, terms=terms))

        # streaming
        K = min(STREAM_STEPS, N)

        def streaming(obs=obs, K=K) -> np.ndarray:
            obs.reset()
            out = np.empty((K, model.n))
            for k in range(K):
                out[k] = obs.step(q[k], qd[k], tau[k], dts[k])
            return out

        t_stream, streamed = best(streaming, repeats=3)
        err = float(np.max(np.abs(streamed - est[:K])))
        if not err < 1e-9 or not np.allclose(est, est2, atol=1e-9):
            raise AssertionError(f"{name}: streaming and batch differ by {err:.2e}")
        step_ms = t_stream / K * 1e3
        full_ms = t_full / N * 1e3
        rec_ms = t_rec / N * 1e3
        rows += [
            {
                "name": f"{name}: streaming step",
                "value": step_ms,
                "unit": "ms/step",
                "baseline": TABLE3_MS[name],
                "baseline_unit": "ms/step (paper Table 3, C++)",
                "ratio": TABLE3_MS[name] / step_ms,
                "note": f"target <= 0.2 ms; max |stream - batch| = {err:.1e}",
            },
            {
                "name": f"{name}: batch replay (model terms included)",
                "value": full_ms,
                "unit": "ms/sample",
                "baseline": CPP_O2_MS[name],
                "baseline_unit": "ms/step (C++ -O2, this machine class)",
                "ratio": CPP_O2_MS[name] / full_ms,
                "note": "target: ratio >= 1",
            },
            {
                "name": f"{name}: batch recursion only",
                "value": rec_ms,
                "unit": "ms/sample",
                "baseline": CPP_O2_MS[name],
                "baseline_unit": "ms/step (C++ -O2, this machine class)",
                "ratio": CPP_O2_MS[name] / rec_ms,
                "note": "model terms precomputed once for all observers",
            },
        ]
    return rows


if __name__ == "__main__":  # pragma: no cover
    for r in run():
        extra = (
            f"  (baseline {r['baseline']:.4f}, ratio {r['ratio']:.2f})" if "baseline" in r else ""
        )
        print(f"{r['name']:48s} {r['value']:.4f} {r['unit']}{extra}")
