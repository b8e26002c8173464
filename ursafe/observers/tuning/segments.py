"""What a single-joint tuning log contains: its moving joint and its constant-velocity
segments (paper §3.3.2), and the settings of the Kalman tuning.

:func:`moving_joint` finds the one joint a log moves (the largest path
:math:`\\int|\\dot q|dt`, which must dominate every other joint's);
:func:`constant_velocity_segments` finds, in every log and for every joint, the
segments over which the velocity noise :math:`R_{\\dot q}` is measured: the velocity
smoothed at ``segment_cutoff`` Hz is at least ``min_velocity`` in magnitude and its
derivative at most ``max_acceleration``, for at least ``min_duration`` seconds after
dropping ``edge`` seconds at each end; a candidate is kept only if it is flat, i.e. a
quadratic fit of the raw velocity varies by at most ``flatness`` times the residual
standard deviation (this rejects the crests of a sinusoidal swing, which are slow but
not constant). :func:`ursafe.observers.tuning.kalman.tune_kalman` pools them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ursafe.errors import InputError
from ursafe.observers.base import scalar_param

__all__ = ["KalmanTuningSettings", "Segment", "constant_velocity_segments", "moving_joint"]


@dataclass
class KalmanTuningSettings:
    """Settings of :func:`~ursafe.observers.tuning.kalman.tune_kalman` (see the docstrings
    of this module and of :mod:`ursafe.observers.tuning.kalman`).

    Attributes
    ----------
    rest_velocity : rad/s; a joint moves above, is still below (filtered velocity).
    dominance : the moving joint's path must be this many times every other joint's.
    outlier : drop residuals beyond this many robust standard deviations (0 = keep all).
    current : ``"raw"`` (default) or ``"filtered"`` current in :math:`\\tau = K i`.
    min_velocity : rad/s, constant-velocity segments move at least this fast.
    max_acceleration : rad/s², bound of the smoothed acceleration in a segment.
    min_duration : s, shortest segment (after ``edge`` is dropped at each end).
    edge : s dropped at each end of a candidate segment.
    flatness : the quadratic trend of a segment may vary by this many noise std.
    segment_cutoff : Hz, low-pass of the velocity used to find the segments.
    """

    rest_velocity: float = 0.02
    dominance: float = 3.0
    outlier: float = 6.0
    current: str = "raw"
    min_velocity: float = 0.05
    max_acceleration: float = 0.05
    min_duration: float = 0.5
    edge: float = 0.1
    flatness: float = 1.0
    segment_cutoff: float = 2.0

    def with_overrides(self, **values: Any) -> KalmanTuningSettings:
        """A checked copy with the given fields replaced (``None`` values keep the field)."""
        return replace(self, **{k: v for k, v in values.items() if v is not None}).check()

    def check(self) -> KalmanTuningSettings:
        """Validate the settings; returns ``self``."""
        for name in ("rest_velocity", "min_velocity", "max_acceleration", "min_duration"):
            scalar_param(getattr(self, name), f"tune kalman: {name}", positive=True)
        for name in ("outlier", "edge"):
            scalar_param(getattr(self, name), f"tune kalman: {name}", nonneg=True)
        scalar_param(self.flatness, "tune kalman: flatness", positive=True)
        scalar_param(self.segment_cutoff, "tune kalman: segment_cutoff", positive=True)
        if scalar_param(self.dominance, "tune kalman: dominance", positive=True) < 1:
            raise InputError(f"tune kalman: dominance must be >= 1, got {self.dominance}")
        if self.current not in ("raw", "filtered"):
            raise InputError(
                f"tune kalman: current must be 'raw' or 'filtered', got {self.current!r}"
            )
        return self


@dataclass
class Segment:
    """A constant-velocity segment: ``log`` index, ``joint`` (0-based), time span
    ``t0``-``t1`` [s, the log's time base], ``n`` samples, ``mean`` velocity [rad/s],
    ``var`` of :math:`\\dot q - \\bar{\\dot q}` [(rad/s)²], ``trend`` (peak-to-peak of the
    quadratic fit, in noise std)."""

    log: int
    joint: int
    t0: float
    t1: float
    n: int
    mean: float
    var: float
    trend: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "log": self.log,
            "joint": self.joint + 1,
            "t0": self.t0,
            "t1": self.t1,
            "n": self.n,
            "mean": self.mean,
            "var": self.var,
            "trend": self.trend,
        }


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Half-open index ranges ``[a, b)`` of the True runs of ``mask``."""
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(), strict=True))


def _smooth_velocity(
    t: np.ndarray, qd: np.ndarray, cutoff: float, order: int, where: str
) -> tuple[np.ndarray, np.ndarray]:
    """Zero-phase low-passed velocity and its derivative at the log's own time stamps
    (on a uniform grid, as :func:`ursafe.processing.filtering.process` does)."""
    import scipy.interpolate

    from ursafe.processing.filtering import central_difference, lowpass, sampling_rate

    fs = sampling_rate(t)
    grid = t[0] + np.arange(int(np.floor((t[-1] - t[0]) * fs)) + 1) / fs
    v = lowpass(scipy.interpolate.CubicSpline(t, qd, axis=0)(grid), fs, cutoff, order, where)
    a = central_difference(grid, v)
    back = scipy.interpolate.CubicSpline(grid, np.hstack([v, a]), axis=0)(t)
    n = qd.shape[1]
    return back[:, :n], back[:, n:]


def constant_velocity_segments(
    t: Any,
    qd: Any,
    settings: KalmanTuningSettings | None = None,
    log_index: int = 0,
    order: int = 5,
    where: str = "log",
) -> list[Segment]:
    """Constant-velocity segments of every joint of one log (criteria: module docstring).

    Parameters
    ----------
    t : (N,) time [s]. qd : (N, n) measured (raw) velocities [rad/s].
    settings : :class:`KalmanTuningSettings`. log_index : stored in each segment.
    order : Butterworth order of the smoothing.

    Returns
    -------
    list of :class:`Segment`, by joint then time.
    """
    s = (settings or KalmanTuningSettings()).check()
    t = np.asarray(t, dtype=float)
    qd = np.asarray(qd, dtype=float)
    if qd.ndim != 2 or qd.shape[0] != t.shape[0]:
        raise InputError(f"{where}: qd has shape {qd.shape}, expected ({t.shape[0]}, n)")
    v_s, a_s = _smooth_velocity(t, qd, s.segment_cutoff, order, f"{where}: qd")
    out: list[Segment] = []
    for j in range(qd.shape[1]):
        cand = (np.abs(v_s[:, j]) >= s.min_velocity) & (np.abs(a_s[:, j]) <= s.max_acceleration)
        for a, b in _runs(cand):
            sel = np.flatnonzero((t >= t[a] + s.edge) & (t <= t[b - 1] - s.edge))
            if sel.size < 10 or t[sel[-1]] - t[sel[0]] < s.min_duration:
                continue
            tt = t[sel] - t[sel].mean()
            v = qd[sel, j]
            fit = np.polyval(np.polyfit(tt, v, 2), tt)
            noise = float(np.std(v - fit, ddof=3))
            trend = float(np.ptp(fit)) / noise if noise > 0 else math.inf
            if trend > s.flatness:
                continue
            out.append(
                Segment(
                    log=log_index,
                    joint=j,
                    t0=float(t[sel[0]]),
                    t1=float(t[sel[-1]]),
                    n=int(sel.size),
                    mean=float(v.mean()),
                    var=float(np.var(v, ddof=1)),
                    trend=trend,
                )
            )
    return out


def moving_joint(t: Any, qd: Any, dominance: float = 3.0, where: str = "log") -> tuple[int, float]:
    """The joint a single-joint log moves: ``(joint (0-based), path ratio)``.

    The path :math:`\\int|\\dot q_j|dt` of the moving joint must be at least ``dominance``
    times every other joint's (ratio ``inf`` for a one-joint robot).

    Raises
    ------
    InputError
        Nothing moves, or several joints move comparably.
    """
    t = np.asarray(t, dtype=float)
    qd = np.asarray(qd, dtype=float)
    path = np.sum(np.abs(qd[1:]) * np.diff(t)[:, None], axis=0)
    order = np.argsort(path)[::-1]
    k = int(order[0])
    if path[k] <= 0:
        raise InputError(f"{where}: no joint moves; a single-joint log is needed")
    if path.size == 1:
        return k, math.inf
    ratio = float(path[k] / path[order[1]]) if path[order[1]] > 0 else math.inf
    if ratio < dominance:
        raise InputError(
            f"{where}: joints {k + 1} and {int(order[1]) + 1} both move (paths "
            f"{path[k]:.3g} and {path[order[1]]:.3g} rad); a single-joint log moves one joint"
        )
    return k, ratio
