"""Collision events from threshold crossings, and their evaluation against ground truth.

A collision is detected when some joint's estimate leaves its band
:math:`[\\hat\\tau_{d,lb,i}, \\hat\\tau_{d,ub,i}]` (paper §3.4). Consecutive samples out
of band form one *crossing*; crossings closer than ``merge_gap`` seconds (a
collision often makes the estimate oscillate around a bound) are merged into one
:class:`Event`:

* ``t_start``: time of the first sample out of band (the detection instant),
* ``t_end``: time of the last sample out of band,
* ``joints``: the 1-based joints that left their band during the event,
* ``peak``: the estimate of largest magnitude among those joints during the event
  [N m, signed], at joint ``peak_joint``,
* ``joint_t_start``: first crossing time of each of those joints
  (the paper's Tables 4-5 list detection times per joint).

All times are in the log's own time base.

With ground-truth labels (``collision``, simulation), :func:`evaluate` matches
events to the labelled collisions: an event detects a collision if it *starts*
within ``[t_on, t_off + tolerance]`` of it; the detection delay is
``t_start - t_on`` of the first such event. Labelled collisions without one are
*missed*; events that detect none are *false positives* (including events that
start before a collision and run into it: they did not start because of it).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ursafe.errors import InputError

__all__ = [
    "Event",
    "collision_intervals",
    "combine_events",
    "crossing_mask",
    "detect_events",
    "evaluate",
]


@dataclass
class Event:
    """One detected collision (see the module docstring)."""

    t_start: float
    t_end: float
    joints: list[int]
    observer: str
    peak: float
    peak_joint: int
    joint_t_start: dict[int, float] = field(default_factory=dict)
    isolation: dict[str, Any] | None = None  # ursafe.detection.isolation.annotate_events
    force: dict[str, Any] | None = None

    def to_dict(self) -> dict[str, Any]:
        extra = {k: v for k, v in (("isolation", self.isolation), ("force", self.force)) if v}
        return {
            "t_start": self.t_start,
            "t_end": self.t_end,
            "joints": list(self.joints),
            "observer": self.observer,
            "peak": self.peak,
            "peak_joint": self.peak_joint,
            "joint_t_start": {str(j): v for j, v in self.joint_t_start.items()},
            **extra,
        }


def crossing_mask(tau_hat: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Boolean (N, n): sample ``k`` of joint ``i`` is outside ``[lower_i, upper_i]``.

    The bounds are (n,) (static) or (N, n) (time-varying, one row per sample).
    """
    tau_hat = np.asarray(tau_hat, dtype=float)
    lower = np.asarray(lower, dtype=float)
    upper = np.asarray(upper, dtype=float)
    shapes = ((tau_hat.shape[1],), tau_hat.shape) if tau_hat.ndim == 2 else ()
    if tau_hat.ndim != 2 or lower.shape not in shapes or upper.shape != lower.shape:
        raise InputError(
            f"crossings: estimates {tau_hat.shape} and bounds {lower.shape}/{upper.shape} "
            "do not match"
        )
    return (tau_hat > upper) | (tau_hat < lower)


def _runs(flag: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and end (inclusive) indices of the runs of True in a 1-D bool array."""
    f = np.concatenate([[False], flag.astype(bool), [False]])
    d = np.diff(f.astype(np.int8))
    return np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1


def detect_events(
    t: np.ndarray,
    tau_hat: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    observer: str = "",
    merge_gap: float = 0.0,
    warmup: float = 0.0,
    min_samples: int = 1,
) -> list[Event]:
    """Collision events of one detector.

    Parameters
    ----------
    t : (N,) time [s]. tau_hat : (N, n) estimates. lower, upper : (n,) bounds, or
        (N, n) time-varying bounds
        (:meth:`~ursafe.detection.thresholds.bounds.Thresholds.bounds`).
    observer : label stored in the events.
    merge_gap : crossings separated by at most this time [s] form one event.
    warmup : samples with ``t < t[0] + warmup`` are ignored (observer transient).
    min_samples : consecutive samples out of band before an event is declared
        (a debounce; 1 = at the first crossing). The event's ``t_start`` is the
        declaration instant, i.e. the ``min_samples``-th consecutive sample out of
        band, so the reported delays are those of a causal, on-line detector.

    Returns
    -------
    list of Event, by start time.
    """
    t = np.asarray(t, dtype=float)
    mask = crossing_mask(tau_hat, lower, upper)
    if t.shape != (mask.shape[0],):
        raise InputError(f"detect: t has shape {t.shape}, estimates have {mask.shape[0]} samples")
    if warmup > 0 and t.size:
        mask[t < t[0] + warmup] = False
    starts, ends = _runs(np.asarray(mask.any(axis=1)))
    if min_samples > 1 and starts.size:
        keep = ends - starts + 1 >= min_samples
        starts = starts[keep] + (min_samples - 1)
        ends = ends[keep]
    if starts.size == 0:
        return []
    # merge crossings closer than merge_gap
    groups: list[list[int]] = [[int(starts[0]), int(ends[0])]]
    for s, e in zip(starts[1:], ends[1:], strict=True):
        if t[s] - t[groups[-1][1]] <= merge_gap:
            groups[-1][1] = int(e)
        else:
            groups.append([int(s), int(e)])
    tau_hat = np.asarray(tau_hat, dtype=float)
    events = []
    for i0, i1 in groups:
        seg = mask[i0 : i1 + 1]
        crossed = np.flatnonzero(seg.any(axis=0))
        first = {int(j) + 1: float(t[i0 + int(np.argmax(seg[:, j]))]) for j in crossed}
        vals = tau_hat[i0 : i1 + 1, crossed]
        k, jj = np.unravel_index(int(np.argmax(np.abs(vals))), vals.shape)
        events.append(
            Event(
                t_start=float(t[i0]),
                t_end=float(t[i1]),
                joints=[int(j) + 1 for j in crossed],
                observer=observer,
                peak=float(vals[k, jj]),
                peak_joint=int(crossed[jj]) + 1,
                joint_t_start=first,
            )
        )
    return events


def combine_events(events: Sequence[Event], merge_gap: float = 0.0, label: str = "") -> list[Event]:
    """Union of several detectors' events (the paper's suggestion of a fast and a slow
    observer together): overlapping or close events (gap <= ``merge_gap``) merge; the
    merged event starts at the earliest detection."""
    evs = sorted(events, key=lambda e: e.t_start)
    out: list[Event] = []
    for e in evs:
        if out and e.t_start - out[-1].t_end <= merge_gap:
            o = out[-1]
            o.t_end = max(o.t_end, e.t_end)
            o.joints = sorted(set(o.joints) | set(e.joints))
            for j, tj in e.joint_t_start.items():
                o.joint_t_start[j] = min(tj, o.joint_t_start.get(j, tj))
            if abs(e.peak) > abs(o.peak):
                o.peak, o.peak_joint = e.peak, e.peak_joint
            names = o.observer.split("+")
            if e.observer not in names:
                o.observer = "+".join([*names, e.observer])
        else:
            out.append(
                Event(
                    e.t_start,
                    e.t_end,
                    list(e.joints),
                    e.observer,
                    e.peak,
                    e.peak_joint,
                    dict(e.joint_t_start),
                )
            )
    if label:
        for o in out:
            o.observer = label
    return out


def collision_intervals(t: np.ndarray, collision: np.ndarray) -> list[tuple[float, float]]:
    """Labelled collisions as ``(t_on, t_off)`` from a 0/1 label per sample."""
    t = np.asarray(t, dtype=float)
    c = np.asarray(collision)
    if c.shape != t.shape:
        raise InputError(f"collision labels: shape {c.shape} does not match t {t.shape}")
    s, e = _runs(c > 0)
    return [(float(t[a]), float(t[b])) for a, b in zip(s, e, strict=True)]


def evaluate(
    events: Sequence[Event],
    t: np.ndarray,
    collision: np.ndarray,
    tolerance: float = 0.5,
    tau_ext: np.ndarray | None = None,
) -> dict[str, Any]:
    """Detection delays, missed collisions and false positives against labels.

    Parameters
    ----------
    events : the detector's events. t : (N,) time. collision : (N,) 0/1 labels.
    tolerance : an event starting up to this long after a collision ends still
        detects it [s].
    tau_ext : (N, n) ground-truth external torque, optional: adds each collision's
        peak |tau_ext| and the joints it loads (> 5 % of that peak).

    Returns
    -------
    dict with ``collisions`` (one entry per labelled collision: ``t_on``, ``t_off``,
    ``detected``, ``delay``, ``event``), ``n_collisions``, ``n_detected``, ``missed``,
    ``false_positives`` (count), ``false_positive_events`` (their start times),
    ``max_delay`` and ``mean_delay`` (None if nothing detected).
    """
    intervals = collision_intervals(t, collision)
    t = np.asarray(t, dtype=float)
    used: set[int] = set()
    rows = []
    for on, off in intervals:
        match = None
        for i, e in enumerate(events):
            if on <= e.t_start <= off + tolerance:
                match = i
                break
        row: dict[str, Any] = {
            "t_on": on,
            "t_off": off,
            "detected": match is not None,
            "delay": None if match is None else events[match].t_start - on,
            "event": match,
        }
        if tau_ext is not None:
            sel = (t >= on) & (t <= off)
            seg = np.abs(np.asarray(tau_ext, dtype=float)[sel])
            peak = float(seg.max()) if seg.size else 0.0
            row["peak_tau_ext"] = peak
            row["joints_true"] = (
                [int(j) + 1 for j in np.flatnonzero(seg.max(axis=0) > 0.05 * peak)]
                if seg.size and peak > 0
                else []
            )
        rows.append(row)
        # every event starting inside this collision's window belongs to it
        for i, e in enumerate(events):
            if on <= e.t_start <= off + tolerance:
                used.add(i)
    fps = [i for i in range(len(events)) if i not in used]
    delays = [r["delay"] for r in rows if r["detected"]]
    return {
        "collisions": rows,
        "n_collisions": len(rows),
        "n_detected": len(delays),
        "missed": len(rows) - len(delays),
        "false_positives": len(fps),
        "false_positive_events": [events[i].t_start for i in fps],
        "max_delay": max(delays) if delays else None,
        "mean_delay": float(np.mean(delays)) if delays else None,
    }
