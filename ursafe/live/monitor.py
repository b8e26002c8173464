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

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ursafe.detection.coverage import DEFAULT_MAX_GAP_SAMPLES
from ursafe.detection.events import Event
from ursafe.live.detector import Decision, LiveDetector
from ursafe.live.events import Onset
from ursafe.live.recorder import LogRecorder
from ursafe.live.result import LiveResult, Span, check_sample
from ursafe.live.session import LiveCallbacks, LiveOptions, _Session
from ursafe.live.stats import StreamStats

__all__ = ["LiveOptions", "LiveResult", "Span", "check_sample", "run_live"]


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
    opts = LiveOptions(
        period=period,
        follow_payload=follow_payload,
        duration=duration,
        max_samples=max_samples,
        idle_exit=idle_exit,
        stall_timeout=stall_timeout,
        reconnect=reconnect,
        reconnect_timeout=reconnect_timeout,
        retry_every=retry_every,
        poll_sleep=poll_sleep,
        max_gap_samples=max_gap_samples,
    )
    calls = LiveCallbacks(on_onset, on_event, on_status, on_fault, on_sample)
    return _Session(source, opts, detector, record, record_path, calls, reaction, clock).run()
