"""Model stage: generated NumPy kernels against Pinocchio called sample by sample.

All batch timings use the same random samples (30,000 by default). Ours and
Pinocchio's are timed in interleaved repetitions (one of each per round, so both see
the same load of the shared machine); value and baseline are the medians over the
rounds. ``ratio`` is Pinocchio's median divided by ours: above 1 means the generated
code is faster; the targets are >= 4 for the regressor and >= 2 for M(q). The fused
observer kernel (M, C^T qd, g in one pass, ``robot.observer_terms``) is timed against
both the separate generated kernels and Pinocchio in the same rounds (targets >= 2.5
and >= 5 batch, >= 1 per call on the scalar path). Every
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


def _fused_rows(robot, model, data, q: np.ndarray, qd: np.ndarray, pi: np.ndarray) -> list[dict]:
    """Batch: ``robot.observer_terms`` (one generated pass over recursions of the links)
    against the separate generated M, C^T qd, g kernels and Pinocchio's loop, in the
    same interleaved rounds."""
    import pinocchio as pin

    N = q.shape[0]
    K = robot.observer_constants(pi)
    robot.observer_terms(q[:100], qd[:100], constants=K)  # warm up

    def separate() -> tuple[np.ndarray, ...]:
        return robot.mass_matrix(q, pi), robot.coriolis_transpose(q, qd, pi), robot.gravity(q, pi)

    def pin_three() -> tuple[np.ndarray, ...]:
        Mp = np.empty((N, robot.n, robot.n))
        CTp, gp = np.empty((N, robot.n)), np.empty((N, robot.n))
        for k in range(N):
            Mp[k] = pin.crba(model, data, q[k])
            CTp[k] = pin.computeCoriolisMatrix(model, data, q[k], qd[k]).T @ qd[k]
            gp[k] = pin.computeGeneralizedGravity(model, data, q[k])
        return Mp, CTp, gp

    times, last, _ = interleaved(
        {"fused": lambda: robot.observer_terms(q, qd, constants=K), "separate": separate,
         "pin": pin_three},
        REPEATS,
    )  # fmt: skip
    t = last["fused"]
    M, CT, g = last["separate"]
    Mp, CTp, gp = last["pin"]
    err_pin = max(
        _check("fused M", np.triu(t.M), np.triu(Mp), 1e-12),
        _check("fused C^T qd", t.ct, CTp, 1e-12),
        _check("fused g", t.g, gp, 1e-12),
    )
    err_sep = max(_rel_err(t.M, M), _rel_err(t.ct, CT), _rel_err(t.g, g))
    fused_s, sep_s, pin_s = (median(times[k]) for k in ("fused", "separate", "pin"))
    what = (
        "robot.observer_terms: M (full), p, C^T qd, g and friction from one generated kernel "
        f"over recursions of the links ({robot.gen.observer_terms.nbuf} work rows, chunks of "
        "OBSERVER_CHUNK samples)"
    )
    vs_sep = _row(
        "M, C^T qd, g: fused observer kernel vs the separate generated ones, batch",
        fused_s,
        sep_s,
        N,
        "us/sample",
        f"{what}; baseline: mass_matrix + coriolis_transpose + gravity (the expanded "
        f"kernels), same rounds; max rel. diff {err_sep:.1e}",
    )
    vs_sep["target"] = {
        "goal": "ratio >= 2.5",
        "met": vs_sep["ratio"] >= 2.5,
        "why": f"{vs_sep['ratio']:.2f}x of 2.5x: the fused kernel's operation count is what "
        "is left (one NumPy call per operation)",
    }
    vs_pin = _row(
        "M, C^T qd, g: fused observer kernel vs Pinocchio, batch",
        fused_s,
        pin_s,
        N,
        "us/sample",
        f"{what}; baseline: crba + computeCoriolisMatrix (C^T qd) + "
        f"computeGeneralizedGravity per sample in a Python loop; max rel. diff {err_pin:.1e}",
    )
    vs_pin["target"] = {
        "goal": "ratio >= 5",
        "met": vs_pin["ratio"] >= 5,
        "why": f"{vs_pin['ratio']:.2f}x of 5x",
    }
    return [vs_sep, vs_pin]


def _fused_scalar_rows(
    robot, model, data, q: np.ndarray, qd: np.ndarray, pi: np.ndarray
) -> list[dict]:
    """Scalar: one ``observer_terms_1`` call per sample (M, p, C^T qd, g, F) against
    Pinocchio's three calls and the three separate generated scalar kernels."""
    import pinocchio as pin

    S = q.shape[0]
    K = robot.observer_constants(pi)
    P = robot.params_tuple(pi)
    qs, qds, sgs = q.tolist(), qd.tolist(), np.sign(qd).tolist()
    gen = robot.gen

    def fused() -> None:
        for k in range(S):
            gen.observer_terms_1(qs[k], qds[k], sgs[k], K)

    def separate() -> None:
        for k in range(S):
            gen.mass_matrix_1(qs[k], P)
            gen.coriolis_transpose_1(qs[k], qds[k], P)
            gen.gravity_1(qs[k], P)

    def pin_three() -> None:
        for k in range(S):
            pin.crba(model, data, q[k])
            pin.computeCoriolisMatrix(model, data, q[k], qd[k]).T @ qd[k]
            pin.computeGeneralizedGravity(model, data, q[k])

    one = np.array(gen.observer_terms_1(qs[0], qds[0], sgs[0], K))
    n = robot.n
    _check("fused scalar M", np.triu(one[: n * n].reshape(n, n)),
           np.triu(pin.crba(model, data, q[0])), 1e-12)  # fmt: skip
    _check("fused scalar g", one[n * n + 2 * n : n * n + 3 * n],
           pin.computeGeneralizedGravity(model, data, q[0]), 1e-12)  # fmt: skip
    times, _, _ = interleaved({"fused": fused, "separate": separate, "pin": pin_three}, REPEATS)
    fused_s, sep_s, pin_s = (median(times[k]) for k in ("fused", "separate", "pin"))
    note = "results not kept on either side (plain floats, the parameters' constants K once)"
    vs_pin = _row(
        "M, C^T qd, g: fused observer kernel vs Pinocchio, scalar path per call",
        fused_s,
        pin_s,
        S,
        "us/call",
        f"observer_terms_1 (M, p, C^T qd, g, friction in one call) vs crba + "
        f"computeCoriolisMatrix (C^T qd) + computeGeneralizedGravity; {note}",
    )
    vs_pin["target"] = {
        "goal": "ratio >= 1",
        "met": vs_pin["ratio"] >= 1,
        "why": f"{vs_pin['ratio']:.2f}x of 1x: the scalar kernel is Python float arithmetic, "
        "several hundred operations of some ns each, against three C++ calls of about "
        "a microsecond",
    }
    vs_sep = _row(
        "M, C^T qd, g: fused observer kernel vs the separate generated ones, scalar per call",
        fused_s,
        sep_s,
        S,
        "us/call",
        f"observer_terms_1 vs mass_matrix_1 + coriolis_transpose_1 + gravity_1; {note}",
    )
    floor = _scalar_floor_row(gen.observer_terms_1, pin_s, S)
    return [vs_pin, vs_sep, floor]


def _kernel_ops(fn: Callable[..., object]) -> tuple[int, int]:
    """Binary operations and calls (sin, cos ...) in a generated kernel's source."""
    import ast
    import inspect
    import textwrap

    tree = ast.parse(textwrap.dedent(inspect.getsource(fn)))
    binops = sum(isinstance(x, ast.BinOp) for x in ast.walk(tree))
    calls = sum(isinstance(x, ast.Call) for x in ast.walk(tree))
    return binops, calls


def _scalar_floor_row(kernel: Callable[..., object], pin_s: float, S: int) -> dict:
    """The floor of the scalar path in this run: a function of as many multiplications
    and additions of local floats as the fused kernel has binary operations, and as
    many ``math.sin`` calls as it has calls, timed per call as the kernel is."""
    import math
    import time as _time

    binops, calls = _kernel_ops(kernel)
    lines = ["def bare(a, b):"]
    for k in range(binops):  # independent operations of two local floats each
        lines.append(f"    x{k % 16} = a {'*' if k % 2 else '+'} b")
    for k in range(calls):
        lines.append(f"    s{k} = sin(a)")
    lines.append("    return a")
    ns: dict[str, object] = {"sin": math.sin}
    exec(compile("\n".join(lines), "<floor>", "exec"), ns)  # noqa: S102 - our own source
    bare = ns["bare"]
    assert callable(bare)
    out = []
    for _ in range(7):
        t0 = _time.perf_counter()
        for _ in range(S):
            bare(1.25, 0.75)
        out.append(_time.perf_counter() - t0)
    floor_s = median(out)  # for S calls, as the kernel's and Pinocchio's times
    row = _row(
        "scalar path floor: the fused kernel's operation count in bare Python floats",
        floor_s,
        pin_s,
        S,
        "us/call",
        f"{binops} multiplications/additions of two local floats (each stored in one of "
        f"16 locals) and {calls} "
        "math.sin calls in one generated function, no output (the fused kernel has that many "
        "binary operations and calls); against the same three Pinocchio calls; below 1x "
        "the scalar target cannot be met by Python float arithmetic of this operation "
        "count, only by a compiled kernel",
    )
    return row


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

    # ---- the observers' fused kernel: M, C^T qd and g (with p and F) in one pass
    rows += _fused_rows(robot, model, data, q, qd, pi)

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
    rows += _fused_scalar_rows(robot, model, data, q[:S], qd[:S], pi)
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
