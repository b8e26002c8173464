"""Time-varying thresholds that grow with the joint speed and acceleration
(Sotoudehnejad et al. 2012; paper §2.3).

Without a collision, an observer's estimate is the unmodelled dynamics, which is
larger while the robot moves fast (friction and inertial errors scale with
:math:`|\\dot q|` and :math:`|\\ddot q|`) than near rest. A static band must cover the
worst moment of the task; a band that follows the motion can be tighter near rest.
Per joint :math:`i` the bounds are

.. math::
    f_{ub,i}(t) = a_{0} + a_{1}|\\dot q_i(t)| + a_{2}|\\ddot q_i(t)|, \\qquad
    f_{lb,i}(t) = b_{0} - b_{1}|\\dot q_i(t)| - b_{2}|\\ddot q_i(t)|,

with :math:`a_1, a_2, b_1, b_2 \\ge 0`, fitted as the **tightest envelope** of the
collision-free estimates: the linear programme (SciPy's HiGHS)

.. math::
    \\min_{a}\\ \\sum_k f_{ub,i}(t_k) \\quad \\text{s.t.}\\quad
    f_{ub,i}(t_k) \\ge \\hat\\tau_{d,i}(t_k)\\ \\forall k,

over every sample :math:`k` of every collision-free run after the warm-up (and the
mirror problem for :math:`f_{lb}`). The static bound is a feasible point
(:math:`a_1 = a_2 = 0`, :math:`a_0 = \\max\\hat\\tau_{d,i}`), so the envelope is never
looser on average. The margins are applied as for static bounds:
:math:`ub(t) = f_{ub}(t) + \\mu|f_{ub}(t)| + a`, :math:`lb(t) = f_{lb}(t) -
\\mu|f_{lb}(t)| - a`.

Features, computed causally from the measured velocity (usable on-line):
:math:`|\\dot q_i|` as measured, and :math:`\\ddot q_i` from the Tustin-discretised
filtered differentiator :math:`\\omega_a s/(s + \\omega_a)` of :math:`\\dot q_i`
(``qdd_cutoff`` :math:`\\omega_a` [rad/s], default 30), started at rest.

Caveat (the paper's): a collision also accelerates the robot, so the bound grows
during the collision it should detect; and the coefficients are task-dependent
(fit them on runs that cover the motions to be monitored).

The bounds themselves (:class:`~ursafe.detection.thresholds.bounds.DynamicThresholds`,
with :func:`~ursafe.detection.thresholds.bounds.motion_features` and
:func:`~ursafe.detection.thresholds.bounds.dynamic_bounds`) live in
:mod:`ursafe.detection.thresholds.bounds`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ursafe.detection.thresholds.bounds import (
    DEFAULT_QDD_CUTOFF,
    DynamicThresholds,
    dynamic_bounds,
    motion_features,
)
from ursafe.detection.thresholds.static import compute_thresholds
from ursafe.errors import InputError

__all__ = [
    "DEFAULT_QDD_CUTOFF",
    "compute_dynamic_thresholds",
    "dynamic_bounds",
    "fit_envelope",
    "motion_features",
]


def fit_envelope(y: np.ndarray, v: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Tightest ``c0 + c1 v + c2 w >= y`` (c1, c2 >= 0) minimising the mean bound.

    Parameters
    ----------
    y, v, w : (K,) samples of the estimate and of the two non-negative features.

    Returns
    -------
    (3,) coefficients ``c0, c1, c2``.
    """
    from scipy.optimize import linprog

    y = np.asarray(y, dtype=float)
    v = np.asarray(v, dtype=float)
    w = np.asarray(w, dtype=float)
    if y.size == 0:
        raise InputError("dynamic thresholds: no sample to fit")
    # Pareto pre-filter: a sample whose constraint another one implies (smaller or equal
    # features, larger or equal value) is dropped; keeps the LP small and exact.
    cost = np.array([1.0, v.mean(), w.mean()])  # the mean bound over every sample
    keep = _undominated(y, v, w)
    y, v, w = y[keep], v[keep], w[keep]
    A = -np.column_stack([np.ones_like(v), v, w])
    res = linprog(
        cost,
        A_ub=A,
        b_ub=-y,
        bounds=[(None, None), (0, None), (0, None)],
        method="highs",
    )
    if res.status != 0:  # pragma: no cover - the static bound is always feasible
        raise InputError(f"dynamic thresholds: the envelope LP failed ({res.message})")
    c = np.asarray(res.x, dtype=float)
    # guard against solver tolerance: lift c0 so that every sample is inside
    c[0] += max(0.0, float(np.max(y - (c[0] + c[1] * v + c[2] * w))))
    return c


def _undominated(y: np.ndarray, v: np.ndarray, w: np.ndarray, bins: int = 64) -> np.ndarray:
    """Indices of the samples whose constraint no other sample implies (exact filter).

    The features are cut into quantile cells; cell ``(a, b)`` holds the samples with
    ``ev[a] <= v < ev[a+1]`` and ``ew[b] <= w < ew[b+1]``. A sample of cell ``(a, b)``
    is dropped when some sample of a cell ``(< a, < b)`` -- whose features are both
    smaller -- has a value at least as large: with ``c1, c2 >= 0`` that sample's
    constraint implies this one's. Kept samples are never dropped by dropped ones,
    so the LP's solution is unchanged.
    """
    if y.size < 4 * bins:
        return np.arange(y.size)
    ev = np.quantile(v, np.linspace(0, 1, bins + 1))
    ew = np.quantile(w, np.linspace(0, 1, bins + 1))
    iv = np.clip(np.searchsorted(ev, v, side="right") - 1, 0, bins - 1)
    iw = np.clip(np.searchsorted(ew, w, side="right") - 1, 0, bins - 1)
    # max value per cell, then its running max over the cells (<= a, <= b)
    cell = np.full((bins, bins), -np.inf)
    np.maximum.at(cell, (iv, iw), y)
    run = np.maximum.accumulate(np.maximum.accumulate(cell, axis=0), axis=1)
    below = np.full((bins + 1, bins + 1), -np.inf)
    below[1:, 1:] = run
    dominated = below[iv, iw] >= y
    return np.flatnonzero(~dominated)


def compute_dynamic_thresholds(
    series: Sequence[np.ndarray],
    qd: Sequence[np.ndarray],
    times: Sequence[np.ndarray],
    margin: float = 0.1,
    abs_margin: float = 0.0,
    warmup: float = 0.0,
    qdd_cutoff: float = DEFAULT_QDD_CUTOFF,
) -> DynamicThresholds:
    """Dynamic bounds (see the module docstring) from collision-free runs.

    Parameters
    ----------
    series : estimates (N, n) of each run. qd : measured velocities (N, n) of each run.
    times : time stamps (N,) of each run. margin, abs_margin, warmup : as for
        :func:`~ursafe.detection.thresholds.static.compute_thresholds`.
    qdd_cutoff : cut-off of the acceleration estimate [rad/s].

    Returns
    -------
    DynamicThresholds
        With ``coef_upper`` / ``coef_lower`` (n, 3); its ``lower`` / ``upper`` are the
        static bounds of the same data (a fallback).
    """
    if not (len(series) == len(qd) == len(times)) or not series:
        raise InputError("dynamic thresholds: need estimates, velocities and times of every run")
    static = compute_thresholds(
        list(series), margin, abs_margin, times=list(times), warmup=max(warmup, 0.0)
    )
    ys, vs, ws = [], [], []
    for i, (s, d, t) in enumerate(zip(series, qd, times, strict=True)):
        s = np.asarray(s, dtype=float)
        t = np.asarray(t, dtype=float)
        d = np.asarray(d, dtype=float)
        if d.shape != s.shape:
            raise InputError(f"dynamic thresholds: run {i}: qd {d.shape} vs estimates {s.shape}")
        v, w = motion_features(t, d, qdd_cutoff)
        keep = t >= t[0] + warmup
        ys.append(s[keep])
        vs.append(v[keep])
        ws.append(w[keep])
    y = np.concatenate(ys)
    v = np.concatenate(vs)
    w = np.concatenate(ws)
    n = y.shape[1]
    up = np.array([fit_envelope(y[:, j], v[:, j], w[:, j]) for j in range(n)])
    lo = np.array([fit_envelope(-y[:, j], v[:, j], w[:, j]) for j in range(n)])
    lo[:, 0] = -lo[:, 0]  # f_lb = b0 - b1 |qd| - b2 |qdd|
    return DynamicThresholds.from_static(static, lo, up, qdd_cutoff)
