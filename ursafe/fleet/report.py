"""The outputs of a fleet replay: the events table, the per-log table, the failure
list, the summary and its plot.

Events table (``events.csv`` or ``events.parquet``), one row per event:

==============  ==============================================================
column          meaning
==============  ==============================================================
robot, log      the manifest's robot name and the log file
kind            ``detector`` (one detector's event), ``combined`` (the events of
                all thresholded detectors merged: one per incident, what the
                summary counts), ``baseline`` (the Eq. 38 baseline), ``dual``
detector        the detector label (``combined``: the labels joined by ``+``)
t_start, t_end  detection instant and end [s], in the log's own time base
wall_time       ISO 8601 time of ``t_start`` (empty when the log has no start)
hour            hour of ``t_start``: since the fleet's first full hour (wall
                clock) when every log has a start, else the robot's operating
                hours (its logs one after the other, in manifest order)
joints          the 1-based joints that crossed, ``"1,4"``
peak            peak estimate [N m] (full precision), on ``peak_joint``
==============  ==============================================================

Per-log table (``logs.csv``): robot, log, status (clear / collision / not evaluated /
failed), exit code, samples, duration, events, first detection, the report's
coverage (JSON, when the report has one) and warnings, the reader's notes (a CSV
import's kept and skipped rows), the error of a failed log.
``failures.json`` lists the logs without a report (failed, or not evaluated) with
their errors; ``summary.json`` and
``report.md`` the counts, the robot-hours replayed and the throughput; ``fleet.png``
the events per robot per hour and per joint.

Timing fields of the summary: ``wall_s`` the whole run; ``setup_s`` the cluster's
start and the workers' warm-up (0 in serial), before any log is replayed;
``replay_s`` the replay of the tasks; ``robot_hours_per_minute`` the robot-hours over
``replay_s`` (the setup is not throughput: it is paid once, however many logs).
"""

from __future__ import annotations

import csv
import datetime as dt
import io
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ursafe.errors import UrsafeError, most_severe
from ursafe.fleet.replay import LogResult, TaskResult

__all__ = [
    "EVENT_COLUMNS",
    "FleetResult",
    "event_rows",
    "log_rows",
    "plot_fleet",
    "summary",
    "write_events",
]

EVENT_COLUMNS = (
    "robot",
    "log",
    "kind",
    "detector",
    "t_start",
    "t_end",
    "wall_time",
    "hour",
    "joints",
    "peak",
    "peak_joint",
)
LOG_COLUMNS = (
    "robot",
    "log",
    "status",
    "exit_code",
    "start",
    "n_samples",
    "duration_s",
    "n_events",
    "first_detection",
    "coverage",
    "warnings",
    "notes",
    "error",
)


@dataclass
class FleetResult:
    """A fleet replay: its per-log results in manifest order and how it ran."""

    manifest: str
    logs: list[LogResult]
    tasks: list[TaskResult]
    where: str
    workers: int
    wall: float
    timings: dict[str, float] = field(default_factory=dict)
    #: per worker of a cluster: its id and BLAS thread count (before the tasks)
    worker_info: list[dict[str, Any]] = field(default_factory=list)

    @property
    def exit_code(self) -> int:
        """The most severe exit code over the fleet (:func:`ursafe.errors.most_severe`)."""
        return most_severe(lr.exit_code for lr in self.logs)

    @property
    def failures(self) -> list[LogResult]:
        """The logs without a report (failed, or not evaluated), with their errors."""
        return [lr for lr in self.logs if lr.error is not None]

    @property
    def robot_hours(self) -> float:
        """Hours of log replayed (failed logs excluded)."""
        return sum(_duration(lr) for lr in self.logs) / 3600.0

    @property
    def setup_seconds(self) -> float:
        """Wall time before the first task: the cluster's start and the workers' warm-up."""
        return float(self.timings.get("cluster_start", 0.0) + self.timings.get("warmup", 0.0))

    @property
    def replay_seconds(self) -> float:
        """Wall time of the replay itself (from the first task sent to the last result);
        the whole run when it was not measured."""
        return float(self.timings.get("replay", self.wall))

    @property
    def robot_hours_per_minute(self) -> float | None:
        """Throughput: robot-hours over :attr:`replay_seconds` (the setup excluded)."""
        t = self.replay_seconds
        return self.robot_hours / (t / 60.0) if t > 0 else None


def _duration(lr: LogResult) -> float:
    r = lr.report
    return float(r["t_last"] - r["t_first"]) if r else 0.0


def _parse(start: str | None) -> dt.datetime | None:
    return dt.datetime.fromisoformat(start) if start else None


def _hours_origin(logs: Sequence[LogResult]) -> tuple[dt.datetime | None, dict[int, float]]:
    """``(wall-clock origin or None, per log index: the hour of its first sample)``."""
    ok = [(k, lr) for k, lr in enumerate(logs) if lr.report is not None]
    if ok and all(lr.start for _, lr in ok):
        first = min(_parse(lr.start) for _, lr in ok)  # type: ignore[type-var]
        origin = first.replace(minute=0, second=0, microsecond=0)  # type: ignore[union-attr]
        return origin, {
            k: (_parse(lr.start) - origin).total_seconds() / 3600.0  # type: ignore[operator]
            for k, lr in ok
        }
    hours: dict[int, float] = {}
    used: dict[str, float] = {}
    for k, lr in ok:
        hours[k] = used.get(lr.robot, 0.0) / 3600.0
        used[lr.robot] = used.get(lr.robot, 0.0) + _duration(lr)
    return None, hours


def event_rows(result: FleetResult) -> list[dict[str, Any]]:
    """The fleet's events table (see the module docstring), in manifest order."""
    origin, hour0 = _hours_origin(result.logs)
    rows: list[dict[str, Any]] = []
    for k, lr in enumerate(result.logs):
        r = lr.report
        if r is None:
            continue
        t_first = float(r["t_first"])
        start = _parse(lr.start) if origin is not None else None
        groups: list[tuple[str, str | None, list[dict[str, Any]]]] = [
            ("detector", None, r.get("events") or []),
            ("combined", "+".join(r.get("detectors") or {}), r.get("combined") or []),
        ]
        for lab, c in (r.get("combos") or {}).items():
            groups.append(("dual", lab, c.get("events") or []))
        b = r.get("baseline")
        if b and b.get("thresholded"):
            groups.append(("baseline", b.get("label"), b.get("events") or []))
        for kind, label, events in groups:
            for e in events:
                t = float(e["t_start"])
                wall = (start + dt.timedelta(seconds=t - t_first)).isoformat() if start else ""
                rows.append(
                    {
                        "robot": lr.robot,
                        "log": lr.log,
                        "kind": kind,
                        "detector": label or str(e.get("observer", "")),
                        "t_start": t,
                        "t_end": float(e["t_end"]),
                        "wall_time": wall,
                        "hour": hour0[k] + (t - t_first) / 3600.0,
                        "joints": ",".join(str(int(j)) for j in e.get("joints", [])),
                        "peak": float(e["peak"]),
                        "peak_joint": int(e["peak_joint"]),
                    }
                )
    return rows


def log_rows(result: FleetResult) -> list[dict[str, Any]]:
    """The per-log table (see the module docstring), in manifest order."""
    rows = []
    for lr in result.logs:
        r = lr.report or {}
        cov = r.get("coverage")
        rows.append(
            {
                "robot": lr.robot,
                "log": lr.log,
                "status": lr.status,
                "exit_code": lr.exit_code,
                "start": lr.start or "",
                "n_samples": r.get("n_samples", ""),
                "duration_s": _duration(lr) if lr.report else "",
                "n_events": len(r.get("combined") or []) if lr.report else "",
                "first_detection": "" if r.get("first_detection") is None else r["first_detection"],
                "coverage": json.dumps(cov, sort_keys=True, default=str) if cov else "",
                "warnings": "; ".join(r.get("warnings") or []),
                "notes": " | ".join(" ".join(n.split()) for n in lr.notes),
                "error": lr.error or "",
            }
        )
    return rows


def csv_text(rows: Sequence[dict[str, Any]], columns: Sequence[str]) -> str:
    """``rows`` as CSV (floats with full precision: ``repr``)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for row in rows:
        w.writerow([repr(v) if isinstance(v, float) else v for v in (row[c] for c in columns)])
    return buf.getvalue()


def write_events(rows: Sequence[dict[str, Any]], path: Path, fmt: str = "csv") -> None:
    """Write the events table atomically, as CSV or Parquet (needs ``pyarrow``)."""
    from ursafe.io import atomic_path, write_text

    if fmt == "csv":
        write_text(path, csv_text(rows, EVENT_COLUMNS))
        return
    if fmt != "parquet":
        raise UrsafeError(f"events format must be csv or parquet, got {fmt!r}")
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise UrsafeError(
            "--format parquet needs pyarrow, the optional extra 'tables': "
            "pip install 'ursafe[tables]' (or use --format csv)"
        ) from None
    types = {
        "t_start": pa.float64(),
        "t_end": pa.float64(),
        "hour": pa.float64(),
        "peak": pa.float64(),
        "peak_joint": pa.int64(),
    }
    table = pa.table(
        {c: pa.array([r[c] for r in rows], type=types.get(c, pa.string())) for c in EVENT_COLUMNS}
    )
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)


def read_events(path: Path) -> list[dict[str, Any]]:
    """Read an events table back (CSV or Parquet), with the column types restored."""
    if path.suffix == ".parquet":
        import pyarrow.parquet as pq

        return pq.read_table(path).to_pylist()
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        for c in ("t_start", "t_end", "hour", "peak"):
            r[c] = float(r[c])
        r["peak_joint"] = int(r["peak_joint"])
    return rows


def summary(result: FleetResult, events: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Counts of the fleet (JSON-able): logs per status, events per robot and joint,
    robot-hours, throughput, the exit code."""
    status = {s: 0 for s in ("clear", "collision", "not evaluated", "failed")}
    for lr in result.logs:
        status[lr.status] = status.get(lr.status, 0) + 1
    combined = [e for e in events if e["kind"] == "combined"]
    robots: dict[str, dict[str, Any]] = {}
    for lr in result.logs:
        d = robots.setdefault(lr.robot, {"logs": 0, "failed": 0, "hours": 0.0, "events": 0})
        d["logs"] += 1
        d["failed"] += lr.status == "failed"
        d["hours"] += _duration(lr) / 3600.0
    per_joint: dict[str, int] = {}
    for e in combined:
        robots[e["robot"]]["events"] += 1
        for j in filter(None, e["joints"].split(",")):
            per_joint[j] = per_joint.get(j, 0) + 1
    for d in robots.values():
        d["events_per_hour"] = d["events"] / d["hours"] if d["hours"] > 0 else None
    hours = result.robot_hours
    workers = sorted({t.worker for t in result.tasks if t.worker != "?"})
    return {
        "schema": "ursafe-fleet-summary/1",
        "manifest": result.manifest,
        "where": result.where,
        "workers": result.workers,
        "worker_processes": len(workers),
        "worker_info": result.worker_info,
        "model_loads": sum(t.model_loaded for t in result.tasks),
        "replay": sorted({t.replay for t in result.tasks} - {"none"}),
        "n_robots": len(robots),
        "n_logs": len(result.logs),
        "n_tasks": len(result.tasks),
        "status": status,
        "n_events": len(combined),
        "events_per_joint": dict(sorted(per_joint.items(), key=lambda kv: int(kv[0]))),
        "robots": robots,
        "robot_hours": hours,
        "wall_s": result.wall,
        "setup_s": result.setup_seconds,
        "replay_s": result.replay_seconds,
        "cpu_s": sum(t.cpu_seconds for t in result.tasks),
        "robot_hours_per_minute": result.robot_hours_per_minute,
        "timings": result.timings,
        "exit_code": result.exit_code,
        "failures": [
            {
                "robot": lr.robot,
                "log": lr.log,
                "status": lr.status,
                "exit_code": lr.exit_code,
                "error": lr.error,
            }
            for lr in result.failures
        ],
    }


def report_markdown(s: dict[str, Any], files: dict[str, str]) -> str:
    """A short Markdown report of :func:`summary`."""
    st = s["status"]
    lines = [
        "# Fleet replay",
        "",
        f"Manifest `{s['manifest']}`: {s['n_robots']} robot(s), {s['n_logs']} log(s) in "
        f"{s['n_tasks']} task(s) on {s['where']}.",
        "",
        f"- logs: {st['clear']} clear, {st['collision']} with a collision, "
        f"{st['not evaluated']} not evaluated, {st['failed']} failed",
        f"- {s['n_events']} event(s) (all thresholded detectors merged) in "
        f"{s['robot_hours']:.3f} robot-hours",
        f"- replay {s['replay_s']:.1f} s: "
        + (
            f"{s['robot_hours_per_minute']:.3f} robot-hours per minute"
            if s["robot_hours_per_minute"] is not None
            else "-"
        )
        + f" (not counted: {s['setup_s']:.1f} s of cluster start and warm-up; wall time"
        f" {s['wall_s']:.1f} s in all)",
        f"- exit code {s['exit_code']}",
        "",
        "| robot | logs | failed | hours | events | events / hour |",
        "|---|---|---|---|---|---|",
    ]
    for name, d in s["robots"].items():
        eph = "-" if d["events_per_hour"] is None else f"{d['events_per_hour']:.1f}"
        lines.append(
            f"| {name} | {d['logs']} | {d['failed']} | {d['hours']:.3f} | {d['events']} | {eph} |"
        )
    if s["events_per_joint"]:
        lines += [
            "",
            "Events per joint: "
            + ", ".join(f"joint {j}: {n}" for j, n in s["events_per_joint"].items()),
        ]
    if s["failures"]:
        lines += ["", "## Failures", ""]
        lines += [
            f"- `{f['log']}` ({f['robot']}, exit {f['exit_code']}): {f['error']}"
            for f in s["failures"]
        ]
    lines += ["", "## Files", ""]
    lines += [f"- {what}: `{name}`" for what, name in files.items()]
    return "\n".join(lines) + "\n"


def plot_fleet(path: Path, result: FleetResult, events: Sequence[dict[str, Any]]) -> None:
    """Events per robot per hour (top) and per joint (bottom), written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker
    import numpy as np

    from ursafe.io import atomic_path

    robots = list(dict.fromkeys(lr.robot for lr in result.logs))
    combined = [e for e in events if e["kind"] == "combined"]
    origin, hour0 = _hours_origin(result.logs)
    last = max(
        [hour0[k] + _duration(lr) / 3600.0 for k, lr in enumerate(result.logs) if k in hour0]
        + [1e-9]
    )
    n_hours = max(1, math.ceil(last))
    grid = np.zeros((len(robots), n_hours))
    joints = np.zeros((len(robots), 6))
    for e in combined:
        i = robots.index(e["robot"])
        grid[i, min(n_hours - 1, int(math.floor(e["hour"])))] += 1
        for j in filter(None, e["joints"].split(",")):
            if 1 <= int(j) <= joints.shape[1]:
                joints[i, int(j) - 1] += 1
    fig, (a1, a2) = plt.subplots(
        2, 1, figsize=(max(7.0, 0.4 * n_hours + 4), 3.5 + 0.5 * len(robots)), squeeze=True
    )
    mesh = a1.pcolormesh(
        np.arange(n_hours + 1), np.arange(len(robots) + 1), grid, cmap="viridis", vmin=0
    )
    a1.set_yticks(np.arange(len(robots)) + 0.5, robots)
    a1.invert_yaxis()
    a1.xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(integer=True))
    a1.set_xlabel(
        f"hour since {origin.strftime('%Y-%m-%d %H:%M %Z')}"
        if origin is not None
        else "operating hour of the robot"
    )
    a1.set_title("events per robot per hour (all detectors merged)")
    fig.colorbar(mesh, ax=a1, label="events")
    width = 0.8 / 6
    x = np.arange(len(robots))
    for j in range(6):
        a2.bar(x + (j - 2.5) * width, joints[:, j], width, label=f"joint {j + 1}")
    a2.set_xticks(x, robots)
    a2.yaxis.set_major_locator(matplotlib.ticker.MaxNLocator(integer=True))
    a2.set_ylabel("events")
    a2.legend(ncol=6, fontsize="small", loc="upper center", bbox_to_anchor=(0.5, -0.12))
    a2.set_title("events per robot per joint (an event counts for each joint that crossed)")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format=path.suffix.lstrip(".") or "png")
    plt.close(fig)
