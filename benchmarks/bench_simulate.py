"""Benchmark of the experiment stage: simulated UR10e runs and the CSV importer.

``run()`` returns rows ``{name, value, unit, baseline, ratio}`` for
``docs/performance.md`` (assembled by ``make bench``). The target:
simulating 30 s of motion at 1 kHz takes seconds, not minutes; the baseline
of a simulation row is real time (the simulated duration), so ``ratio`` is
the fraction of real time the simulation needs.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ursafe.config import PROJECT_DIR
from ursafe.experiment.collisions import parse_collision
from ursafe.experiment.simulate import SimulationSettings, simulate

Q0 = np.array([0.0, -1.5708, 0.0, -1.5708, 0.0, 0.0])
AMP = np.array([1.2, 0.5, 0.8, 0.8, 1.0, 1.5])
W = np.array([0.9, 1.3, 1.7, 2.1, 2.5, 2.9])


def reference(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A smooth multi-joint motion from rest (|qd| up to ~2 rad/s)."""
    t = np.asarray(t, dtype=float)[:, None]
    return (
        Q0 + 0.5 * AMP * (1 - np.cos(W * t)),
        0.5 * AMP * W * np.sin(W * t),
        0.5 * AMP * W**2 * np.cos(W * t),
    )


def _sim_row(integrator: str, duration: float, collisions: list) -> dict:
    from ursafe.model import load_robot

    robot = load_robot()
    s = SimulationSettings(integrator=integrator)
    simulate(reference, 0.05, s, robot=robot)  # warm-up (model load, caches)
    t0 = time.perf_counter()
    simulate(reference, duration, s, collisions=collisions, robot=robot)
    wall = time.perf_counter() - t0
    per_step = wall / (duration * s.integration_rate) * 1e6
    return {
        "name": f"simulate {duration:g} s at 1 kHz ({integrator}, 500 Hz log, 2 collisions)",
        "value": round(wall, 3),
        "unit": "s",
        "baseline": duration,
        "ratio": round(wall / duration, 4),
        "per_step_us": round(per_step, 1),
    }


def run() -> list[dict]:
    """Time the simulator (30 s at 1 kHz) and the import of the real logs."""
    cols = [
        parse_collision("hard:t=4.0,link=4,force=80,dir=1,0,0"),
        parse_collision("soft:t=6.0,link=6,force=40,duration=1.5"),
    ]
    rows = [_sim_row("semi-implicit", 30.0, cols)]
    rk4 = _sim_row("rk4", 10.0, cols)
    rk4["name"] += "; 30 s extrapolated in 'note'"
    rk4["note"] = f"30 s ~ {3 * rk4['value']:.1f} s"
    rows.append(rk4)

    data = PROJECT_DIR.parent / "shared" / "data" / "ur10e-real"
    files = sorted(Path(data).glob("*/*.csv")) if data.is_dir() else []
    if files:
        from ursafe.experiment.importers import import_csv

        t0 = time.perf_counter()
        n_rows = 0
        for f in files:
            _, rep = import_csv(f)
            n_rows += rep.total_rows
        wall = time.perf_counter() - t0
        rows.append(
            {
                "name": f"import {len(files)} real UR10e CSV logs ({n_rows} rows)",
                "value": round(wall, 3),
                "unit": "s",
                "baseline": None,
                "ratio": None,
                "rows_per_s": round(n_rows / wall),
            }
        )
    return rows


if __name__ == "__main__":  # pragma: no cover
    for row in run():
        print(row)
