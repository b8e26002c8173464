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

Time-varying bounds growing with :math:`|\\dot q|` and :math:`|\\ddot q|`
(``kind = "dynamic"``) are fitted by :mod:`ursafe.detection.dynamic`; a
:class:`Thresholds` of either kind gives its bounds along a log with
:meth:`Thresholds.bounds`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ursafe.errors import InputError

__all__ = ["Thresholds", "compute_thresholds"]


@dataclass
class Thresholds:
    """Per-joint static bounds of one detector.

    Attributes
    ----------
    lower, upper : ndarray (n,)
        :math:`\\hat\\tau_{d,lb}` and :math:`\\hat\\tau_{d,ub}` [N m].
    min, max : ndarray (n,)
        The collision-free extremes they were made from.
    margin, abs_margin : float
        Relative and absolute margins.
    n_samples : int
        Samples used (after the warm-up).
    params : dict
        Observer name and tuning, so the same detector can be rebuilt.
    kind : {"static", "dynamic"}
        ``"dynamic"``: bounds along the log from ``coef_lower`` / ``coef_upper``
        ((n, 3): ``c0, c1, c2`` of ``c0 -/+ (c1 |qd| + c2 |qdd|)``, see
        :mod:`ursafe.detection.dynamic`); ``lower`` / ``upper`` are then the static
        bounds of the same data.
    coef_lower, coef_upper : ndarray (n, 3) or None
    qdd_cutoff : float
        Cut-off of the causal acceleration estimate [rad/s] (dynamic bounds).
    noise_mean, noise_std : ndarray (n,) or None
        Mean and standard deviation of the collision-free estimates (the residual
        noise :math:`\\sigma_i` of the isolation test, :mod:`ursafe.detection.isolation`).
    false_alarm : dict or None
        With bounds for a stated false-alarm rate
        (:mod:`ursafe.detection.false_alarm`): the statement (requested and expected
        rate, its 90 % interval, blocks, GEV parameters).
    """

    lower: np.ndarray
    upper: np.ndarray
    min: np.ndarray
    max: np.ndarray
    margin: float = 0.1
    abs_margin: float = 0.0
    n_samples: int = 0
    params: dict[str, Any] = field(default_factory=dict)
    kind: str = "static"
    coef_lower: np.ndarray | None = None
    coef_upper: np.ndarray | None = None
    qdd_cutoff: float = 30.0
    noise_mean: np.ndarray | None = None
    noise_std: np.ndarray | None = None
    false_alarm: dict[str, Any] | None = None

    @property
    def n(self) -> int:
        return int(self.lower.shape[0])

    def bounds(self, t: Any, qd: Any) -> tuple[np.ndarray, np.ndarray]:
        """``(lower, upper)`` along a log: (n,) each when static, (N, n) when dynamic."""
        if self.kind != "dynamic":
            return self.lower, self.upper
        from ursafe.detection.dynamic import dynamic_bounds

        assert self.coef_lower is not None and self.coef_upper is not None
        return dynamic_bounds(
            self.coef_lower,
            self.coef_upper,
            np.asarray(t, dtype=float),
            np.asarray(qd, dtype=float),
            self.margin,
            self.abs_margin,
            self.qdd_cutoff,
        )

    def to_dict(self) -> dict[str, Any]:
        d = {
            **self.params,
            "lower": self.lower.tolist(),
            "upper": self.upper.tolist(),
            "min": self.min.tolist(),
            "max": self.max.tolist(),
            "margin": self.margin,
            "abs_margin": self.abs_margin,
            "n_samples": self.n_samples,
        }
        if self.noise_mean is not None and self.noise_std is not None:
            d["noise_mean"] = self.noise_mean.tolist()
            d["noise_std"] = self.noise_std.tolist()
        if self.false_alarm is not None:
            d["false_alarm"] = self.false_alarm
        if self.kind == "dynamic":
            assert self.coef_lower is not None and self.coef_upper is not None
            d["kind"] = "dynamic"
            d["dynamic"] = {
                "bound": "upper c0 + c1 |qd| + c2 |qdd|, lower c0 - c1 |qd| - c2 |qdd|",
                "coef_upper": self.coef_upper.tolist(),
                "coef_lower": self.coef_lower.tolist(),
                "qdd_cutoff": self.qdd_cutoff,
            }
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str = "thresholds") -> Thresholds:
        """Inverse of :meth:`to_dict`; raises :class:`InputError` naming ``where``."""
        try:
            lower = np.asarray(d["lower"], dtype=float)
            upper = np.asarray(d["upper"], dtype=float)
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"{where}: needs numeric 'lower' and 'upper' lists ({exc})") from None
        if lower.ndim != 1 or lower.shape != upper.shape or lower.size == 0:
            raise InputError(f"{where}: 'lower' and 'upper' must be lists of equal length")
        if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))):
            raise InputError(f"{where}: non-finite bound")
        if np.any(lower > upper):
            raise InputError(f"{where}: a lower bound is above its upper bound")
        extra = {k: v for k, v in d.items() if k in ("observer", "params", "label")}
        kind = d.get("kind", "static")
        dyn: dict[str, Any] = {}
        if kind == "dynamic":
            dyn = _dynamic_from_dict(d.get("dynamic"), lower.size, where)
        elif kind != "static":
            raise InputError(f"{where}: kind must be 'static' or 'dynamic', got {kind!r}")
        noise: dict[str, Any] = {}
        for key in ("noise_mean", "noise_std"):
            if key in d:
                try:
                    v = np.asarray(d[key], dtype=float)
                except (TypeError, ValueError):
                    v = np.zeros(0)
                if v.shape != lower.shape or not np.all(np.isfinite(v)):
                    raise InputError(f"{where}: {key} must be {lower.size} finite numbers")
                if key == "noise_std" and np.any(v < 0):
                    raise InputError(f"{where}: noise_std must be >= 0")
                noise[key] = v
        fa = d.get("false_alarm")
        if fa is not None and not isinstance(fa, dict):
            raise InputError(f"{where}: false_alarm must be an object")
        return cls(
            **noise,
            false_alarm=fa,
            lower=lower,
            upper=upper,
            min=np.asarray(d.get("min", lower), dtype=float),
            max=np.asarray(d.get("max", upper), dtype=float),
            margin=float(d.get("margin", 0.1)),
            abs_margin=float(d.get("abs_margin", 0.0)),
            n_samples=int(d.get("n_samples", 0)),
            params=extra,
            kind=kind,
            **dyn,
        )


def _dynamic_from_dict(d: Any, n: int, where: str) -> dict[str, Any]:
    if not isinstance(d, dict):
        raise InputError(f"{where}: kind 'dynamic' needs a 'dynamic' object")
    out: dict[str, Any] = {}
    for key in ("coef_lower", "coef_upper"):
        try:
            c = np.asarray(d[key], dtype=float)
        except (KeyError, TypeError, ValueError):
            raise InputError(f"{where}: dynamic.{key} must be {n} rows of 3 numbers") from None
        if c.shape != (n, 3) or not np.all(np.isfinite(c)):
            raise InputError(f"{where}: dynamic.{key} must be {n} rows of 3 finite numbers")
        if np.any(c[:, 1:] < 0):
            raise InputError(f"{where}: dynamic.{key}: the |qd|, |qdd| coefficients must be >= 0")
        out[key] = c
    try:
        out["qdd_cutoff"] = float(d.get("qdd_cutoff", 30.0))
    except (TypeError, ValueError):
        raise InputError(f"{where}: dynamic.qdd_cutoff must be a number") from None
    if not (np.isfinite(out["qdd_cutoff"]) and out["qdd_cutoff"] > 0):
        raise InputError(f"{where}: dynamic.qdd_cutoff must be > 0")
    return out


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
) -> Thresholds:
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
    Thresholds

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
    return Thresholds(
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
