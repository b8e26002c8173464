"""Counting new, repeated, missed and late samples of a stream from its time stamps.

ur_rtde's getters return the latest sample its background thread received, so a
poll may see a sample again (*repeated*: polled before the next one arrived -- normal
when polling faster than the controller), or miss some (the time stamp jumped by
more than one period: *missed* = the jump in periods minus one). A sample is *late*
when it is seen more than ``late_after`` periods after it was due on the
controller's clock, as extrapolated from the first sample (so a monitor falling
behind shows up even when it misses nothing). The period is the controller's (2 ms at
500 Hz); it is estimated from the time stamps when not given.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

__all__ = ["StreamStats"]


@dataclass
class StreamStats:
    """Counters of one stream (see the module docstring). ``period`` [s]."""

    period: float | None = None
    late_after: float = 2.0
    drift: float = 2e-4
    received: int = 0
    missed: int = 0
    repeated: int = 0
    late: int = 0
    gaps: int = 0
    reconnects: int = 0
    #: samples rejected before the observers (non-finite or implausible values)
    invalid: int = 0
    #: times the stream was lost (no new sample before the deadline, or not RTDE)
    stream_lost: int = 0
    #: times the controller's clock went back (or jumped forward) within a connection
    clock_jumps: int = 0
    t_first: float | None = None
    t_last: float | None = None
    _floor: float | None = None
    _ts_ref: float | None = None

    def see(self, ts: float, wall: float) -> str:
        """Classify a polled time stamp ``ts`` seen at wall-clock ``wall`` [s]:
        ``"new"``, ``"repeated"`` or ``"old"`` (older than the last one: ignored)."""
        if self.t_last is not None and ts == self.t_last:
            self.repeated += 1
            return "repeated"
        if self.t_last is not None and ts < self.t_last:
            return "old"
        if self.t_last is not None:
            dt = ts - self.t_last
            if self.period is None:
                self.period = dt
            k = int(round(dt / self.period))
            if k > 1:
                self.missed += k - 1
                self.gaps += 1
        else:
            self.t_first = ts
        offset = wall - ts
        if self._floor is None or self._ts_ref is None:
            self._floor = offset
        else:
            self._floor = min(self._floor + self.drift * (ts - self._ts_ref), offset)
            if self.period is not None and offset - self._floor > self.late_after * self.period:
                self.late += 1
        self._ts_ref = ts
        self.received += 1
        self.t_last = ts
        return "new"

    def restart(self, reconnect: bool = True) -> None:
        """After a reconnection (or a clock jump, ``reconnect=False``): the clock
        reference is taken again; counters stay."""
        self._floor = self._ts_ref = None
        self.t_last = None
        if reconnect:
            self.reconnects += 1

    def skip(self, ts: float, max_ahead: float) -> None:
        """A sample at ``ts`` that was rejected: the next one is not counted as missed
        because of it (when ``ts`` lies less than ``max_ahead`` [s] after the last one)."""
        if self.t_last is not None and self.t_last < ts <= self.t_last + max_ahead:
            self.t_last = ts

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d.pop("_floor")
        d.pop("_ts_ref")
        return d
