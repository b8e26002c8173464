"""What a worker runs: one task = a group of logs of one robot through ``detect``.

A :class:`Task` holds only paths and settings (a few hundred bytes pickled); the
worker opens the model, the thresholds and every log itself (h5py handles do not
travel between processes), replays the logs with :func:`replay_group` -- exactly
the library call behind ``ursafe detect`` -- and sends back one :class:`LogResult`
per log (the detect report, or the error of a log that failed). The model
(``model.json`` -> :class:`~ursafe.observers.RobotDynamics`, and with it the
generated model code) is loaded once per worker process and kept in a cache keyed
by the file's path, size and modification time; BLAS runs single-threaded inside a
task (one task per worker thread, so the workers do not oversubscribe the cores).
"""

from __future__ import annotations

import inspect
import os
import socket
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ursafe.detection.settings import DetectionSettings
from ursafe.errors import (
    EXIT_BAD_INPUT,
    EXIT_COLLISION,
    EXIT_INTERNAL,
    EXIT_NOT_EVALUATED,
    EXIT_OK,
    UrsafeError,
)

if TYPE_CHECKING:
    from ursafe.experiment.log import Log
    from ursafe.observers.dynamics import DynamicsModel
    from ursafe.settings import Settings

__all__ = [
    "DetectOptions",
    "LogResult",
    "Task",
    "TaskResult",
    "error_exit_code",
    "replay_group",
    "run_task",
    "warm_worker",
]

#: logs of a task opened and replayed together (bounds a worker's memory)
LOAD_BATCH = 8
#: status of a log by its exit code
STATUS = {0: "clear", 1: "collision", 3: "not evaluated"}


@dataclass(frozen=True)
class DetectOptions:
    """The settings of ``ursafe detect`` that a fleet replay uses.

    ``detection``: the ``[detection]`` settings (:class:`DetectionSettings`, one place for
    their defaults). ``friction_eps``: None = the thresholds file's (as ``detect``
    without ``--friction-eps``); 0 = sign. ``config_dual``: the config's dual detectors,
    used for a thresholds file without its own ``dual`` list (as ``detect``), from
    ``detection``.
    """

    detection: DetectionSettings = field(default_factory=DetectionSettings)
    labels: tuple[str, ...] = ()
    friction_eps: float | None = None

    @property
    def config_dual(self) -> list[list[str]]:
        """The config's dual detectors (``[detection] dual``) as label pairs."""
        from ursafe.detection.specs import parse_dual

        return [list(parse_dual(d)) for d in self.detection.dual]

    @classmethod
    def from_config(cls, settings: Settings, **overrides: Any) -> DetectOptions:
        """Options from the typed config (the defaults of ``ursafe detect``);
        ``overrides`` (``labels``, ``friction_eps``) that are not None win."""
        values: dict[str, Any] = {"detection": DetectionSettings.from_config(settings)}
        values.update({k: v for k, v in overrides.items() if v is not None})
        values["labels"] = tuple(values.get("labels", ()))
        opts = cls(**values)
        _ = opts.config_dual  # a bad [detection] dual fails here, not on a worker
        return opts


@dataclass(frozen=True)
class Task:
    """A group of logs of one robot (sent to a worker)."""

    key: str
    robot: str
    model: str
    thresholds: str
    logs: tuple[tuple[str, str | None], ...]  # (path, start)
    options: DetectOptions


@dataclass
class LogResult:
    """The outcome of one log: the detect ``report`` or the ``error`` (then ``report`` None)."""

    robot: str
    log: str
    start: str | None
    exit_code: int
    status: str
    report: dict[str, Any] | None = None
    error: str | None = None
    notes: list[str] = field(default_factory=list)


@dataclass
class TaskResult:
    """What a task sends back: its logs' results and where and how it ran."""

    key: str
    worker: str
    logs: list[LogResult]
    seconds: float
    model_loaded: bool
    replay: str
    cpu_seconds: float = 0.0


def error_exit_code(exc: BaseException) -> int:
    """The exit code of an error (the table of :mod:`ursafe.errors`)."""
    if isinstance(exc, UrsafeError):
        return int(exc.exit_code)
    if isinstance(exc, OSError | ValueError | KeyError):  # unreadable / malformed input
        return EXIT_BAD_INPUT
    return EXIT_INTERNAL


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if isinstance(exc, UrsafeError) else f"{type(exc).__name__}: {text}"


def report_exit_code(report: dict[str, Any]) -> int:
    """Exit code of one evaluated log's report, as ``ursafe detect`` exits: the report's
    own ``exit_code`` if it states one, else 1 when any thresholded detector (one of the
    file's, a dual detector, the thresholded baseline) has an event, else 0; 3 when a
    labelled collision lies in a span not evaluated (its coverage says so)."""
    code = report.get("exit_code")
    if isinstance(code, int) and not isinstance(code, bool):
        return code
    found = bool(report.get("events")) or any(
        c.get("events") for c in (report.get("combos") or {}).values()
    )
    base = report.get("baseline") or {}
    found = found or bool(base.get("thresholded") and base.get("events"))
    from ursafe.detection.coverage import coverage_exit_code

    return coverage_exit_code(report.get("coverage"), EXIT_COLLISION if found else EXIT_OK)


# --------------------------------------------------------------------------- worker caches

#: per-process caches (a worker process keeps them between tasks)
_MODELS: dict[tuple[Any, ...], tuple[Any, np.ndarray, np.ndarray]] = {}
_THRESHOLDS: dict[tuple[Any, ...], dict[str, Any]] = {}


def _file_key(path: str) -> tuple[str, int, int]:
    st = os.stat(path)
    return (str(Path(path).resolve()), st.st_size, st.st_mtime_ns)


def cached_model(path: str, eps: float | None) -> tuple[tuple[Any, np.ndarray, np.ndarray], bool]:
    """``((model, gains, pi), loaded_now)`` of ``model.json``, once per process."""
    from ursafe.estimation.model_file import load_model

    key = (*_file_key(path), eps)
    if key in _MODELS:
        return _MODELS[key], False
    from ursafe.io import malformed_as_input_error

    with malformed_as_input_error(path, "model file"):
        mf = load_model(path)
    _MODELS[key] = (mf.dynamics(eps), mf.drive_gains, mf.pi)
    return _MODELS[key], True


def cached_thresholds(path: str) -> dict[str, Any]:
    """:func:`~ursafe.detection.thresholds.file.read_thresholds`, once per process and file."""
    from ursafe.detection.thresholds.file import read_thresholds

    key = _file_key(path)
    if key not in _THRESHOLDS:
        from ursafe.io import malformed_as_input_error

        with malformed_as_input_error(path, "thresholds file"):
            _THRESHOLDS[key] = read_thresholds(path)
    return _THRESHOLDS[key]


def detect_settings(
    th: dict[str, Any], options: DetectOptions
) -> tuple[float | None, list[list[str]] | None]:
    """``(friction_eps, combos)`` exactly as ``ursafe detect`` chooses them."""
    if options.friction_eps is None:
        eps = th.get("friction_eps")
    else:
        eps = options.friction_eps if options.friction_eps > 0 else None
    if th.get("dual"):
        combos = None  # the file's
    else:
        combos = [list(c) for c in options.config_dual if all(lab in th["detectors"] for lab in c)]
    return eps, combos


# --------------------------------------------------------------------------- replay


def replay_group(
    model: DynamicsModel,
    gains: np.ndarray,
    thresholds: dict[str, Any],
    logs: Sequence[tuple[str, Log]],
    options: DetectOptions,
    pi: np.ndarray | None = None,
    combos: Sequence[Sequence[str]] | None = None,
) -> tuple[list[dict[str, Any] | BaseException], str]:
    """Replay a group of logs of one robot; one detect report (or the error) per log.

    Each report is :func:`~ursafe.detection.engine.detect_log` of the log with the
    settings of ``ursafe detect``, as a dict
    (:meth:`~ursafe.detection.report.DetectionReport.to_dict`). A many-logs-at-once
    replay ``ursafe.detection.engine.detect_logs`` is used when the library has it (its
    reports are those of ``detect_log`` per log); if it raises, the group is replayed
    log by log so that only the failing log carries the error.

    Returns
    -------
    reports : per log, the report dict or the exception. replay : the function used.
    """
    from ursafe.detection import engine

    kwargs: dict[str, Any] = {
        "labels": list(options.labels) or None,
        "settings": options.detection,
        "pi": pi,
        "combos": combos,
    }
    batch = getattr(engine, "detect_logs", None)
    if batch is not None and len(logs) > 1:
        try:
            accepted: Mapping[str, inspect.Parameter] = inspect.signature(batch).parameters
        except (TypeError, ValueError):
            accepted = {}
        wanted = {**kwargs, "log_names": [name for name, _ in logs]}
        if "errors" in accepted:
            wanted["errors"] = "report"  # a failing log gets its error, the others go on
        # only when it takes every setting of detect_log: the reports must be the same
        takes_any = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in accepted.values())
        if takes_any or all(k in accepted for k in wanted):
            try:
                got = batch(model, gains, [lg for _, lg in logs], thresholds, **wanted)
            except Exception:  # noqa: BLE001 - replayed log by log below, errors per log
                got = None
            if got is not None and len(got) == len(logs):
                reports: list[dict[str, Any] | BaseException] = []
                for r in got:
                    r = r[0] if isinstance(r, tuple) else r
                    r = r if isinstance(r, dict) else r.to_dict()
                    if "error" in r and "events" not in r:
                        exc = UrsafeError(str(r["error"]))
                        exc.exit_code = int(r.get("exit_code", EXIT_BAD_INPUT))
                        reports.append(exc)
                    else:
                        reports.append(r)
                return reports, "detect_logs"
    out: list[dict[str, Any] | BaseException] = []
    for name, log in logs:
        try:
            report, _ = engine.detect_log(model, gains, log, thresholds, log_name=name, **kwargs)
            out.append(report.to_dict())
        except Exception as exc:  # noqa: BLE001 - a bad log is recorded, the rest goes on
            out.append(exc)
    return out, "detect_log"


def _failed(task: Task, path: str, start: str | None, exc: BaseException) -> LogResult:
    """A log without a report: ``not evaluated`` (exit 3, too little coverage) or ``failed``."""
    code = error_exit_code(exc)
    msg = _one_line(exc)
    return LogResult(
        robot=task.robot,
        log=path,
        start=start,
        exit_code=code,
        status="not evaluated" if code == EXIT_NOT_EVALUATED else "failed",
        error=msg if path in msg else f"{path}: {msg}",
    )


def blas_threads() -> int | None:
    """The BLAS thread count of this process (None if no BLAS is loaded)."""
    from threadpoolctl import threadpool_info

    counts = [d["num_threads"] for d in threadpool_info() if d.get("user_api") == "blas"]
    return max(counts) if counts else None


def warm_worker() -> dict[str, Any]:
    """Import the detection code and load the default robot's generated model code in
    this process (run once on every worker before the tasks); returns the worker's id
    and its BLAS thread count."""
    from ursafe.detection import engine  # noqa: F401 - imported for its side effect
    from ursafe.model import load_robot

    load_robot()
    return {"worker": f"{socket.gethostname()}:{os.getpid()}", "blas_threads": blas_threads()}


def run_task(task: Task) -> TaskResult:
    """Run one task (on a worker, or in this process): open, replay, report."""
    from ursafe.estimation.model_file import check_log_robot
    from ursafe.experiment.importers import load_any_log
    from ursafe.trajectory._blas import single_threaded_blas

    t0, c0 = time.perf_counter(), time.process_time()
    worker = f"{socket.gethostname()}:{os.getpid()}"
    with single_threaded_blas():
        try:
            th = cached_thresholds(task.thresholds)
            eps, combos = detect_settings(th, task.options)
            (model, gains, pi), loaded = cached_model(task.model, eps)
        except Exception as exc:  # noqa: BLE001 - the robot's files: every log fails with it
            where = exc if isinstance(exc, UrsafeError) else RuntimeError(_one_line(exc))
            return TaskResult(
                task.key,
                worker,
                [_failed(task, p, s, where) for p, s in task.logs],
                time.perf_counter() - t0,
                False,
                "none",
            )
        results: dict[int, LogResult] = {}
        hows = set()
        for b in range(0, len(task.logs), LOAD_BATCH):  # bounded memory: a few logs at a time
            loaded_logs: list[tuple[str, Any]] = []
            index: list[int] = []
            notes: dict[int, list[str]] = {}
            for k in range(b, min(b + LOAD_BATCH, len(task.logs))):
                path, start = task.logs[k]
                try:
                    log, notes[k] = load_any_log(path)
                    check_log_robot(task.model, log, path)
                    loaded_logs.append((path, log))
                    index.append(k)
                except Exception as exc:  # noqa: BLE001 - recorded, the rest goes on
                    results[k] = _failed(task, path, start, exc)
            reports, how = replay_group(model, gains, th, loaded_logs, task.options, pi, combos)
            hows.add(how)
            for k, (path, log), rep in zip(index, loaded_logs, reports, strict=True):
                start = task.logs[k][1] or _log_start(log)
                if isinstance(rep, BaseException):
                    results[k] = _failed(task, path, start, rep)
                    continue
                code = report_exit_code(rep)
                results[k] = LogResult(
                    robot=task.robot,
                    log=path,
                    start=start,
                    exit_code=code,
                    status=STATUS.get(code, "failed"),
                    report=rep,
                    notes=notes.get(k, []),
                )
            del loaded_logs
        how = "+".join(sorted(hows)) or "none"
    ordered = [results[k] for k in range(len(task.logs))]
    return TaskResult(
        task.key,
        worker,
        ordered,
        time.perf_counter() - t0,
        loaded,
        how,
        time.process_time() - c0,
    )


def _log_start(log: Log) -> str | None:
    """The log's own ``start_time`` attribute (ISO 8601), if valid."""
    value = getattr(log, "attrs", {}).get("start_time")
    if not value:
        return None
    from ursafe.errors import InputError
    from ursafe.workflows.fleet_sim import start_time

    try:
        return start_time(str(value)).isoformat()
    except InputError:
        return None
