"""What a live session did: its result, the spans it did not evaluate, the sample check.

:class:`LiveResult` is what :func:`~ursafe.live.monitor.run_live` returns (counters,
events, latencies, coverage, the exit code); :class:`Span` a span not evaluated;
:func:`check_sample` the test every sample passes before it reaches the observers.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ursafe.detection.events import Event
from ursafe.errors import EXIT_COLLISION, EXIT_DRIFT, EXIT_NOT_EVALUATED, EXIT_OK, most_severe
from ursafe.experiment.log import N_JOINTS, PLAUSIBLE_LIMITS
from ursafe.live.events import Onset
from ursafe.live.stats import StreamStats

__all__ = ["MISSED", "MISSED_MERGE", "LiveResult", "Span", "check_sample"]

#: Sample fields checked by :func:`check_sample` (RTDE name in messages).
_CHECKED = {
    "q": "actual_q",
    "qd": "actual_qd",
    "current": "actual_current",
    "current_target": "target_current",
    "torque_target": "target_moment",
}


#: the limits of the checked fields, one per value of the five vectors in order
_LIMITS = np.repeat([PLAUSIBLE_LIMITS[k] for k in _CHECKED], N_JOINTS)
_LIMIT_T = float(PLAUSIBLE_LIMITS["t"])


def _all_plausible(sample: dict[str, Any]) -> bool:
    """The usual case in one comparison: a float time stamp and every checked field a
    float vector of N_JOINTS values within its limit (False for anything else, which
    :func:`check_sample` then looks at field by field)."""
    t = sample.get("t")
    if type(t) is not float or not -_LIMIT_T <= t <= _LIMIT_T:
        return False
    try:
        x = np.concatenate([sample[k] for k in _CHECKED])
    except (KeyError, TypeError, ValueError):
        return False
    if x.dtype != np.float64 or x.shape != _LIMITS.shape:
        return False
    return bool((np.abs(x) <= _LIMITS).all())  # False for a NaN


def check_sample(sample: dict[str, Any]) -> str | None:
    """Why ``sample`` cannot be evaluated (``"actual_current joint 1 = nan"``), or None.

    A sample is valid when its time stamp is finite and within ``|t| <= 1e10`` s and
    ``q``, ``qd``, ``current`` (and ``current_target``, ``torque_target`` when present)
    are finite vectors within :data:`ursafe.experiment.log.PLAUSIBLE_LIMITS` -- the
    limits every log reader applies, so a recording always reads back.
    """
    if _all_plausible(sample):
        return None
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
