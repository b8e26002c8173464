"""Fitting the nonlinear joint friction after the linear identification (paper §2.1 Remark).

The paper identifies the linear friction ``fv qd + fc sign(qd) + f0`` together with
the rigid-body parameters and notes that a nonlinear model (a Stribeck effect)
can replace it afterwards, joint by joint, by nonlinear least squares (Gaz et
al., 2018). This module does that step on the residual torque

    r = K * current - Y_rb(q, qd, qdd) pi_rb

(measured torque minus the identified rigid-body and rotor model, friction columns
zeroed), preferably on the single-joint runs (one joint swings, the others hold).
The model fitted (Stribeck curve, ``hold`` or ``smooth`` Coulomb transition) is
:class:`ursafe.model.friction.FrictionModel`; see there for the formula.

* ``"smooth"``: ``eps`` is fitted (bounded below by ``eps_min``).
* ``"hold"`` (default): ``delta`` (the presliding distance) is fitted, then the
  memoryless ``eps`` with the curve fixed. The default is no play (docs/friction.md:
  a play of the log's position resolution made every joint worse).

The Stribeck velocity is bounded by half the largest fitted speed, so the Stribeck
term dies out inside the measured range and the curve is extrapolated beyond it
with the slope ``fv`` (as the linear model does), not with a fitted curvature.
"""

from __future__ import annotations

import datetime
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.optimize

from ursafe.errors import ExcitationError, InputError
from ursafe.model.friction import (
    CURVE_PARAMS,
    TRANSITIONS,
    FrictionModel,
    JointFriction,
    displacement,
    hold_state,
    play_operator,
    rigid_body_params,
)
from ursafe.model.symbolic import PARAMS_PER_LINK

if TYPE_CHECKING:
    from ursafe.estimation.model_file import IdentifiedModel
    from ursafe.model.robot import Robot
    from ursafe.processing.filtering import Signals

    #: a 1-D array, or a list of them (one per log)
    _Series = np.ndarray | Sequence[np.ndarray]
    #: one value, or one per series (a list or tuple)
    _Play = float | list[float] | tuple[float, ...] | None

LOSSES = ("linear", "soft_l1", "huber", "cauchy", "arctan")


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


def residual_torque(robot: Robot, model: IdentifiedModel, sig: Signals) -> np.ndarray:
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


def _as_segments(
    qd: _Series,
    r: _Series,
    t: _Series | None,
    play: _Play,
    where: str,
) -> list[Segment]:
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
    qd: _Series,
    r: _Series,
    t: _Series | None = None,
    settings: FitSettings | None = None,
    play: _Play = None,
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


def _fit_eps(
    jf: JointFriction, qd: np.ndarray, r: np.ndarray, s: FitSettings, eps_max: float, f_scale: float
) -> float:
    def fun(le: np.ndarray) -> np.ndarray:
        return jf.curve(qd, np.tanh(qd / math.exp(le[0]))) - r

    lo, hi = math.log(s.eps_min), math.log(eps_max)
    x0 = min(max(math.log(0.02 * float(np.max(np.abs(qd)))), lo + 1e-6), hi - 1e-6)
    res = scipy.optimize.least_squares(
        fun, [x0], bounds=([lo], [hi]), loss=s.loss, f_scale=f_scale, max_nfev=100
    )
    return float(math.exp(res.x[0]))


def _param_std(res: Any, f_scale: float, loss: str, names: list[str]) -> dict[str, float]:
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
    robot: Robot,
    model: IdentifiedModel,
    sigs: Sequence[Signals],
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
            pl = [plays[j]] * len(idx)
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
