"""Many logs at once: the observers' batch replay across logs (a fleet's day).

:func:`replay_logs` replays every log of a list through several observers. The model
terms of each log are computed in batch (optionally ``workers`` threads, one log per
task: the generated kernels spend their time in NumPy loops that release the GIL, and
each thread has its own work arrays), then each observer runs all logs of a group in
one call of :meth:`~ursafe.observers.base.Observer.replay_many`, which stacks them on a
leading batch axis (logs x joints) so that the Python-level cost of a time step is
paid once for all logs. The results equal :meth:`Observer.replay` log by log (to
rounding). Logs are processed in groups of ``group`` to bound the memory of the model
terms (the inertia matrices of 100 logs of 60 s at 500 Hz take 860 MB).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ursafe.errors import InputError
from ursafe.observers.base import LogTerms, Observer, check_times

if TYPE_CHECKING:
    from ursafe.experiment.log import Log

__all__ = ["LogInput", "log_input", "replay_logs"]

#: Default number of logs replayed together.
GROUP = 32


@dataclass(frozen=True)
class LogInput:
    """One log as the observers read it: time [s], positions, velocities, torques [N m]."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray


def _touch(terms: LogTerms, names: Sequence[str]) -> LogTerms:
    for name in names:
        getattr(terms, name)
    return terms


def replay_logs(
    observers: Mapping[str, Observer],
    logs: Sequence[LogInput],
    workers: int = 1,
    group: int = GROUP,
) -> list[dict[str, np.ndarray]]:
    """Estimates of every observer for every log: one ``{label: (N_i, n)}`` per log.

    Parameters
    ----------
    observers : label -> observer (all of the same model).
    logs : the logs (:class:`LogInput`).
    workers : threads computing the model terms (1: none); the result does not
        depend on it.
    group : logs replayed together (bounds the memory).

    Raises
    ------
    InputError
        Malformed log (shapes, times) or a failed replay; the message names the log's
        position in the list.
    """
    if workers < 1:
        raise InputError(f"workers must be >= 1, got {workers}")
    if group < 1:
        raise InputError(f"group must be >= 1, got {group}")
    obs = list(observers.items())
    models = {id(o.model) for _, o in obs}
    if len(models) > 1:
        raise InputError("replay_logs: the observers must share one model")
    out: list[dict[str, np.ndarray]] = [{} for _ in logs]
    if not obs or not logs:
        return out
    model = obs[0][1].model
    names = list(dict.fromkeys(name for _, o in obs for name in o.terms_used))
    pool = ThreadPoolExecutor(workers) if workers > 1 else None
    try:
        for start in range(0, len(logs), group):
            chunk = logs[start : start + group]
            ts, terms = [], []
            for k, lg in enumerate(chunk, start):
                try:
                    t = check_times(lg.t)
                    terms.append(LogTerms(model, lg.q, lg.qd, lg.tau, t))
                except InputError as exc:
                    raise InputError(f"log {k}: {exc}") from None
                ts.append(t)
            if pool is not None:
                terms = list(pool.map(lambda tm: _touch(tm, names), terms))
            for label, o in obs:
                est = o.replay_many(ts, terms)
                for k, e in enumerate(est):
                    out[start + k][label] = e
            del terms
    finally:
        if pool is not None:
            pool.shutdown()
    return out


def log_input(log: Log, gains: np.ndarray) -> LogInput:
    """A :class:`~ursafe.experiment.log.Log` as observer input (tau = diag(K) i, Eq. 9)."""
    cur = np.asarray(log.current, dtype=float)
    if cur.ndim != 2 or cur.shape[1] != gains.size:
        raise InputError(f"current has shape {cur.shape}, expected (N, {gains.size})")
    return LogInput(np.asarray(log.t, dtype=float), log.q, log.qd, cur * gains)
