"""Model stage: generated NumPy kernels against Pinocchio called sample by sample.

All batch timings use the same random samples (30,000 by default). Ours and
Pinocchio's are timed in interleaved repetitions (one of each per round, so both see
the same load of the shared machine); value and baseline are the medians over the
rounds. ``ratio`` is Pinocchio's median divided by ours: above 1 means the generated
code is faster; the targets are >= 4 for the regressor and >= 2 for M(q). Every
comparison also checks that both sides computed the same numbers (a wrong result is
an error, not a benchmark row). The last row notes the machine's load.
"""

from __future__ import annotations

import os
from collections.abc import Callable

import numpy as np
from _timing import interleaved, load_note, median

from ursafe.config import DEFAULT_URDF
from ursafe.model import load_robot
from ursafe.model.symbolic import PARAMS_PER_LINK

N_SAMPLES = 30_000
N_SCALAR = 2_000
REPEATS = 7
#: our rigid-body column order taken from Pinocchio's [m h Ixx Ixy Iyy Ixz Iyz Izz]
PIN_PERM = [4, 5, 7, 6, 8, 9, 1, 2, 3, 0]


def pair_time(
    ours: Callable[[], object], theirs: Callable[[], object], repeats: int = REPEATS
) -> tuple[float, float, object, object]:
    """Medians of interleaved repetitions of ``ours`` and ``theirs``, and their last results."""
    times, last, _ = interleaved({"ours": ours, "theirs": theirs}, repeats)
    return median(times["ours"]), median(times["theirs"]), last["ours"], last["theirs"]


def _rel_err(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300))


def _check(what: str, a: np.ndarray, b: np.ndarray, tol: float = 1e-9) -> float:
    err = _rel_err(a, b)
    if not err < tol:
        raise AssertionError(f"{what}: generated and Pinocchio results differ (rel. {err:.2e})")
    return err


def _row(name: str, ours_s: float, pin_s: float, count: int, unit: str, note: str) -> dict:
    value = ours_s / count * 1e6
    baseline = pin_s / count * 1e6
    return {
        "name": name,
        "value": value,
        "unit": unit,
        "baseline": baseline,
        "baseline_unit": unit,
        "ratio": baseline / value,
        "note": note,
    }


def run(n_samples: int = N_SAMPLES, n_scalar: int = N_SCALAR) -> list[dict]:
    import pinocchio as pin

    robot = load_robot()
    model = pin.buildModelFromUrdf(str(DEFAULT_URDF))
    data = model.createData()
    rng = np.random.default_rng(0)
    N = n_samples
    q = rng.uniform(-np.pi, np.pi, (N, robot.n))
    qd = rng.uniform(-2.0, 2.0, (N, robot.n))
    qdd = rng.uniform(-5.0, 5.0, (N, robot.n))
    pi = robot.pi_urdf
    rows: list[dict] = []

    # ---- observation matrix W (paper Eq. 5), rows grouped by joint
    rigid = np.array([PARAMS_PER_LINK * i + k for i in range(robot.n) for k in range(10)])
    pin_cols = np.array([10 * i + p for i in range(robot.n) for p in PIN_PERM])
    robot.observation_matrix(q[:100], qd[:100], qdd[:100])  # warm up

    def pin_regressor(Wp: np.ndarray | None = None) -> np.ndarray:
        if Wp is None:  # a fresh W, like the generated side returns
            Wp = np.empty((robot.n * N, 10 * robot.n))
        for k in range(N):
            Wp[k::N] = pin.computeJointTorqueRegressor(model, data, q[k], qd[k], qdd[k])
        return Wp

    t_ours, t_pin, W, Wp = pair_time(lambda: robot.observation_matrix(q, qd, qdd), pin_regressor)
    reused = np.zeros_like(Wp)
    buf = robot.regressor_T(q[:1], qd[:1], qdd[:1])  # noqa: F841  (warm the code path)
    buf = np.zeros((robot.n_params, robot.n, N))
    robot.observation_matrix(q, qd, qdd, buffer=buf)  # touch it once
    pin_regressor(reused)
    t_ours_reused, t_pin_reused, W2, _ = pair_time(
        lambda: robot.observation_matrix(q, qd, qdd, buffer=buf), lambda: pin_regressor(reused)
    )
    err = _check("regressor", W[:, rigid], Wp[:, pin_cols])
    rows.append(
        _row(
            "observation matrix W (6N x 84), generated batch",
            t_ours,
            t_pin,
            N,
            "us/sample",
            f"baseline: computeJointTorqueRegressor in a Python loop into a W allocated "
            f"once before the loop (both sides return a fresh W; into an already-touched, "
            f"reused W the loop takes {t_pin_reused / N * 1e6:.2f} us/sample). Pinocchio has "
            f"no rotor/friction columns: its 60 rigid-body columns are compared like for like "
            f"(max rel. diff {err:.1e}); our time builds all 84 columns "
            f"(60 rigid + 6 rotor + 18 friction)",
        )
    )

    _check("regressor (reused buffer)", W2, W)
    rows.append(
        _row(
            "observation matrix W (6N x 84), generated batch into a reused buffer",
            t_ours_reused,
            t_pin_reused,
            N,
            "us/sample",
            "both sides write into an output they have written before (no first-touch page"
            " faults): `observation_matrix(..., buffer=buf)` against the Pinocchio loop into"
            " a reused W; same 60-column comparison",
        )
    )

    r = rows[-2]  # the fresh-W row: the like-for-like comparison
    r["target"] = {
        "goal": "ratio >= 4",
        "met": r["ratio"] >= 4,
        "why": f"{r['ratio']:.2f}x of 4x: the generated kernel builds all 84 columns "
        "(Pinocchio's 60) into a fresh 6N x 84 array, its first-touch page faults included "
        "(into a reused buffer: the next row)",
    }

    # ---- M(q), C^T qd, g(q) batch against Pinocchio per sample
    robot.mass_matrix(q[:100], pi)

    def pin_crba() -> np.ndarray:
        Mp = np.empty((N, robot.n, robot.n))
        for k in range(N):
            Mp[k] = pin.crba(model, data, q[k])
        return Mp

    t_ours, t_pin, M, Mp = pair_time(lambda: robot.mass_matrix(q, pi), pin_crba)
    err = _check("M", np.triu(M), np.triu(Mp))
    rows.append(
        _row(
            "M(q), generated batch",
            t_ours,
            t_pin,
            N,
            "us/sample",
            f"baseline: crba per sample (upper triangle; ours fills the full symmetric "
            f"matrix), max rel. diff {err:.1e}",
        )
        | {
            "target": {
                "goal": "ratio >= 2",
                "met": t_pin / t_ours >= 2,
                "why": f"{t_pin / t_ours:.2f}x of 2x: CRBA is O(n^2) per sample in C++; "
                "the generated M is a few hundred NumPy array operations over all "
                "samples, each through a temporary of N values",
            }
        }
    )

    def pin_ctqd() -> np.ndarray:
        CTp = np.empty((N, robot.n))
        for k in range(N):
            CTp[k] = pin.computeCoriolisMatrix(model, data, q[k], qd[k]).T @ qd[k]
        return CTp

    t_ours, t_pin, CT, CTp = pair_time(lambda: robot.coriolis_transpose(q, qd, pi), pin_ctqd)
    err = _check("C^T qd", CT, CTp)
    rows.append(
        _row(
            "C(q, qd)^T qd, generated batch",
            t_ours,
            t_pin,
            N,
            "us/sample",
            f"baseline: computeCoriolisMatrix then C^T qd per sample, max rel. diff {err:.1e}",
        )
    )

    def pin_gravity() -> np.ndarray:
        gp = np.empty((N, robot.n))
        for k in range(N):
            gp[k] = pin.computeGeneralizedGravity(model, data, q[k])
        return gp

    t_ours, t_pin, g, gp = pair_time(lambda: robot.gravity(q, pi), pin_gravity)
    err = _check("g", g, gp)
    rows.append(
        _row(
            "g(q), generated batch",
            t_ours,
            t_pin,
            N,
            "us/sample",
            f"baseline: computeGeneralizedGravity per sample, max rel. diff {err:.1e}",
        )
    )

    # ---- scalar (streaming) path: one call per sample
    S = min(n_scalar, N)
    P = robot.params_tuple(pi)
    qs = q[:S].tolist()
    qds = qd[:S].tolist()
    qa, qda = q[:S], qd[:S]
    sc = robot.scalar
    cases = [
        (
            "M(q), scalar path per call",
            lambda k: sc.mass_matrix(qs[k], P),
            lambda k: pin.crba(model, data, qa[k]),
            "robot.scalar.mass_matrix vs crba",
        ),
        (
            "C(q, qd)^T qd, scalar path per call",
            lambda k: sc.coriolis_transpose(qs[k], qds[k], P),
            lambda k: pin.computeCoriolisMatrix(model, data, qa[k], qda[k]).T @ qda[k],
            "robot.scalar.coriolis_transpose vs computeCoriolisMatrix then C^T qd",
        ),
        (
            "g(q), scalar path per call",
            lambda k: sc.gravity(qs[k], P),
            lambda k: pin.computeGeneralizedGravity(model, data, qa[k]),
            "robot.scalar.gravity vs computeGeneralizedGravity",
        ),
    ]
    for name, ours, theirs, note in cases:
        _check(name, np.array([ours(k) for k in range(5)]), np.array([theirs(k) for k in range(5)]))
        t_ours, t_pin, _, _ = pair_time(
            lambda ours=ours: [ours(k) for k in range(S)],
            lambda theirs=theirs: [theirs(k) for k in range(S)],
        )
        rows.append(
            _row(name, t_ours, t_pin, S, "us/call", f"{note}; plain floats, tuple parameters")
        )
    rows.append(
        {
            "name": "machine load during the model rounds",
            "value": os.getloadavg()[0],
            "unit": "(1-min load average)",
            "note": f"{load_note()}; medians of {REPEATS} interleaved rounds per row",
        }
    )
    return rows


if __name__ == "__main__":  # pragma: no cover
    for r in run():
        pin = f"pin {r['baseline']:8.3f}  ratio {r['ratio']:.2f}" if "baseline" in r else ""
        print(f"{r['name']:45s} {r['value']:8.3f} {r['unit']:10s} {pin}")
