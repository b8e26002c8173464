"""Thresholded observers, one sample at a time: what ``ursafe monitor`` runs.

:class:`LiveDetector` builds, from a thresholds file (:func:`ursafe.detection.thresholds_file.
read_thresholds`), the same observers ``ursafe detect`` builds (same resolved
parameters) and feeds them through their streaming :meth:`~ursafe.observers.base.
Observer.step` -- the code whose batch twin :meth:`~ursafe.observers.base.Observer.replay`
``detect`` runs, equal to ~1e-12. Each estimate is compared with the detector's bounds
(static, or the dynamic bounds of :mod:`ursafe.detection.dynamic`, whose acceleration
feature is a causal high-pass filter stepped here sample by sample) and passed to
:class:`~ursafe.live.events.StreamingEvents`. So the monitor's events on a stream are
``detect``'s events on the recording of that stream (same joints, same first-detection
sample) as long as the stream was not interrupted: after a reconnection the
observers start again (initialised under the paper's "no collision" assumption,
§3.1) and the warm-up applies again.

The Eq. (38) baseline ``ur`` is supported too: :math:`\\mathrm{diag}(K)(I_{target} -
I_{real})` needs no state.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ursafe.detection.baseline import BASELINE_NAME
from ursafe.detection.bounds import DynamicThresholds, Thresholds
from ursafe.detection.events import Event
from ursafe.detection.isolation import (
    ISOLATION_LEAD,
    IsolationSettings,
    annotate_events,
    model_kinematics,
)
from ursafe.detection.settings import DetectionSettings
from ursafe.errors import InputError
from ursafe.live.events import Onset, StreamingEvents
from ursafe.observers import Observer, make_observer
from ursafe.observers.bandpass import highpass_step

__all__ = ["Decision", "LiveDetector"]


@dataclass
class _Channel:
    label: str
    observer: Observer | None  # None = the Eq. 38 baseline
    th: Thresholds
    events: StreamingEvents
    closed: list[Event] = field(default_factory=list)
    # dynamic thresholds: causal acceleration feature (high-pass of qd)
    qd_prev: np.ndarray | None = None
    qdd_hp: np.ndarray | None = None


@dataclass
class Decision:
    """The outcome of one sample: onsets declared and events closed by it; ``finite``
    is False when an estimate was not finite (the caller re-initialises: the monitor
    then resets the detector)."""

    t: float
    onsets: list[Onset]
    closed: list[Event]
    finite: bool = True


class LiveDetector:
    """Streaming detectors of a thresholds file.

    Parameters
    ----------
    model : DynamicsModel. gains : (n,) drive gains [N m/A].
    thresholds : :func:`~ursafe.detection.thresholds_file.read_thresholds` result.
    labels : detectors to run (default: every non-baseline detector of the file, and
        the thresholded Eq. 38 baseline when ``baseline``).
    merge_gap, warmup, min_samples : as ``ursafe detect`` (the ``[detection]`` config);
        None: :class:`~ursafe.detection.settings.DetectionSettings`'s defaults.
    isolation : ``[isolation]`` settings of the ``isolation`` and ``force`` each closed
        event gets, as ``detect``'s (:func:`~ursafe.detection.isolation.annotate_events`,
        on the samples of the event and the second before it, which this detector keeps;
        default :class:`~ursafe.detection.isolation.IsolationSettings`).
    robot : kinematics of the force estimate (default: the model's own,
        :func:`~ursafe.detection.isolation.model_kinematics`).
    """

    def __init__(
        self,
        model: Any,
        gains: np.ndarray,
        thresholds: dict[str, Any],
        labels: Sequence[str] | None = None,
        merge_gap: float | None = None,
        warmup: float | None = None,
        min_samples: int | None = None,
        baseline: bool = False,
        isolation: IsolationSettings | None = None,
        robot: Any = None,
    ) -> None:
        d = DetectionSettings()
        merge_gap = d.merge_gap if merge_gap is None else merge_gap
        warmup = d.warmup if warmup is None else warmup
        min_samples = d.min_samples if min_samples is None else min_samples
        dets: dict[str, Thresholds] = thresholds["detectors"]
        where = thresholds.get("_path", "thresholds")
        if labels:
            missing = [lab for lab in labels if lab not in dets]
            if missing:
                raise InputError(
                    f"{where}: no thresholds for {', '.join(map(repr, missing))} "
                    f"(it has {', '.join(map(repr, dets))})"
                )
            chosen = list(dict.fromkeys(labels))
        else:
            chosen = [lab for lab, th in dets.items() if th.params.get("observer") != BASELINE_NAME]
            if baseline:  # as `ursafe detect`: the thresholded Eq. 38 baseline beside
                chosen += [
                    lab for lab, th in dets.items() if th.params.get("observer") == BASELINE_NAME
                ]
        if not chosen:
            raise InputError(f"{where}: no detector to run")
        self.gains = np.asarray(gains, dtype=float)
        self.n = int(self.gains.size)
        self.warmup = float(warmup)
        self.channels: list[_Channel] = []
        for lab in chosen:
            th = dets[lab]
            name = th.params.get("observer")
            obs = None
            if name != BASELINE_NAME:
                obs = make_observer(str(name), model, **th.params.get("params", {}))
            if th.n != self.n:
                raise InputError(f"{where}: detector {lab!r} has {th.n} bounds for {self.n} joints")
            self.channels.append(
                _Channel(lab, obs, th, StreamingEvents(lab, merge_gap, warmup, min_samples))
            )
        self.needs_target = any(c.observer is None for c in self.channels)
        self._t_prev: float | None = None
        self.model = model
        self.isolation = isolation or IsolationSettings()
        if robot is None:  # here, not on the first event inside the real-time loop
            robot = model_kinematics(model)
        self._robot = robot
        self._dets = dets
        # the recent samples isolation reads when an event closes: the open events' and
        # ISOLATION_LEAD seconds before (the decoupled estimate's filter settles there)
        self._buf_t: deque[float] = deque()
        self._buf_q: deque[np.ndarray] = deque()
        self._buf_est: dict[str, deque[np.ndarray]] = {c.label: deque() for c in self.channels}

    @property
    def labels(self) -> list[str]:
        return [c.label for c in self.channels]

    def reset(self) -> list[Event]:
        """Start every observer and the warm-up again; returns the events it closes."""
        out = self.finish()
        for c in self.channels:
            if c.observer is not None:
                c.observer.reset()
            c.events.reset()
            c.qd_prev = c.qdd_hp = None
        self._t_prev = None
        self._buf_t, self._buf_q = deque(), deque()
        self._buf_est = {c.label: deque() for c in self.channels}
        return out

    def finish(self) -> list[Event]:
        """Close the open events (end of the stream)."""
        out = []
        for c in self.channels:
            ev = c.events.finish()
            if ev is not None:
                c.closed.append(ev)
                out.append(ev)
        self._annotate(out)
        return out

    def events(self) -> list[Event]:
        """Every closed event so far, by start time (as ``detect``'s ``events``)."""
        return sorted((e for c in self.channels for e in c.closed), key=lambda e: e.t_start)

    def step(
        self,
        t: float,
        q: np.ndarray,
        qd: np.ndarray,
        current: np.ndarray,
        current_target: np.ndarray | None = None,
    ) -> Decision:
        """Process one sample (time ``t`` [s], currents [A]) through every detector."""
        dt = 0.0 if self._t_prev is None else t - self._t_prev
        if self._t_prev is not None and not dt > 0:
            raise InputError(f"live detector: time went from {self._t_prev} to {t}")
        self._t_prev = t
        tau = current * self.gains  # Eq. 9
        ests: dict[str, np.ndarray] = {}
        onsets: list[Onset] = []
        closed: list[Event] = []
        for c in self.channels:
            if c.observer is None:
                if current_target is None:
                    raise InputError(f"detector {c.label!r} needs the target current")
                est = (current_target - current) * self.gains  # Eq. 38
            else:
                est = c.observer.step(q, qd, tau, dt)
            ests[c.label] = np.array(est, dtype=float)
            lower, upper = self._bounds(c, qd, dt)
            onset, ev = c.events.update(t, est, lower, upper)
            if onset is not None:
                onsets.append(onset)
            if ev is not None:
                c.closed.append(ev)
                closed.append(ev)
        # the sample is kept once every channel has processed it (the buffers stay aligned)
        self._buf_t.append(float(t))
        self._buf_q.append(np.array(q, dtype=float))
        for lab, x in ests.items():
            self._buf_est[lab].append(x)
        self._annotate(closed)
        # keep the open events' samples and ISOLATION_LEAD s before the oldest of them
        starts = [c.events.t_open for c in self.channels if c.events.t_open is not None]
        self._trim(min([t, *starts]) - ISOLATION_LEAD)
        finite = all(bool(np.all(np.isfinite(x))) for x in ests.values())
        return Decision(t, onsets, closed, finite)

    def _trim(self, t_keep: float) -> None:
        """Forget the samples before ``t_keep`` (from the front: O(1) per sample)."""
        while self._buf_t and self._buf_t[0] < t_keep:
            self._buf_t.popleft()
            self._buf_q.popleft()
            for buf in self._buf_est.values():
                buf.popleft()

    def _annotate(self, events: list[Event]) -> None:
        """``isolation`` and ``force`` of closed events, from the kept samples."""
        if not events or not self._buf_t:
            return
        labels = {e.observer for e in events}
        est = {lab: np.asarray(self._buf_est[lab]) for lab in labels}
        observers = {c.label: c.observer for c in self.channels if c.label in labels}
        annotate_events(
            events,
            np.asarray(self._buf_t),
            np.asarray(self._buf_q),
            est,
            self._dets,
            self._robot,
            self.isolation,
            observers,
            self.model,
        )

    @staticmethod
    def _bounds(c: _Channel, qd: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        th = c.th
        if not isinstance(th, DynamicThresholds):
            return th.lower, th.upper
        assert th.coef_lower is not None and th.coef_upper is not None
        wc = np.full(qd.shape, float(th.qdd_cutoff))
        if c.qd_prev is None or c.qdd_hp is None:
            c.qdd_hp = np.zeros_like(qd)
        else:
            c.qdd_hp = highpass_step(c.qd_prev, c.qdd_hp, qd, wc, dt)
        c.qd_prev = np.array(qd, dtype=float)
        v = np.abs(qd)
        w = np.abs(th.qdd_cutoff * c.qdd_hp)
        cu, cl = th.coef_upper, th.coef_lower
        fu = cu[:, 0] + cu[:, 1] * v + cu[:, 2] * w
        fl = cl[:, 0] - cl[:, 1] * v - cl[:, 2] * w
        return (
            fl - th.margin * np.abs(fl) - th.abs_margin,
            fu + th.margin * np.abs(fu) + th.abs_margin,
        )
