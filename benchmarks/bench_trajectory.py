"""Trajectory optimisation: ``ursafe trajectory optimize --harmonics 12 --period 30``.

Rows:

* wall time of the whole optimisation (the config's seeded restarts, seed 0, the
  starts in parallel on every usable core, pruning on), against the paper's "up to
  10 h on a usual desktop computer" (MATLAB patternsearch); the target is < 120 s on
  this 2-core machine; the machine's load before and after is noted (the time is
  wall-clock, so a shared machine makes it pessimistic);
* the achieved cond(W_b) (our base regressor, 0.1 s midpoint grid) against the
  paper's own N = 12, T = 30 trajectory evaluated the same way in the same run
  (imported from ``ptrnSrch_N12T30QR.mat`` when the shared folder is present); the
  target is <= 0.5x the paper's; the paper reports 93.27 with its authors'
  base-column choice;
* one objective + gradient evaluation (the inner loop of SLSQP).

``ratio`` = baseline / value (> 1: faster, or better conditioned, than the paper).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from _cpp_baseline import shared_dir
from _timing import load_note

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
PAPER_MAT = shared_dir() / "data" / "ur10e-real" / "trajectories" / "ptrnSrch_N12T30QR.mat"
TARGET_S = 120.0
PAPER_HOURS = 10.0
PAPER_COND = 93.27


def run() -> list[dict]:
    from ursafe.config import load_config
    from ursafe.settings import Settings
    from ursafe.trajectory import Limits, import_mat
    from ursafe.trajectory.fourier import midpoint_grid, time_grid
    from ursafe.trajectory.optimize import (
        OptimizeSettings,
        _Constraints,
        _Objective,
        _random_start,
        base_model_from_config,
        condition_number,
        optimize_trajectory,
    )

    cfg = load_config()
    sec = cfg["trajectory"]
    limits = Limits.from_mapping(sec)
    q0 = np.array(sec["q0"])
    regressor, _ = base_model_from_config(Settings.from_config(cfg).model)
    s = OptimizeSettings.from_config(
        Settings.from_config(cfg).trajectory, harmonics=12, period=30.0, seed=0
    )
    from ursafe.trajectory.optimize import resolve_workers

    workers = resolve_workers(s.workers, s.restarts)
    rows: list[dict] = []

    # one objective + gradient evaluation
    obj = _Objective(regressor, q0, 12, 30.0, midpoint_grid(30.0, s.grid_dt), "cond")
    cons = _Constraints(q0, limits, 12, 30.0, time_grid(30.0, s.constraint_dt)[1:-1])
    x = _random_start(np.random.default_rng(0), 12, cons, 0.6)
    best = np.inf
    for k in range(3):
        xk = x * (1 + 1e-3 * k)
        t0 = time.perf_counter()
        obj.value(xk)
        obj.grad(xk)
        best = min(best, time.perf_counter() - t0)
    rows.append({
        "name": "trajectory: log cond(W_b) + gradient, N=12 T=30 (300 samples, 144 vars)",
        "value": best * 1e3, "unit": "ms",
        "note": "31 batched base-regressor calls per gradient (chain rule via q, qd, qdd)",
    })  # fmt: skip

    load_before = load_note()
    t0 = time.perf_counter()
    res = optimize_trajectory(regressor, limits, q0, s)
    wall = time.perf_counter() - t0
    prov = res.trajectory.meta["provenance"]
    stopped = sum(1 for st in res.starts if st.status != "done")
    rows.append({
        "name": f"trajectory: optimize N=12 T=30 ({s.restarts} seeded starts, seed 0, "
                f"{workers} workers)",
        "value": wall, "unit": "s",
        "baseline": PAPER_HOURS * 3600.0, "baseline_unit": "s (the paper: up to 10 h)",
        "ratio": PAPER_HOURS * 3600.0 / wall,
        "note": f"target < {TARGET_S:g} s: {'met' if wall < TARGET_S else 'missed'} "
                f"({wall / TARGET_S:.2f}x the target); {stopped} start(s) stopped early as "
                f"unable to beat the best, {prov['starts_not_run']} not run; within every "
                f"limit on a 0.01 s grid: {res.report.within_limits}; load before: "
                f"{load_before}, after: {load_note()}",
        "target": {"goal": f"< {TARGET_S:g} s", "met": wall < TARGET_S,
                   "why": _optimize_why(res, wall, workers), "measured": f"{wall:.0f} s"},
    })  # fmt: skip
    paper_cond = None
    if PAPER_MAT.exists():
        paper = import_mat(PAPER_MAT)
        paper_cond = condition_number(regressor, paper, s.grid_dt)
        paper_grid = condition_number(regressor, paper, t=np.arange(0.0, 30.0 + 1e-9, 0.5))
        rows.append({
            "name": "trajectory: cond(W_b) of the paper's N=12 T=30 trajectory, our base regressor",
            "value": paper_cond, "unit": "",
            "baseline": PAPER_COND, "ratio": PAPER_COND / paper_cond,
            "note": f"0.1 s grid; {paper_grid:.2f} on the paper's 0.5 s grid. cond depends on "
                    "the base-column choice (seeded QR) and the URDF; it also breaks its own "
                    "limits between its 0.5 s check points",
        })  # fmt: skip
    rows.append({
        "name": "trajectory: cond(W_b) reached by our optimiser, N=12 T=30",
        "value": res.cond, "unit": "",
        "baseline": paper_cond if paper_cond is not None else PAPER_COND,
        "ratio": (paper_cond if paper_cond is not None else PAPER_COND) / res.cond,
        "note": (f"baseline: the paper's trajectory with our base regressor (same grid, same "
                 f"run); target ratio >= 2: {'met' if paper_cond / res.cond >= 2 else 'missed'}")
                if paper_cond is not None else "baseline: the paper's reported 93.27",
    })  # fmt: skip
    if paper_cond is not None:
        rows[-1]["target"] = {
            "goal": "cond <= 0.5x the paper's (ratio >= 2)",
            "met": paper_cond / res.cond >= 2,
            "why": "the best seeded start did not reach half the paper's cond",
        }
    return rows


def _optimize_why(res, wall: float, workers: int) -> str:
    """Where the optimisation's wall time went (this run's starts), for a missed target."""
    times = sorted((st.wall_time_s for st in res.starts), reverse=True)
    if not times:
        return ""
    return (
        f"{wall / TARGET_S:.2f}x the target: {len(times)} SLSQP starts of "
        f"{min(times):.0f}-{max(times):.0f} s each ({sum(times):.0f} s of work) on "
        f"{workers} workers; {sum(st.status != 'done' for st in res.starts)} of them "
        "stopped early as unable to beat the best (the rest each had a chance to), and "
        "fewer starts (or --time-budget) would change the seeded result"
    )


if __name__ == "__main__":  # pragma: no cover
    for row in run():
        print(row)
