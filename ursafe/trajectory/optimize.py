"""Excitation-trajectory optimisation: minimise cond(W_b) (or -log det) under joint limits.

The paper's authors ran MATLAB's ``patternsearch`` for up to 10 hours. Here:

* **Variables**: the Fourier coefficients ``x = [a_i, b_i]`` per joint (12 N). The
  quintic is solved from them, so every trajectory meets its boundary conditions.
* **Constraints are linear** in ``x`` (q, qd, qdd are, see :func:`fourier.basis`):
  position, velocity and acceleration limits on a 0.1 s grid, shrunk by a small
  margin, with their exact (constant) Jacobian.
* **Objective**: ``log cond(W_b)`` (raw cond has gradients ~1e6 and stalls SLSQP) or
  ``-log det(W_bᵀW_b / rows)``, with ``W_b`` stacked from the base regressor on a
  midpoint time grid (Eq. 5).
* **Gradient**: chain rule through (q, qd, qdd). The regressor's derivatives with
  respect to the 18 joint variables are taken by finite differences *per sample*
  (31 batched regressor evaluations instead of 12 N + 1 whole trajectories):
  central in q, a one-sided 3-point rule in qd that steps away from zero (exact for
  the quadratic velocity terms and never flips sign(qd)), forward in qdd (exact: Y
  is linear in qdd). Eigenvalue derivatives ``dλ = vᵀ dM v`` of ``M = WᵀW`` give the
  gradient of log cond.
* **SLSQP** from seeded random feasible starts (restarts); the best is kept.
* **Verification**: the result is checked on a 0.01 s grid with polished maxima;
  violating instants are added to the constraint grid and SLSQP is re-run; if a
  violation is still left, the coefficients are scaled down exactly onto the limits
  (q - q0, qd, qdd all scale linearly with x).

The optimiser is written against any base regressor ``regressor(q, qd, qdd) -> (n, 6, p)``
(``robot.base().regressor`` in ursafe).
"""

from __future__ import annotations

import datetime as _dt
import math
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from scipy import optimize as sopt

from ursafe.errors import InputError, SolverError
from ursafe.trajectory._blas import single_threaded_blas
from ursafe.trajectory.fourier import N_JOINTS, Trajectory, basis, midpoint_grid, time_grid
from ursafe.trajectory.limits import CHECK_DT, LimitReport, Limits, check_trajectory

#: A base regressor: (q, qd, qdd) each (n, 6) -> (n, 6, p).
Regressor = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]
Progress = Callable[[str], None]

#: Default spacing of the grid on which cond(W_b) is evaluated [s].
COND_DT = 0.1
OBJECTIVES = ("cond", "logdet")
_CHUNK = 16384
_H_Q = 1e-5
_H_QD = 1e-4
_H_QDD = 1.0


# --------------------------------------------------------------- W and cond
def _regress(regressor: Regressor, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
    n = q.shape[0]
    if n <= _CHUNK:
        return np.asarray(regressor(q, qd, qdd))
    parts = [regressor(q[i : i + _CHUNK], qd[i : i + _CHUNK], qdd[i : i + _CHUNK])
             for i in range(0, n, _CHUNK)]  # fmt: skip
    return np.concatenate(parts, axis=0)


def observation_matrix(regressor: Regressor, traj: Trajectory, t: np.ndarray) -> np.ndarray:
    """``W_b`` of Eq. (5): the base regressor at times ``t`` stacked (6 n, p), rows by sample."""
    q, qd, qdd = traj.evaluate(t)
    y = _regress(regressor, q, qd, qdd)
    return y.reshape(-1, y.shape[-1])


def condition_number(
    regressor: Regressor, traj: Trajectory, dt: float = COND_DT, t: np.ndarray | None = None
) -> float:
    """cond(W_b) of ``traj`` on the midpoint grid of spacing ``dt`` (or on times ``t``)."""
    tt = midpoint_grid(traj.period, dt) if t is None else np.asarray(t, dtype=float)
    return float(np.linalg.cond(observation_matrix(regressor, traj, tt)))


# ------------------------------------------------------------------ settings
@dataclass
class OptimizeSettings:
    """Options of :func:`optimize_trajectory` (the ``[trajectory]`` config section)."""

    harmonics: int = 12
    period: float = 30.0
    objective: str = "cond"
    seed: int = 0
    restarts: int = 8
    grid_dt: float = COND_DT  # objective grid (midpoints)
    constraint_dt: float = 0.1  # grid of the linear constraints
    check_dt: float = CHECK_DT  # verification grid
    margin: float = 0.005  # constraints use limits shrunk by this fraction
    init_fill: float = 0.6  # random starts use this fraction of the limits
    maxiter: int = 300
    ftol: float = 1e-7
    max_refine: int = 3  # re-solves with violating fine-grid instants added
    max_rounds: int = 10  # SLSQP restarts from its own result (see below)
    round_tol: float = 2e-3  # stop the rounds when log cond gains less than this
    workers: int = 1  # starts run in parallel (0: every usable core); see _run_starts
    prune: bool = True  # stop a start that cannot beat the best of the earlier ones
    time_budget: float | None = None  # s of wall time; then no new start, the others stop

    def validate(self) -> None:
        if not isinstance(self.harmonics, int | np.integer) or self.harmonics < 1:
            raise InputError(f"harmonics must be a positive integer, got {self.harmonics!r}")
        if not (math.isfinite(self.period) and self.period > 0):
            raise InputError(f"period must be positive, got {self.period!r}")
        if self.objective not in OBJECTIVES:
            raise InputError(f"objective must be one of {OBJECTIVES}, got {self.objective!r}")
        if self.restarts < 1:
            raise InputError(f"restarts must be >= 1, got {self.restarts!r}")
        for name in ("grid_dt", "constraint_dt", "check_dt"):
            v = getattr(self, name)
            if not (v > 0 and v < self.period):
                raise InputError(f"{name} must be in (0, period), got {v!r}")
        if not 0 <= self.margin < 0.5:
            raise InputError(f"margin must be in [0, 0.5), got {self.margin!r}")
        if not 0 < self.init_fill <= 1:
            raise InputError(f"init_fill must be in (0, 1], got {self.init_fill!r}")
        if not isinstance(self.workers, int | np.integer) or self.workers < 0:
            raise InputError(f"workers must be an integer >= 0, got {self.workers!r}")
        if self.time_budget is not None and not (
            math.isfinite(self.time_budget) and self.time_budget > 0
        ):
            raise InputError(f"time_budget must be > 0 s, got {self.time_budget!r}")

    @classmethod
    def from_config(cls, section: dict[str, Any], **overrides: Any) -> OptimizeSettings:
        known = {f for f in cls.__dataclass_fields__}
        kw = {k: section[k] for k in known if k in section}
        kw.update({k: v for k, v in overrides.items() if v is not None})
        s = cls(**kw)
        s.harmonics = int(s.harmonics)
        s.period = float(s.period)
        s.workers = int(s.workers)
        s.prune = bool(s.prune)
        # 0 in the config file (TOML has no null): no budget
        s.time_budget = float(s.time_budget) if s.time_budget else None
        s.validate()
        return s


# ----------------------------------------------------------------- objective
#: one evaluation of the objective: (value, regressor, eigenvalues, eigenvectors of
#: W^T W, the states (q, qd, qdd), cond)
_Evaluation = tuple[
    float, np.ndarray, np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray, np.ndarray], float
]


class _Objective:
    """log cond(W_b) or -log det(W_bᵀW_b/rows) of x, with its gradient; caches the last x."""

    def __init__(self, regressor: Regressor, q0: np.ndarray, harmonics: int, period: float,
                 t: np.ndarray, kind: str) -> None:  # fmt: skip
        self.regressor = regressor
        self.q0 = np.asarray(q0, dtype=float)
        self.n2 = 2 * harmonics
        self.h = [basis(t, harmonics, period, m) for m in range(3)]  # (n, 2N) each
        self.nt = t.size
        self.kind = kind
        self._x: np.ndarray | None = None
        self._val: _Evaluation | None = None
        self._gx: np.ndarray | None = None
        self.n_eval = 0
        self.n_grad = 0

    def _states(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        xm = x.reshape(N_JOINTS, self.n2)
        return (self.q0 + self.h[0] @ xm.T, self.h[1] @ xm.T, self.h[2] @ xm.T)

    def _evaluate(self, x: np.ndarray) -> _Evaluation:
        if self._x is not None and np.array_equal(x, self._x):
            return self._val  # type: ignore[return-value]
        q, qd, qdd = self._states(x)
        y = _regress(self.regressor, q, qd, qdd)
        w = y.reshape(-1, y.shape[-1])
        m = w.T @ w
        lam, vec = np.linalg.eigh(m)
        lmax = lam[-1]
        lmin = max(lam[0], lmax * 1e-30, 1e-300)
        if self.kind == "cond":
            f = 0.5 * (math.log(lmax) - math.log(lmin))
        else:
            lam_c = np.maximum(lam, lmax * 1e-30) / w.shape[0]
            f = -float(np.sum(np.log(lam_c)))
        self.n_eval += 1
        self._x = x.copy()
        self._val = (f, y, lam, vec, (q, qd, qdd), math.sqrt(lmax / lmin))
        self._gx = None
        return self._val

    def value(self, x: np.ndarray) -> float:
        return self._evaluate(x)[0]

    def cond(self, x: np.ndarray) -> float:
        return self._evaluate(x)[5]

    def grad(self, x: np.ndarray) -> np.ndarray:
        f, y, lam, vec, (q, qd, qdd), _ = self._evaluate(x)
        if self._gx is not None:
            return self._gx
        n = self.nt
        # 31 perturbed copies of every sample: base, q±h (12), qd+σh, qd+2σh (12), qdd+h (6).
        sig = np.where(qd >= 0, 1.0, -1.0)
        qs, qds, qdds = [q], [qd], [qdd]
        eye = np.eye(N_JOINTS)
        for i in range(N_JOINTS):
            for s in (1.0, -1.0):
                qs.append(q + s * _H_Q * eye[i])
                qds.append(qd)
                qdds.append(qdd)
        for i in range(N_JOINTS):
            for s in (1.0, 2.0):
                qs.append(q)
                qds.append(qd + s * _H_QD * sig[:, i : i + 1] * eye[i])
                qdds.append(qdd)
        for i in range(N_JOINTS):
            qs.append(q)
            qds.append(qd)
            qdds.append(qdd + _H_QDD * eye[i])
        yp = _regress(self.regressor, np.vstack(qs[1:]), np.vstack(qds[1:]), np.vstack(qdds[1:]))
        k = len(qs) - 1
        if self.kind == "cond":
            v2 = vec[:, [0, -1]]  # (p, 2)
            lmin = max(lam[0], lam[-1] * 1e-30, 1e-300)
            u = y @ v2  # (n, 6, 2)
            c = np.einsum("knrv,nrv->knv", (yp @ v2).reshape(k, n, N_JOINTS, 2), u)
            c0 = np.einsum("nrv,nrv->nv", u, u)
            wgt = np.array([-0.5 / lmin, 0.5 / lam[-1]]) * 2.0  # dλ = 2 uᵀ dY v
            c = c @ wgt  # (k, n)
            c0 = c0 @ wgt
        else:
            lam_c = np.maximum(lam, lam[-1] * 1e-30)
            minv = (vec / lam_c) @ vec.T
            z = y @ minv  # (n, 6, p)
            c = -2.0 * np.einsum("knrp,nrp->kn", yp.reshape(k, n, N_JOINTS, -1), z)
            c0 = -2.0 * np.einsum("nrp,nrp->n", y, z)
        g = np.empty((3, n, N_JOINTS))
        for i in range(N_JOINTS):
            g[0, :, i] = (c[2 * i] - c[2 * i + 1]) / (2 * _H_Q)
            j = 12 + 2 * i
            g[1, :, i] = (-3.0 * c0 + 4.0 * c[j] - c[j + 1]) / (2 * _H_QD) * sig[:, i]
            g[2, :, i] = (c[24 + i] - c0) / _H_QDD
        gx = g[0].T @ self.h[0] + g[1].T @ self.h[1] + g[2].T @ self.h[2]  # (6, 2N)
        self.n_grad += 1
        self._gx = gx.reshape(-1)
        return self._gx


# --------------------------------------------------------------- constraints
class _Constraints:
    """Linear inequality constraints ``G x <= c`` on a set of times (block diagonal)."""

    def __init__(self, q0: np.ndarray, limits: Limits, harmonics: int, period: float,
                 t: np.ndarray) -> None:  # fmt: skip
        self.q0, self.limits, self.n, self.period = q0, limits, harmonics, period
        self.set_times(t)

    def set_times(self, t: np.ndarray) -> None:
        self.t = np.unique(np.asarray(t, dtype=float))
        h = [basis(self.t, self.n, self.period, m) for m in range(3)]
        blk = np.vstack([h[0], -h[0], h[1], -h[1], h[2], -h[2]])  # (6 nc, 2N)
        nc, n2 = self.t.size, 2 * self.n
        lim = self.limits
        g = np.zeros((N_JOINTS, 6 * nc, N_JOINTS, n2))
        c = np.empty((N_JOINTS, 6 * nc))
        for i in range(N_JOINTS):
            g[i, :, i, :] = blk
            c[i] = np.repeat(
                [lim.q_max[i] - self.q0[i], self.q0[i] - lim.q_min[i],
                 lim.qd_max[i], lim.qd_max[i], lim.qdd_max[i], lim.qdd_max[i]], nc,
            )  # fmt: skip
        self.g = g.reshape(N_JOINTS * 6 * nc, N_JOINTS * n2)
        self.c = c.reshape(-1)

    def scipy(self) -> dict[str, Any]:
        g, c = self.g, self.c
        return {"type": "ineq", "fun": lambda x: c - g @ x, "jac": lambda x: -g}

    def fill_ratio(self, x: np.ndarray) -> float:
        """max over constraints of (G x)/c: the factor by which x must shrink to be feasible."""
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.where(self.c > 0, (self.g @ x) / self.c, np.where(self.g @ x > 0, np.inf, 0))
        return float(np.max(r))


def _exact_scale(report: LimitReport, q0: np.ndarray) -> float:
    """Largest factor s <= 1 with the scaled trajectory q0 + s (q - q0) inside the limits."""
    lim = report.limits
    r = [np.max(report.qd_ratio), np.max(report.qdd_ratio)]
    with np.errstate(divide="ignore", invalid="ignore"):
        up = np.where(report.q_hi > q0, (report.q_hi - q0) / (lim.q_max - q0), 0.0)
        lo = np.where(report.q_lo < q0, (q0 - report.q_lo) / (q0 - lim.q_min), 0.0)
    r += [
        float(np.max(np.nan_to_num(up, nan=np.inf))),
        float(np.max(np.nan_to_num(lo, nan=np.inf))),
    ]
    worst = max(r)
    return 1.0 if worst <= 1.0 else 1.0 / worst


def _random_start(rng: np.random.Generator, harmonics: int, cons: _Constraints,
                  fill: float) -> np.ndarray:  # fmt: skip
    k = np.arange(1, harmonics + 1)
    x = rng.standard_normal((N_JOINTS, 2, harmonics)) / np.sqrt(k)
    x = x.reshape(-1)
    ratio = cons.fill_ratio(x)
    return x * (fill / ratio)


# ------------------------------------------------------------------ results
@dataclass
class StartResult:
    start: int
    cond: float
    objective: float
    iterations: int
    message: str
    wall_time_s: float
    scaled_by: float
    #: "done", "stopped: cannot beat the best" or "stopped: time budget"
    status: str = "done"


@dataclass
class OptimizeResult:
    trajectory: Trajectory
    cond: float
    objective_value: float
    report: LimitReport
    wall_time_s: float
    starts: list[StartResult] = field(default_factory=list)


def _now_iso() -> str:
    return _dt.datetime.now(_dt.UTC).replace(microsecond=0).isoformat()


@single_threaded_blas()  # small matrices: one BLAS thread is faster and deterministic
def optimize_trajectory(
    regressor: Regressor,
    limits: Limits,
    q0: Any,
    settings: OptimizeSettings | None = None,
    progress: Progress | None = None,
    base_info: dict[str, Any] | None = None,
) -> OptimizeResult:
    """Find Fourier coefficients minimising cond(W_b) (or -log det) within ``limits``.

    ``regressor(q, qd, qdd) -> (n, 6, p)`` is the base regressor (rigid + rotor base
    columns and the friction columns). Returns the best of ``settings.restarts``
    seeded starts; its limits hold on the ``check_dt`` grid with polished maxima.
    ``base_info`` (e.g. the base-column choice) is recorded in the provenance.
    """
    s = settings or OptimizeSettings()
    s.validate()
    q0 = np.asarray(q0, dtype=float).reshape(-1)
    limits.validate(q0=q0, where="trajectory limits")
    say = progress or (lambda _msg: None)
    t_start = time.perf_counter()
    n = int(s.harmonics)
    obj = _Objective(regressor, q0, n, s.period, midpoint_grid(s.period, s.grid_dt), s.objective)
    tight = limits.scaled(1.0 - s.margin, q0)
    base_t = time_grid(s.period, s.constraint_dt)[1:-1]  # the ends hold by construction
    rng = np.random.default_rng(s.seed)
    best: tuple[float, np.ndarray, float] | None = None  # (objective, x, cond)
    starts: list[StartResult] = []
    say(
        f"optimise N={n} T={s.period:g} s objective={s.objective} seed={s.seed} "
        f"restarts={s.restarts}: {12 * n} variables, constraints on {base_t.size} instants"
    )
    total = s.restarts
    # every start from the same seeded sequence, whatever the number of workers
    xs = []
    for _ in range(total):
        cons = _Constraints(q0, tight, n, s.period, base_t)
        xs.append(_random_start(rng, n, cons, s.init_fill))
    workers = resolve_workers(s.workers, total)
    deadline = None if s.time_budget is None else t_start + s.time_budget
    ctx = _StartContext(obj, q0, tight, limits, n, s, base_t, say, total, deadline)
    outs = _run_starts(ctx, xs, workers)
    skipped = total - len(outs)
    if skipped:
        say(f"time budget of {s.time_budget:g} s reached: {skipped} start(s) not run")
    for out in outs:
        starts.append(out.result)
        if best is None or out.f < best[0]:
            best = (out.f, out.x, out.c)
    assert best is not None
    f_best, x_best, c_best = best
    traj = Trajectory.from_vector(x_best, q0, s.period)
    rep = check_trajectory(traj, limits, s.check_dt)
    if not rep.within_limits:  # pragma: no cover - the exact scaling prevents this
        raise SolverError(
            "optimised trajectory violates its limits: " + "; ".join(rep.violations())
        )
    wall = time.perf_counter() - t_start
    from ursafe import __version__

    meta = {
        "limits": limits,
        "objective": s.objective,
        "cond": c_best,
        "cond_grid_dt": s.grid_dt,
        "check": rep.to_dict(),
        "seed": s.seed,
        "provenance": {
            "tool": "ursafe",
            "version": __version__,
            "created": _now_iso(),
            "wall_time_s": round(wall, 3),
            "method": "SLSQP on log cond, linear limit constraints, seeded random starts",
            "objective_value": f_best,
            "settings": asdict(s),
            "starts": [asdict(x) for x in starts],
            "workers": workers,
            "starts_not_run": skipped,
            "base_model": base_info or {},
        },
    }
    say(f"best cond {c_best:.3f} ({wall:.1f} s); within limits on a {s.check_dt:g} s grid")
    return OptimizeResult(traj.with_meta(**meta), c_best, f_best, rep, wall, starts)


# ------------------------------------------------------------- the starts
def resolve_workers(workers: int, restarts: int) -> int:
    """The number of parallel starts: ``workers`` (0: every usable core), at most ``restarts``."""
    if workers == 0:
        try:
            workers = len(os.sched_getaffinity(0))
        except AttributeError:  # pragma: no cover - not Linux
            workers = os.cpu_count() or 1
    return max(1, min(int(workers), int(restarts)))


class _Budget(Exception):
    """The time budget ran out inside an SLSQP run."""


@dataclass
class _StartContext:
    obj: _Objective
    q0: np.ndarray
    tight: Limits
    limits: Limits
    n: int
    s: OptimizeSettings
    base_t: np.ndarray
    say: Progress
    total: int
    deadline: float | None


@dataclass
class _StartOut:
    result: StartResult
    x: np.ndarray
    f: float
    c: float


def _run_start(ctx: _StartContext, r: int, x: np.ndarray, best_f: float) -> _StartOut:
    """One seeded start: SLSQP rounds, refinement, the exact scaling onto the limits.

    ``best_f`` is the best objective of the earlier starts this one is compared with
    (``inf``: none). With ``settings.prune``, after each SLSQP round the start stops when
    even its last round's gain repeated for every remaining round would not reach it.
    """
    obj, s, q0, limits, tight, say, total = (
        ctx.obj, ctx.s, ctx.q0, ctx.limits, ctx.tight, ctx.say, ctx.total,
    )  # fmt: skip
    t0 = time.perf_counter()
    cons = _Constraints(q0, tight, ctx.n, s.period, ctx.base_t)
    state: dict[str, Any] = {"it": 0, "last": time.perf_counter(), "x": x.copy()}

    def callback(xk: np.ndarray) -> None:
        state["it"] += 1
        state["x"] = np.array(xk, dtype=float)
        now = time.perf_counter()
        if ctx.deadline is not None and now > ctx.deadline:
            raise _Budget
        if now - state["last"] >= 2.0:
            state["last"] = now
            say(f"  start {r + 1}/{total} iter {state['it']}: cond {obj.cond(xk):.2f} "
                f"({now - t0:.0f} s)")  # fmt: skip

    iters, msg, refines, status = 0, "", 0, "done"
    f_prev = obj.value(x)
    # SLSQP declares convergence early on this problem (a short line-search step
    # below ftol); restarting it from its own result (fresh BFGS) keeps improving,
    # so run rounds until one gains less than round_tol in log cond.
    for _round in range(s.max_rounds):
        it0 = state["it"]
        try:
            res = sopt.minimize(
                obj.value,
                x,
                jac=obj.grad,
                method="SLSQP",
                constraints=[cons.scipy()],
                callback=callback,
                options={"maxiter": s.maxiter, "ftol": s.ftol},
            )
        except _Budget:
            if np.all(np.isfinite(state["x"])):
                x = state["x"]
            iters += state["it"] - it0
            status = msg = "stopped: time budget"
            break
        if np.all(np.isfinite(res.x)):
            x = res.x
        iters += int(res.nit)
        msg = str(res.message)
        traj = Trajectory.from_vector(x, q0, s.period)
        # Small excess over the true limits (grid effects): scaled away below.
        # A larger one (SLSQP stopped early, coarse grid): add the violating
        # fine-grid instants to the constraints and continue from here.
        scale = _exact_scale(check_trajectory(traj, limits, s.check_dt), q0)
        if scale < 1.0 - s.margin and refines < s.max_refine:
            tf = time_grid(s.period, s.check_dt)
            qf, qdf, qddf = traj.evaluate(tf)
            bad = (
                (qf > tight.q_max) | (qf < tight.q_min)
                | (np.abs(qdf) > tight.qd_max * (1 + 1e-9))
                | (np.abs(qddf) > tight.qdd_max * (1 + 1e-9))
            ).any(axis=1)  # fmt: skip
            new_t = tf[bad]
            say(
                f"  start {r + 1}: over the limits by {100 * (1 / scale - 1):.2f} %; adding "
                f"{new_t.size} fine-grid instants to the constraints"
            )
            cons.set_times(np.concatenate([cons.t, new_t]))
            refines += 1
            continue
        f_now = obj.value(x)
        gain = f_prev - f_now
        if gain < s.round_tol:
            break
        remaining = s.max_rounds - _round - 1
        if s.prune and remaining > 0 and f_now - gain * remaining > best_f:
            status = "stopped: cannot beat the best"
            say(f"  start {r + 1}: stopped, log cond {f_now:.4f} cannot reach the best "
                f"{best_f:.4f} in {remaining} more round(s)")  # fmt: skip
            break
        f_prev = f_now
    traj = Trajectory.from_vector(x, q0, s.period)
    rep = check_trajectory(traj, limits, s.check_dt)
    scale = _exact_scale(rep, q0)
    if scale < 1.0:
        x = x * (scale * (1 - 1e-9))
        say(f"  start {r + 1}: scaled by {scale:.6f} onto the limits (fine-grid check)")
    c = obj.cond(x)
    f = obj.value(x)
    wall = time.perf_counter() - t0
    say(f"  start {r + 1}/{total}: cond {c:.3f} after {iters} iterations, {wall:.1f} s"
        f" ({msg})")  # fmt: skip
    return _StartOut(StartResult(r + 1, c, f, iters, msg, wall, scale, status), x.copy(), f, c)


#: the context of the worker processes (inherited through fork, not pickled)
_WORKER_CTX: _StartContext | None = None


def _worker_task(r: int, x: np.ndarray, best_f: float) -> _StartOut:
    assert _WORKER_CTX is not None
    with single_threaded_blas():
        return _run_start(_WORKER_CTX, r, x, best_f)


def _run_starts(ctx: _StartContext, xs: list[np.ndarray], workers: int) -> list[_StartOut]:
    """Run the starts, ``workers`` at a time; deterministic for a seed and ``workers``.

    Start ``r`` is compared (pruning) with the best of starts ``0 .. r - workers`` and
    begins only when those have finished, so what it sees does not depend on timing.
    With ``workers > 1`` the starts run in forked processes (the objective and the
    regressor are inherited, not pickled). Starts not begun before the time budget
    runs out are not run (at least one always is).
    """
    total = len(xs)
    outs: dict[int, _StartOut] = {}

    def ref(r: int) -> float:
        prev = [outs[k].f for k in range(r - workers + 1) if k in outs]
        return min(prev) if prev else math.inf

    def out_of_time() -> bool:
        return ctx.deadline is not None and time.perf_counter() > ctx.deadline

    if workers == 1 or total == 1:
        for r in range(total):
            if r > 0 and out_of_time():
                break
            outs[r] = _run_start(ctx, r, xs[r], ref(r))
        return [outs[r] for r in sorted(outs)]
    global _WORKER_CTX
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    _WORKER_CTX = ctx
    try:
        with ProcessPoolExecutor(workers, mp_context=mp.get_context("fork")) as pool:
            running: dict[Any, int] = {}
            nxt = 0
            while nxt < total or running:
                while (
                    nxt < total
                    and len(running) < workers
                    and all(k in outs for k in range(nxt - workers + 1))
                    and not (nxt > 0 and out_of_time())
                ):
                    running[pool.submit(_worker_task, nxt, xs[nxt], ref(nxt))] = nxt
                    nxt += 1
                if not running:
                    break  # out of time: the remaining starts are not run
                done, _ = wait(list(running), return_when=FIRST_COMPLETED)
                for fut in done:
                    outs[running.pop(fut)] = fut.result()
    finally:
        _WORKER_CTX = None
    return [outs[r] for r in sorted(outs)]


# ------------------------------------------------------------- the project model
def base_model_from_config(cfg: dict[str, Any]) -> tuple[Regressor, dict[str, Any]]:
    """The base regressor of the config's robot (``[model]``) and a record of its
    base-column choice (cond(W_b) depends on it; recorded in every result file)."""
    from ursafe.config import urdf_path
    from ursafe.model import load_robot_config
    from ursafe.model.base import base_sampling

    # the same lookup as every other command ([model] robot / urdf, --robot)
    path = urdf_path(cfg)
    seed, n_samples = base_sampling(cfg)
    robot = load_robot_config(cfg)
    base = robot.base(seed=seed, n_samples=n_samples)
    info = {
        "urdf": str(path.name),
        "base_seed": seed,
        "base_samples": n_samples,
        "n_base": int(base.n_base),
        "n_base_rigid": int(base.n_base_rigid),
        "base_columns": [robot.param_names[i] for i in base.idx_base],
    }
    return base.regressor, info
