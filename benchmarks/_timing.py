"""Timing helpers shared by the benchmark modules: interleaved repetitions, medians,
the machine's load.

Two implementations timed a minute apart on a shared machine are not compared: the
load changes between them. :func:`interleaved` runs every contender once per round,
round after round, so that each sees the same load; the ratio is that of the medians.
"""

from __future__ import annotations

import os
import statistics
import time
from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["interleaved", "load_note", "median"]


def interleaved(
    fns: Mapping[str, Callable[[], Any]],
    repeats: int,
    clock: Callable[[], float] = time.perf_counter,
) -> tuple[dict[str, list[float]], dict[str, Any], dict[str, list[Any]]]:
    """Time every function ``repeats`` times, one of each per round.

    Parameters
    ----------
    fns : name -> function of no argument. A function may return a :class:`Measured`
        to report a time it measured itself (e.g. an external program's own timer)
        with its result.
    repeats : rounds.
    clock : the timer (wall clock by default).

    Returns
    -------
    times : name -> the ``repeats`` times [s]. last : name -> the last result.
    measured : name -> the results of every round, for the functions returning
    a :class:`Measured` with ``keep`` (the others' results are not kept: they may be
    large).
    """
    times: dict[str, list[float]] = {k: [] for k in fns}
    last: dict[str, Any] = {}
    measured: dict[str, list[Any]] = {}
    for _ in range(repeats):
        for name, fn in fns.items():
            last.pop(name, None)  # free the previous result before the next run
            t0 = clock()
            out = fn()
            dt = clock() - t0
            if isinstance(out, Measured):
                dt, keep, out = out.seconds, out.keep, out.result
                if keep:
                    measured.setdefault(name, []).append(out)
            times[name].append(dt)
            last[name] = out
    return times, last, measured


class Measured:
    """A result with its own time: see :func:`interleaved`."""

    def __init__(self, seconds: float, result: Any = None, keep: bool = True) -> None:
        self.seconds = float(seconds)
        self.result = result
        #: keep the result of every round (False for large results)
        self.keep = keep


def median(xs: list[float]) -> float:
    return float(statistics.median(xs))


def load_note() -> str:
    """The machine's load average now (1, 5, 15 min) and its core count, as text."""
    try:
        one, five, fifteen = os.getloadavg()
    except OSError:  # pragma: no cover - not available
        return "load average unavailable"
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return f"load average {one:.2f} / {five:.2f} / {fifteen:.2f} on {cores} cores"
