"""Joint limits and the constraint checker that reports a trajectory's true maxima.

The paper's authors checked their constraints on a 0.5 s grid only; their N = 12,
T = 30 trajectory breaks its own limits between the check points. Here the
checker evaluates q, qd, qdd analytically on a fine grid (0.01 s by default) and
then polishes every near-maximal grid point with Newton steps on the analytic
next derivatives, so the reported maxima are the true ones to ~1e-12.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ursafe.errors import InputError
from ursafe.trajectory.fourier import N_JOINTS, Trajectory, time_grid

if TYPE_CHECKING:
    from ursafe.settings.pipeline import TrajectorySection

#: Default spacing of the verification grid [s].
CHECK_DT = 0.01
#: Relative tolerance of ``within_limits`` (round-off only).
TOLERANCE = 1e-9

_KEYS = ("q_min", "q_max", "qd_max", "qdd_max")


def _vec(value: Any, name: str, where: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise InputError(f"{where}: {name} must be 6 numbers, got {value!r}") from None
    if arr.shape != (N_JOINTS,):
        raise InputError(f"{where}: {name} must have 6 entries, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{where}: {name} contains NaN or infinite values")
    return arr


@dataclass(frozen=True, eq=False)
class Limits:
    """Joint limits: positions ``q_min < q_max`` [rad], ``|qd| <= qd_max`` [rad/s],
    ``|qdd| <= qdd_max`` [rad/s²] (each (6,))."""

    q_min: np.ndarray
    q_max: np.ndarray
    qd_max: np.ndarray
    qdd_max: np.ndarray

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], where: str = "limits") -> Limits:
        """Build and validate from a mapping with keys q_min, q_max, qd_max, qdd_max
        (``q2d_max`` is accepted for qdd_max, as in the paper's .mat files)."""
        d = dict(data)
        if "qdd_max" not in d and "q2d_max" in d:
            d["qdd_max"] = d["q2d_max"]
        missing = [k for k in _KEYS if k not in d]
        if missing:
            raise InputError(f"{where}: missing {', '.join(missing)}")
        lim = cls(*(_vec(d[k], k, where) for k in _KEYS))
        lim.validate(where=where)
        return lim

    @classmethod
    def from_section(cls, trajectory: TrajectorySection, where: str = "[trajectory]") -> Limits:
        """The design limits of the ``[trajectory]`` section (``q_min``, ``q_max``,
        ``qd_max``, ``qdd_max``), validated as :meth:`from_mapping` does."""
        return cls.from_mapping({k: getattr(trajectory, k) for k in _KEYS}, where=where)

    def validate(self, q0: Any = None, where: str = "limits") -> None:
        """Raise :class:`InputError` if the limits cannot hold (or ``q0`` violates them)."""
        bad = np.flatnonzero(self.q_min >= self.q_max)
        if bad.size:
            j = bad[0]
            raise InputError(
                f"{where}: q_min >= q_max for joint {j + 1} "
                f"({self.q_min[j]:g} >= {self.q_max[j]:g}): no position can satisfy the limits"
            )
        for name in ("qd_max", "qdd_max"):
            arr = getattr(self, name)
            bad = np.flatnonzero(arr <= 0)
            if bad.size:
                raise InputError(
                    f"{where}: {name} must be > 0 (joint {bad[0] + 1}: {arr[bad[0]]:g})"
                )
        if q0 is not None:
            q0 = _vec(q0, "q0", where)
            out = np.flatnonzero((q0 < self.q_min) | (q0 > self.q_max))
            if out.size:
                j = out[0]
                raise InputError(
                    f"{where}: q0 of joint {j + 1} = {q0[j]:g} rad is outside "
                    f"[{self.q_min[j]:g}, {self.q_max[j]:g}]: the trajectory starts and ends "
                    "at q0, so the position limits cannot hold"
                )

    def to_dict(self) -> dict[str, list[float]]:
        return {k: [float(v) for v in getattr(self, k)] for k in _KEYS}

    def scaled(self, factor: float, q0: np.ndarray) -> Limits:
        """Limits shrunk by ``factor`` (< 1): velocity/acceleration bounds times factor,
        position bounds pulled towards ``q0``."""
        q0 = np.asarray(q0, dtype=float)
        return Limits(
            q0 + factor * (self.q_min - q0),
            q0 + factor * (self.q_max - q0),
            factor * self.qd_max,
            factor * self.qdd_max,
        )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Limits):
            return NotImplemented
        return all(np.array_equal(getattr(self, k), getattr(other, k)) for k in _KEYS)

    __hash__ = None  # type: ignore[assignment]


@dataclass(frozen=True)
class LimitReport:
    """True extremes of a trajectory over one period and their ratios to the limits."""

    q_lo: np.ndarray  # (6,) min q
    q_hi: np.ndarray  # (6,) max q
    max_qd: np.ndarray  # (6,) max |qd|
    max_qdd: np.ndarray  # (6,) max |qdd|
    t_max_qd: np.ndarray  # (6,) time of max |qd|
    t_max_qdd: np.ndarray  # (6,) time of max |qdd|
    limits: Limits
    dt: float

    @property
    def qd_ratio(self) -> np.ndarray:
        return self.max_qd / self.limits.qd_max

    @property
    def qdd_ratio(self) -> np.ndarray:
        return self.max_qdd / self.limits.qdd_max

    @property
    def q_excess(self) -> np.ndarray:
        """How far (rad, >= 0) each joint goes beyond its position limits."""
        return np.maximum(
            np.maximum(self.limits.q_min - self.q_lo, self.q_hi - self.limits.q_max), 0.0
        )

    @property
    def within_limits(self) -> bool:
        tol = 1 + TOLERANCE
        span = self.limits.q_max - self.limits.q_min
        return bool(
            np.all(self.qd_ratio <= tol)
            and np.all(self.qdd_ratio <= tol)
            and np.all(self.q_excess <= TOLERANCE * span)
        )

    def violations(self) -> list[str]:
        """Readable list of the violated limits (empty when within limits)."""
        out: list[str] = []
        span = self.limits.q_max - self.limits.q_min
        for j in range(N_JOINTS):
            if self.q_excess[j] > TOLERANCE * span[j]:
                out.append(
                    f"q{j + 1} reaches [{self.q_lo[j]:.4f}, {self.q_hi[j]:.4f}] rad, limits "
                    f"[{self.limits.q_min[j]:.4f}, {self.limits.q_max[j]:.4f}] "
                    f"(by {self.q_excess[j]:.4f} rad)"
                )
            if self.qd_ratio[j] > 1 + TOLERANCE:
                out.append(
                    f"|qd{j + 1}| reaches {self.max_qd[j]:.4f} rad/s at "
                    f"t = {self.t_max_qd[j]:.3f} s, limit {self.limits.qd_max[j]:g} "
                    f"({100 * (self.qd_ratio[j] - 1):.1f} % over)"
                )
            if self.qdd_ratio[j] > 1 + TOLERANCE:
                out.append(
                    f"|qdd{j + 1}| reaches {self.max_qdd[j]:.4f} rad/s^2 at t = "
                    f"{self.t_max_qdd[j]:.3f} s, limit {self.limits.qdd_max[j]:g} "
                    f"({100 * (self.qdd_ratio[j] - 1):.1f} % over)"
                )
        return out

    def to_dict(self) -> dict[str, Any]:
        return {
            "within_limits": self.within_limits,
            "q_min_reached": self.q_lo.tolist(),
            "q_max_reached": self.q_hi.tolist(),
            "max_qd": self.max_qd.tolist(),
            "max_qdd": self.max_qdd.tolist(),
            "max_qd_ratio": self.qd_ratio.tolist(),
            "max_qdd_ratio": self.qdd_ratio.tolist(),
            "check_dt": self.dt,
        }


def _polish(
    traj: Trajectory, order: int, sign: float, t0: np.ndarray, j: int
) -> tuple[float, float]:
    """Newton steps on d/dt (sign * x_j) = 0 from the candidate times ``t0``; returns
    the best (value, time) among the grid values and the polished ones."""
    t = t0.copy()
    for _ in range(6):
        d1 = traj.derivative(t, order + 1)[:, j]
        d2 = traj.derivative(t, order + 2)[:, j]
        step = np.where(sign * d2 < 0, -d1 / np.where(d2 == 0, 1.0, d2), 0.0)
        t = t + np.clip(step, -0.05, 0.05)
    vals = sign * traj.derivative(np.concatenate([t0, t]), order)[:, j]
    k = int(np.argmax(vals))
    return float(vals[k]), float(np.concatenate([t0, t])[k])


def _extreme(
    traj: Trajectory, tg: np.ndarray, x: np.ndarray, order: int, sign: float
) -> tuple[np.ndarray, np.ndarray]:
    """Max over time of ``sign * x`` per joint, polished: values and times (6,), (6,)."""
    vals = np.empty(N_JOINTS)
    times = np.empty(N_JOINTS)
    y = sign * x
    for j in range(N_JOINTS):
        col = y[:, j]
        top = col.max()
        span = max(top - col.min(), 1e-300)
        cand = np.flatnonzero(col >= top - 1e-3 * span)
        # keep local maxima on the grid (and the ends)
        left = np.r_[col[0] - 1, col[:-1]]
        right = np.r_[col[1:], col[-1] - 1]
        cand = cand[(col[cand] >= left[cand]) & (col[cand] >= right[cand])][:50]
        if cand.size == 0:
            cand = np.array([int(np.argmax(col))])
        v, t = _polish(traj, order, sign, tg[cand], j)
        vals[j], times[j] = v, t
    return sign * vals, times


def check_trajectory(traj: Trajectory, limits: Limits, dt: float = CHECK_DT) -> LimitReport:
    """True extremes of ``traj`` (grid ``dt`` + Newton polishing) against ``limits``."""
    if not (dt > 0 and math.isfinite(dt)):
        raise InputError(f"check grid spacing must be positive, got {dt!r}")
    tg = time_grid(traj.period, dt)
    q, qd, qdd = traj.evaluate(tg)
    q_hi, _ = _extreme(traj, tg, q, 0, 1.0)
    q_lo, _ = _extreme(traj, tg, q, 0, -1.0)
    qd_hi, tqd_hi = _extreme(traj, tg, qd, 1, 1.0)
    qd_lo, tqd_lo = _extreme(traj, tg, qd, 1, -1.0)
    qdd_hi, tqdd_hi = _extreme(traj, tg, qdd, 2, 1.0)
    qdd_lo, tqdd_lo = _extreme(traj, tg, qdd, 2, -1.0)
    max_qd = np.maximum(qd_hi, -qd_lo)
    max_qdd = np.maximum(qdd_hi, -qdd_lo)
    t_qd = np.where(qd_hi >= -qd_lo, tqd_hi, tqd_lo)
    t_qdd = np.where(qdd_hi >= -qdd_lo, tqdd_hi, tqdd_lo)
    return LimitReport(q_lo, q_hi, max_qd, max_qdd, t_qd % traj.period, t_qdd % traj.period,
                       limits, float(dt))  # fmt: skip


#: The joint acceleration bound [rad/s^2] a physical command is checked against when
#: the robot's description gives none (UR publish no acceleration limits; their
#: descriptions say "acceleration limits are not publicly available"). An assumption,
#: stated here and in docs/trajectory.md, overridable by ``[trajectory] hard_qdd_max``:
#: generous (several times the paper's design bounds of 1-2.5 rad/s^2) so that it only
#: stops trajectories no robot program should contain.
HARD_QDD_MAX = 40.0


def robot_limits(chain: Any, qdd_max: Any = HARD_QDD_MAX) -> Limits:
    """The robot's own limits: position and velocity ranges of its description.

    Parameters
    ----------
    chain : a :class:`~ursafe.model.urdf.Chain` (or anything with ``joints`` whose
        items have ``lower``, ``upper``, ``velocity``).
    qdd_max : acceleration bound (scalar or per joint), see :data:`HARD_QDD_MAX`.
    """
    joints = list(chain.joints)
    q_min = np.array([j.lower for j in joints], dtype=float)
    q_max = np.array([j.upper for j in joints], dtype=float)
    qd = np.array([j.velocity for j in joints], dtype=float)
    # a description without a limit (inf) falls back to the plausibility range of a log
    q_min = np.where(np.isfinite(q_min), q_min, -4 * np.pi)
    q_max = np.where(np.isfinite(q_max), q_max, 4 * np.pi)
    qd = np.where(np.isfinite(qd), qd, 2 * np.pi)
    qdd = np.broadcast_to(np.asarray(qdd_max, dtype=float), q_min.shape).copy()
    return Limits(q_min, q_max, qd, qdd)


def require_robot_limits(traj: Trajectory, chain: Any, where: Any, dt: float = CHECK_DT) -> None:
    """Refuse a trajectory that leaves the position or velocity limits of ``chain``'s description.

    The true extremes of :func:`check_trajectory` against :func:`robot_limits`
    (acceleration not checked here: UR publish no acceleration limits).

    Raises
    ------
    InputError
        Naming ``where`` (the trajectory file), the joint and the limit exceeded
        (optimise a trajectory for this robot: ``ursafe trajectory optimize --robot ARM``).
    """
    lim = robot_limits(chain, qdd_max=np.inf)
    rep = check_trajectory(traj, lim, dt)
    tol = 1 + TOLERANCE
    for j, joint in enumerate(chain.joints):
        lo, hi, vmax = lim.q_min[j], lim.q_max[j], lim.qd_max[j]
        if rep.q_lo[j] < lo - TOLERANCE * abs(lo) or rep.q_hi[j] > hi + TOLERANCE * abs(hi):
            raise InputError(
                f"{where}: joint {j + 1} ({joint.name}) leaves {chain.name}'s position limits"
                f" [{lo:.3f}, {hi:.3f}] rad; optimise a trajectory for this robot"
            )
        if rep.max_qd[j] > vmax * tol:
            raise InputError(
                f"{where}: joint {j + 1} ({joint.name}) exceeds {chain.name}'s velocity limit"
                f" {vmax:.3f} rad/s ({rep.max_qd[j]:.3f}); optimise a trajectory"
                " for this robot"
            )
