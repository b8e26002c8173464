"""Nonlinear joint friction fitted after the linear identification (paper §2.1 Remark).

The paper identifies the linear friction ``fv qd + fc sign(qd) + f0`` together with
the rigid-body parameters and notes that a nonlinear model (a Stribeck effect)
can replace it afterwards, joint by joint, by nonlinear least squares (Gaz et
al., 2018). This module does that step on the residual torque

    r = K * current - Y_rb(q, qd, qdd) pi_rb

(measured torque minus the identified rigid-body and rotor model, friction columns
zeroed), preferably on the single-joint runs (one joint swings, the others hold).

Model (``kind = "stribeck"``), per joint::

    tau_f = fv qd + (fc + fs exp(-(qd / vs)^2)) c + f0

``c`` in [-1, 1] is the Coulomb direction, i.e. how the model treats zero velocity
(``transition``):

* ``"smooth"``: ``c = tanh(qd / eps)``, memoryless; ``eps`` is fitted (bounded
  below by ``eps_min``). At rest it gives ``f0`` instead of chattering at
  ``+-(fc + fs)`` with the sign of the velocity noise.
* ``"hold"`` (default): a rate-independent presliding state (Dahl 1968) driven
  by the displacement ``x = integral of qd dt``: ``c <- s + (c - s) exp(-|dx| / delta)``
  with ``s = sign(dx)``. ``delta`` (the presliding distance) is fitted. At
  stand-still ``c`` keeps the direction of the last motion (the friction stays
  where the motion left it instead of chattering), a slow creep in one direction
  still counts as motion, and velocity noise at rest (back-and-forth displacements
  much smaller than ``delta``) lets ``c`` relax only slowly. Optionally a play
  (backlash) operator of half-width ``play`` filters the displacement first
  (``p = clip(p, x - play, x + play)``); the default is no play (docs/friction.md:
  a play of the log's position resolution made every joint worse).

The Stribeck velocity is bounded by half the largest fitted speed, so the Stribeck
term dies out inside the measured range and the curve is extrapolated beyond it
with the slope ``fv`` (as the linear model does), not with a fitted curvature.

Both transitions are stored (``eps`` and ``delta``, ``play``) so a caller without
the motion history (a streaming observer that only passes ``qd``) can use the
memoryless form: :func:`friction_torque`. :class:`FrictionTracker` carries the
hold state sample by sample.

In ``model.json`` the model is a ``"friction_model"`` block (kept under
``"extra"`` so that the model file's loader keeps it)::

    {"kind": "stribeck", "transition": "hold",
     "joints": [{"joint": 1, "fitted": true, "transition": "hold",
                 "fv": .., "fc": .., "fs": .., "vs": .., "f0": .., "eps": .., "delta": ..,
                 "play": .., "std": {..}, "diagnostics": {..}}, ...],
     "provenance": {..}}

When the block is absent the model's linear friction (``pi``, ``friction_eps``) is
used everywhere, as before.
"""

from __future__ import annotations

import copy
import datetime
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
import scipy.optimize

from ursafe.errors import ExcitationError, InputError
from ursafe.model.symbolic import PARAMS_PER_LINK

KINDS = ("stribeck",)
TRANSITIONS = ("hold", "smooth")
LOSSES = ("linear", "soft_l1", "huber", "cauchy", "arctan")
#: curve parameters shared by both transitions
CURVE_PARAMS = ("fv", "fc", "fs", "vs", "f0")
#: indices of fv, fc, f0 inside one link's block of the standard parameters
FRICTION_COLUMNS = (11, 12, 13)
EXTRA_KEY = "friction_model"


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


def default_play(q: np.ndarray, t: np.ndarray | None = None) -> float:
    """Play half-width from the position resolution of a log's raw joint positions.

    The smallest step of the raw position that occurs at least 1 % of the time
    among the nonzero steps (the encoder or logging quantum: 1e-4 rad in the real
    UR logs), times 2: a back-and-forth of one count is noise, not motion. At
    least 1e-6 rad.
    """
    q = np.asarray(q, dtype=float)
    d = np.abs(np.diff(q))
    d = d[d > 1e-12]
    if d.size == 0:
        return 1e-6
    return float(max(2.0 * np.percentile(d, 1.0), 1e-6))


# -------------------------------------------------------------------- access & use
#: parsed blocks by the identity of the model's dict (the observers call per sample)
_PARSED: dict[int, tuple[dict, FrictionModel]] = {}


def friction_model_of(model) -> FrictionModel | None:
    """The nonlinear friction of an :class:`IdentifiedModel`, or None (linear friction)."""
    d = getattr(model, "friction_model", None)
    if d is None:
        d = (getattr(model, "extra", None) or {}).get(EXTRA_KEY)
    if d is None:
        return None
    if isinstance(d, FrictionModel):
        return d
    hit = _PARSED.get(id(d))
    if hit is not None and hit[0] is d:
        return hit[1]
    fm = FrictionModel.from_dict(d)
    if len(_PARSED) > 32:
        _PARSED.clear()
    _PARSED[id(d)] = (d, fm)
    if fm.n != model.n:
        raise InputError(f"friction_model: {fm.n} joints, but the model has {model.n}")
    return fm


def with_friction_model(model, fm: FrictionModel | None):
    """A copy of ``model`` carrying ``fm`` (None removes the block: linear friction)."""
    out = copy.copy(model)
    out.extra = dict(model.extra or {})
    if fm is None:
        out.extra.pop(EXTRA_KEY, None)
    else:
        if fm.n != model.n:
            raise InputError(f"friction model has {fm.n} joints, the model {model.n}")
        out.extra[EXTRA_KEY] = fm.to_dict()
    return out


def linear_friction(model, qd: np.ndarray) -> np.ndarray:
    """The model's linear friction ``fv qd + fc sign(qd) + f0`` (tanh if friction_eps > 0)."""
    qd = np.asarray(qd, dtype=float)
    r = np.asarray(model.pi, dtype=float).reshape(model.n, PARAMS_PER_LINK)
    eps = model.friction_eps
    sg = np.tanh(qd / eps) if eps is not None and eps > 0 else np.sign(qd)
    return r[:, 11] * qd + r[:, 12] * sg + r[:, 13]


def friction_torque(model, qd: np.ndarray, tracker: FrictionTracker | None = None, dt=None):
    """Friction torque of ``model`` at ``qd`` ((N, n) or (n,)): the drop-in for observers.

    The nonlinear friction when the model has a ``friction_model`` block (its
    memoryless smooth form, or the hold state when a ``tracker`` and the step ``dt``
    are given for one sample), otherwise the linear ``fv qd + fc sign(qd) + f0``
    exactly like ``robot.friction(qd, model.pi, model.friction_eps)``.
    """
    fm = friction_model_of(model)
    if fm is None:
        return linear_friction(model, qd)
    if tracker is not None:
        if dt is None:
            raise InputError("friction_torque: a tracker needs the time step dt")
        return tracker.step(qd, dt)
    return fm.torque(qd)


def rigid_body_params(pi: np.ndarray, n: int) -> np.ndarray:
    """Standard parameters with the linear friction columns (fv, fc, f0) zeroed."""
    p = np.array(pi, dtype=float).reshape(n, PARAMS_PER_LINK)
    p[:, list(FRICTION_COLUMNS)] = 0.0
    return p.ravel()


def predict_torque(robot, model, t, q, qd, qdd, qd_friction=None) -> np.ndarray:
    """Predicted joint torque of ``model``: rigid body + its friction (nonlinear if present).

    Without a ``friction_model`` block (and ``qd_friction``) this is exactly
    ``robot.inverse_dynamics(q, qd, qdd, model.pi, model.friction_eps)``.
    ``qd_friction``: the velocity the friction is evaluated at (default ``qd``).
    """
    fm = friction_model_of(model)
    if fm is None and qd_friction is None:
        return robot.inverse_dynamics(q, qd, qdd, model.pi, model.friction_eps)
    rb = robot.inverse_dynamics(q, qd, qdd, rigid_body_params(model.pi, model.n))
    v = qd if qd_friction is None else qd_friction
    if fm is None:
        return rb + linear_friction(model, v)
    return rb + fm.series(t, v)


def residual_torque(robot, model, sig) -> np.ndarray:
    """Measured torque (drive gain x current) minus the rigid-body model: (N, n)."""
    from ursafe.estimation.estimate import measured_torque

    tau = measured_torque(sig, model.drive_gains)
    return tau - robot.inverse_dynamics(
        sig.q, sig.qd, sig.qdd, rigid_body_params(model.pi, model.n)
    )


# ------------------------------------------------------------------------- fitting
@dataclass
class FitSettings:
    """Settings of the friction fit (defaults are general, not tuned to one log).

    Attributes
    ----------
    transition : "hold" or "smooth" (what the fitted model uses)
    loss : scipy ``least_squares`` loss; robust losses down-weight samples off the curve
    f_scale : residual scale of the robust loss [N m]; None = the robust standard
        deviation (1.4826 MAD) of the linear-friction fit on the same samples
    moving_speed : rad/s; a joint is excited when it moves faster than this in both
        directions during at least ``min_samples`` samples each
    min_samples : samples per direction above ``moving_speed``
    eps_min, eps_max : bounds of the smooth transition width [rad/s]; ``eps_max``
        None = 0.25 max |qd|
    delta_min, delta_max : bounds of the presliding distance [rad]
    play : play half-width [rad] of the hold transition, per joint or for all;
        None = :func:`default_play` (from the logs' position resolution); default 0
    vs_min : lower bound of the Stribeck velocity [rad/s]
    vs_max_fraction : upper bound of the Stribeck velocity as a fraction of max |qd|
    starts : starting Stribeck velocities as fractions of max |qd| (best fit kept)
    max_nfev : evaluations per start
    """

    transition: str = "hold"
    loss: str = "soft_l1"
    f_scale: float | None = None
    moving_speed: float = 0.05
    min_samples: int = 100
    eps_min: float = 1e-3
    eps_max: float | None = None
    delta_min: float = 1e-6
    delta_max: float = 0.05
    play: float | Sequence[float] | None = 0.0
    vs_min: float = 1e-3
    vs_max_fraction: float = 0.5
    starts: tuple[float, ...] = (0.05, 0.2, 0.6)
    max_nfev: int = 400

    def check(self) -> None:
        if self.transition not in TRANSITIONS:
            raise InputError(f"transition must be one of {TRANSITIONS}, got {self.transition!r}")
        if self.loss not in LOSSES:
            raise InputError(f"loss must be one of {LOSSES}, got {self.loss!r}")
        if self.f_scale is not None and not self.f_scale > 0:
            raise InputError(f"f_scale must be > 0, got {self.f_scale}")
        if not self.moving_speed > 0:
            raise InputError(f"moving_speed must be > 0, got {self.moving_speed}")
        if self.min_samples < 1:
            raise InputError(f"min_samples must be >= 1, got {self.min_samples}")
        if not 0 < self.eps_min:
            raise InputError(f"eps_min must be > 0, got {self.eps_min}")
        if not 0 < self.delta_min < self.delta_max:
            raise InputError("need 0 < delta_min < delta_max")
        if not self.starts:
            raise InputError("at least one start is needed")
        if not 0 < self.vs_max_fraction <= 1:
            raise InputError(f"vs_max_fraction must be in (0, 1], got {self.vs_max_fraction}")


@dataclass
class Segment:
    """One continuous series of one joint: time, velocity, residual torque."""

    t: np.ndarray
    qd: np.ndarray
    r: np.ndarray
    play: float = 0.0


@dataclass
class JointFit:
    """Result of fitting one joint: the friction, and the fit's diagnostics."""

    joint: JointFriction
    rms: float
    rms_linear: float
    n_samples: int
    success: bool
    message: str

    def to_dict(self) -> dict[str, Any]:
        return {
            "rms": self.rms,
            "rms_linear": self.rms_linear,
            "n_samples": self.n_samples,
            "success": self.success,
            "message": self.message,
        }


def _as_segments(qd, r, t, play, where: str) -> list[Segment]:
    """Normalise the inputs of :func:`fit_joint` to a list of checked segments."""
    if isinstance(qd, list | tuple) and len(qd) and np.ndim(qd[0]) == 1:
        qds, rs = list(qd), list(r)
        ts = list(t) if t is not None else [None] * len(qds)
    else:
        qds, rs, ts = [qd], [r], [t]
    if not (len(qds) == len(rs) == len(ts)):
        raise InputError(f"{where}: {len(qds)} velocity series but {len(rs)} torque series")
    plays = list(play) if isinstance(play, list | tuple) else [play] * len(qds)
    segs = []
    for k, (a, b, c, w) in enumerate(zip(qds, rs, ts, plays, strict=True)):
        a = np.asarray(a, dtype=float)
        b = np.asarray(b, dtype=float)
        if a.ndim != 1 or a.shape != b.shape:
            raise InputError(
                f"{where}: series {k + 1}: qd and torque must be 1-D of equal length,"
                f" got {a.shape} and {b.shape}"
            )
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
            raise InputError(f"{where}: series {k + 1}: non-finite velocity or torque")
        if c is None:
            c = np.arange(a.size, dtype=float) * 0.01
        c = np.asarray(c, dtype=float)
        if c.shape != a.shape or (c.size > 1 and np.any(np.diff(c) <= 0)):
            raise InputError(f"{where}: series {k + 1}: t must increase, one value per sample")
        segs.append(Segment(c, a, b, float(w if w is not None else 0.0)))
    return segs


def _check_excitation(segs: list[Segment], s: FitSettings, where: str) -> None:
    n = sum(g.qd.size for g in segs)
    need = max(2 * s.min_samples, 20)
    if n < need:
        raise InputError(f"{where}: {n} samples are too few for a friction fit (need >= {need})")
    qd = np.concatenate([g.qd for g in segs])
    up = int(np.sum(qd > s.moving_speed))
    down = int(np.sum(qd < -s.moving_speed))
    if up < s.min_samples or down < s.min_samples:
        raise ExcitationError(
            f"{where}: the joint does not move enough to identify its friction:"
            f" {up} samples above +{s.moving_speed} rad/s and {down} below"
            f" -{s.moving_speed} rad/s (need {s.min_samples} each; max |qd| ="
            f" {np.max(np.abs(qd)):.3g} rad/s)"
        )


def _linear_fit(qd: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    A = np.column_stack([qd, np.sign(qd), np.ones_like(qd)])
    x, *_ = np.linalg.lstsq(A, r, rcond=None)
    return x, r - A @ x


def _robust_sigma(e: np.ndarray) -> float:
    return float(1.4826 * np.median(np.abs(e - np.median(e))))


def _ar1_inflation(e: np.ndarray) -> float:
    """sqrt(n / n_eff) for AR(1)-correlated residuals (n_eff = n (1 - rho) / (1 + rho))."""
    e = e - e.mean()
    den = float(np.dot(e, e))
    if e.size < 3 or den <= 0:
        return 1.0
    rho = float(np.dot(e[1:], e[:-1]) / den)
    rho = min(max(rho, 0.0), 0.999)
    return math.sqrt((1 + rho) / (1 - rho))


def fit_joint(
    qd,
    r,
    t=None,
    settings: FitSettings | None = None,
    play: float | Sequence[float] | None = None,
    where: str = "joint",
) -> JointFit:
    """Fit one joint's friction to its residual torque by bounded nonlinear least squares.

    ``qd``, ``r`` (and ``t``) are 1-D arrays, or lists of them (several logs: the hold
    state restarts in each). ``play`` is the hold transition's play half-width (per
    series or one value; None = 0). Raises :class:`InputError` for too few or bad
    samples, :class:`ExcitationError` when the joint does not move in both
    directions.
    """
    s = settings or FitSettings()
    s.check()
    segs = _as_segments(qd, r, t, play, where)
    _check_excitation(segs, s, where)
    qd_all = np.concatenate([g.qd for g in segs])
    r_all = np.concatenate([g.r for g in segs])
    vmax = float(np.max(np.abs(qd_all)))
    lin, e_lin = _linear_fit(qd_all, r_all)
    f_scale = s.f_scale or max(_robust_sigma(e_lin), 1e-6 * (np.std(r_all) + 1e-12))
    eps_max = s.eps_max if s.eps_max is not None else 0.25 * vmax
    eps_max = max(eps_max, 2 * s.eps_min)
    hold = s.transition == "hold"
    # parameters: fv, fc, fs, vs, f0, w (w = eps or delta, fitted in log scale)
    w_lo, w_hi = (s.delta_min, s.delta_max) if hold else (s.eps_min, eps_max)
    lo = np.array([0.0, 0.0, 0.0, s.vs_min, -np.inf, math.log(w_lo)])
    hi = np.array(
        [
            np.inf,
            np.inf,
            np.inf,
            max(s.vs_max_fraction * vmax, 2 * s.vs_min),
            np.inf,
            math.log(w_hi),
        ]
    )
    played = [play_operator(displacement(g.t, g.qd), g.play) for g in segs] if hold else []
    cache: dict[float, np.ndarray] = {}

    def coulomb(logw: float) -> np.ndarray:
        if not hold:
            return np.tanh(qd_all / math.exp(logw))
        c = cache.get(logw)
        if c is None:
            eps0 = max(s.eps_min, 1e-2 * vmax)
            c = np.concatenate(
                [
                    hold_state(p, math.exp(logw), float(np.tanh(g.qd[0] / eps0)))
                    for p, g in zip(played, segs, strict=True)
                ]
            )
            if len(cache) > 64:
                cache.clear()
            cache[logw] = c
        return c

    def model_fn(x: np.ndarray) -> np.ndarray:
        fv, fc, fs, vs, f0, logw = x
        return fv * qd_all + (fc + fs * np.exp(-((qd_all / vs) ** 2))) * coulomb(logw) + f0

    def fun(x: np.ndarray) -> np.ndarray:
        return model_fn(x) - r_all

    w0 = math.log(min(max(1e-3 if hold else 0.02 * vmax, w_lo * 1.01), w_hi / 1.01))
    best = None
    for frac in s.starts:
        x0 = np.array(
            [
                max(lin[0], 0.0),
                max(lin[1], 0.0) * 0.8,
                max(lin[1], 0.0) * 0.2 + 1e-3,
                min(max(frac * vmax, lo[3] * 1.01), hi[3] / 1.01),
                lin[2],
                w0,
            ]
        )
        res = scipy.optimize.least_squares(
            fun,
            x0,
            bounds=(lo, hi),
            loss=s.loss,
            f_scale=f_scale,
            x_scale="jac",
            max_nfev=s.max_nfev,
        )
        if best is None or res.cost < best.cost:
            best = res
    assert best is not None
    x = best.x
    names = ["fv", "fc", "fs", "vs", "f0", "delta" if hold else "eps"]
    std = _param_std(best, f_scale, s.loss, names)
    at_bound = [
        nm
        for nm, v, a, b in zip(names, x, lo, hi, strict=True)
        if np.isfinite(a)
        and abs(v - a) <= 1e-6 * max(1.0, abs(a))
        or np.isfinite(b)
        and abs(v - b) <= 1e-6 * max(1.0, abs(b))
    ]
    # no Gaussian uncertainty for a parameter at its bound (nor for vs without a Stribeck term)
    for nm in at_bound + (["vs"] if "fs" in at_bound else []):
        std[nm] = float("nan")
    e = best.fun
    jf = JointFriction(
        fv=float(x[0]),
        fc=float(x[1]),
        fs=float(x[2]),
        vs=float(x[3]),
        f0=float(x[4]),
        transition=s.transition,
        play=float(segs[0].play) if hold else 0.0,
    )
    w = float(math.exp(x[5]))
    if hold:
        jf.delta = w
        # the memoryless form for callers without history: eps fitted with the curve fixed
        jf.eps = _fit_eps(jf, qd_all, r_all, s, eps_max, f_scale)
    else:
        jf.eps = w
    rms = float(np.sqrt(np.mean(e**2)))
    rms_lin = float(np.sqrt(np.mean(e_lin**2)))
    jf.std = std
    jf.diagnostics = {
        "rms": rms,
        "rms_linear": rms_lin,
        "rms_robust": _robust_sigma(e),
        "n_samples": int(qd_all.size),
        "n_series": len(segs),
        "max_abs_qd": vmax,
        "loss": s.loss,
        "f_scale": float(f_scale),
        "cost": float(best.cost),
        "nfev": int(best.nfev),
        "success": bool(best.success),
        "message": str(best.message),
        "at_bound": at_bound,
        "std_inflation": _ar1_inflation(e),
        "linear": {"fv": float(lin[0]), "fc": float(lin[1]), "f0": float(lin[2])},
    }
    return JointFit(jf, rms, rms_lin, int(qd_all.size), bool(best.success), str(best.message))


def _fit_eps(jf: JointFriction, qd, r, s: FitSettings, eps_max: float, f_scale: float) -> float:
    def fun(le: np.ndarray) -> np.ndarray:
        return jf.curve(qd, np.tanh(qd / math.exp(le[0]))) - r

    lo, hi = math.log(s.eps_min), math.log(eps_max)
    x0 = min(max(math.log(0.02 * float(np.max(np.abs(qd)))), lo + 1e-6), hi - 1e-6)
    res = scipy.optimize.least_squares(
        fun, [x0], bounds=([lo], [hi]), loss=s.loss, f_scale=f_scale, max_nfev=100
    )
    return float(math.exp(res.x[0]))


def _param_std(res, f_scale: float, loss: str, names: list[str]) -> dict[str, float]:
    """Standard deviations from the Gauss-Newton covariance at the solution.

    ``res.jac`` is the loss-weighted Jacobian; the residual variance is the weighted
    cost per degree of freedom, inflated for the correlation of neighbouring samples
    (filtered signals: AR(1) effective sample count). The last parameter is fitted in
    log scale and converted (delta method).
    """
    J = res.jac
    m, p = J.shape
    dof = max(m - p, 1)
    s2 = 2.0 * res.cost / dof
    try:
        cov = np.linalg.pinv(J.T @ J) * s2
    except np.linalg.LinAlgError:  # pragma: no cover
        return {k: float("nan") for k in names}
    sd = np.sqrt(np.clip(np.diag(cov), 0, None)) * _ar1_inflation(res.fun)
    sd[-1] *= math.exp(res.x[-1])
    return {k: float(v) for k, v in zip(names, sd, strict=True)}


# ---------------------------------------------------------------- whole-robot fit
@dataclass
class FrictionFit:
    """Result of :func:`fit_friction`: the model block and a per-joint summary."""

    model: FrictionModel
    fits: dict[int, JointFit]
    used: dict[int, list[str]]
    skipped: dict[int, str]

    def table(self) -> list[dict[str, Any]]:
        rows = []
        for j, jf in enumerate(self.model.joints):
            row: dict[str, Any] = {"joint": j + 1, "fitted": jf.fitted}
            row.update({k: getattr(jf, k) for k in (*CURVE_PARAMS, "eps", "delta", "play")})
            if j in self.fits:
                row.update(self.fits[j].to_dict())
                row["logs"] = self.used[j]
            else:
                row["reason"] = self.skipped.get(j, "")
            rows.append(row)
        return rows


def _moving(qd: np.ndarray, s: FitSettings) -> bool:
    return bool(
        np.sum(qd > s.moving_speed) >= s.min_samples
        and np.sum(qd < -s.moving_speed) >= s.min_samples
    )


def fit_friction(
    robot,
    model,
    sigs: Sequence[Any],
    names: Sequence[str] | None = None,
    joints: Sequence[int] | None = None,
    settings: FitSettings | None = None,
) -> FrictionFit:
    """Fit the nonlinear friction of every joint from processed logs.

    ``sigs`` are :class:`~ursafe.processing.filtering.Signals` (single-joint runs
    ideally; any processed log works). Joint j is fitted on the logs in which it
    moves in both directions (:class:`FitSettings` ``moving_speed``,
    ``min_samples``), on the residual torque of :func:`residual_torque`.
    ``joints`` (0-based) restricts the fit; a requested joint that no log excites is an
    :class:`ExcitationError`. Joints not fitted keep the linear friction.
    """
    s = settings or FitSettings()
    s.check()
    if not sigs:
        raise InputError("no logs given for the friction fit")
    names = list(names) if names is not None else [f"log {k + 1}" for k in range(len(sigs))]
    n = model.n
    plays = s.play
    if plays is not None and not np.isscalar(plays):
        plays = [float(v) for v in plays]  # type: ignore[union-attr]
        if len(plays) != n:
            raise InputError(f"play: expected {n} values, got {len(plays)}")
    req = None if joints is None else sorted(set(int(j) for j in joints))
    if req is not None and any(not 0 <= j < n for j in req):
        raise InputError(f"joints must be in 1..{n}")
    resid = [residual_torque(robot, model, g) for g in sigs]
    pi = np.asarray(model.pi, dtype=float).reshape(n, PARAMS_PER_LINK)
    joint_models: list[JointFriction] = []
    fits: dict[int, JointFit] = {}
    used: dict[int, list[str]] = {}
    skipped: dict[int, str] = {}
    for j in range(n):
        lin = JointFriction(
            fv=float(pi[j, 11]),
            fc=float(pi[j, 12]),
            f0=float(pi[j, 13]),
            eps=float(model.friction_eps or 0.0),
            transition="smooth",
            fitted=False,
        )
        if req is not None and j not in req:
            skipped[j] = "not requested"
            joint_models.append(lin)
            continue
        idx = [k for k, g in enumerate(sigs) if _moving(np.asarray(g.qd)[:, j], s)]
        if not idx:
            best = max(np.max(np.abs(np.asarray(g.qd)[:, j])) for g in sigs)
            msg = (
                f"joint {j + 1}: no log moves it in both directions faster than"
                f" {s.moving_speed} rad/s for {s.min_samples} samples each (max |qd| ="
                f" {best:.3g} rad/s)"
            )
            if req is not None:
                raise ExcitationError(msg)
            skipped[j] = msg
            joint_models.append(lin)
            continue
        if plays is None:
            pl = [default_play(np.asarray(sigs[k].q)[:, j]) for k in idx]
        elif np.isscalar(plays):
            pl = [float(plays)] * len(idx)  # type: ignore[arg-type]
        else:
            pl = [plays[j]] * len(idx)  # type: ignore[index]
        # one play per joint: the largest of its logs' resolutions
        pl = [max(pl)] * len(idx)
        fit = fit_joint(
            [np.asarray(sigs[k].qd)[:, j] for k in idx],
            [resid[k][:, j] for k in idx],
            [np.asarray(sigs[k].t) for k in idx],
            s,
            pl,
            where=f"joint {j + 1}",
        )
        fits[j] = fit
        used[j] = [names[k] for k in idx]
        joint_models.append(fit.joint)
    if not fits:
        raise ExcitationError(
            "no joint moves enough in the given logs to fit its friction: "
            + "; ".join(skipped.values())
        )
    prov = {
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "logs": names,
        "settings": {
            k: (list(v) if isinstance(v, tuple) else v)
            for k, v in vars(s).items()
            if k != "play" or v is not None
        },
    }
    fm = FrictionModel(joint_models, "stribeck", s.transition, prov)
    return FrictionFit(fm, fits, used, skipped)


# ------------------------------------------------------------------- comparison
def stand_still(qd: np.ndarray, t: np.ndarray, speed: float, min_duration: float) -> np.ndarray:
    """Samples of stand-still phases: |qd| < ``speed`` for at least ``min_duration`` s (1-D)."""
    qd = np.asarray(qd, dtype=float)
    t = np.asarray(t, dtype=float)
    slow = np.abs(qd) < speed
    out = np.zeros_like(slow)
    k = 0
    n = slow.size
    while k < n:
        if not slow[k]:
            k += 1
            continue
        e = k
        while e + 1 < n and slow[e + 1]:
            e += 1
        if t[e] - t[k] >= min_duration:
            out[k : e + 1] = True
        k = e + 1
    return out


def compare_friction(
    robot,
    models: dict[str, Any],
    sig,
    rest_speed: float = 0.01,
    min_duration: float = 0.5,
) -> dict[str, Any]:
    """Per-joint RMS of the torque prediction of several models on one processed log.

    For each model (name -> IdentifiedModel): the RMS over all samples, over the
    samples where the joint is slow (|qd_j| < ``rest_speed``), over its stand-still
    phases (slow for at least ``min_duration`` s: where sign(qd) chatters), and while
    it moves. Fractions of the samples in each class are reported too.
    """
    from ursafe.estimation.estimate import measured_torque

    t = np.asarray(sig.t, dtype=float)
    qd = np.asarray(sig.qd, dtype=float)
    n = qd.shape[1]
    slow = np.abs(qd) < rest_speed
    still = np.column_stack([stand_still(qd[:, j], t, rest_speed, min_duration) for j in range(n)])

    def rms(e: np.ndarray, mask: np.ndarray) -> list[float]:
        return [
            float(np.sqrt(np.mean(e[mask[:, j], j] ** 2))) if mask[:, j].any() else float("nan")
            for j in range(n)
        ]

    out: dict[str, Any] = {
        "samples": int(t.size),
        "rest_speed": rest_speed,
        "min_duration": min_duration,
        "fraction_slow": slow.mean(axis=0).tolist(),
        "fraction_stand_still": still.mean(axis=0).tolist(),
        "models": {},
    }
    for name, m in models.items():
        tau = measured_torque(sig, m.drive_gains)
        e = tau - predict_torque(robot, m, t, sig.q, qd, sig.qdd)
        out["models"][name] = {
            "rms": np.sqrt(np.mean(e**2, axis=0)).tolist(),
            "rms_slow": rms(e, slow),
            "rms_stand_still": rms(e, still),
            "rms_moving": rms(e, ~slow),
        }
    return out
