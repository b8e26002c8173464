"""Static collision-detection thresholds (paper §2.3 and §3.4, Figure 8).

Without a collision an observer's estimate is the unmodelled dynamics: a
collision shows as an estimate outside the band it spans during collision-free
motion. The paper chooses, from the estimates of a collision-free run of the task,
bounds that "exceed maximum and minimum values of :math:`\\hat\\tau_{d,i}` by 5-10 %".
Here, for joint ``i`` with extremes :math:`M_i = \\max_k \\hat\\tau_{d,i}(t_k)` and
:math:`m_i = \\min_k \\hat\\tau_{d,i}(t_k)` over all samples of all given runs:

.. math::
    \\hat\\tau_{d,ub,i} = M_i + \\mu|M_i| + a, \\qquad
    \\hat\\tau_{d,lb,i} = m_i - \\mu|m_i| - a

with the relative margin :math:`\\mu` (``margin``, default 0.1) and an optional
absolute margin :math:`a` [N m] (``abs_margin``, default 0). The absolute value
keeps the band widening outwards whatever the signs (an extreme near zero gets
almost no relative margin: use ``abs_margin`` if that matters). Thresholds from
one run of a task are *task-specific*; from several runs covering the workspace
(e.g. validation runs) they are *global* (looser, but valid for any task).

The first ``warmup`` seconds of each run are skipped: every observer starts from
an assumed zero (or quasi-static) disturbance and needs a few time constants to
converge to the model error.

Time-varying bounds growing with :math:`|\\dot q|` and :math:`|\\ddot q|` are
fitted by :mod:`ursafe.detection.thresholds.dynamic`; both kinds are classes of
:mod:`ursafe.detection.thresholds.bounds`
(:class:`~ursafe.detection.thresholds.bounds.StaticThresholds`,
:class:`~ursafe.detection.thresholds.bounds.DynamicThresholds`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ursafe.detection.thresholds.bounds import StaticThresholds
from ursafe.errors import InputError

__all__ = ["OUTLIER_RATIO", "check_outliers", "compute_thresholds"]


#: An extreme more than this many times the run's 99 % quantile of |estimate| is an
#: isolated outlier, not the collision-free band (:func:`check_outliers`).
OUTLIER_RATIO = 10.0


def check_outliers(
    runs: Sequence[np.ndarray], names: Sequence[str], ratio: float | None = OUTLIER_RATIO
) -> None:
    """Refuse collision-free runs whose extremes are isolated outliers.

    Static bounds are the extremes of the collision-free estimates (paper §3.4), so
    one corrupted sample (a spike in a current) would set a bound that no collision
    can cross. Per run and joint, with :math:`q` the 99 % quantile of
    ``|tau_hat|`` (its band), a run is refused when
    ``max |tau_hat| > r q`` (``r = ratio``). An estimate of a collision-free
    run that is not corrupted stays within a few times its band (ratios of 1.1-3 on
    the simulated and the real UR10e logs); the factor 10 is an assumption stated
    here, and ``ratio=None`` (``ursafe thresholds --allow-outliers``) turns it off.

    Raises
    ------
    InputError
        Naming the run, the joint, the value and the band.
    """
    if ratio is None:
        return
    for name, s in zip(names, runs, strict=False):
        a = np.abs(np.asarray(s, dtype=float))
        if a.shape[0] < 1000:  # too few samples for a robust band
            continue
        q = np.quantile(a, 0.99, axis=0)
        peak = a.max(axis=0)
        bad = np.flatnonzero((q > 0) & (peak > ratio * q))
        if bad.size:
            j = int(bad[0])
            i = int(np.argmax(a[:, j]))
            raise InputError(
                f"{name}: the collision-free estimate of joint {j + 1} has an isolated outlier "
                f"{float(s[i, j]):.4g} at sample {i} ({peak[j] / q[j]:.3g} x its 99 % band "
                f"{q[j]:.4g}); thresholds would be set by it. Check the log for a spike or a "
                "collision (or pass --allow-outliers)"
            )


def compute_thresholds(
    series: np.ndarray | Sequence[np.ndarray],
    margin: float = 0.1,
    abs_margin: float = 0.0,
    times: np.ndarray | Sequence[np.ndarray] | None = None,
    warmup: float = 0.0,
    names: Sequence[str] | None = None,
    outlier_ratio: float | None = OUTLIER_RATIO,
) -> StaticThresholds:
    """Static bounds from collision-free estimate series (see the module docstring).

    Parameters
    ----------
    series : (N, n) array or a sequence of them
        Disturbance estimates of collision-free runs (one array per run).
    margin : float
        Relative margin :math:`\\mu` >= 0 (the paper: 0.05-0.10).
    abs_margin : float
        Absolute margin [N m] >= 0.
    times : (N,) array or a sequence of them, optional
        Time stamps of each run; required when ``warmup`` > 0.
    warmup : float
        Seconds skipped at the start of each run.
    names : sequence of str, optional
        The runs' names (file names), for error messages.
    outlier_ratio : float or None
        See :func:`check_outliers`; ``None`` disables the check.

    Returns
    -------
    StaticThresholds

    Raises
    ------
    InputError
        A run whose extreme is an isolated outlier (:func:`check_outliers`).
    """
    if isinstance(series, np.ndarray):
        series = [series]
        if times is not None and isinstance(times, np.ndarray):
            times = [times]
    runs = [np.asarray(s, dtype=float) for s in series]
    if not runs:
        raise InputError("thresholds: no collision-free series given")
    if not margin >= 0 or not abs_margin >= 0:
        raise InputError("thresholds: margins must be >= 0")
    n = runs[0].shape[1] if runs[0].ndim == 2 else -1
    kept = []
    for i, s in enumerate(runs):
        if s.ndim != 2 or s.shape[1] != n:
            raise InputError(f"thresholds: series {i} has shape {s.shape}, expected (N, {n})")
        if warmup > 0:
            if times is None:
                raise InputError("thresholds: warmup needs the time stamps of every series")
            t = np.asarray(times[i], dtype=float)
            if t.shape != (s.shape[0],):
                raise InputError(f"thresholds: times {i} does not match series {i}")
            s = s[t >= t[0] + warmup]
        if not np.all(np.isfinite(s)):
            raise InputError(f"thresholds: series {i} has non-finite values")
        kept.append(s)
    data = np.concatenate(kept, axis=0)
    if data.shape[0] == 0:
        raise InputError("thresholds: no sample left after the warm-up")
    if names is None:
        names = [f"series {i}" for i in range(len(kept))]
    check_outliers(kept, names, outlier_ratio)
    hi = data.max(axis=0)
    lo = data.min(axis=0)
    return StaticThresholds(
        lower=lo - margin * np.abs(lo) - abs_margin,
        upper=hi + margin * np.abs(hi) + abs_margin,
        min=lo,
        max=hi,
        margin=float(margin),
        abs_margin=float(abs_margin),
        n_samples=int(data.shape[0]),
        noise_mean=data.mean(axis=0),
        noise_std=data.std(axis=0),
    )
