"""Simulated collisions: an external force at a point of a link.

A collision is given on the command line as a SPEC string (documented in
``docs/simulation.md``)::

    KIND:key=value,key=value,...

    hard:t=12.0,link=4,force=80
    soft:t=20,link=6,force=40,duration=1.5,dir=0,0,-1,point=0,0,0.1

``KIND`` is ``hard`` (a stiff impact: a half-sine force pulse of tens of ms,
like the paper's brick) or ``soft`` (a person's push: a smooth ramp up, a hold
and a ramp down over about a second). Keys:

========== ======================================= ===================
key        meaning                                 default
========== ======================================= ===================
t          start time [s] (simulation time)        required
link       link the force acts on: 1..6, 7 = tool0 6
force      peak force magnitude [N]                hard 80, soft 40
duration   length of the contact [s]               hard 0.03, soft 1.5
dir        force direction, base frame (x,y,z)     0,0,-1
point      point of application, link frame [m]    0,0,0
rise       ramp time of a soft push [s]            duration / 3
========== ======================================= ===================

The force enters the dynamics of the paper's Eq. (1) as the external joint
torque ``tau_ext = J_p(q)^T F`` with ``J_p`` the linear-velocity Jacobian of
the point (``robot.point_jacobian``). The ground-truth label is 1 while the
force is non-zero, i.e. for ``t < time < t + duration``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from ursafe.errors import InputError

if TYPE_CHECKING:
    from ursafe.model.robot import Robot

KINDS = ("hard", "soft")
DEFAULTS: dict[str, dict[str, float]] = {
    "hard": {"force": 80.0, "duration": 0.03},
    "soft": {"force": 40.0, "duration": 1.5},
}
KEYS = ("t", "link", "force", "duration", "dir", "point", "rise")


@dataclasses.dataclass(frozen=True)
class Collision:
    """One external force event.

    Attributes
    ----------
    kind : str
        ``"hard"`` (half-sine pulse) or ``"soft"`` (cosine ramp, hold, ramp).
    t : float
        Start time [s].
    link : int
        Link 1..6 (7 = tool0) the force acts on.
    force : float
        Peak force magnitude [N] (> 0).
    duration : float
        Length of the contact [s] (> 0).
    direction : tuple of float
        Unit force direction in the base frame.
    point : tuple of float
        Point of application in the link frame [m].
    rise : float
        Ramp time of a soft push [s] (``0 < rise <= duration / 2``).
    """

    kind: str
    t: float
    link: int = 6
    force: float = 80.0
    duration: float = 0.03
    direction: tuple[float, float, float] = (0.0, 0.0, -1.0)
    point: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rise: float = 0.0

    @property
    def t_end(self) -> float:
        """End of the contact [s]."""
        return self.t + self.duration

    def profile(self, t: np.ndarray | float) -> np.ndarray:
        """Force magnitude [N] at times ``t`` (0 outside ``(t, t + duration)``)."""
        tt = np.asarray(t, dtype=np.float64)
        tau = tt - self.t
        inside = (tau > 0) & (tau < self.duration)
        out = np.zeros_like(tt)
        if self.kind == "hard":
            out = np.where(inside, self.force * np.sin(np.pi * tau / self.duration), 0.0)
        else:
            r = self.rise
            up = 0.5 * (1 - np.cos(np.pi * np.clip(tau, 0, r) / r))
            down = 0.5 * (1 - np.cos(np.pi * np.clip(self.duration - tau, 0, r) / r))
            out = np.where(inside, self.force * np.minimum(up, down), 0.0)
        return np.maximum(out, 0.0)

    def force_vector(self, t: np.ndarray | float) -> np.ndarray:
        """Force [N] in the base frame at times ``t``: shape ``t.shape + (3,)``."""
        return self.profile(t)[..., None] * np.asarray(self.direction)

    def active(self, t: np.ndarray | float) -> np.ndarray:
        """Label: True while the force is non-zero."""
        tt = np.asarray(t, dtype=np.float64)
        return (tt > self.t) & (tt < self.t_end)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able description (stored in the simulated log's attributes)."""
        d = dataclasses.asdict(self)
        d["direction"] = list(self.direction)
        d["point"] = list(self.point)
        return d

    def spec(self) -> str:
        """The SPEC string of this collision."""
        vec = ",".join
        return (
            f"{self.kind}:t={self.t:g},link={self.link},force={self.force:g},"
            f"duration={self.duration:g},dir={vec(f'{v:g}' for v in self.direction)},"
            f"point={vec(f'{v:g}' for v in self.point)}"
            + (f",rise={self.rise:g}" if self.kind == "soft" else "")
        )


def _floats(spec: str, key: str, text: str, n: int) -> tuple[float, ...]:
    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise InputError(f"collision '{spec}': {key}={text} is not a number list") from None
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise InputError(f"collision '{spec}': {key} needs {n} finite numbers, got '{text}'")
    return vals


def parse_collision(spec: str) -> Collision:
    """Parse a collision SPEC string (see the module docstring).

    Parameters
    ----------
    spec : str
        E.g. ``"hard:t=12.0,link=4,force=80"``.

    Returns
    -------
    Collision

    Raises
    ------
    InputError
        On an unknown kind or key, a missing ``t``, or a bad value.
    """
    s = spec.strip()
    kind, sep, rest = s.partition(":")
    kind = kind.strip().lower()
    if not sep or kind not in KINDS:
        raise InputError(
            f"collision '{spec}': expected 'hard:...' or 'soft:...' "
            "(e.g. 'hard:t=12,link=4,force=80')"
        )
    values: dict[str, str] = {}
    key: str | None = None
    for token in rest.split(","):
        token = token.strip()
        if not token:
            continue
        if "=" in token:
            key, _, val = token.partition("=")
            key = key.strip().lower()
            if key not in KEYS:
                raise InputError(
                    f"collision '{spec}': unknown key '{key}' (known: {', '.join(KEYS)})"
                )
            if key in values:
                raise InputError(f"collision '{spec}': key '{key}' given twice")
            values[key] = val.strip()
        elif key in ("dir", "point"):
            values[key] += "," + token
        else:
            raise InputError(f"collision '{spec}': cannot parse '{token}' (expected key=value)")
    if "t" not in values:
        raise InputError(f"collision '{spec}': missing the start time t=...")
    (t0,) = _floats(spec, "t", values["t"], 1)
    force = _floats(spec, "force", values["force"], 1)[0] if "force" in values else None
    duration = _floats(spec, "duration", values["duration"], 1)[0] if "duration" in values else None
    force = DEFAULTS[kind]["force"] if force is None else force
    duration = DEFAULTS[kind]["duration"] if duration is None else duration
    link_text = values.get("link", "6")
    try:
        link = int(link_text)
    except ValueError:
        raise InputError(f"collision '{spec}': link={link_text} is not an integer") from None
    direction = _floats(spec, "dir", values["dir"], 3) if "dir" in values else (0.0, 0.0, -1.0)
    point = _floats(spec, "point", values["point"], 3) if "point" in values else (0.0, 0.0, 0.0)
    rise = _floats(spec, "rise", values["rise"], 1)[0] if "rise" in values else duration / 3
    if kind == "hard" and "rise" in values:
        raise InputError(f"collision '{spec}': rise applies to soft collisions only")
    return make_collision(kind, t0, link, force, duration, direction, point, rise, spec=spec)


def make_collision(
    kind: str,
    t: float,
    link: int = 6,
    force: float | None = None,
    duration: float | None = None,
    direction: Sequence[float] = (0.0, 0.0, -1.0),
    point: Sequence[float] = (0.0, 0.0, 0.0),
    rise: float | None = None,
    spec: str | None = None,
) -> Collision:
    """Build a validated :class:`Collision` (defaults as in :func:`parse_collision`)."""
    what = f"collision '{spec}'" if spec else f"{kind} collision at t={t}"
    if kind not in KINDS:
        raise InputError(f"{what}: kind must be 'hard' or 'soft'")
    force = DEFAULTS[kind]["force"] if force is None else float(force)
    duration = DEFAULTS[kind]["duration"] if duration is None else float(duration)
    if not (math.isfinite(t) and t >= 0):
        raise InputError(f"{what}: t must be finite and >= 0")
    if not 1 <= int(link) <= 7:
        raise InputError(f"{what}: link must be 1..6 (7 = tool0), got {link}")
    if not (math.isfinite(force) and force > 0):
        raise InputError(f"{what}: force must be > 0 N, got {force}")
    if not (math.isfinite(duration) and duration > 0):
        raise InputError(f"{what}: duration must be > 0 s, got {duration}")
    d = np.asarray(direction, dtype=np.float64)
    if d.shape != (3,) or not np.all(np.isfinite(d)) or np.linalg.norm(d) == 0:
        raise InputError(f"{what}: dir must be a non-zero 3-vector")
    d = d / np.linalg.norm(d)
    p = np.asarray(point, dtype=np.float64)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise InputError(f"{what}: point must be a finite 3-vector")
    r = duration / 3 if rise is None else float(rise)
    if kind == "soft" and not (0 < r <= duration / 2):
        raise InputError(f"{what}: rise must be in (0, duration/2], got {r}")
    return Collision(
        kind=kind,
        t=float(t),
        link=int(link),
        force=force,
        duration=duration,
        direction=(float(d[0]), float(d[1]), float(d[2])),
        point=(float(p[0]), float(p[1]), float(p[2])),
        rise=r if kind == "soft" else 0.0,
    )


def collision_labels(collisions: Sequence[Collision], t: np.ndarray) -> np.ndarray:
    """Ground-truth labels (uint8, 1 while any force acts) at times ``t``."""
    lab = np.zeros(np.shape(t), dtype=bool)
    for c in collisions:
        lab |= c.active(t)
    return lab.astype(np.uint8)


def external_torque(
    robot: Robot, collisions: Sequence[Collision], t: np.ndarray, q: np.ndarray
) -> np.ndarray:
    """Ground-truth external joint torque ``tau_ext = sum J_p(q)^T F(t)`` (batch).

    Parameters
    ----------
    robot : Robot
        The model (``robot.point_jacobian``).
    collisions : sequence of Collision
    t : ndarray, shape (N,)
    q : ndarray, shape (N, 6)

    Returns
    -------
    ndarray, shape (N, 6)
    """
    t = np.asarray(t, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    out = np.zeros((len(t), q.shape[1]))
    for c in collisions:
        idx = np.flatnonzero(c.active(t))
        if len(idx) == 0:
            continue
        J = np.asarray(robot.point_jacobian(q[idx], c.link, np.asarray(c.point)))
        F = c.force_vector(t[idx])
        out[idx] += np.einsum("nij,ni->nj", J, F)
    return out
