"""The session behind :func:`ursafe.live.monitor.run_live`: its options and callbacks,
and :class:`_Session`, whose methods are the session's named steps (connect, poll,
lose; for each new sample: check, clock, missed samples, payload, decision, record)
in the order :mod:`ursafe.live.monitor`'s docstring gives."""

from __future__ import annotations

import gc
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ursafe.detection.coverage import DEFAULT_MAX_GAP_SAMPLES, step_cover
from ursafe.detection.events import Event
from ursafe.live.detector import Decision, LiveDetector
from ursafe.live.events import Onset
from ursafe.live.recorder import LogRecorder
from ursafe.live.result import MISSED, MISSED_MERGE, LiveResult, Span, check_sample
from ursafe.live.stats import StreamStats
from ursafe.model.payload import sample_payload

__all__ = ["LiveCallbacks", "LiveOptions"]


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


@dataclass(frozen=True)
class LiveOptions:
    """How a live session runs (the parameters of :func:`run_live` of the same names)."""

    period: float | None = None
    follow_payload: bool = True
    duration: float | None = None
    max_samples: int | None = None
    idle_exit: float | None = None
    stall_timeout: float = 0.25
    reconnect: bool = True
    reconnect_timeout: float | None = None
    retry_every: float = 1.0
    poll_sleep: float = 1e-4
    max_gap_samples: int = DEFAULT_MAX_GAP_SAMPLES


@dataclass(frozen=True)
class LiveCallbacks:
    """What :func:`run_live` tells its caller, as things happen (each optional)."""

    on_onset: Callable[[Onset, float], None] | None = None
    on_event: Callable[[Event], None] | None = None
    on_status: Callable[[str], None] | None = None
    on_fault: Callable[[Span], None] | None = None
    on_sample: Callable[[dict[str, Any], Decision | None, StreamStats], None] | None = None


class _Session:
    """One live session: the state of :func:`run_live`'s loop and its steps."""

    def __init__(
        self,
        source: Any,
        opts: LiveOptions,
        detector: LiveDetector | None,
        record: Callable[[Path, dict[str, Any]], LogRecorder] | None,
        record_path: Path | None,
        calls: LiveCallbacks,
        reaction: Any,
        clock: Callable[[], float],
    ) -> None:
        self.source, self.o, self.detector, self.calls = source, opts, detector, calls
        self.record, self.record_path, self.reaction, self.clock = (
            record, record_path, reaction, clock,
        )  # fmt: skip
        self.say: Callable[[str], None] = calls.on_status or (lambda m: None)
        self.stats = StreamStats(period=opts.period)
        self.res = LiveResult(stats=self.stats)
        self.spans = self.res.not_evaluated
        self.lat: list[float] = []
        self.rec: LogRecorder | None = None
        self.part = 1
        self.rec_last_t = -np.inf
        self.host = getattr(source, "host", "source")
        self.warmup = detector.warmup if detector is not None else 0.0
        self.has_pending = getattr(source, "has_pending", None)
        self.t_start = clock()
        self.watch = _PayloadWatch()
        self.defaults: dict[str, float] = {}
        self.last_ts: Any = None  # last time stamp polled (new or not)
        self.last_good: float | None = None  # last sample evaluated (its time stamp)
        self.last_new = self.t_start  # wall clock of the last valid new sample
        self.last_new_conn = self.t_start  # wall clock of the last (re)connection
        self.blocked = 0.0  # seconds in the client's close / connect since the last one
        self.lost: Span | None = None  # the open "stream lost" span
        self.segment: str | None = "warm-up"  # why the next segment starts (None: running)
        self.seg_t0: float | None = None

    # ----------------------------------------------------------------- small steps
    def wall(self) -> float:
        return self.clock() - self.t_start

    def fault(self, span: Span) -> Span:
        self.spans.append(span)
        if self.calls.on_fault:
            self.calls.on_fault(span)
        return span

    def emit(self, events: list[Event]) -> None:
        for ev in events:
            if self.reaction is not None:
                self.reaction.closed(ev)
            self.res.events.append(ev)
            if self.calls.on_event:
                self.calls.on_event(ev)

    def reinit(self, why: str) -> None:
        """Observers and warm-up start again at the next sample (events closed)."""
        if self.detector is not None:
            self.emit(self.detector.reset())
        self.segment = f"warm-up after {why}"

    def _warm(self) -> str:
        return f", warm-up {self.warmup:g} s" if self.detector else ""

    def check_stop(self, stop: threading.Event) -> None:
        o, res = self.o, self.res
        if stop.is_set():
            res.stop_reason = "interrupted"
            raise _End
        if o.duration is not None and self.clock() - self.t_start >= o.duration:
            res.stop_reason = "duration"
            raise _End
        # idle: no sample for idle_exit s, not counting the time spent inside the
        # client's own close / connect calls (ur_rtde takes ~2 s to let go of a stalled
        # connection: a stall is a loss, not the end of the stream)
        if o.idle_exit is not None:
            if self.clock() - self.last_new - self.blocked >= o.idle_exit:
                res.stop_reason = "idle"
                raise _End

    def blocking(self, call: Callable[[], Any]) -> Any:
        t0 = self.clock()
        try:
            return call()
        finally:
            self.blocked += self.clock() - t0

    def bound_handshake(self, deadline: float | None) -> None:
        """A client's handshake waits no longer than the reconnection may last (a
        server sending garbage must not hold it past ``reconnect_timeout``)."""
        for attr in ("reply_timeout", "probe_timeout"):
            if hasattr(self.source, attr):
                full = self.defaults.setdefault(attr, float(getattr(self.source, attr)))
                left = full if deadline is None else deadline - self.clock()
                setattr(self.source, attr, min(full, max(0.2, left)))

    # ------------------------------------------------------------- the connection
    def connect(self, deadline: float | None, stop: threading.Event) -> bool:
        first = True
        while True:
            self.check_stop(stop)
            self.bound_handshake(deadline)
            try:
                self.blocking(self.source.connect)
                if self.reaction is not None:
                    self.reaction.connected()
                return True
            except ConnectionError as exc:
                if first:
                    self.say(f"cannot connect: {exc}; retrying every {self.o.retry_every:g} s")
                    first = False
            if deadline is not None and self.clock() >= deadline:
                return False
            t_next = self.clock() + self.o.retry_every
            while self.clock() < t_next:  # the stop flag checked meanwhile
                self.check_stop(stop)
                time.sleep(min(0.05, self.o.retry_every))

    def lose(self, reason: str, stop: threading.Event) -> None:
        """The stream is lost: say it at once, close what is open, reconnect."""
        o, stats, res = self.o, self.stats, self.res
        if self.lost is None:
            stats.stream_lost += 1
            t_last = self.last_good
            where = "before any sample" if t_last is None else f"after t = {t_last:.3f} s"
            self.say(
                f"STREAM LOST {where} ({stats.received} samples so far): {reason}; "
                "not evaluated from here; reconnecting"
            )
            self.lost = self.fault(Span(f"stream lost: {reason}", t_last, None, self.wall()))
            self.reinit("stream lost")
        else:
            self.say(f"still no sample: {reason}; reconnecting")
        if self.rec is not None:
            self.rec.close()  # a complete, valid file while we wait
        try:
            self.blocking(self.source.close)
        except Exception:  # noqa: BLE001 - closing a dead client must not mask the loss
            pass
        if not o.reconnect:
            res.stop_reason = "connection lost"
            raise _End
        timeout = o.reconnect_timeout
        deadline = None if timeout is None else self.clock() + timeout
        if not self.connect(deadline, stop):
            res.stop_reason = (
                f"connection lost and not back within {timeout:g} s"
                if timeout is not None
                else "connection lost"
            )
            raise _End
        stats.restart()
        self.last_ts = None
        self.last_new_conn = self.clock()
        self.say("reconnected; waiting for samples")

    def poll(self, stop: threading.Event) -> tuple[dict[str, Any], Any, float] | None:
        """The next new sample ``(sample, its time stamp, when it arrived)``, or None
        (nothing new yet, or the stream was lost and made again meanwhile)."""
        o, src = self.o, self.source
        now = self.clock()
        try:
            ts = src.timestamp()
            pending = bool(self.has_pending()) if self.has_pending is not None else False
        except ConnectionError as exc:
            self.lose(f"not RTDE ({exc})", stop)
            return None
        if self.has_pending is not None:  # an in-order client says whether one came
            nothing = not pending
        else:  # a latest-sample client: a time stamp not seen yet
            nothing = ts == self.last_ts or ts != ts
        if nothing:
            since = now - max(self.last_new, self.last_new_conn)
            # lost already: a connection made again has until the idle exit to deliver
            # (the end of a replay); else the deadline
            limit = o.stall_timeout
            if self.lost is not None and o.idle_exit is not None:
                limit = max(o.stall_timeout, 2 * o.idle_exit)
            if since >= limit:
                self.lose(f"no new sample for {o.stall_timeout:g} s", stop)
                return None
            if o.poll_sleep > 0:
                time.sleep(o.poll_sleep)
            return None
        seen = self.clock()
        rx = getattr(src, "received_at", None)
        if rx is not None and self.clock is time.perf_counter:  # the packet's arrival
            seen = min(seen, float(rx))
        try:
            sample = src.read()
        except ConnectionError as exc:
            self.lose(f"not RTDE ({exc})", stop)
            return None
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            sample = {"t": ts, "_error": f"incomplete sample ({exc})"}
        ts = sample.get("t", ts)
        self.last_ts = ts
        return sample, ts, seen

    # ------------------------------------------------------------ one sample's steps
    def reject(self, ts: Any, why: str) -> None:
        """An invalid sample: rejected before the observers, said, observers reset."""
        self.stats.invalid += 1
        tsf = float(ts) if isinstance(ts, float | int) and np.isfinite(ts) else None
        if tsf is not None:
            self.stats.skip(tsf, self.o.stall_timeout)
        last = self.spans[-1] if self.spans else None
        if (
            last is not None
            and last.reason.startswith("invalid sample")
            and self.segment == "warm-up after invalid sample"
            and self.seg_t0 is None
        ):  # the same run of invalid samples
            last.count += 1
            last.t_to = tsf if tsf is not None else last.t_to
            return
        self.say(
            f"INVALID SAMPLE at t = {ts!r}: {why}; rejected before the observers, "
            f"observers re-initialised{self._warm()}"
        )
        self.fault(Span(f"invalid sample: {why}", tsf, tsf, self.wall()))
        self.reinit("invalid sample")
        self.seg_t0 = None

    def stream_back(self, ts: float) -> None:
        lost = self.lost
        if lost is None:
            return
        lost.t_to, lost.wall_to = ts, self.wall()
        self.say(
            f"stream back at t = {ts:.3f} s (not evaluated: {lost.text()}); "
            f"observers reset{self._warm()}"
        )
        self.lost = None

    def clock_jump(self, ts: float, t_prev: float | None) -> str | None:
        """A time stamp back, or too far ahead, without a reconnection: handled as one."""
        jump = None
        if t_prev is not None and ts < t_prev:
            jump = f"clock went back from {t_prev:.3f} to {ts:.3f} s"
        elif t_prev is not None and ts - t_prev > self.o.stall_timeout:
            jump = f"time stamps jumped from {t_prev:.3f} to {ts:.3f} s"
        if jump is not None:
            assert t_prev is not None
            self.stats.clock_jumps += 1
            self.say(
                f"CLOCK JUMP: {jump}, without a reconnection; handled as one: "
                f"observers reset{self._warm()}"
            )
            self.fault(Span(jump, t_prev, ts, self.wall(), self.wall()))
            self.reinit("clock jump")
            self.stats.restart(reconnect=False)
        return jump

    def missed(self, ts: float, t_prev: float | None, gap: int) -> None:
        """Samples the time stamps say were sent and never came: said at once."""
        if gap <= 0 or t_prev is None:
            return
        last = self.spans[-1] if self.spans else None
        if (
            last is not None
            and last.reason == MISSED
            and last.t_to is not None
            and t_prev - last.t_to <= MISSED_MERGE
        ):  # the same run of losses: one span, its count grows
            last.count += gap
            last.t_to, last.wall_to = ts, self.wall()
            return
        self.say(
            f"MISSED {gap} sample(s) between t = {t_prev:.3f} and {ts:.3f} s: the "
            "time stamps say they were sent and they never came; not evaluated"
        )
        self.fault(Span(MISSED, t_prev, ts, self.wall(), self.wall(), count=gap))

    def follow_payload(self, sample: dict[str, Any], ts: float, first: bool) -> None:
        """The controller's payload changed: the detector's model follows it."""
        det = self.detector
        if det is None or not self.o.follow_payload or not self.watch.changed(sample):
            return
        p = sample_payload(sample)
        if p is None:
            return
        known = det.payload
        if known is not None and p.same_as(known):
            return
        if known is None and p.is_none:
            det.payload = p  # the model's own: nothing to change
            return
        was = "" if known is None else f" (was {known.describe()})"
        self.say(
            f"PAYLOAD at t = {ts:.3f} s: {p.describe()}{was}, from the controller; the "
            "observers' model switched"
            + ("" if first else f", observers re-initialised, warm-up {self.warmup:g} s")
        )
        self.emit(det.set_payload(p))
        self.res.payload_changes.append({"t": ts, "payload": p.to_dict()})
        if not first:
            self.segment = "warm-up after payload change"

    def open_segment(self, ts: float) -> None:
        if self.segment is None:
            return
        self.seg_t0 = ts
        if self.detector is not None and self.warmup > 0:
            self.spans.append(
                Span(self.segment, ts, ts + self.warmup, self.wall(), None, fault=False)
            )
        self.segment = None

    def decide(
        self, sample: dict[str, Any], ts: float, seen: float, t_prev: float | None, jump: Any
    ) -> Decision | None:
        """The detector's decision on the sample, its latency and what it declares."""
        det, res = self.detector, self.res
        if det is None:
            return None
        d = det.step(ts, sample["q"], sample["qd"], sample["current"], sample.get("current_target"))
        latency = self.clock() - seen
        self.lat.append(latency)
        for o in d.onsets:
            if self.reaction is not None:  # first: the robot's program is told at once
                self.reaction.onset(o)
            res.onsets.append(o)
            if self.calls.on_onset:
                self.calls.on_onset(o, latency)
        self.emit(d.closed)
        assert self.seg_t0 is not None
        if not d.finite:  # never carried on: the estimate would poison the state
            self.say(f"NON-FINITE ESTIMATE at t = {ts:.3f} s; observers re-initialised")
            self.fault(Span("non-finite estimate", ts, ts, self.wall(), self.wall()))
            self.reinit("non-finite estimate")
        elif ts >= self.seg_t0 + self.warmup:
            res.evaluated += 1
            start = self.seg_t0 + self.warmup
            if t_prev is not None and ts > start and jump is None:
                dt = ts - t_prev
                covered, miss = step_cover(
                    dt, ts - max(t_prev, start), self.stats.period or dt, self.o.max_gap_samples
                )
                res.evaluated_time += covered
                res.missed_evaluated += miss
        if self.reaction is not None:
            self.reaction.sample(ts)
        return d

    def store(self, sample: dict[str, Any], ts: float) -> None:
        """The sample into the recording (a new part when the clock went back)."""
        if self.record is None or self.record_path is None:
            return
        if self.rec is None or ts <= self.rec_last_t:
            if self.rec is not None:
                self.rec.close()
                self.part += 1
                self.say(f"the controller's clock went back: recording goes on in part {self.part}")
            path = self.record_path if self.part == 1 else _part_path(self.record_path, self.part)
            self.res.recordings.append(str(path))
            self.rec = self.record(path, sample)
        elif self.rec.closed:
            self.rec.reopen()
        self.rec.append(sample)
        self.rec_last_t = ts
        if self.detector is None:
            self.res.evaluated += 1

    def handle(self, sample: dict[str, Any], ts: Any, seen: float) -> None:
        """One polled sample, through every step in order (module docstring)."""
        why = sample.get("_error") or check_sample(sample)
        if why is not None:  # rejected before the observers
            self.reject(ts, why)
            return
        ts = float(ts)
        self.stream_back(ts)
        stats, res = self.stats, self.res
        t_prev = stats.t_last
        jump = self.clock_jump(ts, t_prev)
        missed_before = stats.missed
        if stats.see(ts, seen) != "new":
            return
        self.missed(ts, t_prev, stats.missed - missed_before)
        self.last_new, self.blocked, self.last_good = seen, 0.0, ts
        if res.t_first is None:
            res.t_first = ts
        res.t_last = ts
        self.follow_payload(sample, ts, res.t_first is None)
        self.open_segment(ts)
        d = self.decide(sample, ts, seen, t_prev, jump)
        if self.calls.on_sample is not None:
            self.calls.on_sample(sample, d, stats)
        if self.detector is not None:  # off the decision's path: while the next one comes
            self.detector.prepare(stats.period)
        self.store(sample, ts)

    # ------------------------------------------------------------------- the session
    def run(self) -> LiveResult:
        o, res = self.o, self.res
        stop, restore_signals = _stop_requests()
        # what exists now is never collected again: no long pause of the cyclic garbage
        # collector inside the loop (the objects of each sample are freed by their counts)
        gc.freeze()
        try:
            timeout = o.reconnect_timeout
            if not self.connect(None if timeout is None else self.t_start + timeout, stop):
                res.stop_reason = f"could not connect to {self.host}"
                raise _End
            self.say("connected")
            self.last_new_conn = self.clock()
            while True:
                self.check_stop(stop)
                got = self.poll(stop)
                if got is not None:
                    self.handle(*got)
                if o.max_samples is not None and self.stats.received >= o.max_samples:
                    res.stop_reason = "samples"
                    break
        except _End:
            pass
        except KeyboardInterrupt:
            res.stop_reason = "interrupted"
        finally:
            self.close(restore_signals)
        return self.result()

    def close(self, restore_signals: Callable[[], None]) -> None:
        """Every way out: events closed, recording closed, register reset, source
        closed, the signal handlers and the garbage collector given back."""
        try:  # the recording closed before the signal handlers are given back
            if self.detector is not None:
                self.emit(self.detector.finish())
        finally:
            if self.rec is not None:
                self.rec.close()
            if self.reaction is not None:
                try:  # the register reset before the connection is closed
                    self.reaction.end()
                except Exception:  # noqa: BLE001 - a failed write must not mask the result
                    pass
            try:
                self.source.close()
            except Exception:  # noqa: BLE001 - closing a dead client must not mask the result
                pass
            restore_signals()
            gc.unfreeze()

    def result(self) -> LiveResult:
        res, stats = self.res, self.stats
        res.wall_time = self.wall()
        lost = self.lost
        if lost is not None:
            lost.wall_to = res.wall_time
            if res.stop_reason == "idle":  # that silence was the stream's end
                lost.fault = False
                lost.reason = (
                    f"the stream's end (no new sample for {self.o.idle_exit:g} s, idle exit)"
                )
                stats.stream_lost -= 1
        if stats.received == 0:
            why = res.stop_reason or "no sample"
            self.spans.insert(
                0, Span(f"no sample received ({why})", None, None, 0.0, res.wall_time)
            )
        res.latencies = np.asarray(self.lat)
        if self.detector is not None:
            res.drift = [d.to_dict() for d in self.detector.drift_reports()]
        return res
