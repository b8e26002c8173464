"""``ursafe fleet``: a fleet's logs replayed through ``detect``, here or on Dask.

:func:`run_fleet` reads the manifest (:mod:`ursafe.fleet.manifest`), cuts it into
tasks (:func:`ursafe.fleet.execute.make_tasks`), runs them serially, on a local
Dask cluster or on a scheduler at an address (:func:`ursafe.fleet.execute.run_tasks`)
and collects one result per log in manifest order. :func:`write_fleet` writes the
outputs (:mod:`ursafe.fleet.report`) into a folder, every file atomically. The
results do not depend on where the tasks ran: each log's report is
:func:`~ursafe.detection.engine.detect_log` with ``ursafe detect``'s settings.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ursafe.errors import InputError
from ursafe.fleet.execute import make_tasks, open_client, prepare_workers, run_tasks
from ursafe.fleet.manifest import Manifest, read_manifest
from ursafe.fleet.replay import DetectOptions
from ursafe.fleet.report import (
    FleetResult,
    event_rows,
    log_rows,
    plot_fleet,
    report_markdown,
    summary,
    write_events,
)
from ursafe.settings.choices import EVENT_FORMATS as FORMATS

if TYPE_CHECKING:
    from ursafe.settings.runs import FleetSection

__all__ = ["FleetSettings", "output_paths", "run_fleet", "write_fleet"]


@dataclass(frozen=True)
class FleetSettings:
    """How to run a fleet (config section ``[fleet]``, then the command line).

    ``workers``: local cluster processes (0 = one per usable core).
    ``serial``: in this process, without Dask. ``scheduler``: a Dask scheduler address
    (None: a local cluster of ``workers`` processes). ``group_size``: logs per task
    (0 = automatic). ``connect_timeout`` [s]: how long to wait for the scheduler.
    ``format``: of the events table, ``csv`` or ``parquet``.
    """

    workers: int = 0
    scheduler: str | None = None
    serial: bool = False
    group_size: int = 0
    connect_timeout: float = 3.0
    format: str = "csv"

    def __post_init__(self) -> None:
        if self.format not in FORMATS:
            raise InputError(f"[fleet] format must be csv or parquet, got {self.format!r}")
        if self.workers < 0:
            raise InputError(f"[fleet] workers must be >= 0 (0 = one per core), got {self.workers}")
        if self.group_size < 0:
            raise InputError(f"[fleet] group_size must be >= 0, got {self.group_size}")
        if not self.connect_timeout > 0:
            raise InputError(f"[fleet] connect_timeout must be > 0, got {self.connect_timeout}")

    @property
    def n_workers(self) -> int:
        """``workers``, with 0 resolved to the usable cores of this machine."""
        if self.workers:
            return self.workers
        try:
            return max(1, len(os.sched_getaffinity(0)))
        except AttributeError:  # pragma: no cover - not Linux
            return max(1, os.cpu_count() or 1)

    @classmethod
    def from_config(cls, section: FleetSection, **overrides: Any) -> FleetSettings:
        """Settings from the typed ``[fleet]`` section; ``overrides`` that are not None
        win."""
        values: dict[str, Any] = {
            "workers": section.workers,
            "group_size": section.group_size,
            "connect_timeout": section.connect_timeout,
            "format": section.format,
        }
        values.update({k: v for k, v in overrides.items() if v is not None})
        return cls(**values)


def output_paths(outdir: Path, fmt: str) -> dict[str, Path]:
    """The files :func:`write_fleet` writes."""
    return {
        "events": outdir / f"events.{fmt}",
        "logs": outdir / "logs.csv",
        "failures": outdir / "failures.json",
        "reports": outdir / "reports.jsonl",
        "summary": outdir / "summary.json",
        "report": outdir / "report.md",
        "plot": outdir / "fleet.png",
    }


def check_outputs(manifest: Manifest, outdir: Path, fmt: str, plot: Path | None) -> None:
    """Refuse an output folder that is a file, or an output that is an input.

    The inputs are the manifest and every model, thresholds file and log it names; the
    outputs every file :func:`write_fleet` writes and the folder itself
    (:func:`ursafe.outputs.check_outputs`, the one check of every command).
    """
    from ursafe.outputs import OutputError
    from ursafe.outputs import check_outputs as check

    if outdir.exists() and not outdir.is_dir():
        raise InputError(f"-o {outdir}: exists and is not a folder")
    outs = [("-o", outdir)] + [
        (f"-o {outdir}: {p.name}", p) for p in output_paths(outdir, fmt).values()
    ]
    if plot:
        outs.append(("--plot", plot))
    try:
        check(outs, manifest.named_inputs())
    except OutputError as exc:
        raise OutputError(f"{exc} (the output is one of the fleet's input files)") from None


def run_fleet(
    manifest: Manifest | str | Path,
    settings: FleetSettings,
    options: DetectOptions,
    progress: Callable[[str], None] | None = None,
) -> FleetResult:
    """Replay every log of ``manifest`` (see the module docstring)."""
    say = progress or (lambda _m: None)
    m = manifest if isinstance(manifest, Manifest) else read_manifest(manifest)
    t0 = time.perf_counter()
    timings: dict[str, float] = {}
    if settings.serial:
        tasks = make_tasks(m, options, settings.group_size, 1)
        say(f"[fleet] {m.n_logs} log(s) of {len(m.robots)} robot(s): {len(tasks)} task(s), serial")
        t1 = time.perf_counter()
        results = run_tasks(tasks, None, say)
        timings["replay"] = time.perf_counter() - t1
        where, workers = "this process (serial)", 1
        worker_info = []
    else:
        client = open_client(settings.scheduler, settings.n_workers, settings.connect_timeout, say)
        with client as c:
            timings["cluster_start"] = time.perf_counter() - t0
            t1 = time.perf_counter()
            worker_info = prepare_workers(c, settings.connect_timeout, settings.scheduler)
            timings["warmup"] = time.perf_counter() - t1
            slots = max(1, sum(c.nthreads().values()))
            tasks = make_tasks(m, options, settings.group_size, slots)
            say(
                f"[fleet] {m.n_logs} log(s) of {len(m.robots)} robot(s): {len(tasks)} task(s) "
                f"on {slots} worker thread(s)"
            )
            t1 = time.perf_counter()
            results = run_tasks(tasks, c, say)
            timings["replay"] = time.perf_counter() - t1
            where = (
                f"the Dask scheduler {settings.scheduler}"
                if settings.scheduler
                else f"a local Dask cluster of {settings.n_workers} worker(s)"
            )
            workers = slots
    logs = [lr for r in results for lr in r.logs]
    return FleetResult(
        manifest=str(m.path),
        logs=logs,
        tasks=results,
        where=where,
        workers=workers,
        wall=time.perf_counter() - t0,
        timings=timings,
        worker_info=worker_info,
    )


def write_fleet(
    result: FleetResult, outdir: str | Path, fmt: str = "csv", plot: Path | None = None
) -> dict[str, Any]:
    """Write the fleet's outputs into ``outdir``; returns the summary (with ``files``)."""
    import json

    from ursafe.io import write_json, write_text

    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    paths = output_paths(out, fmt)
    if plot is not None:
        paths["plot"] = plot
    events = event_rows(result)
    from ursafe.fleet.report import LOG_COLUMNS, csv_text

    write_events(events, paths["events"], fmt)
    write_text(paths["logs"], csv_text(log_rows(result), LOG_COLUMNS))
    s = summary(result, events)
    write_json(paths["failures"], s["failures"])
    write_text(
        paths["reports"],
        "".join(
            json.dumps({"robot": lr.robot, "log": lr.log, "report": lr.report}, default=_plain)
            + "\n"
            for lr in result.logs
        ),
    )
    plot_fleet(paths["plot"], result, events)
    s["files"] = {k: str(v) for k, v in paths.items()}
    write_json(paths["summary"], s)
    write_text(
        paths["report"], report_markdown(s, {k: Path(v).name for k, v in s["files"].items()})
    )
    return s


def _plain(o: Any) -> Any:
    return o.tolist() if hasattr(o, "tolist") else str(o)
