"""Thresholded observers, one sample at a time: what ``ursafe monitor`` runs.

:class:`LiveDetector` builds, from a thresholds file (:func:`ursafe.detection.thresholds.file.
read_thresholds`), the same observers ``ursafe detect`` builds (same resolved
parameters) and feeds them through their streaming :meth:`~ursafe.observers.base.
Observer.step` -- the code whose batch twin :meth:`~ursafe.observers.base.Observer.replay`
``detect`` runs, equal to ~1e-12. Each estimate is compared with the detector's bounds
(static, or the dynamic bounds of :mod:`ursafe.detection.thresholds.dynamic`, whose acceleration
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
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from ursafe.detection.baseline import BASELINE_NAME
from ursafe.detection.drift import (
    DriftReport,
    DriftSettings,
    DriftTracker,
    StreamingColumns,
    disturbance_rate,
    drift_regressor_names,
    supports_drift,
)
from ursafe.detection.events import Event
from ursafe.detection.isolation import (
    ISOLATION_LEAD,
    IsolationSettings,
    annotate_events,
    model_kinematics,
)
from ursafe.detection.settings import DetectionSettings
from ursafe.detection.thresholds.bounds import DynamicThresholds, Thresholds
from ursafe.errors import InputError
from ursafe.live.events import Onset, StreamingEvents
from ursafe.observers import Observer, make_observer
from ursafe.observers.bandpass import highpass_step

if TYPE_CHECKING:
    from ursafe.model.robot import Robot
    from ursafe.observers.dynamics import DynamicsModel, RobotDynamics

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
    # drift (ursafe.detection.drift): the tracker, its columns, the open block's samples
    tracker: DriftTracker | None = None
    columns: StreamingColumns | None = None
    block: int = -1
    rows: list[tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = field(
        default_factory=list
    )
    # the noise factor on the bounds after the warm-up (1 until it is known)
    noise: np.ndarray | None = None
    warm_est: list[tuple[float, np.ndarray]] = field(default_factory=list)


@dataclass
class Decision:
    """The outcome of one sample: onsets declared and events closed by it; ``finite``
    is False when an estimate was not finite (the caller re-initialises: the monitor
    then resets the detector)."""

    t: float
    onsets: list[Onset]
    closed: list[Event]
    finite: bool = True
    #: label -> (n,) estimate and the (lower, upper) bounds it was compared with (what
    #: the live view shows; references to this sample's arrays, not copies)
    estimates: dict[str, np.ndarray] = field(default_factory=dict)
    bounds: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)


class LiveDetector:
    """Streaming detectors of a thresholds file.

    Parameters
    ----------
    model : DynamicsModel. gains : (n,) drive gains [N m/A].
    thresholds : :func:`~ursafe.detection.thresholds.file.read_thresholds` result.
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
    drift : :class:`~ursafe.detection.drift.DriftSettings` (default its defaults): the
        drift estimate ``detect`` removes, removed here the same way, block by block
        (:class:`~ursafe.detection.drift.DriftTracker`), and the noise factor on the
        bounds after the warm-up (:func:`~ursafe.detection.engine.noise_factor`).
    payload : the :class:`~ursafe.model.payload.Payload` the observers' model carries
        (:meth:`set_payload` changes it; None: the model's own).
    """

    def __init__(
        self,
        model: DynamicsModel,
        gains: np.ndarray,
        thresholds: dict[str, Any],
        labels: Sequence[str] | None = None,
        merge_gap: float | None = None,
        warmup: float | None = None,
        min_samples: int | None = None,
        baseline: bool = False,
        isolation: IsolationSettings | None = None,
        robot: Robot | None = None,
        drift: DriftSettings | None = None,
        payload: Any = None,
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
        self.drift = drift if drift is not None else DriftSettings()
        self.payload = payload
        self._base_model = model
        if payload is not None and not payload.is_none:
            # a payload is added to the robot model's inertial parameters: a RobotDynamics
            # (another model raises AttributeError here, as it always did)
            model = cast("RobotDynamics", model).with_payload(payload)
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
        self._dt = 0.0
        self._t0: float | None = None
        self.model = model
        self._adapt = self.drift.enabled and supports_drift(model)
        self._no_drift: set[str] = set()
        self._past_drift: list[DriftReport] = []
        self._raw: tuple[float, Any] | None = None
        # the sample rate of the observers' disturbance rate: the calibration's (as detect)
        env = thresholds.get("envelope") or {}
        self._rate_hz: float | None = float(env["rate"]) if env.get("rate") else None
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
        self._past_drift += [r for r in self.drift_reports(current=True) if r.findings]
        for c in self.channels:
            if c.observer is not None:
                c.observer.reset()
            c.events.reset()
            c.qd_prev = c.qdd_hp = None
            c.tracker = c.columns = None
            c.block, c.rows, c.noise, c.warm_est = -1, [], None, []
        self._t_prev = None
        self._t0 = None
        self._buf_t, self._buf_q = deque(), deque()
        self._buf_est = {c.label: deque() for c in self.channels}
        return out

    def set_payload(self, payload: Any) -> list[Event]:
        """A payload change (the controller's ``payload`` fields): the observers get the
        model with ``payload`` and start again (:meth:`reset`: their momentum
        :math:`M(q)\\dot q` jumps with the model, which must not become an event), with
        the warm-up. Returns the events it closes."""
        out = self.reset()
        self.payload = payload
        model = self._base_model
        if payload is not None and not payload.is_none:
            # a payload is added to the robot model's inertial parameters: a RobotDynamics
            # (another model raises AttributeError here, as it always did)
            model = cast("RobotDynamics", model).with_payload(payload)
        self.model = model
        for c in self.channels:
            if c.observer is not None:
                c.observer = make_observer(
                    str(c.th.params.get("observer")), model, **c.th.params.get("params", {})
                )
        self._adapt = self.drift.enabled and supports_drift(model)
        return out

    def drift_reports(self, current: bool = False) -> list[DriftReport]:
        """The adapted detectors' drift (:class:`~ursafe.detection.drift.DriftReport`):
        the earlier segments' reports with findings, then the current segment's
        (``current``: only those)."""
        now = [
            c.tracker.report(self.n)
            for c in self.channels
            if c.tracker is not None and c.label not in self._no_drift
        ]
        return now if current else [*self._past_drift, *now]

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
        self._dt = dt
        if self._t0 is None:
            self._t0 = float(t)
        tau = current * self.gains  # Eq. 9
        ests: dict[str, np.ndarray] = {}
        bounds: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        onsets: list[Onset] = []
        closed: list[Event] = []
        for c in self.channels:
            if c.observer is None:
                if current_target is None:
                    raise InputError(f"detector {c.label!r} needs the target current")
                est = (current_target - current) * self.gains  # Eq. 38
            else:
                est = c.observer.step(q, qd, tau, dt)
            lower, upper = self._bounds(c, qd, dt)
            if c.observer is not None and self._adapt:
                est = self._adapted(c, t, q, qd, np.asarray(est, dtype=float), lower, upper)
            if c.observer is not None and c.th.noise_hf_warmup is not None:
                lower, upper = self._noise(c, t, est, lower, upper)
            ests[c.label] = np.array(est, dtype=float)
            bounds[c.label] = (lower, upper)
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
        return Decision(t, onsets, closed, finite, ests, bounds)

    def _adapted(
        self,
        c: _Channel,
        t: float,
        q: np.ndarray,
        qd: np.ndarray,
        r: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
    ) -> np.ndarray:
        """The estimate minus the drift (as :func:`~ursafe.detection.drift.adapt_log`)."""
        if c.tracker is None:  # the first sample: its rate, columns and calibration
            assert c.observer is not None
            rate_hz = 1.0 / 0.002 if self._rate_hz is None else self._rate_hz
            rate = disturbance_rate(c.observer, self.model, rate_hz, q0=q)
            if rate is None:  # a band-pass: nothing to adapt
                self._no_drift.add(c.label)
                c.tracker = DriftTracker([], np.ones(self.n), self.drift, self.warmup)
                return r
            cal = c.th.params.get("drift") or {}
            names = drift_regressor_names(self.model, self.drift.payload)
            half = 0.5 * (c.th.upper - c.th.lower)
            c.tracker = DriftTracker(
                names, half, self.drift, self.warmup, cal.get("theta"), cal.get("spread"),
                c.label,
            )  # fmt: skip
            # drift is adapted only when supports_drift found the Eq. 3 friction in the
            # model's pi, which only the robot model (RobotDynamics) has
            c.columns = StreamingColumns(
                cast("RobotDynamics", self.model), self.drift.payload, rate
            )
        if c.label in self._no_drift or c.columns is None:
            return r
        if self._raw is None or self._raw[0] != t:  # one sample's columns for every detector
            self._raw = (t, c.columns.raw(q, qd))
        phi = c.columns.step(t, q, qd, self._raw[1])
        blk = c.tracker.block_of(t)
        if blk != c.block and c.rows:  # the block closed: learn from it
            self._learn(c)
        c.block = blk
        a = c.tracker.correct(phi[None], r[None])[0]
        lo, up = _as_shape(lower, r.shape), _as_shape(upper, r.shape)
        c.rows.append((float(t), phi, r, a, lo, up))
        return a

    @staticmethod
    def _learn(c: _Channel) -> None:
        """The drift tracker learns the open block's samples (the block is closed)."""
        assert c.tracker is not None
        ts, ph, rr, aa, lo, up = (np.asarray(x) for x in zip(*c.rows, strict=True))
        c.tracker.learn(ts, ph, rr, aa, lo, up)
        c.rows = []

    def prepare(self, period: float | None = None) -> None:
        """Work for the next sample done now, after this one's decision: a drift block
        that the next sample (expected ``period`` s after the last one; default the
        last time step) will close is learnt here instead of inside that sample's
        :meth:`step`. The same samples are learnt in the same order, so the results do
        not change; only the learning leaves the decision's path (the monitor calls this
        after each sample, while it waits for the next). A next sample that comes
        earlier than expected, still inside the learnt block, opens a block of its own
        (the block is learnt in two parts: the only case where this differs from
        ``detect``)."""
        if not self._adapt or self._t_prev is None:
            return
        dt = self._dt if period is None else float(period)
        if not dt > 0:
            return
        t_next = self._t_prev + dt
        for c in self.channels:
            if c.tracker is None or not c.rows or c.label in self._no_drift:
                continue
            if c.tracker.block_of(t_next) != c.block:
                self._learn(c)

    def _noise(
        self, c: _Channel, t: float, est: np.ndarray, lower: np.ndarray, upper: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The bounds after the warm-up times the noise factor of the warm-up
        (:func:`~ursafe.detection.engine.noise_factor`, as ``detect``)."""
        assert self._t0 is not None
        if t < self._t0 + self.warmup:
            c.warm_est.append((float(t), np.array(est, dtype=float)))
            return lower, upper
        if c.noise is None:
            from ursafe.detection.engine import noise_factor

            if c.warm_est:
                ts = np.array([x for x, _ in c.warm_est])
                es = np.array([e for _, e in c.warm_est])
                c.noise = noise_factor(es, ts, c.th.noise_hf_warmup, self.warmup)
            else:
                c.noise = np.ones(self.n)
            c.warm_est = []
        return lower * c.noise, upper * c.noise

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


def _as_shape(x: Any, shape: tuple[int, ...]) -> np.ndarray:
    """``x`` as a float array of ``shape`` (itself when it is one already: no copy)."""
    if isinstance(x, np.ndarray) and x.dtype == np.float64 and x.shape == shape:
        return x
    return np.broadcast_to(np.asarray(x, dtype=float), shape)
