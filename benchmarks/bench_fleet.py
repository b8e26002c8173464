"""Fleet replay (`ursafe fleet`): robot-hours replayed per wall-clock minute.

A synthetic fleet (`ursafe simulate-fleet`, default config: the simulated UR10e at
its [simulation] log rate, the [detection] detectors plus the Eq. 38 baseline) of
ROBOTS arms x LOGS logs of DURATION s; each log file is then copied COPIES times
under other names, each copy marked with its own ``bench_copy`` attribute (the fleet
refuses a log listed twice: a copy must be a file of its own), so that the fleet holds
ROBOTS * LOGS * COPIES logs to replay without simulating all of them (every copy is
opened and replayed on its own: nothing is cached per log). The same fleet is
replayed

* serially, in this process (no Dask): the single-process figure;
* on a local Dask cluster of 1 worker and of 2 workers (one thread each), in the
  same run. Throughput counts the replay only (the tasks submitted until the last
  result), after the cluster started and the workers loaded the model code; the
  cluster start is in the note.

The scaling ratio (2 workers / 1 worker) has the target 1.7 on a 2-core machine. On a
shared machine the workers get less than their cores: the rows say how much CPU they
got, and a last row estimates the ratio on free cores from the tasks' CPU time.
Environment: URSAFE_BENCH_FLEET_ROBOTS, _LOGS, _DURATION, _COPIES (defaults 2, 2,
60, 6).
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import h5py

from ursafe.config import load_config
from ursafe.fleet import DetectOptions, FleetSettings, read_manifest, run_fleet
from ursafe.settings import Settings
from ursafe.workflows.fleet_sim import FleetSimSettings, simulate_fleet, write_manifest_toml


def _env(name: str, default: float) -> float:
    return float(os.environ.get(f"URSAFE_BENCH_FLEET_{name}", default))


def _replicate(fleet, copies: int) -> Path:
    robots = []
    for r in fleet.robots:
        logs = []
        for lg in r["logs"]:
            src = fleet.outdir / lg["path"]
            logs.append(lg)
            for k in range(1, copies):
                rel = str(Path(lg["path"]).with_name(f"{Path(lg['path']).stem}-copy{k}.h5"))
                shutil.copyfile(src, fleet.outdir / rel)
                with h5py.File(fleet.outdir / rel, "a") as f:
                    f.attrs["bench_copy"] = k  # its own file, not a duplicate
                logs.append({"path": rel, "start": lg["start"]})
        robots.append({**r, "logs": logs})
    path = fleet.outdir / "manifest-bench.toml"
    write_manifest_toml(path, robots)
    return path


def run() -> list[dict]:
    cfg = load_config()
    robots, logs = int(_env("ROBOTS", 2)), int(_env("LOGS", 2))
    duration, copies = _env("DURATION", 60.0), int(_env("COPIES", 6))
    options = DetectOptions.from_config(Settings.from_config(cfg))
    say = lambda m: print(m, file=sys.stderr)  # noqa: E731
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        sim = FleetSimSettings.from_config(
            Settings.from_config(cfg).simulate_fleet,
            robots=robots,
            logs_per_robot=logs,
            duration=duration,
        )
        fleet = simulate_fleet(sim, Path(d) / "fleet", cfg, say)
        t_sim = time.perf_counter() - t0
        manifest = read_manifest(_replicate(fleet, copies))
        runs = {}
        for label, settings in [
            ("serial", FleetSettings(serial=True)),
            ("1 worker", FleetSettings(workers=1)),
            ("2 workers", FleetSettings(workers=2)),
        ]:
            res = run_fleet(manifest, settings, options, say)
            assert not res.failures, res.failures[0].error
            replay = res.timings["replay"]
            cpu = sum(t.cpu_seconds for t in res.tasks)
            runs[label] = {
                "cpu": cpu,
                "cpu_share": cpu / (replay * (1 if settings.serial else settings.workers)),
                "load": os.getloadavg()[0],
                "hours": res.robot_hours,
                "replay": replay,
                "rate": res.robot_hours / (replay / 60.0),
                "start": res.timings.get("cluster_start", 0.0) + res.timings.get("warmup", 0.0),
                "tasks": len(res.tasks),
                "events": [(lr.log, lr.exit_code) for lr in res.logs],
            }
    same = runs["serial"]["events"] == runs["1 worker"]["events"] == runs["2 workers"]["events"]
    hours = runs["serial"]["hours"]
    what = (
        f"{manifest.n_logs} logs ({robots} arms x {logs} logs x {copies} copies) of "
        f"{duration:g} s = {hours:.3f} robot-hours"
    )
    rows = [
        {
            "name": f"fleet replay, serial single process: {what}",
            "value": round(runs["serial"]["rate"], 3),
            "unit": "robot-h/min",
            "note": f"replay {runs['serial']['replay']:.1f} s, "
            f"{100 * runs['serial']['cpu_share']:.0f} % of a core; fleet simulated in "
            f"{t_sim:.0f} s (not timed); load average {runs['serial']['load']:.1f}",
        }
    ]
    for label in ("1 worker", "2 workers"):
        r = runs[label]
        rows.append(
            {
                "name": f"fleet replay, local Dask cluster, {label}",
                "value": round(r["rate"], 3),
                "unit": "robot-h/min",
                "baseline": round(runs["serial"]["rate"], 3),
                "baseline_unit": "robot-h/min (serial)",
                "ratio": round(r["rate"] / runs["serial"]["rate"], 3),
                "note": f"replay {r['replay']:.1f} s in {r['tasks']} tasks, the workers got "
                f"{100 * r['cpu_share']:.0f} % of their cores (CPU time of the tasks / wall / "
                f"workers); cluster start and worker warm-up {r['start']:.1f} s (not in the "
                f"rate); load average {r['load']:.1f}",
            }
        )
    ratio = runs["2 workers"]["rate"] / runs["1 worker"]["rate"]
    rows.append(
        {
            "name": "fleet scaling, 2 workers / 1 worker (same run)",
            "value": round(ratio, 3),
            "unit": "x",
            "baseline": 1.7,
            "baseline_unit": "x (target)",
            "ratio": round(ratio / 1.7, 3),
            "note": f"{os.cpu_count()} logical cores, shared with whatever else runs (the "
            "workers' CPU share above says how much they got); per-log exit codes identical "
            f"in the three runs: {same}",
        }
    )
    cpu1, cpu2 = runs["1 worker"]["cpu"], runs["2 workers"]["cpu"]
    rows.append(
        {
            "name": "fleet scaling on free cores, estimated: 2 x CPU time (1 worker) / CPU time "
            "(2 workers)",
            "value": round(2 * cpu1 / cpu2, 3),
            "unit": "x",
            "baseline": 1.7,
            "baseline_unit": "x (target)",
            "ratio": round(2 * cpu1 / cpu2 / 1.7, 3),
            "note": f"the tasks' CPU time: {cpu1:.1f} s on 1 worker, {cpu2:.1f} s on 2; the "
            "ratio 2 workers would reach with a core each (assumes a task's CPU time does not "
            "depend on the load; an estimate, not a measurement)",
        }
    )
    return rows


if __name__ == "__main__":  # pragma: no cover
    for row in run():
        print(row)
