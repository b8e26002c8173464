"""The live loop behind ``ursafe monitor`` and ``ursafe record``.

**The rule.** The monitor evaluates every sample it is given, or says at once and
loudly that it does not (docs/monitor.md, "What is not evaluated"). :func:`run_live`
polls a source (:class:`~ursafe.live.rtde.RTDESource`,
:class:`~ursafe.live.rtde_socket.SocketRTDESource`, or anything with the same
``connect / connected / timestamp / read / close`` methods) and, for every *new*
sample (by its controller time stamp, :class:`~ursafe.live.stats.StreamStats`):

1. checks it (:func:`check_sample`: finite, within the plausibility limits of
   :data:`ursafe.experiment.log.PLAUSIBLE_LIMITS`). An invalid sample never reaches
   the observers: it is counted, reported (``on_fault``), not recorded, and the
   observers are re-initialised (a new warm-up), so their state is never poisoned;
2. checks its time stamp: one older than the last (the controller's clock went back,
   e.g. a restart, without a reconnection) or more than ``stall_timeout`` ahead of it
   is handled as a reconnection (reported, counted, observers reset, the recording
   goes on in a new part file when the clock went back);
3. steps the :class:`~ursafe.live.detector.LiveDetector` (if any), measures the
   latency from the moment the poll saw the sample to the decision, and calls
   ``on_onset`` / ``on_event`` for each collision declared / event closed; an
   estimate that is not finite re-initialises the detector too (reported);
4. appends it to the :class:`~ursafe.live.recorder.LogRecorder` (if any).

**The stream deadline.** No new sample for ``stall_timeout`` seconds (wall clock; 0.25 s,
125 periods at 500 Hz), whatever the client says about the link (a half-open
connection, a stall in the middle of a packet), or a client error (what came is not
RTDE): the stream is *lost*. At once: reported, counted, the open events closed, the
recording closed (a complete, valid file while the monitor waits), the connection
closed and tried again every ``retry_every`` s (up to ``reconnect_timeout``); once a
sample comes again, the observers start again with the warm-up. The recording goes
on in the same file when the controller's time went on, in ``NAME.partK.h5`` when it
went back.

Every span not evaluated (the warm-ups, a lost stream, invalid samples, clock jumps)
is a :class:`Span` of :attr:`LiveResult.not_evaluated`; :attr:`LiveResult.exit_code`
is 3 (not evaluated) when no sample was received or a fault span exists, 1 when a
collision was found, the more severe of both by :func:`ursafe.errors.most_severe`.
"""

from __future__ import annotations

import gc
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ursafe.detection.coverage import DEFAULT_MAX_GAP_SAMPLES, step_cover
from ursafe.detection.events import Event
from ursafe.errors import EXIT_COLLISION, EXIT_DRIFT, EXIT_NOT_EVALUATED, EXIT_OK, most_severe
from ursafe.experiment.log import N_JOINTS, PLAUSIBLE_LIMITS
from ursafe.live.detector import Decision, LiveDetector
from ursafe.live.events import Onset
from ursafe.live.recorder import LogRecorder
from ursafe.live.stats import StreamStats
from ursafe.model.payload import sample_payload

__all__ = ["LiveResult", "Span", "check_sample", "run_live"]

#: Sample fields checked by :func:`check_sample` (RTDE name in messages).
_CHECKED = {
    "q": "actual_q",
    "qd": "actual_qd",
    "current": "actual_current",
    "current_target": "target_current",
    "torque_target": "target_moment",
}


def check_sample(sample: dict[str, Any]) -> str | None:
    """Why ``sample`` cannot be evaluated (``"actual_current joint 1 = nan"``), or None.

    A sample is valid when its time stamp is finite and within ``|t| <= 1e10`` s and
    ``q``, ``qd``, ``current`` (and ``current_target``, ``torque_target`` when present)
    are finite vectors within :data:`ursafe.experiment.log.PLAUSIBLE_LIMITS` -- the
    limits every log reader applies, so a recording always reads back.
    """
    t = sample.get("t")
    try:
        t = float(t)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return f"timestamp = {t!r}"
    if not np.isfinite(t) or abs(t) > PLAUSIBLE_LIMITS["t"]:
        return f"timestamp = {t!r}"
    for key, rtde in _CHECKED.items():
        if key not in sample or sample[key] is None:
            if key in ("q", "qd", "current"):
                return f"{rtde} missing"
            continue
        try:
            x = np.asarray(sample[key], dtype=float).reshape(-1)
        except (TypeError, ValueError):
            return f"{rtde} is not numeric"
        if x.size != N_JOINTS:
            return f"{rtde} has {x.size} values, not {N_JOINTS}"
        if np.abs(x).max() <= PLAUSIBLE_LIMITS[key]:  # the usual case (False for a NaN)
            continue
        bad = ~np.isfinite(x) | (np.abs(np.nan_to_num(x, nan=0.0)) > PLAUSIBLE_LIMITS[key])
        if np.any(bad):
            j = int(np.flatnonzero(bad)[0])
            v = float(x[j])
            limit = f" (limit {PLAUSIBLE_LIMITS[key]:g})" if np.isfinite(v) else ""
            return f"{rtde} joint {j + 1} = {v!r}{limit}"
    return None


#: the reason of a span of samples the stream's time stamps say were sent and never came
MISSED = "missed samples"
#: missed samples within this many seconds of the last ones extend its span (one line)
MISSED_MERGE = 1.0


@dataclass
class Span:
    """A span that was not evaluated.

    ``t_from`` / ``t_to``: controller time stamps [s] (None: before the first sample /
    to the end of the session); ``wall_from`` / ``wall_to``: seconds since the session
    started; ``fault``: a fault of the stream (exit 3), not a warm-up the thresholds
    file asks for or the end of a replay.
    """

    reason: str
    t_from: float | None
    t_to: float | None
    wall_from: float
    wall_to: float | None = None
    fault: bool = True
    count: int = 1

    def to_dict(self) -> dict[str, Any]:
        def r(x: float | None) -> float | None:
            return None if x is None else round(float(x), 6)

        return {
            "reason": self.reason,
            "t_from": r(self.t_from),
            "t_to": r(self.t_to),
            "wall_from": r(self.wall_from),
            "wall_to": r(self.wall_to),
            "fault": self.fault,
            "count": self.count,
        }

    def text(self) -> str:
        a = "the start" if self.t_from is None else f"{self.t_from:.3f} s"
        b = "the end" if self.t_to is None else f"{self.t_to:.3f} s"
        n = f", {self.count} samples" if self.count > 1 else ""
        return f"{a} .. {b} ({self.reason}{n})"


@dataclass
class LiveResult:
    """What a live session did: counters, events, per-sample latencies [s], files, and
    what was not evaluated."""

    stats: StreamStats
    events: list[Event] = field(default_factory=list)
    onsets: list[Onset] = field(default_factory=list)
    latencies: np.ndarray = field(default_factory=lambda: np.zeros(0))
    recordings: list[str] = field(default_factory=list)
    stop_reason: str = ""
    #: samples evaluated: stepped through every detector after its warm-up (without a
    #: detector: recorded)
    evaluated: int = 0
    not_evaluated: list[Span] = field(default_factory=list)
    #: seconds the session lasted (wall clock)
    wall_time: float = 0.0
    #: time stamps of the first and the last sample evaluated or recorded (None: none)
    t_first: float | None = None
    t_last: float | None = None
    #: the controller's payload changes the detector followed: ``{"t", "payload"}``
    payload_changes: list[dict[str, Any]] = field(default_factory=list)
    #: the detectors' drift reports at the end (:class:`~ursafe.detection.drift.DriftReport`
    #: dicts): findings give exit 6 when nothing worse happened
    drift: list[dict[str, Any]] = field(default_factory=list)
    #: evaluated time [s] by :func:`~ursafe.detection.coverage.step_cover` (``detect``'s
    #: definition, on the stream's time stamps) and the samples the time stamps say were
    #: sent inside the evaluated windows and never evaluated (missed)
    evaluated_time: float = 0.0
    missed_evaluated: int = 0

    def coverage(self) -> dict[str, Any]:
        """What the session covered, as ``detect`` defines it (docs/formats.md,
        "Coverage"): ``fraction`` = evaluated time / the span of the stream's time
        stamps; ``sent`` = samples the time stamps say the controller sent (received +
        missed); ``missed`` those of them inside an evaluated window the monitor never
        saw (they lower ``fraction``: each covers nothing)."""
        span = 0.0
        if self.t_first is not None and self.t_last is not None:
            span = max(self.t_last - self.t_first, 0.0)
        frac = min(self.evaluated_time / span, 1.0) if span > 0 else 0.0
        return {
            "fraction": frac if self.evaluated else 0.0,
            "evaluated_time": self.evaluated_time,
            "span": span,
            "sent": self.stats.received + self.stats.missed,
            "missed": self.missed_evaluated,
        }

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

    @property
    def faults(self) -> list[Span]:
        return [s for s in self.not_evaluated if s.fault]

    @property
    def exit_code(self) -> int:
        """3 when nothing was received or the stream had a fault, 1 for a collision,
        the more severe of both (:func:`ursafe.errors.most_severe`), else 0."""
        codes = [EXIT_OK]
        if any(d.get("findings") for d in self.drift):
            codes.append(EXIT_DRIFT)
        if self.onsets or self.events:
            codes.append(EXIT_COLLISION)
        if self.stats.received == 0 or self.faults:
            codes.append(EXIT_NOT_EVALUATED)
        return most_severe(codes)

    def exit_meaning(self) -> str:
        code = self.exit_code
        if code == EXIT_NOT_EVALUATED:
            why = "no sample received" if self.stats.received == 0 else "the stream had faults"
            hit = ", a collision was found too" if (self.onsets or self.events) else ""
            return f"not evaluated: {why}{hit}"
        meanings = {
            EXIT_COLLISION: "collision",
            EXIT_OK: "no collision",
            EXIT_DRIFT: "no collision; drift reported",
        }
        return meanings.get(code, str(code))

    def summary(self) -> dict[str, Any]:
        """The summary line's fields (``{"type": "summary", ...}`` of ``--json``)."""
        return {
            "type": "summary",
            "stats": self.stats.to_dict(),
            "latency": self.latency_summary(),
            "evaluated": self.evaluated,
            "t_first": self.t_first,
            "t_last": self.t_last,
            "not_evaluated": [s.to_dict() for s in self.not_evaluated],
            "coverage": self.coverage(),
            "n_collisions": len(self.onsets),
            "n_events": len(self.events),
            "recordings": self.recordings,
            "payload_changes": self.payload_changes,
            "drift": self.drift,
            "stop_reason": self.stop_reason,
            "wall_time": round(self.wall_time, 3),
            "exit_code": self.exit_code,
            "exit_meaning": self.exit_meaning(),
        }

    def summary_text(self, what: str = "evaluated") -> str:
        """The last line of a session, in words."""
        s = self.stats
        span = (
            f" (t = {self.t_first:.3f} .. {self.t_last:.3f} s)"
            if self.t_first is not None and self.t_last is not None
            else ""
        )
        ne = "; ".join(x.text() for x in self.not_evaluated) or "nothing"
        cov = self.coverage()
        covered = ""
        if what == "evaluated":
            covered = f", coverage {100 * cov['fraction']:.1f} %"
            if s.missed:
                covered += f" ({s.missed} samples the time stamps say were sent never came)"
        return (
            f"summary: {self.evaluated} samples {what}{span} of {s.received} received"
            f"{covered}; "
            f"not evaluated: {ne}; {len(self.onsets)} collision(s); stopped: "
            f"{self.stop_reason}; exit {self.exit_code} ({self.exit_meaning()})"
        )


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


class _PayloadWatch:
    """Whether a sample's payload fields differ from the last sample's (the payload is
    parsed only then: it changes a few times a shift, the loop runs 500 times a second)."""

    _KEYS = ("payload_mass", "payload_com", "payload_inertia")

    def __init__(self) -> None:
        self._last: tuple[bytes | None, ...] | None = None

    def changed(self, sample: dict[str, Any]) -> bool:
        now = tuple(
            None if (v := sample.get(k)) is None else np.asarray(v, dtype=float).tobytes()
            for k in self._KEYS
        )
        same = now == self._last
        self._last = now
        return not same


class _End(Exception):
    """Ends the session loop (``stop_reason`` already set)."""


def run_live(
    source: Any,
    period: float | None = None,
    detector: LiveDetector | None = None,
    follow_payload: bool = True,
    record: Callable[[Path, dict[str, Any]], LogRecorder] | None = None,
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
    on_fault: Callable[[Span], None] | None = None,
    on_sample: Callable[[dict[str, Any], Decision | None, StreamStats], None] | None = None,
    reaction: Any = None,
    max_gap_samples: int = DEFAULT_MAX_GAP_SAMPLES,
    clock: Callable[[], float] = time.perf_counter,
) -> LiveResult:
    """Receive, check, detect and record until a stop condition (module docstring).

    Parameters
    ----------
    source : connected or not; :meth:`connect` is called first.
    period : the controller's sample period [s] (1 / RTDE frequency); estimated from
        the first two time stamps when None.
    detector : None for a plain recording.
    follow_payload : switch the detector's model when the controller's ``payload``,
        ``payload_cog``, ``payload_inertia`` change (:meth:`LiveDetector.set_payload`:
        observers re-initialised, warm-up, said at once); False for a configured payload.
    record, record_path : a recorder factory ``record(path, first_sample)`` (the first
        sample says which fields and payload the controller has) and the recording's
        path (both or neither).
    duration : stop after this many seconds of wall-clock time.
    max_samples : stop after this many new samples.
    idle_exit : stop when no new sample came for this long: that silence is the end of
        the stream (e.g. of a replay), not a fault (the stream lost just before is
        then its end; reported as such).
    stall_timeout : the stream deadline [s] (module docstring).
    reconnect, reconnect_timeout, retry_every : what to do when it is lost.
    poll_sleep : pause between polls [s].
    on_onset(onset, latency_s), on_event(event), on_status(message),
    on_fault(span) : callbacks; ``on_fault`` at once, when a span not evaluated begins.
    on_sample(sample, decision, stats) : after each new valid sample's decision
        (``decision`` None without a detector); what the live view reads. It runs in
        the monitor's loop: it must only copy what it needs (its cost is latency).
    reaction : an object told ``connected()`` after each (re)connection, ``onset(o)``
        for each collision declared (before ``on_onset``), ``closed(event)`` for each
        event closed, ``sample(t)`` after each new sample's decision and ``end()``
        before the source is closed at the end
        (:class:`~ursafe.live.register.RegisterReaction`).
    max_gap_samples : ``[detection] max_gap_samples``: the coverage's gap
        (:func:`~ursafe.detection.coverage.step_cover`, as ``detect``).

    Returns
    -------
    LiveResult
        Never raises for the stream's faults (could not connect, lost and not back
        within ``reconnect_timeout``, not RTDE): they are spans of ``not_evaluated``
        and ``exit_code`` 3. Ctrl-C and SIGTERM end the session cleanly
        (``stop_reason = "interrupted"``).
    """
    say = on_status or (lambda m: None)
    stats = StreamStats(period=period)
    res = LiveResult(stats=stats)
    spans = res.not_evaluated
    lat: list[float] = []
    rec: LogRecorder | None = None
    part = 1
    rec_last_t = -np.inf
    host = getattr(source, "host", "source")
    warmup = detector.warmup if detector is not None else 0.0
    has_pending = getattr(source, "has_pending", None)
    t_start = clock()
    stop, restore_signals = _stop_requests()
    watch = _PayloadWatch()
    # what exists now is never collected again: no long pause of the cyclic garbage
    # collector inside the loop (the objects of each sample are freed by their counts)
    gc.freeze()

    # state of the loop
    st: dict[str, Any] = {
        "last_ts": None,  # last time stamp polled (new or not)
        "last_good": None,  # last sample evaluated (its time stamp)
        "last_new": t_start,  # wall clock of the last valid new sample (or the start)
        "last_new_conn": t_start,  # wall clock of the last (re)connection
        "blocked": 0.0,  # seconds in the client's close / connect since the last sample
        "lost": None,  # the open "stream lost" span
        "segment": "warm-up",  # why the detector's next segment starts (None: running)
        "seg_t0": None,
    }

    def wall() -> float:
        return clock() - t_start

    def fault(span: Span) -> Span:
        spans.append(span)
        if on_fault:
            on_fault(span)
        return span

    def emit(events: list[Event]) -> None:
        for ev in events:
            if reaction is not None:
                reaction.closed(ev)
            res.events.append(ev)
            if on_event:
                on_event(ev)

    def reinit(why: str) -> None:
        """Observers and warm-up start again at the next sample (events closed)."""
        if detector is not None:
            emit(detector.reset())
        st["segment"] = f"warm-up after {why}"

    def check_stop() -> None:
        if stop.is_set():
            res.stop_reason = "interrupted"
            raise _End
        if duration is not None and clock() - t_start >= duration:
            res.stop_reason = "duration"
            raise _End
        # idle: no sample for idle_exit s, not counting the time spent inside the
        # client's own close / connect calls (ur_rtde takes ~2 s to let go of a stalled
        # connection: a stall is a loss, not the end of the stream)
        if idle_exit is not None:
            if clock() - st["last_new"] - st["blocked"] >= idle_exit:
                res.stop_reason = "idle"
                raise _End

    def blocking(call: Callable[[], Any]) -> Any:
        t0 = clock()
        try:
            return call()
        finally:
            st["blocked"] += clock() - t0

    def bound_handshake(deadline: float | None) -> None:
        """A client's handshake waits no longer than the reconnection may last (a
        server sending garbage must not hold it past ``reconnect_timeout``)."""
        for attr in ("reply_timeout", "probe_timeout"):
            if hasattr(source, attr):
                full = defaults.setdefault(attr, float(getattr(source, attr)))
                left = full if deadline is None else deadline - clock()
                setattr(source, attr, min(full, max(0.2, left)))

    defaults: dict[str, float] = {}

    def connect(deadline: float | None) -> bool:
        first = True
        while True:
            check_stop()
            bound_handshake(deadline)
            try:
                blocking(source.connect)
                if reaction is not None:
                    reaction.connected()
                return True
            except ConnectionError as exc:
                if first:
                    say(f"cannot connect: {exc}; retrying every {retry_every:g} s")
                    first = False
            if deadline is not None and clock() >= deadline:
                return False
            t_next = clock() + retry_every
            while clock() < t_next:  # the stop flag checked meanwhile
                check_stop()
                time.sleep(min(0.05, retry_every))

    def lose(reason: str) -> None:
        """The stream is lost: say it at once, close what is open, reconnect."""
        nonlocal rec
        if st["lost"] is None:
            stats.stream_lost += 1
            t_last = st["last_good"]
            where = "before any sample" if t_last is None else f"after t = {t_last:.3f} s"
            say(
                f"STREAM LOST {where} ({stats.received} samples so far): {reason}; "
                "not evaluated from here; reconnecting"
            )
            st["lost"] = fault(Span(f"stream lost: {reason}", t_last, None, wall()))
            reinit("stream lost")
        else:
            say(f"still no sample: {reason}; reconnecting")
        if rec is not None:
            rec.close()  # a complete, valid file while we wait
        try:
            blocking(source.close)
        except Exception:  # noqa: BLE001 - closing a dead client must not mask the loss
            pass
        if not reconnect:
            res.stop_reason = "connection lost"
            raise _End
        deadline = None if reconnect_timeout is None else clock() + reconnect_timeout
        if not connect(deadline):
            res.stop_reason = (
                f"connection lost and not back within {reconnect_timeout:g} s"
                if reconnect_timeout is not None
                else "connection lost"
            )
            raise _End
        stats.restart()
        st["last_ts"] = None
        st["last_new_conn"] = clock()
        say("reconnected; waiting for samples")

    try:
        if not connect(None if reconnect_timeout is None else t_start + reconnect_timeout):
            res.stop_reason = f"could not connect to {host}"
            raise _End
        say("connected")
        st["last_new_conn"] = clock()
        while True:
            check_stop()
            now = clock()
            try:
                ts = source.timestamp()
                pending = bool(has_pending()) if has_pending is not None else False
            except ConnectionError as exc:
                lose(f"not RTDE ({exc})")
                continue
            if has_pending is not None:  # an in-order client says whether one came
                nothing = not pending
            else:  # a latest-sample client: a time stamp not seen yet
                nothing = ts == st["last_ts"] or ts != ts
            if nothing:
                since = now - max(st["last_new"], st["last_new_conn"])
                # lost already: a connection made again has until the idle exit to
                # deliver (the end of a replay); else the deadline
                limit = stall_timeout
                if st["lost"] is not None and idle_exit is not None:
                    limit = max(stall_timeout, 2 * idle_exit)
                if since >= limit:
                    lose(f"no new sample for {stall_timeout:g} s")
                    continue
                if poll_sleep > 0:
                    time.sleep(poll_sleep)
                continue
            seen = clock()
            rx = getattr(source, "received_at", None)
            if rx is not None and clock is time.perf_counter:  # the packet's arrival
                seen = min(seen, float(rx))
            try:
                sample = source.read()
            except ConnectionError as exc:
                lose(f"not RTDE ({exc})")
                continue
            except (KeyError, TypeError, ValueError, IndexError) as exc:
                sample = {"t": ts, "_error": f"incomplete sample ({exc})"}
            ts = sample.get("t", ts)
            st["last_ts"] = ts
            why = sample.get("_error") or check_sample(sample)
            if why is not None:  # rejected before the observers
                stats.invalid += 1
                tsf = float(ts) if isinstance(ts, float | int) and np.isfinite(ts) else None
                if tsf is not None:
                    stats.skip(tsf, stall_timeout)
                last = spans[-1] if spans else None
                if (
                    last is not None
                    and last.reason.startswith("invalid sample")
                    and st["segment"] == "warm-up after invalid sample"
                    and st["seg_t0"] is None
                ):  # the same run of invalid samples
                    last.count += 1
                    last.t_to = tsf if tsf is not None else last.t_to
                    continue
                say(
                    f"INVALID SAMPLE at t = {ts!r}: {why}; rejected before the observers, "
                    f"observers re-initialised{f', warm-up {warmup:g} s' if detector else ''}"
                )
                fault(Span(f"invalid sample: {why}", tsf, tsf, wall()))
                reinit("invalid sample")
                st["seg_t0"] = None
                continue
            ts = float(ts)
            if st["lost"] is not None:  # the stream is back
                lost = st["lost"]
                lost.t_to, lost.wall_to = ts, wall()
                say(
                    f"stream back at t = {ts:.3f} s (not evaluated: {lost.text()}); "
                    f"observers reset{f', warm-up {warmup:g} s' if detector else ''}"
                )
                st["lost"] = None
            t_prev = stats.t_last
            jump = None
            if t_prev is not None and ts < t_prev:
                jump = f"clock went back from {t_prev:.3f} to {ts:.3f} s"
            elif t_prev is not None and ts - t_prev > stall_timeout:
                jump = f"time stamps jumped from {t_prev:.3f} to {ts:.3f} s"
            if jump is not None:  # handled as a reconnection
                stats.clock_jumps += 1
                say(
                    f"CLOCK JUMP: {jump}, without a reconnection; handled as one: "
                    f"observers reset{f', warm-up {warmup:g} s' if detector else ''}"
                )
                fault(Span(jump, t_prev, ts, wall(), wall()))
                reinit("clock jump")
                stats.restart(reconnect=False)
            missed_before = stats.missed
            kind = stats.see(ts, seen)
            if kind != "new":
                continue
            if stats.missed > missed_before and t_prev is not None:  # said at once
                gap = stats.missed - missed_before
                last = spans[-1] if spans else None
                if (
                    last is not None
                    and last.reason == MISSED
                    and last.t_to is not None
                    and t_prev - last.t_to <= MISSED_MERGE
                ):  # the same run of losses: one span, its count grows
                    last.count += gap
                    last.t_to, last.wall_to = ts, wall()
                else:
                    say(
                        f"MISSED {gap} sample(s) between t = {t_prev:.3f} and {ts:.3f} s: the "
                        "time stamps say they were sent and they never came; not evaluated"
                    )
                    fault(Span(MISSED, t_prev, ts, wall(), wall(), count=gap))
            st["last_new"] = seen
            st["blocked"] = 0.0
            st["last_good"] = ts
            if res.t_first is None:
                res.t_first = ts
            res.t_last = ts
            p = None
            if detector is not None and follow_payload and watch.changed(sample):
                p = sample_payload(sample)
            if p is not None and detector is not None:
                known = detector.payload
                if known is None or not p.same_as(known):
                    if known is None and p.is_none:
                        detector.payload = p  # the model's own: nothing to change
                    else:
                        was = "" if known is None else f" (was {known.describe()})"
                        first = res.t_first is None
                        say(
                            f"PAYLOAD at t = {ts:.3f} s: {p.describe()}{was}, from the "
                            "controller; the observers' model switched"
                            + ("" if first else f", observers re-initialised, warm-up {warmup:g} s")
                        )
                        emit(detector.set_payload(p))
                        res.payload_changes.append({"t": ts, "payload": p.to_dict()})
                        if not first:
                            st["segment"] = "warm-up after payload change"
            if st["segment"] is not None:  # a new segment: its warm-up
                st["seg_t0"] = ts
                if detector is not None and warmup > 0:
                    spans.append(Span(st["segment"], ts, ts + warmup, wall(), None, fault=False))
                st["segment"] = None
            d: Decision | None = None
            if detector is not None:
                d = detector.step(
                    ts, sample["q"], sample["qd"], sample["current"], sample.get("current_target")
                )
                latency = clock() - seen
                lat.append(latency)
                for o in d.onsets:
                    if reaction is not None:  # first: the robot's program is told at once
                        reaction.onset(o)
                    res.onsets.append(o)
                    if on_onset:
                        on_onset(o, latency)
                emit(d.closed)
                if not d.finite:  # never carried on: the estimate would poison the state
                    say(f"NON-FINITE ESTIMATE at t = {ts:.3f} s; observers re-initialised")
                    fault(Span("non-finite estimate", ts, ts, wall(), wall()))
                    reinit("non-finite estimate")
                elif ts >= st["seg_t0"] + warmup:
                    res.evaluated += 1
                    start = st["seg_t0"] + warmup
                    if t_prev is not None and ts > start and jump is None:
                        dt = ts - t_prev
                        covered, miss = step_cover(
                            dt, ts - max(t_prev, start), stats.period or dt, max_gap_samples
                        )
                        res.evaluated_time += covered
                        res.missed_evaluated += miss
                if reaction is not None:
                    reaction.sample(ts)
            if on_sample is not None:
                on_sample(sample, d, stats)
            if detector is not None:  # off the decision's path: while the next one comes
                detector.prepare(stats.period)
            if record is not None and record_path is not None:
                if rec is None or ts <= rec_last_t:
                    if rec is not None:
                        rec.close()
                        part += 1
                        say(f"the controller's clock went back: recording goes on in part {part}")
                    path = record_path if part == 1 else _part_path(record_path, part)
                    res.recordings.append(str(path))
                    rec = record(path, sample)
                elif rec.closed:
                    rec.reopen()
                rec.append(sample)
                rec_last_t = ts
                if detector is None:
                    res.evaluated += 1
            if max_samples is not None and stats.received >= max_samples:
                res.stop_reason = "samples"
                break
    except _End:
        pass
    except KeyboardInterrupt:
        res.stop_reason = "interrupted"
    finally:
        try:  # the recording closed before the signal handlers are given back
            if detector is not None:
                emit(detector.finish())
        finally:
            if rec is not None:
                rec.close()
            if reaction is not None:
                try:  # the register reset before the connection is closed
                    reaction.end()
                except Exception:  # noqa: BLE001 - a failed write must not mask the result
                    pass
            try:
                source.close()
            except Exception:  # noqa: BLE001 - closing a dead client must not mask the result
                pass
            restore_signals()
            gc.unfreeze()
        res.wall_time = wall()
        lost = st["lost"]
        if lost is not None:
            lost.wall_to = res.wall_time
            if res.stop_reason == "idle":  # that silence was the stream's end
                lost.fault = False
                lost.reason = f"the stream's end (no new sample for {idle_exit:g} s, idle exit)"
                stats.stream_lost -= 1
        if stats.received == 0:
            why = res.stop_reason or "no sample"
            spans.insert(0, Span(f"no sample received ({why})", None, None, 0.0, res.wall_time))
    res.latencies = np.asarray(lat)
    if detector is not None:
        res.drift = [d.to_dict() for d in detector.drift_reports()]
    return res
