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
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy import optimize as sopt

from ursafe.errors import InputError, SolverError
from ursafe.settings.choices import OBJECTIVES
from ursafe.trajectory._blas import single_threaded_blas
from ursafe.trajectory.fourier import Trajectory, midpoint_grid, time_grid
from ursafe.trajectory.limits import CHECK_DT, LimitReport, Limits, check_trajectory
from ursafe.trajectory.objective import (
    COND_DT,
    Regressor,
    _Constraints,
    _exact_scale,
    _Objective,
    _random_start,
)
from ursafe.trajectory.objective import condition_number as condition_number
from ursafe.trajectory.objective import observation_matrix as observation_matrix

if TYPE_CHECKING:
    from ursafe.settings import Settings
    from ursafe.settings.pipeline import ModelSection, TrajectorySection

Progress = Callable[[str], None]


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
    def from_config(cls, section: TrajectorySection, **overrides: Any) -> OptimizeSettings:
        """The options of the ``[trajectory]`` section; ``overrides`` that are not None win
        (validated; ``time_budget = 0``, TOML's way of none, is no budget)."""
        kw: dict[str, Any] = {f: getattr(section, f) for f in cls.__dataclass_fields__}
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
def base_model_from_config(model: Settings | ModelSection) -> tuple[Regressor, dict[str, Any]]:
    """The base regressor of the settings' robot (``[model]``) and a record of its
    base-column choice (cond(W_b) depends on it; recorded in every result file).

    Parameters
    ----------
    model : Settings or ModelSection
        The settings or their ``[model]`` section (robot or URDF, tip, base sampling).
    """
    from ursafe.config import urdf_path
    from ursafe.model import load_robot_config
    from ursafe.model.base import base_sampling

    # the same lookup as every other command ([model] robot / urdf, --robot)
    path = urdf_path(model)
    seed, n_samples = base_sampling(model)
    robot = load_robot_config(model)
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
