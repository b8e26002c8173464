"""What the live view keeps: the monitor's samples in a ring, their bins, the events.

:class:`LiveView` is fed by :func:`ursafe.live.monitor.run_live`'s callbacks in the
monitor's real-time loop and read by the view's server threads
(:mod:`ursafe.live.view.server`). The two sides share no lock:

* the loop (:meth:`LiveView.on_sample`, 500 times a second) copies the sample's time
  stamp, each detector's estimate and bounds into slot ``n % capacity`` of
  preallocated arrays, then advances the counter ``n``: a few small array copies, no
  allocation, no JSON, no lock. The rare callbacks (an onset, a closed event, a span
  not evaluated, a status line) make the page's item of it (a small dict; a span is
  kept as it is, its end filled in later) into a bounded deque, and, when the server
  runs in its own process, write it to the pipe (:mod:`ursafe.live.view.process`);
* the server side, a few times a second and under its own lock, reduces the samples
  written since its last pass to time bins (per joint and detector: the estimate's
  minimum and maximum, the band's lowest lower and highest upper bound, whether a
  sample left the band), keeps the bins of the last ``window`` seconds and builds the
  JSON documents the page gets (:meth:`LiveView.snapshot`, the deltas of the event
  stream). Between those steps it gives the interpreter's lock away
  (``time.sleep(0)``), so that the monitor's thread, if it waits for the lock, runs at
  once rather than after the interpreter's switch interval.

The server reads only slots the loop has finished (below ``n``) and skips those the
ring may overwrite while it reads (a margin of the capacity), so it never sees a
half-written sample. A clock that goes back (a controller restart, a reconnection)
starts a new *generation*: the page then drops its bins and starts again.
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ursafe.errors import InputError
from ursafe.live.view.bins import Bins as _Bins
from ursafe.live.view.bins import plain as _plain
from ursafe.live.view.bins import r as _r
from ursafe.live.view.bins import values as _values

__all__ = ["LiveView"]

#: onsets, closed events, spans and status lines kept (the newest)
_KEEP_ITEMS = 200
_KEEP_STATUS = 50
#: stream counters shown, in order (:class:`~ursafe.live.stats.StreamStats` fields)
STREAM_FIELDS = (
    "received",
    "missed",
    "invalid",
    "stream_lost",
    "clock_jumps",
    "late",
    "gaps",
    "repeated",
    "reconnects",
)


def _let_the_monitor_run() -> None:
    """Give the interpreter's lock away between two steps of the server's work: a
    monitor thread waiting for it runs now, not after the switch interval (5 ms)."""
    time.sleep(0)


class LiveView:
    """The live view's state, fed by the monitor's callbacks (module docstring).

    Parameters
    ----------
    labels : the detectors shown (the :class:`~ursafe.live.detector.LiveDetector`'s
        ``labels``, in its order).
    n_joints : joints of the robot (6).
    window : seconds of the time plots (controller time).
    detector : the :class:`~ursafe.live.detector.LiveDetector` whose drift reports
        and payload are shown (None: neither). Read from the monitor's loop, at most
        once every ``drift_every`` seconds (wall clock), never from the server.
    bins : time bins per window (the plots' resolution).
    rate : updates the page gets per second.
    max_rate : the highest sample rate [Hz] the ring holds a full window of.
    drift_every : seconds between two readings of the detector's drift and payload.
    clock : the wall clock of ``drift_every`` and of the items' ``wall`` times.

    Notes
    -----
    Wire it as ``run_live(..., on_sample=view.on_sample, on_onset=view.on_onset,
    on_event=view.on_event, on_fault=view.on_fault, on_status=view.on_status)``
    (chained with the caller's own callbacks), ``url = view.start(host, port)``
    before and ``view.close()`` in a ``finally`` after.
    """

    def __init__(
        self,
        labels: Sequence[str],
        n_joints: int = 6,
        window: float = 10.0,
        *,
        detector: Any = None,
        bins: int = 400,
        rate: float = 4.0,
        max_rate: float = 500.0,
        drift_every: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not (window > 0 and math.isfinite(window)):
            raise InputError(f"live view: window must be > 0 s, got {window}")
        if n_joints < 1 or bins < 2 or not rate > 0 or not max_rate > 0:
            raise InputError("live view: n_joints >= 1, bins >= 2, rate and max_rate > 0")
        self.labels = list(labels)
        self.n_joints = int(n_joints)
        self.window = float(window)
        self.n_bins = int(bins)
        self.bin_width = self.window / self.n_bins
        self.rate = float(rate)
        self.drift_every = float(drift_every)
        self._clock = clock
        self._detector = detector
        nl = len(self.labels)
        # the ring the loop writes (a window at max_rate, and the margin the server skips)
        self._cap = int(math.ceil(self.window * max_rate * 1.25)) + 16
        self._margin = self._cap // 5
        self._t = np.full(self._cap, np.nan)
        self._g = np.zeros(self._cap, dtype=np.int64)
        self._est = np.full((self._cap, nl, self.n_joints), np.nan)
        self._lo = np.full((self._cap, nl, self.n_joints), np.nan)
        self._hi = np.full((self._cap, nl, self.n_joints), np.nan)
        self._slots = tuple(enumerate(self.labels))
        self._n = 0  # samples written (the loop advances it after the slot is complete)
        self._errors = 0  # samples on_sample could not take
        self._gen = 0
        self._t_prev = -math.inf
        self._stats: Any = None
        # rare items in bounded deques (appends are atomic): (seq, the page's item) for
        # onsets, events and status lines; (seq, wall, Span) for the spans, whose end
        # the monitor fills in later
        self._onsets: deque[tuple[int, dict[str, Any]]] = deque(maxlen=_KEEP_ITEMS)
        self._events: deque[tuple[int, dict[str, Any]]] = deque(maxlen=_KEEP_ITEMS)
        self._spans: deque[tuple[int, float, Any]] = deque(maxlen=_KEEP_ITEMS)
        self._status: deque[tuple[int, dict[str, Any]]] = deque(maxlen=_KEEP_STATUS)
        # served from a process of its own (ursafe.live.view.process): the link to it
        self._link: Any = None
        self._seq = 0
        # what the loop read from the detector (replaced whole, never mutated)
        self._next_poll = -math.inf
        self._drift: list[dict[str, Any]] = []
        self._payload_ref: Any = None
        self._payload_text: str | None = None
        if detector is not None:
            self._read_payload()
        # the server side
        self._lock = threading.Lock()
        self._read = 0  # first sample of the bin still filling
        self._bins = _Bins(2 * self.n_bins + 8, nl, self.n_joints)
        self._sent_id: int | None = None  # first bin of the next delta
        self._sent_seq = 0  # first item of the next delta
        self._sent_gen = -1
        self._t0 = clock()
        self._server: Any = None

    # ------------------------------------------------------------------ the monitor's loop
    def on_sample(self, sample: dict[str, Any], decision: Any, stats: Any) -> None:
        """``run_live``'s ``on_sample``: copy the sample's estimates and bounds (O(1)).

        Never raises: a sample the view cannot take (an estimate of another size) is
        counted (``view_errors`` of :meth:`snapshot`), the monitor goes on."""
        try:
            self._take(sample, decision, stats)
        except Exception:  # noqa: BLE001 - the view must never stop the monitor
            self._errors += 1

    def _take(self, sample: dict[str, Any], decision: Any, stats: Any) -> None:
        self._stats = stats
        t = float(decision.t) if decision is not None else float(sample["t"])
        k = self._n % self._cap
        if t < self._t_prev:  # the clock went back: a new generation of bins
            self._gen += 1
        self._t_prev = t
        self._t[k] = t
        self._g[k] = self._gen
        if decision is not None:
            est, bnd = decision.estimates, decision.bounds
            for i, lab in self._slots:
                e = est.get(lab)
                if e is None:
                    self._est[k, i] = np.nan
                    continue
                lo, hi = bnd[lab]
                self._est[k, i] = e
                self._lo[k, i] = lo
                self._hi[k, i] = hi
        else:
            self._est[k] = np.nan
        self._n += 1
        link = self._link
        if link is not None:  # the sample is complete: the server's process may read it
            link.wrote(self._n, t, self._errors, stats)
        if self._detector is not None or link is not None:
            now = self._clock()
            if now >= self._next_poll:
                self._next_poll = now + self.drift_every
                if self._detector is not None:
                    self._poll_detector()
                if link is not None:
                    link.state(self._drift, self._payload_text, self._spans)

    def _poll_detector(self) -> None:
        """The detector's drift reports (current segment) and payload (about 1 Hz)."""
        det = self._detector
        try:
            reports = det.drift_reports(current=True)
            self._drift = [r.to_dict() for r in reports]
        except Exception:  # noqa: BLE001 - the view must never stop the monitor
            self._drift = []
        self._read_payload()

    def _read_payload(self) -> None:
        p = getattr(self._detector, "payload", None)
        if p is not self._payload_ref:
            self._payload_ref = p
            self._payload_text = None if p is None else str(p.describe())

    def _next_seq(self) -> int:
        s = self._seq
        self._seq = s + 1
        return s

    def _keep(self, kind: str, into: deque[tuple[int, dict[str, Any]]], make: Any) -> None:
        """Keep the page's item ``make(seq, wall)`` (and send it to the server's process);
        never raises: an item the view cannot make is counted (``view_errors``)."""
        try:
            seq = self._next_seq()
            item = make(seq, self._clock() - self._t0)
            into.append((seq, item))
            if self._link is not None:
                self._link.item(kind, item)
        except Exception:  # noqa: BLE001 - the view must never stop the monitor
            self._errors += 1

    def on_onset(self, onset: Any, latency: float) -> None:
        """``run_live``'s ``on_onset``: keep the :class:`~ursafe.live.events.Onset`."""
        self._keep("onset", self._onsets, lambda s, w: self._onset_item(s, w, onset, latency))

    def on_event(self, event: Any) -> None:
        """``run_live``'s ``on_event``: keep the closed :class:`~ursafe.detection.events.Event`."""
        self._keep("event", self._events, lambda s, w: self._event_item(s, w, event))

    def on_fault(self, span: Any) -> None:
        """``run_live``'s ``on_fault``: keep the :class:`~ursafe.live.monitor.Span` (its
        end, filled in later by the monitor, is read at each update)."""
        self._spans.append((self._next_seq(), self._clock() - self._t0, span))
        if self._link is not None:
            try:
                self._link.state(self._drift, self._payload_text, self._spans)
            except Exception:  # noqa: BLE001 - the view must never stop the monitor
                self._errors += 1

    def on_status(self, message: str) -> None:
        """``run_live``'s ``on_status``: keep the status line."""
        self._keep(
            "status", self._status, lambda s, w: {"i": s, "wall": _r(w, 3), "message": str(message)}
        )

    # ------------------------------------------------------------------ the server side
    def _aggregate(self) -> None:
        """Reduce the samples written since the last pass to bins (lock held)."""
        n = self._n
        start = max(self._read, n - (self._cap - self._margin))
        if n <= start:
            return
        absolute = np.arange(start, n, dtype=np.int64)
        idx = absolute % self._cap
        g = self._g[idx]
        gen = int(g[-1])
        keep = g == gen
        if not bool(keep.all()):
            absolute, idx = absolute[keep], idx[keep]
        if gen != self._bins.gen:
            self._bins.clear(gen)
        t = self._t[idx]
        b = np.floor(t / self.bin_width).astype(np.int64)
        starts = np.concatenate([[0], np.flatnonzero(np.diff(b)) + 1]).astype(np.intp)
        est, lo, hi = self._est[idx], self._lo[idx], self._hi[idx]
        with np.errstate(invalid="ignore"):
            out = (est > hi) | (est < lo)
        self._bins.upsert(
            b[starts],
            np.fmin.reduceat(est, starts, axis=0),
            np.fmax.reduceat(est, starts, axis=0),
            np.fmin.reduceat(lo, starts, axis=0),
            np.fmax.reduceat(hi, starts, axis=0),
            np.logical_or.reduceat(out, starts, axis=0),
        )
        self._read = int(absolute[starts[-1]])  # the last bin may still be filling

    def _series(self, slots: NDArray[np.int64]) -> dict[str, Any]:
        bins = self._bins
        out: dict[str, Any] = {}
        for i, lab in self._slots:
            out[lab] = {
                "min": _values(bins.lo_est[slots, i]),
                "max": _values(bins.hi_est[slots, i]),
                "lower": _values(bins.lower[slots, i]),
                "upper": _values(bins.upper[slots, i]),
                "out": bins.out[slots, i].astype(np.int8).tolist(),
            }
            _let_the_monitor_run()
        return out

    def _document(self, full: bool) -> dict[str, Any]:
        """The page's document (lock held): every bin of the window and every item kept
        (``full``), or what changed since the last delta."""
        self._aggregate()
        _let_the_monitor_run()
        bins = self._bins
        last = bins.last_id
        if full:
            first = None if last is None else last - self.n_bins + 1
            min_seq = 0
        else:
            if bins.gen != self._sent_gen:  # a new generation: all of it
                self._sent_id, self._sent_gen = None, bins.gen
            first, min_seq = self._sent_id, self._sent_seq
            if last is not None:  # never more than the window
                oldest = last - self.n_bins + 1
                first = oldest if first is None else max(first, oldest)
            self._sent_id = last
        # copies of the deques (each list() is atomic): an item whose number is taken
        # but not yet appended has the highest number, so the next delta brings it
        kept_onsets, kept_events = list(self._onsets), list(self._events)
        kept_spans, kept_status = list(self._spans), list(self._status)
        if not full:
            seen = [x[0] for k in (kept_onsets, kept_events, kept_spans, kept_status) for x in k]
            self._sent_seq = max([min_seq - 1, *seen]) + 1
        slots = bins.since(first)
        stats = self._stats
        stream = {f: int(getattr(stats, f, 0) or 0) for f in STREAM_FIELDS}
        onsets = [x for s, x in kept_onsets if s >= min_seq]
        events = [x for s, x in kept_events if s >= min_seq]
        status = [x for s, x in kept_status if s >= min_seq]
        t_last = None if last is None else _r((last + 1) * self.bin_width)
        return {
            "type": "full" if full else "delta",
            "gen": bins.gen,
            "labels": list(self.labels),
            "joints": self.n_joints,
            "window": self.window,
            "bin": self.bin_width,
            "t": _r(self._t_prev) if self._n else None,
            "t_last": t_last,
            "samples": self._n,
            "view_errors": self._errors,
            "wall": _r(self._clock() - self._t0, 3),
            "bins": bins.ids[slots].tolist(),
            "series": self._series(slots),
            "onsets": onsets,
            "events": events,
            # spans change (their end is filled in later): every one kept, each time
            "spans": self._span_items(kept_spans),
            "status": status,
            "stream": stream,
            "payload": self._payload_text,
            "drift": _plain(self._drift),
        }

    @staticmethod
    def _onset_item(seq: int, wall: float, o: Any, latency: float) -> dict[str, Any]:
        return {
            "i": seq,
            "wall": _r(wall, 3),
            "t": _r(o.t),
            "observer": str(o.observer),
            "joints": [int(j) for j in o.joints],
            "peak": _r(o.peak, 3),
            "peak_joint": int(o.peak_joint),
            "latency_ms": _r(latency * 1e3, 3),
        }

    @staticmethod
    def _event_item(seq: int, wall: float, ev: Any) -> dict[str, Any]:
        iso = ev.isolation or {}
        force = ev.force or {}
        valid = bool(force.get("valid")) and force.get("peak") is not None
        return {
            "i": seq,
            "wall": _r(wall, 3),
            "t_start": _r(ev.t_start),
            "t_end": _r(ev.t_end),
            "observer": str(ev.observer),
            "joints": [int(j) for j in ev.joints],
            "peak": _r(ev.peak, 3),
            "peak_joint": int(ev.peak_joint),
            "link": _plain(iso.get("link")),
            "alternatives": _plain(list(iso.get("alternatives") or [])),
            "force": _r(float(force["peak"]), 1) if valid else None,
        }

    @staticmethod
    def _span_item(seq: int, wall: float, span: Any) -> dict[str, Any]:
        return {"i": seq, "text": str(span.text()), **_plain(span.to_dict())}

    def _span_items(self, kept: list[Any]) -> list[dict[str, Any]]:
        """The page's items of the spans kept (read now: an end may have been filled in)."""
        return [self._span_item(*x) for x in kept]

    def snapshot(self) -> dict[str, Any]:
        """The full document the page gets first: the bins of the last ``window``
        seconds, the items kept, the stream counters, payload and drift.

        Returns
        -------
        dict
            ``type`` ``"full"``; ``gen`` (the clock's generation); ``labels``,
            ``joints``, ``window`` [s], ``bin`` (bin width [s]); ``t`` (the last
            sample's time stamp), ``t_last`` (the end of the last bin), ``samples``
            (samples seen), ``view_errors`` (samples it could not take); ``bins``:
            the bin indices (bin ``b`` spans ``[b * bin, (b + 1) * bin)`` s);
            ``series``: per label ``min``, ``max`` (the estimate's
            extremes), ``lower``, ``upper`` (the band's outer bounds) and ``out`` (1
            when a sample left the band), each a list per bin of one value per joint
            [N m] (None: not finite); ``onsets`` (``t``, ``observer``, ``joints``,
            ``peak``, ``peak_joint``, ``latency_ms``), ``events`` (``t_start``,
            ``t_end``, ``observer``, ``joints``, ``peak``, ``peak_joint``, ``link``,
            ``alternatives``, ``force`` [N] when estimated), ``spans`` (not evaluated:
            ``text`` and :meth:`~ursafe.live.monitor.Span.to_dict`'s fields),
            ``status`` (``message``), each item with its sequence number ``i`` and
            ``wall`` (seconds since the view was made); ``stream`` (the
            :class:`~ursafe.live.stats.StreamStats` counters of :data:`STREAM_FIELDS`),
            ``payload`` (:meth:`~ursafe.model.payload.Payload.describe`, or None) and
            ``drift`` (:meth:`~ursafe.detection.drift.DriftReport.to_dict` of the
            current segment's reports).
        """
        with self._lock:
            return self._document(full=True)

    def delta(self) -> dict[str, Any]:
        """What changed since the previous :meth:`delta` (``type`` ``"delta"``, the
        fields of :meth:`snapshot`): the bins from the last one sent (it may have
        filled since), the new onsets, events and status lines; every span, the
        counters, payload and drift. A new generation sends all its bins."""
        with self._lock:
            return self._document(full=False)

    @staticmethod
    def encode(doc: dict[str, Any]) -> bytes:
        """A document as compact JSON (strict: no NaN)."""
        return json.dumps(doc, separators=(",", ":"), allow_nan=False).encode()

    # ------------------------------------------------------------------ the server
    def start(self, host: str = "127.0.0.1", port: int = 0, *, process: bool = True) -> str:
        """Serve the page on ``host:port`` (0: a free port).

        With ``process`` (the default) the server runs in a process of its own
        (:mod:`ursafe.live.view.process`): the ring is moved to memory both processes
        map, the rare items go to it through a pipe, and nothing the server does holds
        the monitor's interpreter lock. Without it, in daemon threads of this process.
        The server has no authentication: keep ``host`` a loopback address
        (:func:`~ursafe.live.view.server.is_loopback`) unless the network is trusted.

        Returns
        -------
        str
            The page's URL, ``http://HOST:PORT/``.

        Raises
        ------
        OSError
            The address cannot be bound (in use, not this machine's, unknown name), or
            the server's process could not start.
        """
        if self._server is not None:
            raise RuntimeError("live view: already started")
        server: Any
        if process:
            from ursafe.live.view.process import ViewProcess

            server = ViewProcess(self, host, port)
        else:
            from ursafe.live.view.server import ViewServer

            server = ViewServer(self, host, port)
        self._server = server
        return str(server.url)

    def _ring(self) -> dict[str, NDArray[Any]]:
        """The arrays the loop writes."""
        return {"t": self._t, "g": self._g, "est": self._est, "lo": self._lo, "hi": self._hi}

    def _share(self, arrays: dict[str, NDArray[Any]], link: Any) -> None:
        """Write the ring into ``arrays`` (of the same shapes) from now on, and tell
        ``link`` of each sample (:class:`~ursafe.live.view.process.ViewProcess`)."""
        for name, a in self._ring().items():
            arrays[name][...] = a
        self._t, self._g = arrays["t"], arrays["g"]
        self._est, self._lo, self._hi = arrays["est"], arrays["lo"], arrays["hi"]
        self._link = link
        link.wrote(self._n, self._t_prev, self._errors, self._stats)
        link.state(self._drift, self._payload_text, self._spans)
        for kind, kept in (
            ("onset", self._onsets),
            ("event", self._events),
            ("status", self._status),
        ):
            for _, item in kept:
                link.item(kind, item)

    def _unshare(self) -> None:
        """Back to arrays of its own (the shared memory is about to be unmapped)."""
        self._link = None
        ring = {name: a.copy() for name, a in self._ring().items()}
        self._t, self._g = ring["t"], ring["g"]
        self._est, self._lo, self._hi = ring["est"], ring["lo"], ring["hi"]

    @property
    def url(self) -> str | None:
        """The page's URL once started (None before :meth:`start` and after :meth:`close`)."""
        return None if self._server is None else str(self._server.url)

    def close(self) -> None:
        """Stop the server (its threads or process end, the port is free); safe to call
        twice."""
        server, self._server = self._server, None
        if server is not None:
            server.close()

    def __enter__(self) -> LiveView:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
