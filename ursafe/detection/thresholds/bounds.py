"""Collision-detection bounds of one detector: static or dynamic (paper §2.3, §3.4).

A detector's thresholds are one of two kinds, each a class with one
:meth:`~Thresholds.bounds` method giving ``(lower, upper)`` along a log:

* :class:`StaticThresholds`: constant per-joint bounds
  :math:`\\hat\\tau_{d,lb,i}, \\hat\\tau_{d,ub,i}` (paper §3.4, Figure 8; fitted by
  :func:`ursafe.detection.thresholds.static.compute_thresholds`);
* :class:`DynamicThresholds`: bounds growing with :math:`|\\dot q|` and
  :math:`|\\ddot q|` (Sotoudehnejad et al. 2012, paper §2.3),
  :math:`c_0 \\pm (c_1|\\dot q_i| + c_2|\\ddot q_i|)` with the margins applied as for
  static bounds (fitted by :func:`ursafe.detection.thresholds.dynamic.compute_dynamic_thresholds`).

:meth:`Thresholds.from_dict` / :meth:`Thresholds.to_dict` are the one reader and
writer of a detector's entry in the thresholds file
(:mod:`ursafe.detection.thresholds.file`); the entry's ``"kind"`` chooses the class.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any, ClassVar

import numpy as np

from ursafe.errors import InputError

__all__ = [
    "DEFAULT_QDD_CUTOFF",
    "DynamicThresholds",
    "StaticThresholds",
    "Thresholds",
    "dynamic_bounds",
    "motion_features",
]

#: Cut-off [rad/s] of the causal acceleration estimate of dynamic bounds.
DEFAULT_QDD_CUTOFF = 30.0


@dataclass
class Thresholds:
    """What both kinds of bounds of one detector hold (use a subclass).

    Attributes
    ----------
    lower, upper : ndarray (n,)
        Static bounds :math:`\\hat\\tau_{d,lb}` and :math:`\\hat\\tau_{d,ub}` [N m]
        (for :class:`DynamicThresholds`: the static bounds of the same data).
    min, max : ndarray (n,)
        The collision-free extremes they were made from.
    margin, abs_margin : float
        Relative and absolute margins.
    n_samples : int
        Samples used (after the warm-up).
    params : dict
        Observer name and tuning, so the same detector can be rebuilt.
    noise_mean, noise_std : ndarray (n,) or None
        Mean and standard deviation of the collision-free estimates (the residual
        noise :math:`\\sigma_i` of the isolation test, :mod:`ursafe.detection.isolation`).
    isolation : dict or None
        For an observer whose gain couples the joints (the NDOB): the ``rate`` [1/s] and
        the collision-free ``mean``, ``std``, ``min`` and ``max`` (each (n,)) of its
        decoupled estimate
        (:func:`~ursafe.detection.isolation.decoupled_estimate`), which the isolation test
        uses instead of the estimate (``signal``: ``"decoupled"``).
    false_alarm : dict or None
        With bounds for a stated false-alarm rate
        (:mod:`ursafe.detection.thresholds.false_alarm`): the statement (requested and expected
        rate, its 90 % interval, blocks, GEV parameters).
    """

    #: the file's ``"kind"`` of the class
    kind: ClassVar[str] = ""

    lower: np.ndarray
    upper: np.ndarray
    min: np.ndarray
    max: np.ndarray
    margin: float = 0.1
    abs_margin: float = 0.0
    n_samples: int = 0
    params: dict[str, Any] = field(default_factory=dict)
    noise_mean: np.ndarray | None = None
    noise_std: np.ndarray | None = None
    noise_hf: np.ndarray | None = None
    noise_hf_warmup: np.ndarray | None = None
    isolation: dict[str, Any] | None = None
    false_alarm: dict[str, Any] | None = None

    @property
    def n(self) -> int:
        return int(self.lower.shape[0])

    def bounds(self, t: Any, qd: Any) -> tuple[np.ndarray, np.ndarray]:
        """``(lower, upper)`` along a log with time stamps ``t`` and velocities ``qd``."""
        raise NotImplementedError

    def to_dict(self) -> dict[str, Any]:
        """The detector's entry of the thresholds file."""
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
        for key in ("noise_hf", "noise_hf_warmup"):
            v = getattr(self, key)
            if v is not None:
                d[key] = np.asarray(v).tolist()
        if self.isolation is not None:
            d["isolation"] = {
                k: (v.tolist() if isinstance(v, np.ndarray) else v)
                for k, v in self.isolation.items()
            }
        if self.false_alarm is not None:
            d["false_alarm"] = self.false_alarm
        return d

    @staticmethod
    def from_dict(d: dict[str, Any], where: str = "thresholds") -> Thresholds:
        """Inverse of :meth:`to_dict` (the entry's ``kind`` chooses the class); raises
        :class:`InputError` naming ``where``."""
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
        extra = {k: v for k, v in d.items() if k in ("observer", "params", "label", "drift")}
        drift = d.get("drift")
        if drift is not None:
            ok = isinstance(drift, dict) and isinstance(drift.get("names"), list)
            theta = np.asarray(drift.get("theta", []), dtype=float) if ok else np.zeros(0)
            if not ok or theta.shape != (len(drift["names"]),) or not np.all(np.isfinite(theta)):
                raise InputError(f"{where}: drift must be {{names, theta}} of equal length")
        kind = d.get("kind", "static")
        if kind not in KINDS:
            raise InputError(f"{where}: kind must be 'static' or 'dynamic', got {kind!r}")
        noise: dict[str, Any] = {}
        for key in ("noise_mean", "noise_std", "noise_hf", "noise_hf_warmup"):
            if key in d:
                try:
                    v = np.asarray(d[key], dtype=float)
                except (TypeError, ValueError):
                    v = np.zeros(0)
                if v.shape != lower.shape or not np.all(np.isfinite(v)):
                    raise InputError(f"{where}: {key} must be {lower.size} finite numbers")
                if key != "noise_mean" and np.any(v < 0):
                    raise InputError(f"{where}: {key} must be >= 0")
                noise[key] = v
        fa = d.get("false_alarm")
        if fa is not None and not isinstance(fa, dict):
            raise InputError(f"{where}: false_alarm must be an object")
        iso = _isolation_from_dict(d.get("isolation"), lower.size, where)
        cls = KINDS[kind]
        return cls(
            **noise,
            isolation=iso,
            **cls._kind_from_dict(d, lower.size, where),
            false_alarm=fa,
            lower=lower,
            upper=upper,
            min=np.asarray(d.get("min", lower), dtype=float),
            max=np.asarray(d.get("max", upper), dtype=float),
            margin=float(d.get("margin", 0.1)),
            abs_margin=float(d.get("abs_margin", 0.0)),
            n_samples=int(d.get("n_samples", 0)),
            params=extra,
        )

    @classmethod
    def _kind_from_dict(cls, d: dict[str, Any], n: int, where: str) -> dict[str, Any]:
        """The fields only this kind has, from its file entry."""
        return {}


def _isolation_from_dict(d: Any, n: int, where: str) -> dict[str, Any] | None:
    """The ``isolation`` entry (statistics of the decoupled estimate), checked."""
    if d is None:
        return None
    if not isinstance(d, dict) or d.get("signal") != "decoupled":
        raise InputError(f"{where}: isolation must be an object with signal 'decoupled'")
    try:
        rate = float(d["rate"])
    except (KeyError, TypeError, ValueError):
        rate = float("nan")
    from ursafe.detection.isolation import MIN_RATE

    if not (np.isfinite(rate) and rate >= MIN_RATE):
        raise InputError(f"{where}: isolation.rate must be a number >= {MIN_RATE:g} (1/s)")
    out: dict[str, Any] = {"signal": "decoupled", "rate": rate}
    for key in ("mean", "std", "min", "max"):
        try:
            v = np.asarray(d[key], dtype=float)
        except (KeyError, TypeError, ValueError):
            v = np.zeros(0)
        if v.shape != (n,) or not np.all(np.isfinite(v)):
            raise InputError(f"{where}: isolation.{key} must be {n} finite numbers")
        if key == "std" and np.any(v < 0):
            raise InputError(f"{where}: isolation.std must be >= 0")
        out[key] = v
    return out


@dataclass
class StaticThresholds(Thresholds):
    """Constant per-joint bounds (paper §3.4): the ``lower`` / ``upper`` of every sample."""

    kind: ClassVar[str] = "static"

    def bounds(self, t: Any, qd: Any) -> tuple[np.ndarray, np.ndarray]:
        """``(lower, upper)``, (n,) each, whatever the log."""
        return self.lower, self.upper


@dataclass
class DynamicThresholds(Thresholds):
    """Bounds growing with the motion (paper §2.3, :mod:`ursafe.detection.thresholds.dynamic`).

    Attributes
    ----------
    coef_lower, coef_upper : ndarray (n, 3)
        ``c0, c1, c2`` of ``c0 -/+ (c1 |qd| + c2 |qdd|)`` (before the margins).
    qdd_cutoff : float
        Cut-off of the causal acceleration estimate [rad/s].
    """

    kind: ClassVar[str] = "dynamic"

    coef_lower: np.ndarray | None = None
    coef_upper: np.ndarray | None = None
    qdd_cutoff: float = DEFAULT_QDD_CUTOFF

    def __post_init__(self) -> None:
        if self.coef_lower is None or self.coef_upper is None:
            raise InputError("dynamic thresholds: coef_lower and coef_upper are required")

    @classmethod
    def from_static(
        cls,
        static: Thresholds,
        coef_lower: np.ndarray,
        coef_upper: np.ndarray,
        qdd_cutoff: float = DEFAULT_QDD_CUTOFF,
    ) -> DynamicThresholds:
        """Dynamic bounds whose static fallback is ``static``."""
        common = {f.name: getattr(static, f.name) for f in fields(Thresholds)}
        return cls(
            **common, coef_lower=coef_lower, coef_upper=coef_upper, qdd_cutoff=float(qdd_cutoff)
        )

    def bounds(self, t: Any, qd: Any) -> tuple[np.ndarray, np.ndarray]:
        """``(lower, upper)``, (N, n) each, along the log (:func:`dynamic_bounds`)."""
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
        assert self.coef_lower is not None and self.coef_upper is not None
        d = super().to_dict()
        d["kind"] = "dynamic"
        d["dynamic"] = {
            "bound": "upper c0 + c1 |qd| + c2 |qdd|, lower c0 - c1 |qd| - c2 |qdd|",
            "coef_upper": self.coef_upper.tolist(),
            "coef_lower": self.coef_lower.tolist(),
            "qdd_cutoff": self.qdd_cutoff,
        }
        return d

    @classmethod
    def _kind_from_dict(cls, d: dict[str, Any], n: int, where: str) -> dict[str, Any]:
        dyn = d.get("dynamic")
        if not isinstance(dyn, dict):
            raise InputError(f"{where}: kind 'dynamic' needs a 'dynamic' object")
        out: dict[str, Any] = {}
        for key in ("coef_lower", "coef_upper"):
            try:
                c = np.asarray(dyn[key], dtype=float)
            except (KeyError, TypeError, ValueError):
                raise InputError(f"{where}: dynamic.{key} must be {n} rows of 3 numbers") from None
            if c.shape != (n, 3) or not np.all(np.isfinite(c)):
                raise InputError(f"{where}: dynamic.{key} must be {n} rows of 3 finite numbers")
            if np.any(c[:, 1:] < 0):
                raise InputError(
                    f"{where}: dynamic.{key}: the |qd|, |qdd| coefficients must be >= 0"
                )
            out[key] = c
        try:
            out["qdd_cutoff"] = float(dyn.get("qdd_cutoff", DEFAULT_QDD_CUTOFF))
        except (TypeError, ValueError):
            raise InputError(f"{where}: dynamic.qdd_cutoff must be a number") from None
        if not (np.isfinite(out["qdd_cutoff"]) and out["qdd_cutoff"] > 0):
            raise InputError(f"{where}: dynamic.qdd_cutoff must be > 0")
        return out


#: The class of each ``"kind"`` of the thresholds file.
KINDS: dict[str, type[Thresholds]] = {"static": StaticThresholds, "dynamic": DynamicThresholds}


def motion_features(
    t: np.ndarray, qd: np.ndarray, qdd_cutoff: float = DEFAULT_QDD_CUTOFF
) -> tuple[np.ndarray, np.ndarray]:
    """``(|qd|, |qdd_hat|)``, each (N, n): the causal features of dynamic bounds.

    :math:`\\ddot q_i` comes from the Tustin-discretised filtered differentiator
    :math:`\\omega_a s/(s + \\omega_a)` of :math:`\\dot q_i` (``qdd_cutoff``
    :math:`\\omega_a` [rad/s]), started at rest.
    """
    from ursafe.observers.bandpass import highpass_replay

    t = np.asarray(t, dtype=float)
    qd = np.asarray(qd, dtype=float)
    if qd.ndim != 2 or qd.shape[0] != t.shape[0]:
        raise InputError(f"dynamic thresholds: qd has shape {qd.shape} for {t.shape[0]} samples")
    if not (np.isfinite(qdd_cutoff) and qdd_cutoff > 0):
        raise InputError(f"dynamic thresholds: qdd_cutoff must be > 0 rad/s, got {qdd_cutoff}")
    # omega s / (s + omega) = omega * (high-pass at omega), Tustin, from rest
    qdd = qdd_cutoff * highpass_replay(t, qd, np.full(qd.shape[1], float(qdd_cutoff)))
    return np.abs(qd), np.abs(qdd)


def dynamic_bounds(
    coef_lower: np.ndarray,
    coef_upper: np.ndarray,
    t: np.ndarray,
    qd: np.ndarray,
    margin: float,
    abs_margin: float,
    qdd_cutoff: float,
) -> tuple[np.ndarray, np.ndarray]:
    """``(lower, upper)``, each (N, n), of dynamic thresholds along a log:
    :math:`ub = f_{ub} + \\mu|f_{ub}| + a`, :math:`lb = f_{lb} - \\mu|f_{lb}| - a`."""
    v, w = motion_features(t, qd, qdd_cutoff)
    if v.shape[1] != coef_upper.shape[0]:
        raise InputError(
            f"dynamic thresholds: {coef_upper.shape[0]} joints in the file, {v.shape[1]} in the log"
        )
    fu = coef_upper[:, 0] + coef_upper[:, 1] * v + coef_upper[:, 2] * w
    fl = coef_lower[:, 0] - coef_lower[:, 1] * v - coef_lower[:, 2] * w
    return fl - margin * np.abs(fl) - abs_margin, fu + margin * np.abs(fu) + abs_margin
