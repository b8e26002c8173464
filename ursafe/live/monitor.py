"""The live loop behind ``ursafe monitor`` and ``ursafe record``.

:func:`run_live` polls a source (:class:`~ursafe.live.rtde.RTDESource`, or anything
with the same ``connect / connected / timestamp / read / close`` methods) as fast as
it can, and for every *new* sample (by its controller time stamp,
:class:`~ursafe.live.stats.StreamStats`):

1. steps the :class:`~ursafe.live.detector.LiveDetector` (if any) and measures the
   latency from the moment the poll saw the sample to the decision;
2. appends it to the :class:`~ursafe.live.recorder.LogRecorder` (if any);
3. calls ``on_onset`` for each collision declared, ``on_event`` for each event closed.

When no new sample arrives for ``stall_timeout`` seconds and the client reports
the connection lost, the loop flushes the recording, closes the open events,
reports ``connection lost``, closes the recording (a complete file while it
waits), and tries to connect again every ``retry_every``
seconds (up to ``reconnect_timeout``); once back, the observers start again with
the warm-up (``reconnected``). A recording continues in the same file when the
controller's time goes on increasing (a network loss), and in a new part file
``NAME.partK.h5`` when it went back (the controller restarted).
"""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ursafe.detection.events import Event
from ursafe.errors import CoverageError
from ursafe.live.detector import LiveDetector
from ursafe.live.events import Onset
from ursafe.live.recorder import LogRecorder
from ursafe.live.stats import StreamStats

__all__ = ["LiveResult", "run_live"]


@dataclass
class LiveResult:
    """What a live session did: counters, events, per-sample latencies [s], files."""

    stats: StreamStats
    events: list[Event] = field(default_factory=list)
    onsets: list[Onset] = field(default_factory=list)
    latencies: np.ndarray = field(default_factory=lambda: np.zeros(0))
    recordings: list[str] = field(default_factory=list)
    stop_reason: str = ""

    def latency_summary(self) -> dict[str, float | None]:
        """p50 / p99 / max latency in ms (None without samples)."""
        lat = self.latencies
        if lat.size == 0:
            return {"p50_ms": None, "p99_ms": None, "max_ms": None}
        return {
            "p50_ms": float(np.percentile(lat, 50) * 1e3),
            "p99_ms": float(np.percentile(lat, 99) * 1e3),
            "max_ms": float(lat.max() * 1e3),
        }


def _part_path(path: Path, k: int) -> Path:
    return path.with_name(f"{path.stem}.part{k}{path.suffix}")


def _stop_requests() -> tuple[threading.Event, Callable[[], None]]:
    """``(flag, restore)``: Ctrl-C (SIGINT) and SIGTERM set ``flag`` until ``restore()``.

    The session loop checks the flag between samples and ends there, cleanly. A handler
    that raised ``KeyboardInterrupt`` could raise it anywhere -- inside a library's
    callback that swallows it (a weakref finaliser did), and the session went on. Outside
    the main thread (where handlers cannot be installed) only Ctrl-C's own
    ``KeyboardInterrupt`` ends the session.
    """
    flag = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        return flag, lambda: None
    sigs = (signal.SIGINT, signal.SIGTERM)
    old = {s: signal.getsignal(s) for s in sigs}

    def handler(signum: int, frame: Any) -> None:  # noqa: ARG001 - signal signature
        flag.set()

    for s in sigs:
        signal.signal(s, handler)

    def restore() -> None:
        for s, h in old.items():
            signal.signal(s, h)

    return flag, restore


def run_live(
    source: Any,
    period: float | None = None,
    detector: LiveDetector | None = None,
    record: Callable[[Path], LogRecorder] | None = None,
    record_path: Path | None = None,
    duration: float | None = None,
    max_samples: int | None = None,
    idle_exit: float | None = None,
    stall_timeout: float = 0.25,
    reconnect: bool = True,
    reconnect_timeout: float | None = None,
    retry_every: float = 1.0,
    poll_sleep: float = 1e-4,
    on_onset: Callable[[Onset, float], None] | None = None,
    on_event: Callable[[Event], None] | None = None,
    on_status: Callable[[str], None] | None = None,
    clock: Callable[[], float] = time.perf_counter,
) -> LiveResult:
    """Receive, detect and record until a stop condition (see the module docstring).

    Parameters
    ----------
    source : connected or not; :meth:`connect` is called first.
    period : the controller's sample period [s] (1 / RTDE frequency); estimated from
        the first two time stamps when None.
    detector : None for a plain recording.
    record, record_path : a recorder factory and the recording's path (both or neither).
    duration : stop after this many seconds of wall-clock time.
    max_samples : stop after this many new samples.
    idle_exit : stop when the connection is alive but no new sample came for this
        long (e.g. the end of a replay).
    stall_timeout : no new sample for this long -> check the connection.
    reconnect, reconnect_timeout, retry_every : what to do when it is lost.
    poll_sleep : pause between polls [s].
    on_onset(onset, latency_s), on_event(event), on_status(message) : callbacks.

    Raises
    ------
    CoverageError
        Never connected, or lost and not back within ``reconnect_timeout``.
    KeyboardInterrupt
        Not raised: Ctrl-C ends the session cleanly (``stop_reason = "interrupted"``).
    """
    say = on_status or (lambda m: None)
    stats = StreamStats(period=period)
    res = LiveResult(stats=stats)
    lat: list[float] = []
    rec: LogRecorder | None = None
    part = 1
    rec_last_t = -np.inf

    def open_recorder(path: Path) -> LogRecorder:
        res.recordings.append(str(path))
        return record(path)  # type: ignore[misc]

    def emit(events: list[Event]) -> None:
        for ev in events:
            res.events.append(ev)
            if on_event:
                on_event(ev)

    def connect(deadline: float | None) -> bool:
        first = True
        while True:
            if stop.is_set():
                raise KeyboardInterrupt  # here, between attempts: ends the session cleanly
            try:
                source.connect()
                return True
            except ConnectionError as exc:
                if first:
                    say(f"cannot connect: {exc}; retrying every {retry_every:g} s")
                    first = False
            if deadline is not None and clock() >= deadline:
                return False
            time.sleep(retry_every)

    t_start = clock()
    stop, restore_signals = _stop_requests()
    try:
        if not connect(None if reconnect_timeout is None else t_start + reconnect_timeout):
            raise CoverageError(f"{getattr(source, 'host', 'source')}: could not connect")
        say("connected")
        last_new = clock()
        last_ts: float | None = None
        while True:
            if stop.is_set():
                raise KeyboardInterrupt  # Ctrl-C / SIGTERM, seen between two samples
            now = clock()
            if duration is not None and now - t_start >= duration:
                res.stop_reason = "duration"
                break
            ts = source.timestamp()
            if ts == last_ts or ts != ts:  # nothing new (NaN: nothing yet)
                idle = now - last_new
                if idle >= stall_timeout and not source.connected():
                    # the connection is gone: close what is open, then reconnect
                    emit(detector.reset() if detector else [])
                    if rec is not None:
                        rec.close()  # a complete, valid file while we wait
                    say(
                        f"connection lost after t = {last_ts:.3f} s "
                        f"({stats.received} samples so far); reconnecting"
                    )
                    if not reconnect:
                        res.stop_reason = "connection lost"
                        break
                    deadline = None if reconnect_timeout is None else clock() + reconnect_timeout
                    if not connect(deadline):
                        res.stop_reason = "connection lost"
                        raise CoverageError(
                            f"{getattr(source, 'host', 'source')}: connection lost and not back "
                            f"within {reconnect_timeout:g} s"
                        )
                    stats.restart()
                    last_ts = None
                    last_new = clock()
                    warm = f", warm-up {detector.warmup:g} s" if detector else ""
                    say(f"reconnected; observers reset{warm}")
                    continue
                if idle_exit is not None and idle >= idle_exit:
                    res.stop_reason = "idle"
                    break
                if poll_sleep > 0:
                    time.sleep(poll_sleep)
                continue
            seen = clock()
            sample = source.read()
            ts = sample["t"]
            kind = stats.see(ts, seen)
            last_ts = ts
            if kind != "new":
                continue
            last_new = seen
            if detector is not None:
                d = detector.step(
                    ts, sample["q"], sample["qd"], sample["current"], sample.get("current_target")
                )
                latency = clock() - seen
                lat.append(latency)
                for o in d.onsets:
                    res.onsets.append(o)
                    if on_onset:
                        on_onset(o, latency)
                emit(d.closed)
            if record is not None and record_path is not None:
                if rec is None or ts <= rec_last_t:
                    if rec is not None:
                        rec.close()
                        part += 1
                        say(f"the controller's clock went back: recording goes on in part {part}")
                    rec = open_recorder(record_path if part == 1 else _part_path(record_path, part))
                elif rec.closed:
                    rec.reopen()
                rec.append(sample)
                rec_last_t = ts
            if max_samples is not None and stats.received >= max_samples:
                res.stop_reason = "samples"
                break
    except KeyboardInterrupt:
        res.stop_reason = "interrupted"
    finally:
        restore_signals()
        if detector is not None:
            emit(detector.finish())
        if rec is not None:
            rec.close()
        try:
            source.close()
        except Exception:  # noqa: BLE001 - closing a dead client must not mask the result
            pass
    res.latencies = np.asarray(lat)
    return res
