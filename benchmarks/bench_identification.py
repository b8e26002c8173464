"""Identification stage: the SDP estimate on a 30 s log and the default `ursafe identify`.

Targets: the physically consistent SDP estimate on the 30 s log in under
30 s; the default `ursafe identify` in under 10 minutes on this 2-core machine.
Baseline in the same run: the OLS estimate on the same data (the SDP's extra cost).
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import numpy as np

from ursafe.config import PROJECT_DIR, load_config
from ursafe.estimation.estimate import estimate
from ursafe.experiment.simulate import SimulationSettings, simulate
from ursafe.model import load_robot
from ursafe.processing.filtering import process, signals
from ursafe.trajectory import load_trajectory
from ursafe.workflows.identify import run_identify

HERE = Path(__file__).resolve().parent


def _best(fn, repeats: int = 3) -> float:
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def run() -> list[dict]:
    robot = load_robot()
    rows: list[dict] = []
    # a 30 s log: the real identification run if present, else a simulated 30 s run
    real = Path(
        os.environ.get("URSAFE_DATA", PROJECT_DIR.parent / "shared" / "data" / "ur10e-real")
    ) / ("identification/ur-20_02_10-30sec_12harm.csv")
    if real.is_file():
        from ursafe.experiment.importers import import_csv

        log, _ = import_csv(real)
        log = log.select(slice(634, 3510))
        what = "real 30 s log (rows 635-3510)"
    else:
        traj = load_trajectory(HERE.parent / "trajectories" / "N12T30.json")
        log = simulate(traj.evaluate, 30.0, SimulationSettings(), robot=robot)
        what = "simulated 30 s log"
    sig = signals(process(log))
    gains = np.asarray(SimulationSettings().drive_gains)
    t_ols = _best(lambda: estimate(robot, sig, gains, "ols"))
    t_pc = _best(lambda: estimate(robot, sig, gains, "pc"))
    rows.append(
        {
            "name": f"SDP (pc) estimate, {what}, {sig.q.shape[0]} samples",
            "value": t_pc,
            "unit": "s",
            "baseline": t_ols,
            "baseline_unit": "s (OLS, same data)",
            "ratio": t_ols / t_pc,
            "note": "target < 30 s",
        }
    )
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        cfg = load_config()
        run_identify(cfg, Path(d), lambda m: None)
        wall = time.perf_counter() - t0
    n_runs = 4 if cfg["identify"].get("slow_run") else 3
    rows.append(
        {
            "name": f"default `ursafe identify` (simulated UR10e, {n_runs} runs, all steps)",
            "value": wall,
            "unit": "s",
            "note": "target < 600 s",
        }
    )
    return rows
