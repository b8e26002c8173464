"""Running the tasks of a fleet: in this process, on a local Dask cluster, or on a
Dask scheduler at an address.

Grouping (:func:`make_tasks`): the logs of each robot, in manifest order, are cut
into groups of ``group_size`` logs (0 = automatic: about four tasks per worker
thread over the fleet, so a slow group does not leave the other workers idle; at most
:data:`MAX_AUTO_GROUP` logs; never a group across two robots). Each group is one task
(:class:`~ursafe.fleet.replay.Task`).

Local cluster (:func:`open_client` without an address): ``workers`` processes of one
thread each (a process per core: the replay is NumPy-bound and holds the GIL between
its vector operations), BLAS/OpenMP pinned to one thread in every worker's
environment, the scheduler's HTTP endpoint on a free port (several clusters can run
side by side). With an address (``tcp://host:8786``): the client waits at most
``connect_timeout`` seconds for the scheduler to answer, then fails.
Dask (``dask.distributed``) is the optional extra ``ursafe[fleet]``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import uuid
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from ursafe.errors import EXIT_INTERNAL, InputError, UrsafeError
from ursafe.fleet.manifest import Manifest
from ursafe.fleet.replay import (
    DetectOptions,
    LogResult,
    Task,
    TaskResult,
    run_task,
    warm_worker,
)

__all__ = [
    "BLAS_ENV",
    "check_address",
    "make_tasks",
    "open_client",
    "prepare_workers",
    "require_dask",
    "run_tasks",
]

#: environment of local workers: one BLAS / OpenMP thread each
BLAS_ENV = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "VECLIB_MAXIMUM_THREADS": "1",
    "NUMEXPR_NUM_THREADS": "1",
}


#: largest automatic group: a lost task costs at most this many logs' replay
MAX_AUTO_GROUP = 32


def require_dask() -> Any:
    """``distributed``, or an error naming the extra to install."""
    try:
        import distributed
    except ImportError:
        raise UrsafeError(
            "ursafe fleet needs Dask (dask.distributed), the optional extra 'fleet': "
            "pip install 'ursafe[fleet]' (or run it with --serial)"
        ) from None
    return distributed


def make_tasks(
    manifest: Manifest,
    options: DetectOptions,
    group_size: int = 0,
    slots: int = 1,
    run_id: str | None = None,
) -> list[Task]:
    """The tasks of a fleet (see the module docstring); ``slots``: worker threads.

    Task keys carry ``run_id`` (default: random), so that two runs on one long-lived
    cluster never share a key (the scheduler would hand one the other's result).
    """
    run_id = run_id or uuid.uuid4().hex[:12]
    if group_size < 0:
        raise InputError(f"group size must be >= 0 (0 = automatic), got {group_size}")
    if group_size == 0:
        group_size = min(MAX_AUTO_GROUP, max(1, math.ceil(manifest.n_logs / (4 * max(1, slots)))))
    tasks = []
    for r in manifest.robots:
        logs = [(lg.path, lg.start) for lg in r.logs]
        for k in range(0, len(logs), group_size):
            tasks.append(
                Task(
                    key=f"ursafe-fleet-{run_id}-{r.name}-{k // group_size + 1}",
                    robot=r.name,
                    model=r.model,
                    thresholds=r.thresholds,
                    logs=tuple(logs[k : k + group_size]),
                    options=options,
                )
            )
    return tasks


def check_address(address: str) -> str:
    """A Dask scheduler address (``tcp://host:port`` or ``host:port``), checked."""
    require_dask()
    from distributed.comm.addressing import get_address_host_port

    try:
        get_address_host_port(address)
    except ValueError as exc:
        raise InputError(f"scheduler address {address!r}: {exc}") from None
    return address


@contextlib.contextmanager
def open_client(
    scheduler: str | None = None,
    workers: int = 2,
    connect_timeout: float = 3.0,
    progress: Callable[[str], None] | None = None,
) -> Iterator[Any]:
    """A ``distributed.Client``: on ``scheduler`` (an address), else on a new local
    cluster of ``workers`` one-thread processes (closed on exit).

    Raises
    ------
    UrsafeError
        Dask missing, or no scheduler answered at ``scheduler`` within ``connect_timeout``.
    """
    distributed = require_dask()
    import dask

    say = progress or (lambda _m: None)
    if not (math.isfinite(connect_timeout) and connect_timeout > 0):
        raise InputError(f"connect timeout must be > 0 s, got {connect_timeout}")
    timeout = f"{connect_timeout}s"
    with dask.config.set(
        {
            "distributed.comm.timeouts.connect": timeout,
            "distributed.nanny.pre-spawn-environ": BLAS_ENV,
        }
    ):
        if scheduler:
            check_address(scheduler)
            say(f"[fleet] connecting to the Dask scheduler at {scheduler}")
            try:
                client = distributed.Client(scheduler, timeout=timeout, set_as_default=False)
            except (OSError, TimeoutError) as exc:
                raise UrsafeError(
                    f"--scheduler {scheduler}: no Dask scheduler answered within "
                    f"{connect_timeout:g} s ({' '.join(str(exc).split())[:160]})"
                ) from None
            try:
                yield client
            finally:
                client.close()
            return
        if workers < 1:
            raise InputError(f"--workers must be >= 1, got {workers}")
        say(f"[fleet] starting a local Dask cluster of {workers} worker(s), 1 thread each")
        cluster = distributed.LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0",
            silence_logs=logging.ERROR,
            env=BLAS_ENV,
        )
        try:
            client = distributed.Client(cluster, set_as_default=False)
            try:
                yield client
            finally:
                client.close()
        finally:
            cluster.close()


def prepare_workers(
    client: Any, timeout: float, scheduler: str | None = None
) -> list[dict[str, Any]]:
    """Wait (at most ``timeout`` s) for a worker, then load the detection code and the
    model code on every worker (:func:`~ursafe.fleet.replay.warm_worker`); returns each
    worker's id and BLAS thread count.

    Raises
    ------
    UrsafeError
        No worker joined the scheduler, or a worker cannot run ursafe.
    """
    where = f"the Dask scheduler {scheduler}" if scheduler else "the local cluster"
    try:
        client.wait_for_workers(1, timeout=timeout)
    except (TimeoutError, OSError):
        raise UrsafeError(
            f"{where} has no worker (none joined within {timeout:g} s); start some with "
            "`dask worker ADDRESS --nthreads 1`"
        ) from None
    try:
        return list(client.run(warm_worker).values())
    except Exception as exc:  # noqa: BLE001 - e.g. ursafe missing on a worker
        raise UrsafeError(
            f"the workers of {where} cannot run ursafe ({type(exc).__name__}: "
            f"{' '.join(str(exc).split())[:200]}); install the same ursafe on every worker"
        ) from None


def _lost(task: Task, exc: BaseException) -> TaskResult:
    """A task whose worker failed (killed, lost): every log of it failed."""
    msg = f"the task failed on the cluster: {type(exc).__name__}: {' '.join(str(exc).split())}"
    if len(task.logs) == 1:
        msg = (
            f"{task.logs[0][0]}: the worker replaying this log alone died or failed "
            f"(a memory limit?): {type(exc).__name__}: {' '.join(str(exc).split())}"
        )
    return TaskResult(
        task.key,
        "?",
        [
            LogResult(task.robot, p, s, EXIT_INTERNAL, "failed", error=msg[:400])
            for p, s in task.logs
        ],
        0.0,
        False,
        "lost",
    )


def _gather(tasks: Sequence[Task], client: Any, report: Callable[[TaskResult], None]
            ) -> dict[str, TaskResult]:  # fmt: skip
    """Run ``tasks`` on ``client``; a task whose worker was lost gets :func:`_lost`."""
    distributed = require_dask()
    results: dict[str, TaskResult] = {}
    futures = {client.submit(run_task, t, key=t.key, pure=False): t for t in tasks}
    try:
        for fut in distributed.as_completed(list(futures), loop=client.loop):
            t = futures[fut]
            try:
                results[t.key] = fut.result()
            except Exception as exc:  # noqa: BLE001 - a lost worker: the rest goes on
                results[t.key] = _lost(t, exc)
            report(results[t.key])
    finally:
        for fut in futures:
            fut.release()
    return results


def _singles(task: Task) -> list[Task]:
    """One task per log of ``task`` (to find which of its logs kills a worker)."""
    return [
        dataclasses.replace(task, key=f"{task.key}-log{k + 1}", logs=(lg,))
        for k, lg in enumerate(task.logs)
    ]


def run_tasks(
    tasks: Sequence[Task],
    client: Any | None = None,
    progress: Callable[[str], None] | None = None,
) -> list[TaskResult]:
    """Run ``tasks`` on ``client`` (a ``distributed.Client``), or here when it is None.

    Results come back in the order of ``tasks`` whatever the order they finish in.
    A task whose worker is lost (killed by a memory limit, crashed) is run again one
    log per task, so that only the log that kills a worker is marked failed, not the
    other logs of its task (each log replays the same alone as in a group).
    """
    say = progress or (lambda _m: None)
    n_logs = sum(len(t.logs) for t in tasks)
    done_logs = done_tasks = 0
    results: dict[str, TaskResult] = {}

    def report(res: TaskResult) -> None:
        nonlocal done_logs, done_tasks
        done_logs += len(res.logs)
        done_tasks += 1
        bad = sum(lr.status == "failed" for lr in res.logs)
        say(
            f"[fleet] {done_tasks}/{len(tasks)} tasks, {done_logs}/{n_logs}"
            f" logs ({res.key} on {res.worker}, {res.seconds:.1f} s"
            + (f", {bad} failed" if bad else "")
            + ")"
        )

    if client is None:
        for t in tasks:
            res = run_task(t)
            report(res)
            results[t.key] = res
        return [results[t.key] for t in tasks]
    results = _gather(tasks, client, report)
    lost = [t for t in tasks if results[t.key].replay == "lost" and len(t.logs) > 1]
    if lost:
        say(
            f"[fleet] {len(lost)} task(s) lost their worker: their "
            f"{sum(len(t.logs) for t in lost)} log(s) replayed one per task, so that only"
            " a log that kills a worker fails"
        )
        singles = {t.key: _singles(t) for t in lost}
        again = _gather([s for v in singles.values() for s in v], client, lambda _r: None)
        for t in lost:
            parts = [again[s.key] for s in singles[t.key]]
            results[t.key] = TaskResult(
                t.key,
                ",".join(sorted({r.worker for r in parts})),
                [r.logs[0] for r in parts],
                sum(r.seconds for r in parts),
                any(r.model_loaded for r in parts),
                "+".join(sorted({r.replay for r in parts})) + " (isolated)",
                sum(r.cpu_seconds for r in parts),
            )
    return [results[t.key] for t in tasks]
