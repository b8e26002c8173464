"""Causal, sample-by-sample collision events: the streaming twin of
:func:`ursafe.detection.events.detect_events`.

Fed one estimate at a time, :class:`StreamingEvents` declares a collision at the
same sample as the batch function would (its ``t_start``: the ``min_samples``-th
consecutive sample out of band, after the warm-up, not within ``merge_gap`` of the
previous event), and closes each event once no later crossing can merge into it
(``merge_gap`` seconds after its last sample out of band). A closed event has the
same joints, peak and per-joint first crossing as the batch event: the samples
between its start and its end are buffered (an event's length plus ``merge_gap``,
so memory stays bounded).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ursafe.detection.events import Event

__all__ = ["Onset", "StreamingEvents"]


@dataclass
class Onset:
    """A collision declared at sample time ``t`` (the event's ``t_start``).

    ``joints``: 1-based joints out of band at that sample; ``peak``: the estimate of
    largest magnitude among them [N m, signed], at ``peak_joint``.
    """

    t: float
    joints: list[int]
    observer: str
    peak: float
    peak_joint: int


class StreamingEvents:
    """Threshold crossings -> events, one sample at a time (see the module docstring).

    Parameters
    ----------
    observer : label stored in the events.
    merge_gap, warmup, min_samples : as :func:`~ursafe.detection.events.detect_events`;
        the warm-up counts from the first sample after construction or :meth:`reset`.
    """

    def __init__(
        self, observer: str, merge_gap: float = 0.0, warmup: float = 0.0, min_samples: int = 1
    ) -> None:
        self.observer = observer
        self.merge_gap = float(merge_gap)
        self.warmup = float(warmup)
        self.min_samples = max(1, int(min_samples))
        self.reset()

    def reset(self) -> None:
        """Start again (a new warm-up); an open event is *not* closed: call :meth:`finish`."""
        self._t0: float | None = None
        self._run = 0
        self._open = False
        self._buf_t: list[float] = []
        self._buf_x: list[np.ndarray] = []
        self._buf_m: list[np.ndarray] = []
        self._end = -1  # index into the buffer of the last sample of the last valid run
        self._t_end = -np.inf

    @property
    def open(self) -> bool:
        """An event is in progress (declared, not yet closed)."""
        return self._open

    @property
    def t_open(self) -> float | None:
        """Time of the open event's first sample (None when no event is open)."""
        return self._buf_t[0] if self._open and self._buf_t else None

    def update(
        self, t: float, tau_hat: np.ndarray, lower: np.ndarray, upper: np.ndarray
    ) -> tuple[Onset | None, Event | None]:
        """Process one sample: ``(onset, closed)`` -- a newly declared collision, and an
        event that can no longer grow (each ``None`` when there is none)."""
        if self._t0 is None:
            self._t0 = t
        mask = (tau_hat > upper) | (tau_hat < lower)
        if t < self._t0 + self.warmup:
            mask = np.zeros_like(mask)
        self._run = self._run + 1 if mask.any() else 0
        closed: Event | None = None
        onset: Onset | None = None
        if self._run > self.min_samples:  # a valid run goes on: the event grows
            self._append(t, tau_hat, mask)
            self._end, self._t_end = len(self._buf_t) - 1, t
        elif self._run == self.min_samples:  # a run just became valid
            if self._open and t - self._t_end <= self.merge_gap:
                self._append(t, tau_hat, mask)
                self._end, self._t_end = len(self._buf_t) - 1, t
            else:
                if self._open:
                    closed = self._close()
                self._open = True
                self._append(t, tau_hat, mask)
                self._end, self._t_end = 0, t
                j = np.flatnonzero(mask)
                k = int(j[np.argmax(np.abs(tau_hat[j]))])
                onset = Onset(t, [int(i) + 1 for i in j], self.observer, float(tau_hat[k]), k + 1)
        else:
            if self._open and t - self._t_end > self.merge_gap:
                closed = self._close()
            elif self._open:
                self._append(t, tau_hat, mask)
        return onset, closed

    def finish(self) -> Event | None:
        """Close the open event, if any (end of the stream)."""
        return self._close() if self._open else None

    def _append(self, t: float, x: np.ndarray, m: np.ndarray) -> None:
        self._buf_t.append(t)
        self._buf_x.append(np.array(x, dtype=float))
        self._buf_m.append(np.array(m, dtype=bool))

    def _close(self) -> Event:
        n = self._end + 1
        tt = np.asarray(self._buf_t[:n])
        seg = np.asarray(self._buf_m[:n])
        x = np.asarray(self._buf_x[:n])
        crossed = np.flatnonzero(seg.any(axis=0))
        first = {int(j) + 1: float(tt[int(np.argmax(seg[:, j]))]) for j in crossed}
        vals = x[:, crossed]
        k, jj = np.unravel_index(int(np.argmax(np.abs(vals))), vals.shape)
        ev = Event(
            t_start=float(tt[0]),
            t_end=float(tt[-1]),
            joints=[int(j) + 1 for j in crossed],
            observer=self.observer,
            peak=float(vals[k, jj]),
            peak_joint=int(crossed[jj]) + 1,
            joint_t_start=first,
        )
        self._open = False
        self._buf_t, self._buf_x, self._buf_m = [], [], []
        self._end, self._t_end = -1, -np.inf
        return ev
