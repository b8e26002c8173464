"""One joint's friction fitted to its residual torque (:func:`fit_joint`, used joint by
joint by :func:`ursafe.estimation.friction.fit_friction`): the settings, the samples of
one or several logs, the bounded nonlinear least squares from several starts and the
parameters' standard deviations."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.optimize

from ursafe.errors import ExcitationError, InputError
from ursafe.model.friction import (
    TRANSITIONS,
    JointFriction,
    displacement,
    hold_state,
    play_operator,
)

if TYPE_CHECKING:
    #: a 1-D array, or a list of them (one per log)
    _Series = np.ndarray | Sequence[np.ndarray]
    #: one value, or one per series (a list or tuple)
    _Play = float | list[float] | tuple[float, ...] | None

LOSSES = ("linear", "soft_l1", "huber", "cauchy", "arctan")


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


@dataclass
class _JointProblem:
    """One joint's fit: the stacked samples, the linear first fit and its residual,
    the loss scale, the bounds of ``fv, fc, fs, vs, f0, log w`` (w = eps, or delta of
    the hold transition) and the hold transition's played displacements."""

    s: FitSettings
    segs: list[Segment]
    qd: np.ndarray
    r: np.ndarray
    vmax: float
    lin: np.ndarray
    e_lin: np.ndarray
    f_scale: float
    eps_max: float
    hold: bool
    lo: np.ndarray
    hi: np.ndarray
    played: list[np.ndarray]

    @property
    def names(self) -> list[str]:
        """The fitted parameters' names."""
        return ["fv", "fc", "fs", "vs", "f0", "delta" if self.hold else "eps"]


def _joint_problem(segs: list[Segment], s: FitSettings) -> _JointProblem:
    """The samples, scale and bounds of one joint's fit on ``segs``."""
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
    return _JointProblem(
        s, segs, qd_all, r_all, vmax, lin, e_lin, f_scale, eps_max, hold, lo, hi, played
    )


def _residual_fn(p: _JointProblem) -> Callable[[np.ndarray], np.ndarray]:
    """The model's residual ``f(x) - r`` (the hold states of a width cached)."""
    s, qd_all, vmax, hold = p.s, p.qd, p.vmax, p.hold
    cache: dict[float, np.ndarray] = {}

    def coulomb(logw: float) -> np.ndarray:
        if not hold:
            return np.tanh(qd_all / math.exp(logw))
        c = cache.get(logw)
        if c is None:
            eps0 = max(s.eps_min, 1e-2 * vmax)
            c = np.concatenate(
                [
                    hold_state(pl, math.exp(logw), float(np.tanh(g.qd[0] / eps0)))
                    for pl, g in zip(p.played, p.segs, strict=True)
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
        return model_fn(x) - p.r

    return fun


def _best_start(p: _JointProblem) -> Any:
    """The bounded least-squares fit (``scipy.optimize.least_squares`` result) of the
    lowest cost over the starts ``s.starts`` (fractions of max |qd| for vs)."""
    s, lo, hi, lin, vmax = p.s, p.lo, p.hi, p.lin, p.vmax
    fun = _residual_fn(p)
    w_lo, w_hi = (s.delta_min, s.delta_max) if p.hold else (s.eps_min, p.eps_max)
    w0 = math.log(min(max(1e-3 if p.hold else 0.02 * vmax, w_lo * 1.01), w_hi / 1.01))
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
            f_scale=p.f_scale,
            x_scale="jac",
            max_nfev=s.max_nfev,
        )
        if best is None or res.cost < best.cost:
            best = res
    assert best is not None
    return best


def _at_bounds(p: _JointProblem, x: np.ndarray) -> list[str]:
    """The names of the parameters of ``x`` at one of their bounds."""
    return [
        nm
        for nm, v, a, b in zip(p.names, x, p.lo, p.hi, strict=True)
        if np.isfinite(a)
        and abs(v - a) <= 1e-6 * max(1.0, abs(a))
        or np.isfinite(b)
        and abs(v - b) <= 1e-6 * max(1.0, abs(b))
    ]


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
    p = _joint_problem(segs, s)
    hold, qd_all, r_all, f_scale, e_lin = p.hold, p.qd, p.r, p.f_scale, p.e_lin
    best = _best_start(p)
    x = best.x
    std = _param_std(best, f_scale, s.loss, p.names)
    at_bound = _at_bounds(p, x)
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
        jf.eps = _fit_eps(jf, qd_all, r_all, s, p.eps_max, f_scale)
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
        "max_abs_qd": p.vmax,
        "loss": s.loss,
        "f_scale": float(f_scale),
        "cost": float(best.cost),
        "nfev": int(best.nfev),
        "success": bool(best.success),
        "message": str(best.message),
        "at_bound": at_bound,
        "std_inflation": _ar1_inflation(e),
        "linear": {
            "fv": float(p.lin[0]),
            "fc": float(p.lin[1]),
            "f0": float(p.lin[2]),
        },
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
