"""The joint friction model the observers and the predictions use (paper §2.1 Remark).

The paper's linear friction ``fv qd + fc sign(qd) + f0`` (Eq. 3) is part of the robot
model (its regressor, :meth:`ursafe.model.robot.Robot.friction`). This module holds the
nonlinear per-joint model that can replace it after the identification (fitted by
:mod:`ursafe.estimation.friction`, Gaz et al., 2018).

Model (``kind = "stribeck"``), per joint::

    tau_f = fv qd + (fc + fs exp(-(qd / vs)^2)) c + f0

and, where the identification chose them
(:mod:`ursafe.estimation.friction_terms`, docs/identification.md), three terms of the
joint's posture and speed::

    + fl |g(q)| c + fq qd |qd| + sum_k (a_k sin(k q) + b_k cos(k q))

``g(q)`` the joint's gravity torque of the model (Hamon, Gautier & Garrec 2010: the
Coulomb friction grows with the torque the gear transmits), ``fq`` a quadratic
viscous term, ``fp = [a_1, b_1, a_2, b_2]`` a posture term in the joint's own angle.
A model with ``fl`` or ``fp`` needs the posture: every evaluation then takes ``q``
(and the gravity torque, which :func:`predict_torque` and the observers' dynamics
compute from the model).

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
from typing import TYPE_CHECKING, Any, Protocol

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
    #: load-dependent Coulomb coefficient: ``fl |g(q)| c`` (dimensionless)
    fl: float = 0.0
    #: quadratic viscous coefficient: ``fq qd |qd|`` [N m s^2 / rad^2]
    fq: float = 0.0
    #: posture term ``[a_1, b_1, a_2, b_2]`` of ``sum_k a_k sin(k q) + b_k cos(k q)`` [N m]
    fp: tuple[float, ...] = ()

    @property
    def needs_posture(self) -> bool:
        """Whether the friction depends on the posture (``fl`` or ``fp`` set)."""
        return self.fl != 0.0 or any(v != 0.0 for v in self.fp)

    def posture_torque(self, q: np.ndarray | float) -> np.ndarray:
        """The posture term ``sum_k a_k sin(k q) + b_k cos(k q)`` at joint angles ``q``."""
        qa = np.asarray(q, dtype=float)
        out = np.zeros_like(qa)
        for k in range(len(self.fp) // 2):
            a, b = self.fp[2 * k], self.fp[2 * k + 1]
            out = out + a * np.sin((k + 1) * qa) + b * np.cos((k + 1) * qa)
        return out

    def curve(
        self,
        qd: np.ndarray,
        c: np.ndarray,
        q: np.ndarray | None = None,
        g: np.ndarray | None = None,
    ) -> np.ndarray:
        """The friction for a given Coulomb direction ``c``.

        ``fv qd + (fc + fs exp(-(qd/vs)^2) + fl |g|) c + fq qd |qd| + f0 + posture(q)``;
        ``q`` (the joint's angle) and ``g`` (its gravity torque) are needed when the joint
        has a posture term (:attr:`needs_posture`).
        """
        qd = np.asarray(qd, dtype=float)
        strib = self.fs * np.exp(-((qd / self.vs) ** 2)) if self.fs != 0.0 else 0.0
        out = self.fv * qd + (self.fc + strib) * c + self.f0
        if self.fq != 0.0:
            out = out + self.fq * qd * np.abs(qd)
        if self.needs_posture:
            if q is None or (self.fl != 0.0 and g is None):
                raise InputError(
                    "friction: this joint's friction depends on the posture; pass q and the "
                    "gravity torque (the model's own prediction and the observers do)"
                )
            if self.fl != 0.0:
                out = out + self.fl * np.abs(np.asarray(g, dtype=float)) * c
            out = out + self.posture_torque(q)
        return out

    def smooth_c(self, qd: np.ndarray) -> np.ndarray:
        """The memoryless Coulomb direction ``tanh(qd/eps)`` (``sign`` when eps = 0)."""
        qd = np.asarray(qd, dtype=float)
        return np.tanh(qd / self.eps) if self.eps > 0 else np.sign(qd)

    def torque(
        self, qd: np.ndarray, q: np.ndarray | None = None, g: np.ndarray | None = None
    ) -> np.ndarray:
        """Memoryless friction torque (smooth transition) at velocities ``qd`` (``q``,
        ``g``: the joint's angle and gravity torque, see :meth:`curve`)."""
        return self.curve(qd, self.smooth_c(qd), q, g)

    def hold_c(self, t: np.ndarray, qd: np.ndarray, c0: float | None = None) -> np.ndarray:
        """Coulomb direction of the hold transition along one time series."""
        x = displacement(t, qd)
        first = float(self.smooth_c(qd[:1])[0]) if c0 is None else c0
        return hold_state(play_operator(x, self.play), self.delta, first)

    def series(
        self,
        t: np.ndarray,
        qd: np.ndarray,
        q: np.ndarray | None = None,
        g: np.ndarray | None = None,
    ) -> np.ndarray:
        """Friction torque along one time series with this joint's transition."""
        if self.transition == "hold":
            return self.curve(qd, self.hold_c(t, qd), q, g)
        return self.torque(qd, q, g)

    def to_dict(self, joint: int) -> dict[str, Any]:
        d: dict[str, Any] = {"joint": joint, "fitted": self.fitted, "transition": self.transition}
        for k in (*CURVE_PARAMS, "eps", "delta", "play"):
            d[k] = float(getattr(self, k))
        if self.fl:
            d["fl"] = float(self.fl)
        if self.fq:
            d["fq"] = float(self.fq)
        if self.fp:
            d["fp"] = [float(v) for v in self.fp]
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
            if f.name in d and f.name not in ("std", "diagnostics", "transition", "fitted", "fp"):
                try:
                    kw[f.name] = float(d[f.name])
                except (TypeError, ValueError):
                    raise InputError(f"{where}: {f.name!r} must be a number") from None
                if not math.isfinite(kw[f.name]):
                    raise InputError(f"{where}: {f.name!r} is not finite")
        jf = JointFriction(**kw)
        fp = d.get("fp", [])
        if not isinstance(fp, list) or len(fp) % 2:
            raise InputError(f"{where}: 'fp' must be a list of an even number of values")
        try:
            jf.fp = tuple(float(v) for v in fp)
        except (TypeError, ValueError):
            raise InputError(f"{where}: 'fp' must hold numbers") from None
        if not all(math.isfinite(v) for v in jf.fp):
            raise InputError(f"{where}: 'fp' is not finite")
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

    @property
    def needs_posture(self) -> bool:
        """Whether any joint's friction depends on the posture (then every evaluation
        takes ``q`` and the gravity torque ``g``)."""
        return any(jf.needs_posture for jf in self.joints)

    def _posture(
        self, q: np.ndarray | None, g: np.ndarray | None, rows: int
    ) -> tuple[list[Any], list[Any]]:
        """Per joint the angle and gravity columns (None when not given)."""
        cols: list[list[Any]] = []
        for x, name in ((q, "q"), (g, "gravity")):
            if x is None:
                cols.append([None] * self.n)
                continue
            a = np.atleast_2d(np.asarray(x, dtype=float))
            if a.shape != (rows, self.n):
                raise InputError(f"{name}: expected shape ({rows}, {self.n}), got {np.shape(x)}")
            cols.append([a[:, j] for j in range(self.n)])
        return cols[0], cols[1]

    def torque(
        self, qd: np.ndarray, q: np.ndarray | None = None, g: np.ndarray | None = None
    ) -> np.ndarray:
        """Memoryless friction torque (every joint with its smooth form): (N, n) or (n,).

        ``q`` and ``g`` (the gravity torque, same shape as ``qd``) are needed when the
        model :attr:`needs_posture`.
        """
        a, single = self._qd(qd)
        qs, gs = self._posture(q, g, a.shape[0])
        out = np.column_stack(
            [jf.torque(a[:, j], qs[j], gs[j]) for j, jf in enumerate(self.joints)]
        )
        return out[0] if single else out

    def series(
        self,
        t: np.ndarray,
        qd: np.ndarray,
        q: np.ndarray | None = None,
        g: np.ndarray | None = None,
    ) -> np.ndarray:
        """Friction torque along a time series (hold joints use the motion history): (N, n)."""
        a, _ = self._qd(qd)
        t = np.asarray(t, dtype=float)
        if t.shape != (a.shape[0],):
            raise InputError(f"t: expected shape ({a.shape[0]},), got {t.shape}")
        qs, gs = self._posture(q, g, a.shape[0])
        return np.column_stack(
            [jf.series(t, a[:, j], qs[j], gs[j]) for j, jf in enumerate(self.joints)]
        )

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
        #: per joint: its friction depends on the posture (read once, not per sample)
        self._posture = [jf.needs_posture for jf in self.fm.joints]
        self._x: list[float] | None = None
        self._p: list[float] = []
        self._c: list[float] = []
        self._qd: list[float] = []

    def step(
        self,
        qd: Sequence[float] | np.ndarray,
        dt: float,
        q: Sequence[float] | np.ndarray | None = None,
        g: Sequence[float] | np.ndarray | None = None,
    ) -> np.ndarray:
        """The friction torque (n,) of one sample after a step ``dt`` [s]; ``q`` and the
        gravity torque ``g`` when the model :attr:`~FrictionModel.needs_posture`."""
        v = [float(a) for a in qd]
        qpos = None if q is None else [float(a) for a in q]
        gv = None if g is None else [float(a) for a in g]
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
                pn = min(max(p, x - jf.play), x + jf.play)
                dp = pn - p
                self._p[j] = pn
                if dp != 0.0:
                    s = 1.0 if dp > 0 else -1.0
                    self._c[j] = s + (self._c[j] - s) * math.exp(-abs(dp) / jf.delta)
                c = self._c[j]
            else:
                c = math.tanh(v[j] / jf.eps) if jf.eps > 0 else float(np.sign(v[j]))
            strib = jf.fs * math.exp(-((v[j] / jf.vs) ** 2)) if jf.fs else 0.0
            out[j] = jf.fv * v[j] + (jf.fc + strib) * c + jf.f0
            if jf.fq:
                out[j] += jf.fq * v[j] * abs(v[j])
            if self._posture[j]:
                if qpos is None or (jf.fl and gv is None):
                    raise InputError(
                        "friction: this joint's friction depends on the posture; pass q and "
                        "the gravity torque"
                    )
                if jf.fl:
                    assert gv is not None
                    out[j] += jf.fl * abs(gv[j]) * c
                out[j] += float(jf.posture_torque(qpos[j]))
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
class IdentifiedFriction(Protocol):
    """What :func:`predict_torque` and :func:`friction_torque` read of a model: an
    :class:`~ursafe.estimation.model_file.IdentifiedModel` (declared here, as the model
    stage does not import the estimation stage)."""

    @property
    def n(self) -> int: ...
    @property
    def pi(self) -> np.ndarray: ...
    @property
    def friction_eps(self) -> float | None: ...
    @property
    def friction_model(self) -> FrictionModel | None: ...


def rigid_body_params(pi: np.ndarray, n: int) -> np.ndarray:
    """Standard parameters (Eq. 3) with the linear friction columns (fv, fc, f0) zeroed."""
    p = np.array(pi, dtype=float).reshape(n, PARAMS_PER_LINK)
    p[:, list(FRICTION_COLUMNS)] = 0.0
    return p.ravel()


def predict_torque(
    robot: Robot,
    model: IdentifiedFriction,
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
    if fm.needs_posture:
        return rb + fm.series(t, v, q, robot.gravity(q, rigid_body_params(model.pi, model.n)))
    return rb + fm.series(t, v)


def friction_torque(
    robot: Robot,
    model: IdentifiedFriction,
    qd: np.ndarray,
    tracker: FrictionTracker | None = None,
    dt: float | None = None,
    q: np.ndarray | None = None,
) -> np.ndarray:
    """Friction torque of ``model`` at ``qd`` ((N, n) or (n,)), as the observers see it.

    ``q`` (same shape as ``qd``) is needed when the friction depends on the posture.

    The nonlinear friction when the model has one (its memoryless smooth form, or the
    hold state when a ``tracker`` and the step ``dt`` are given for one sample),
    otherwise the linear friction of the robot model,
    ``robot.friction(qd, model.pi, model.friction_eps)`` (Eq. 3).
    """
    fm = model.friction_model
    if fm is None:
        return robot.friction(qd, model.pi, model.friction_eps)
    g = None
    if fm.needs_posture:
        if q is None:
            raise InputError("friction_torque: this friction depends on the posture; pass q")
        g = robot.gravity(q, rigid_body_params(model.pi, model.n))
    if tracker is not None:
        if dt is None:
            raise InputError("friction_torque: a tracker needs the time step dt")
        return tracker.step(qd, dt, q, g)
    return fm.torque(qd, q, g)
