"""The joint friction model the observers and the predictions use (paper §2.1 Remark).

The paper's linear friction ``fv qd + fc sign(qd) + f0`` (Eq. 3) is part of the robot
model (its regressor, :meth:`ursafe.model.robot.Robot.friction`). This module holds the
nonlinear per-joint model that can replace it after the identification (fitted by
:mod:`ursafe.estimation.friction`, Gaz et al., 2018).

Model (``kind = "stribeck"``), per joint::

    tau_f = fv qd + (fc + fs exp(-(qd / vs)^2)) c + f0

``c`` in [-1, 1] is the Coulomb direction, i.e. how the model treats zero velocity
(``transition``):

* ``"smooth"``: ``c = tanh(qd / eps)``, memoryless (``sign(qd)`` when ``eps = 0``).
  At rest it gives ``f0`` instead of chattering at ``+-(fc + fs)`` with the sign of
  the velocity noise.
* ``"hold"``: a rate-independent presliding state (Dahl 1968) driven by the
  displacement ``x = integral of qd dt``: ``c <- s + (c - s) exp(-|dx| / delta)``
  with ``s = sign(dx)``; ``delta`` is the presliding distance. At stand-still ``c``
  keeps the direction of the last motion, a slow creep in one direction still counts
  as motion, and velocity noise at rest (back-and-forth displacements much smaller
  than ``delta``) lets ``c`` relax only slowly. Optionally a play (backlash)
  operator of half-width ``play`` filters the displacement first
  (``p = clip(p, x - play, x + play)``).

Both transitions are stored (``eps`` and ``delta``, ``play``) so a caller without the
motion history (a streaming observer that only passes ``qd``) can use the memoryless
form (:meth:`FrictionModel.torque`); :class:`FrictionTracker` carries the hold state
sample by sample.

In ``model.json`` the model is the ``"friction_model"`` block under ``"extra"``
(read and written by :class:`ursafe.estimation.model_file.IdentifiedModel`)::

    {"kind": "stribeck", "transition": "hold",
     "joints": [{"joint": 1, "fitted": true, "transition": "hold",
                 "fv": .., "fc": .., "fs": .., "vs": .., "f0": .., "eps": .., "delta": ..,
                 "play": .., "std": {..}, "diagnostics": {..}}, ...],
     "provenance": {..}}

When the block is absent the model's linear friction (``pi``, ``friction_eps``) is
used everywhere.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING, Any

import numpy as np

from ursafe.errors import InputError
from ursafe.model.symbolic import PARAMS_PER_LINK

if TYPE_CHECKING:
    from ursafe.model.robot import Robot

KINDS = ("stribeck",)
TRANSITIONS = ("hold", "smooth")
#: curve parameters shared by both transitions
CURVE_PARAMS = ("fv", "fc", "fs", "vs", "f0")
#: indices of fv, fc, f0 inside one link's block of the standard parameters (Eq. 3)
FRICTION_COLUMNS = (11, 12, 13)


# --------------------------------------------------------------------------- model
@dataclass
class JointFriction:
    """Friction of one joint (see the module docstring for the formula).

    ``fitted = False`` marks a joint that kept the linear friction of the model
    (``fs = 0``; ``eps = 0`` means ``sign(qd)``), evaluated with the smooth form.
    """

    fv: float
    fc: float
    f0: float
    fs: float = 0.0
    vs: float = 1.0
    eps: float = 0.0
    delta: float = 1e-4
    play: float = 0.0
    transition: str = "hold"
    fitted: bool = True
    std: dict[str, float] = field(default_factory=dict)
    diagnostics: dict[str, Any] = field(default_factory=dict)

    def curve(self, qd: np.ndarray, c: np.ndarray) -> np.ndarray:
        """``fv qd + (fc + fs exp(-(qd/vs)^2)) c + f0`` for a given Coulomb direction ``c``."""
        qd = np.asarray(qd, dtype=float)
        strib = self.fs * np.exp(-((qd / self.vs) ** 2)) if self.fs != 0.0 else 0.0
        return self.fv * qd + (self.fc + strib) * c + self.f0

    def smooth_c(self, qd: np.ndarray) -> np.ndarray:
        """The memoryless Coulomb direction ``tanh(qd/eps)`` (``sign`` when eps = 0)."""
        qd = np.asarray(qd, dtype=float)
        return np.tanh(qd / self.eps) if self.eps > 0 else np.sign(qd)

    def torque(self, qd: np.ndarray) -> np.ndarray:
        """Memoryless friction torque (smooth transition) at velocities ``qd``."""
        return self.curve(qd, self.smooth_c(qd))

    def hold_c(self, t: np.ndarray, qd: np.ndarray, c0: float | None = None) -> np.ndarray:
        """Coulomb direction of the hold transition along one time series."""
        x = displacement(t, qd)
        first = float(self.smooth_c(qd[:1])[0]) if c0 is None else c0
        return hold_state(play_operator(x, self.play), self.delta, first)

    def series(self, t: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Friction torque along one time series with this joint's transition."""
        if self.transition == "hold":
            return self.curve(qd, self.hold_c(t, qd))
        return self.torque(qd)

    def to_dict(self, joint: int) -> dict[str, Any]:
        d: dict[str, Any] = {"joint": joint, "fitted": self.fitted, "transition": self.transition}
        for k in (*CURVE_PARAMS, "eps", "delta", "play"):
            d[k] = float(getattr(self, k))
        d["std"] = dict(self.std)
        d["diagnostics"] = dict(self.diagnostics)
        return d

    @staticmethod
    def from_dict(d: dict[str, Any], where: str) -> JointFriction:
        if not isinstance(d, dict):
            raise InputError(f"{where}: a joint entry must be an object")
        missing = [k for k in ("fv", "fc", "f0") if k not in d]
        if missing:
            raise InputError(f"{where}: joint entry lacks {missing}")
        kw: dict[str, Any] = {}
        for f in fields(JointFriction):
            if f.name in d and f.name not in ("std", "diagnostics", "transition", "fitted"):
                try:
                    kw[f.name] = float(d[f.name])
                except (TypeError, ValueError):
                    raise InputError(f"{where}: {f.name!r} must be a number") from None
                if not math.isfinite(kw[f.name]):
                    raise InputError(f"{where}: {f.name!r} is not finite")
        jf = JointFriction(**kw)
        jf.transition = str(d.get("transition", "hold"))
        if jf.transition not in TRANSITIONS:
            raise InputError(f"{where}: transition must be one of {TRANSITIONS}")
        jf.fitted = bool(d.get("fitted", True))
        if jf.vs <= 0 or jf.eps < 0 or jf.delta <= 0 or jf.play < 0:
            raise InputError(f"{where}: need vs > 0, eps >= 0, delta > 0, play >= 0")
        jf.std = {
            k: float(v) if v is not None else float("nan") for k, v in d.get("std", {}).items()
        }
        jf.diagnostics = dict(d.get("diagnostics") or {})
        return jf


@dataclass
class FrictionModel:
    """Per-joint nonlinear friction of a robot (the ``friction_model`` block)."""

    joints: list[JointFriction]
    kind: str = "stribeck"
    transition: str = "hold"
    provenance: dict[str, Any] = field(default_factory=dict)

    @property
    def n(self) -> int:
        return len(self.joints)

    def _qd(self, qd: np.ndarray) -> tuple[np.ndarray, bool]:
        a = np.asarray(qd, dtype=float)
        single = a.ndim == 1
        a = np.atleast_2d(a)
        if a.ndim != 2 or a.shape[1] != self.n:
            raise InputError(f"qd: expected shape (N, {self.n}) or ({self.n},), got {np.shape(qd)}")
        return a, single

    def torque(self, qd: np.ndarray) -> np.ndarray:
        """Memoryless friction torque (every joint with its smooth form): (N, n) or (n,)."""
        a, single = self._qd(qd)
        out = np.column_stack([jf.torque(a[:, j]) for j, jf in enumerate(self.joints)])
        return out[0] if single else out

    def series(self, t: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Friction torque along a time series (hold joints use the motion history): (N, n)."""
        a, _ = self._qd(qd)
        t = np.asarray(t, dtype=float)
        if t.shape != (a.shape[0],):
            raise InputError(f"t: expected shape ({a.shape[0]},), got {t.shape}")
        return np.column_stack([jf.series(t, a[:, j]) for j, jf in enumerate(self.joints)])

    def tracker(self) -> FrictionTracker:
        """A streaming evaluator carrying the hold state (see :class:`FrictionTracker`)."""
        return FrictionTracker(self)

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "transition": self.transition,
            "joints": [jf.to_dict(j + 1) for j, jf in enumerate(self.joints)],
            "provenance": dict(self.provenance),
        }

    @staticmethod
    def from_dict(d: Any, where: str = "friction_model") -> FrictionModel:
        if not isinstance(d, dict):
            raise InputError(f"{where}: must be an object")
        kind = d.get("kind", "stribeck")
        if kind not in KINDS:
            raise InputError(f"{where}: unknown friction kind {kind!r} (known: {KINDS})")
        tr = d.get("transition", "hold")
        if tr not in TRANSITIONS:
            raise InputError(f"{where}: unknown transition {tr!r} (known: {TRANSITIONS})")
        js = d.get("joints")
        if not isinstance(js, list) or not js:
            raise InputError(f"{where}: 'joints' must be a non-empty list")
        joints = [JointFriction.from_dict(e, f"{where}: joint {i + 1}") for i, e in enumerate(js)]
        return FrictionModel(joints, kind, tr, dict(d.get("provenance") or {}))


class FrictionTracker:
    """Friction torque sample by sample, with the hold state (for streaming observers).

    ``step(qd, dt)`` integrates the displacement, updates the play and the Coulomb
    direction of each hold joint and returns the friction torque (n,). Plain floats:
    a few microseconds per joint and sample.
    """

    def __init__(self, fm: FrictionModel) -> None:
        self.fm = fm
        self.reset()

    def reset(self) -> None:
        self._x: list[float] | None = None
        self._p: list[float] = []
        self._c: list[float] = []
        self._qd: list[float] = []

    def step(self, qd: Sequence[float] | np.ndarray, dt: float) -> np.ndarray:
        v = [float(a) for a in qd]
        js = self.fm.joints
        if len(v) != len(js):
            raise InputError(f"qd: expected {len(js)} values, got {len(v)}")
        if self._x is None:
            self._x = [0.0] * len(v)
            self._p = [0.0] * len(v)
            self._qd = list(v)
            self._c = [float(jf.smooth_c(np.array([vj]))[0]) for jf, vj in zip(js, v, strict=True)]
        out = np.empty(len(v))
        for j, jf in enumerate(js):
            if jf.transition == "hold":
                x = self._x[j] + 0.5 * (self._qd[j] + v[j]) * dt
                self._x[j] = x
                p = self._p[j]
                q = min(max(p, x - jf.play), x + jf.play)
                dp = q - p
                self._p[j] = q
                if dp != 0.0:
                    s = 1.0 if dp > 0 else -1.0
                    self._c[j] = s + (self._c[j] - s) * math.exp(-abs(dp) / jf.delta)
                c = self._c[j]
            else:
                c = math.tanh(v[j] / jf.eps) if jf.eps > 0 else float(np.sign(v[j]))
            strib = jf.fs * math.exp(-((v[j] / jf.vs) ** 2)) if jf.fs else 0.0
            out[j] = jf.fv * v[j] + (jf.fc + strib) * c + jf.f0
        self._qd = v
        return out


# ------------------------------------------------------------------ hold machinery
def displacement(t: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """Displacement ``integral qd dt`` (trapezoid, starting at 0) along one series."""
    t = np.asarray(t, dtype=float)
    qd = np.asarray(qd, dtype=float)
    x = np.zeros_like(qd)
    if qd.size > 1:
        x[1:] = np.cumsum(0.5 * (qd[1:] + qd[:-1]) * np.diff(t))
    return x


def play_operator(x: np.ndarray, w: float) -> np.ndarray:
    """Play (backlash) operator of half-width ``w``: the output moves only when pushed."""
    x = np.asarray(x, dtype=float)
    if w <= 0 or x.size == 0:
        return x.copy()
    out = np.empty_like(x)
    p = float(x[0])
    for k, v in enumerate(x.tolist()):
        if v > p + w:
            p = v - w
        elif v < p - w:
            p = v + w
        out[k] = p
    return out


def hold_state(p: np.ndarray, delta: float, c0: float = 0.0) -> np.ndarray:
    """Dahl state along the played displacement ``p``: ``c <- s + (c - s) exp(-|dp|/delta)``."""
    p = np.asarray(p, dtype=float)
    out = np.empty_like(p)
    if p.size == 0:
        return out
    dp = np.diff(p, prepend=p[0])
    idx = np.flatnonzero(dp)
    c = float(c0)
    out[:] = c
    if idx.size == 0:
        return out
    dps = dp[idx].tolist()
    vals = []
    exp = math.exp
    inv = 1.0 / delta
    for d in dps:
        if d > 0:
            c = 1.0 + (c - 1.0) * exp(-d * inv)
        else:
            c = -1.0 + (c + 1.0) * exp(d * inv)
        vals.append(c)
    # c is piecewise constant between its updates
    seg = np.searchsorted(idx, np.arange(p.size), side="right") - 1
    vals_a = np.asarray(vals)
    has = seg >= 0
    out[has] = vals_a[seg[has]]
    return out


# ------------------------------------------------------------- model torque
def rigid_body_params(pi: np.ndarray, n: int) -> np.ndarray:
    """Standard parameters (Eq. 3) with the linear friction columns (fv, fc, f0) zeroed."""
    p = np.array(pi, dtype=float).reshape(n, PARAMS_PER_LINK)
    p[:, list(FRICTION_COLUMNS)] = 0.0
    return p.ravel()


def predict_torque(
    robot: Robot,
    model: Any,  # an IdentifiedModel (model does not import the estimation stage)
    t: np.ndarray,
    q: np.ndarray,
    qd: np.ndarray,
    qdd: np.ndarray,
    qd_friction: np.ndarray | None = None,
) -> np.ndarray:
    """Predicted joint torque of ``model``: rigid body (Eq. 1-2) + its friction.

    ``model`` is an :class:`~ursafe.estimation.model_file.IdentifiedModel` (``pi``,
    ``friction_eps``, ``friction_model``). Without a nonlinear friction model (and
    ``qd_friction``) this is exactly ``robot.inverse_dynamics(q, qd, qdd, model.pi,
    model.friction_eps)``. ``qd_friction``: the velocity the friction is evaluated at
    (default ``qd``).
    """
    fm = model.friction_model
    if fm is None and qd_friction is None:
        return robot.inverse_dynamics(q, qd, qdd, model.pi, model.friction_eps)
    rb = robot.inverse_dynamics(q, qd, qdd, rigid_body_params(model.pi, model.n))
    v = qd if qd_friction is None else qd_friction
    if fm is None:
        return rb + robot.friction(v, model.pi, model.friction_eps)
    return rb + fm.series(t, v)


def friction_torque(
    robot: Robot,
    model: Any,  # an IdentifiedModel (model does not import the estimation stage)
    qd: np.ndarray,
    tracker: FrictionTracker | None = None,
    dt: float | None = None,
) -> np.ndarray:
    """Friction torque of ``model`` at ``qd`` ((N, n) or (n,)), as the observers see it.

    The nonlinear friction when the model has one (its memoryless smooth form, or the
    hold state when a ``tracker`` and the step ``dt`` are given for one sample),
    otherwise the linear friction of the robot model,
    ``robot.friction(qd, model.pi, model.friction_eps)`` (Eq. 3).
    """
    fm = model.friction_model
    if fm is None:
        return robot.friction(qd, model.pi, model.friction_eps)
    if tracker is not None:
        if dt is None:
            raise InputError("friction_torque: a tracker needs the time step dt")
        return tracker.step(qd, dt)
    return fm.torque(qd)
