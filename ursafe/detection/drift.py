"""Drift told apart from a collision: an online estimate of the slowly varying model error.

A robot in production is not the robot of its calibration: its joints warm up (a
harmonic drive's friction falls by some 10-25 %), a tool nobody declared hangs on
the flange, the task runs at another speed. Each leaves a model error in the
observers' disturbance estimate :math:`\\hat\\tau_d` that is *slow, persistent and
shaped like the model's own terms*, while a contact is a torque
:math:`J(q)^T F` that starts and ends. This module estimates the first kind and
removes it before the thresholds, so that a change of conditions does not become a
collision event, and reports it as its own kind of result (:class:`DriftReport`).

Model of the drift (per joint :math:`j`, parameters :math:`\\theta`):

.. math::

    \\hat\\tau_{d,j} \\approx \\underbrace{\\theta_{v,j}\\, f_{v,j}\\dot q_j
    + \\theta_{c,j}\\, f_{c,j}\\,\\sigma(\\dot q_j)}_{\\text{friction change}}
    \\; - \\; \\sum_k G_{jk}(q)\\, \\Delta\\pi_k

where :math:`f_v, f_c` are the model's viscous and Coulomb friction (Eq. 3), so
:math:`\\theta_{v}, \\theta_{c}` are *relative* friction changes (0.2 = the joint's
friction is 20 % *lower* than the model's: :math:`\\tau_d = F_{model} - F_{true}`),
and :math:`G(q)` are the gravity columns of the last link's mass and first moments
(an undeclared payload :math:`\\Delta\\pi = (m, m c_x, m c_y, m c_z)`). Every column
passes through the observer's own disturbance response (a first-order filter of
the rate measured on the observer itself, :func:`disturbance_rate`), so that the
subtracted drift has the lag of the estimate it corrects.

Estimator (causal, the same offline and live): exponentially forgetting weighted
least squares with a zero-mean Gaussian prior (``prior_friction`` relative,
``prior_mass`` kg), updated every ``update_period`` seconds from the samples whose
*adapted* estimate lies inside the detection bounds, more than ``hold`` seconds
away from any sample outside them (a contact's samples are never learnt), with a
rate limit after the warm-up: one update may change the subtracted torque by at
most ``max_rate`` x ``update_period`` times the bound's half-width per joint. What it
cannot absorb: a contact whose torque rises faster than ``max_rate`` half-widths per
second is detected before it is learnt; a contact that builds up more slowly than
that over several ``time_constant`` (about ``1 / max_rate`` s per half-width), or a
vertical force at the tool that stays for minutes, is indistinguishable from a
payload and may be absorbed (docs/observers.md, "Drift").
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from ursafe.errors import InputError

__all__ = [
    "supports_drift",
    "DriftReport",
    "DriftSettings",
    "DriftTracker",
    "adapt_estimate",
    "adapt_log",
    "calibrate_drift",
    "disturbance_rate",
    "drift_regressor",
    "filtered_columns",
]

#: Parameters per joint of the friction part (viscous, Coulomb).
_FRICTION_COLUMNS = ("friction", "viscous")
#: A change of the drift estimate is removed only beyond this many standard deviations.
SHRINK = 1.0
#: The payload part: mass [kg] and first moments [kg m] of the last link.
_PAYLOAD_COLUMNS = ("mass", "mcx", "mcy", "mcz")


@dataclass(frozen=True)
class DriftSettings:
    """Settings of the drift estimate (config ``[drift]``).

    Attributes
    ----------
    enabled : bool
        Estimate and remove the drift (default True).
    time_constant : float
        Forgetting time constant of the estimator [s] (the data of the last few
        ``time_constant`` seconds count), > 0.
    update_period : float
        The estimate is updated every this many seconds [s], > 0.
    settle : float
        Samples of the first ``settle`` seconds of a log (or after a reconnection) are
        not learnt: the observer's own transient [s].
    hold : float
        Samples within ``hold`` seconds of a sample outside the bounds are not learnt [s].
    gate : float
        After the warm-up, a sample is learnt while its adapted estimate stays within
        the bounds widened by ``gate`` half-widths on each side (0: the bounds
        themselves): a model error the warm-up did not resolve keeps being learnt, a
        contact (far outside) freezes the estimate.
    max_rate : float
        After the warm-up, one second of updates changes the subtracted torque by at
        most ``max_rate`` bound half-widths per joint [1/s].
    prior_friction : float
        Prior standard deviation of a relative friction change (0.3 = 30 %).
    prior_mass : float
        Prior standard deviation of an undeclared payload mass [kg]; its first
        moments get ``prior_mass x 0.2 m``.
    payload : bool
        Include the undeclared-payload columns (default True).
    report_friction : float
        A relative friction change is reported above this size (and 4 standard
        deviations).
    report_mass : float
        An undeclared payload is reported above this mass [kg] (and 4 standard
        deviations).
    """

    enabled: bool = True
    time_constant: float = 10.0
    update_period: float = 0.05
    settle: float = 0.1
    hold: float = 0.5
    max_rate: float = 0.5
    gate: float = 1.0
    prior_friction: float = 0.3
    prior_mass: float = 3.0
    payload: bool = True
    report_friction: float = 0.06
    report_mass: float = 0.5

    def __post_init__(self) -> None:
        positive = ("time_constant", "update_period", "max_rate", "prior_friction", "prior_mass")
        for name in positive:
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise InputError(f"[drift] {name} must be a number > 0, got {v!r}")
        for name in ("settle", "hold", "gate", "report_friction", "report_mass"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise InputError(f"[drift] {name} must be a number >= 0, got {v!r}")

    @classmethod
    def from_config(cls, section: Mapping[str, Any] | None) -> DriftSettings:
        """From the ``[drift]`` config section (missing keys: defaults)."""
        section = dict(section or {})
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(section) - known)
        if unknown:
            raise InputError(
                f"[drift]: unknown key(s) {', '.join(unknown)} (known: {', '.join(sorted(known))})"
            )
        return cls(**section)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class DriftReport:
    """The drift found on one log by one detector.

    Attributes
    ----------
    detector : str
    friction : list of dict
        Per joint: ``{"joint", "viscous", "coulomb", "viscous_std", "coulomb_std"}``,
        relative changes (0.2 = friction 20 % lower than the model's).
    payload : dict or None
        ``{"mass", "mass_std", "com"}`` of an undeclared payload (None without the
        payload columns).
    findings : list of dict
        What is reported: ``{"kind": "friction" | "payload", "joints", "size", "t",
        "cause", "action"}``; ``t`` is when it was first significant.
    max_correction : list of float
        Largest subtracted torque per joint [N m].
    frozen_time : float
        Time the estimate did not learn (contacts, their hold) [s].
    theta : list of float
        The final estimate of every drift column (calibration included).
    spread : list of float
        Largest distance of the estimate from its start (the calibration's drift)
        after the warm-up, per column.
    note : why the estimate was not adapted, if it was not.
    """

    detector: str
    friction: list[dict[str, float]] = field(default_factory=list)
    payload: dict[str, Any] | None = None
    findings: list[dict[str, Any]] = field(default_factory=list)
    max_correction: list[float] = field(default_factory=list)
    frozen_time: float = 0.0
    theta: list[float] = field(default_factory=list)
    spread: list[float] = field(default_factory=list)
    note: str = ""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def lines(self, where: str) -> list[str]:
        """One text line per finding."""
        out = []
        for f in self.findings:
            joints = ",".join(str(j) for j in f["joints"])
            out.append(
                f"{where}: drift ({self.detector}) from t = {f['t']:.3f} s, joint(s) {joints}: "
                f"{f['cause']} ({f['size']}); {f['action']}"
            )
        return out


def _friction_parts(model: Any, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The model's viscous and Coulomb friction torques along ``qd`` (N, n) each
    (``qd`` may be one sample, (n,))."""
    fv, f0 = _friction_constants(model)
    viscous = qd * fv
    total = np.asarray(model.friction(qd), dtype=float)
    coulomb = total - viscous - f0
    return viscous, coulomb


def _friction_constants(model: Any) -> tuple[np.ndarray, np.ndarray]:
    """The model's viscous coefficients ``fv`` and offsets ``f0`` (n,) each (Eq. 3; zero
    for a parameter vector without friction)."""
    n = int(model.n)
    pi = np.asarray(model.pi, dtype=float)
    per = pi.size // n
    if per < 14:
        return np.zeros(n), np.zeros(n)
    return pi[per - 3 :: per][:n], pi[per - 1 :: per][:n]


def supports_drift(model: Any) -> bool:
    """Whether ``model`` has the parameters the drift columns are made of (``pi`` with
    14 per joint: the inertial ten, rotor inertia and the Eq. 3 friction)."""
    pi = getattr(model, "pi", None)
    n = getattr(model, "n", None)
    return pi is not None and n is not None and np.size(pi) == 14 * int(n)


def drift_regressor_names(model: Any, payload: bool = True) -> list[str]:
    """The names of :func:`drift_regressor`'s columns for ``model``."""
    n = int(model.n)
    cols = [f"{c}_{j + 1}" for j in range(n) for c in _FRICTION_COLUMNS]
    robot = getattr(model, "robot", None)
    if payload and robot is not None and hasattr(robot, "gravity"):
        cols += list(_PAYLOAD_COLUMNS)
    return cols


def _friction_columns(model: Any, qd: np.ndarray, P: int) -> np.ndarray:
    """The drift columns (N, n, P) with the friction ones filled: joint j's friction
    scaled (column 2j) and its viscous share apart (2j + 1); the payload ones zero."""
    N, n = qd.shape
    viscous, coulomb = _friction_parts(model, qd)
    phi = np.zeros((N, n, P))
    idx = np.arange(n)
    phi[:, idx, 2 * idx] = viscous + coulomb
    phi[:, idx, 2 * idx + 1] = viscous
    return phi


def drift_regressor(
    model: Any, q: np.ndarray, qd: np.ndarray, payload: bool = True
) -> tuple[np.ndarray, np.ndarray | None, list[str]]:
    """The drift columns :math:`\\Phi(q, \\dot q)`, shape (N, n, P), and their names.

    ``P = 2 n`` friction columns (joint j's friction scaled, and its viscous share
    apart: both act on joint j only), plus 4 payload columns when ``payload`` and the
    model has a robot with a gravity term: the torque of the last link's mass and
    first moments in the momentum form the observers use (Eq. 22-25),
    :math:`-(\\dot p_k - C_k^T \\dot q + g_k)` with :math:`p_k = M_k(q)\\dot q` for a unit
    parameter ``k``. Returned apart: ``phi`` holds every column without its
    :math:`\\dot p_k` and ``momentum`` (N, n, 4) the :math:`-p_k` (None without payload
    columns), differentiated by :func:`momentum_rate` in :func:`filtered_columns`.
    """
    q = np.asarray(q, dtype=float)
    qd = np.asarray(qd, dtype=float)
    N, n = qd.shape
    cols = drift_regressor_names(model, payload)
    phi = _friction_columns(model, qd, len(cols))
    if len(cols) == 2 * n:
        return phi, None, cols
    terms = np.asarray(model.robot.payload_terms(q, qd), dtype=float)  # (N, 2, 4, n)
    phi[:, :, 2 * n :] = np.swapaxes(terms[:, 1], 1, 2)
    mom = -np.swapaxes(terms[:, 0], 1, 2)
    return phi, mom, cols


def momentum_rate(mom: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Causal derivative of the payload columns' momentum: the two-sample difference
    :math:`(p_k - p_{k-2}) / (t_k - t_{k-2})` (one sample late, half the noise of the
    one-sample difference: the velocity noise in these columns would otherwise bias the
    estimate, as noisy regressors do); the first sample 0, the second one-sample."""
    d = np.zeros_like(mom)
    if len(t) > 1:
        d[1] = (mom[1] - mom[0]) / (t[1] - t[0])
    if len(t) > 2:
        d[2:] = (mom[2:] - mom[:-2]) / (t[2:] - t[:-2])[:, None, None]
    return d


def filtered_columns(
    phi: np.ndarray, mom: np.ndarray | None, t: np.ndarray, rate: np.ndarray
) -> np.ndarray:
    """The drift columns through the observer's first-order disturbance response at
    ``rate`` (n,): :math:`LP(\\Phi)`, and for the payload columns also
    :math:`LP(\\dot p)` with :func:`momentum_rate`'s causal derivative."""
    out = _lowpass(phi, t, rate)
    if mom is not None:
        out[:, :, -4:] += _lowpass(momentum_rate(mom, t), t, rate)
    return out


def disturbance_rate(
    observer: Any, model: Any, rate_hz: float, q0: Any = None
) -> np.ndarray | None:
    """The rate [1/s] of each joint's first-order response of ``observer`` to a
    disturbance step, measured on the observer itself.

    A 2 s synthetic standstill at ``q0`` (default: the model's zero pose) with a
    1 N m step on every joint at 1 s (after the observer's own start-up) is replayed;
    the rate is :math:`-\\ln(1 - y(t)/y_\\infty)/t` at the sample where the response
    first passes 63 %. Observers without a disturbance lag (the response reaches 63 %
    within one sample) get the sample rate. None for an observer whose estimate
    does not hold a constant disturbance (a band-pass): it has no drift to remove.
    """
    n = int(model.n)
    dt = 1.0 / float(rate_hz)
    N = int(round(2.0 / dt)) + 1
    t = np.arange(N) * dt
    q = np.tile(np.zeros(n) if q0 is None else np.asarray(q0, dtype=float), (N, 1))
    qd = np.zeros((N, n))
    g = np.asarray(model.gravity(q[:1]), dtype=float)[0]
    f = np.asarray(model.friction(qd[:1]), dtype=float)[0]
    step = (t >= 1.0).astype(float)[:, None] * np.ones(n)
    tau = g + f + step
    from ursafe.observers import LogTerms

    y = np.asarray(observer.replay(t, terms=LogTerms(model, q, qd, tau, t)), dtype=float)
    k0 = int(np.searchsorted(t, 1.0))
    base = y[k0 - 1]
    resp = y[k0:] - base
    final = resp[-1]
    rates = np.full(n, 1.0 / dt)
    peak = np.max(np.abs(resp), axis=0)
    if np.all(np.abs(final) < 0.5 * np.maximum(peak, 1e-12)):
        return None  # a band-pass: a constant disturbance does not stay in its estimate
    for j in range(n):
        if not np.isfinite(final[j]) or abs(final[j]) < 1e-9:
            continue
        frac = resp[:, j] / final[j]
        hit = np.flatnonzero(frac >= 1 - math.exp(-1))
        if hit.size == 0:
            continue
        i = int(hit[0])
        tt = (i + 1) * dt
        fr = min(float(frac[i]), 1 - 1e-9)
        rates[j] = min(-math.log(1 - fr) / tt, 1.0 / dt)
    return rates


class StreamingColumns:
    """:func:`drift_regressor` and :func:`filtered_columns`, one sample at a time (the
    live detector): the same functions on one-sample batches and the same recurrences,
    so the columns equal the offline ones to rounding."""

    def __init__(self, model: Any, payload: bool, rate: np.ndarray) -> None:
        self.model, self.payload, self.rate = model, payload, np.asarray(rate, dtype=float)
        self.names = drift_regressor_names(model, payload)
        self._units = len(self.names) > 2 * int(model.n)
        if self._units:  # the scalar terms (the monitor's real time)
            self._scalar = model.robot.scalar
        # the friction columns' constants (as _friction_parts), once
        self._fv, self._f0 = _friction_constants(model)
        self._idx = np.arange(int(model.n))
        self._single = hasattr(model, "friction_1")
        self.reset()

    def raw(self, q: Any, qd: Any) -> tuple[np.ndarray, np.ndarray | None]:
        """:func:`drift_regressor` of one sample: (n, P) and the payload momentum."""
        q, qd = np.asarray(q, dtype=float), np.asarray(qd, dtype=float)
        n = int(self.model.n)
        if self._single:  # _friction_columns on one sample, without the batch overhead
            viscous = qd * self._fv
            coulomb = np.asarray(self.model.friction_1(qd), dtype=float) - viscous - self._f0
            phi = np.zeros((n, len(self.names)))
            idx = self._idx
            phi[idx, 2 * idx] = viscous + coulomb
            phi[idx, 2 * idx + 1] = viscous
        else:
            phi = _friction_columns(self.model, qd[None], len(self.names))[0]
        if not self._units:
            return phi, None
        terms = self._scalar.payload_terms(q.tolist(), qd.tolist())  # (2, 4, n)
        phi[:, 2 * n :] = terms[1].T
        return phi, -terms[0].T

    def reset(self) -> None:
        self.t: list[float] = []
        self.mom: list[np.ndarray] = []
        self.y: np.ndarray | None = None
        self.yd: np.ndarray | None = None
        self._t_last = 0.0
        self._a_dt = -1.0
        self._a = np.zeros((0, 1))

    def step(self, t: float, q: np.ndarray, qd: np.ndarray, raw: Any = None) -> np.ndarray:
        """The filtered columns (n, P) of one sample (``raw``: this sample's unfiltered
        columns already computed by :meth:`raw`, shared between detectors)."""
        x, m = self.raw(q, qd) if raw is None else raw
        mom = None if m is None else m[None]
        if mom is not None:
            self.t, self.mom = [*self.t[-2:], float(t)], [*self.mom[-2:], mom[0]]
            k = len(self.t)
            if k == 1:
                d = np.zeros_like(mom[0])
            elif k == 2:
                d = (self.mom[1] - self.mom[0]) / (self.t[1] - self.t[0])
            else:
                d = (self.mom[-1] - self.mom[-3]) / (self.t[-1] - self.t[-3])
        if self.y is None:
            self.y = x.copy()
            self.yd = None if mom is None else d.copy()
        else:
            dt = float(t) - self._t_last
            if dt != self._a_dt:  # the same factor while the period is (bit-identical)
                self._a_dt, self._a = dt, (1.0 - np.exp(-dt * self.rate))[:, None]
            a = self._a
            self.y += a * (x - self.y)
            if mom is not None:
                assert self.yd is not None
                self.yd += a * (d - self.yd)
        self._t_last = float(t)
        out = self.y.copy()
        if mom is not None:
            assert self.yd is not None
            out[:, -4:] += self.yd
        return out


def _lowpass(x: np.ndarray, t: np.ndarray, rate: np.ndarray) -> np.ndarray:
    """Causal first-order filter along axis 0 of ``x`` (N, n, P), per-joint ``rate``."""
    out = np.empty_like(x)
    out[0] = x[0]
    dt = np.diff(t)
    a = 1.0 - np.exp(-np.outer(dt, rate))  # (N-1, n)
    y = x[0].copy()
    for k in range(1, x.shape[0]):
        y += a[k - 1][:, None] * (x[k] - y)
        out[k] = y
    return out


def _priors(names: list[str], st: DriftSettings) -> np.ndarray:
    """Prior precision of every drift column."""
    prior = np.empty(len(names))
    for k, name in enumerate(names):
        if name.startswith("friction"):
            prior[k] = 1.0 / st.prior_friction**2
        elif name.startswith("viscous"):  # the viscous share apart: a smaller change
            prior[k] = 1.0 / (st.prior_friction / 3) ** 2
        elif name == "mass":
            prior[k] = 1.0 / st.prior_mass**2
        else:
            prior[k] = 1.0 / (0.2 * st.prior_mass) ** 2
    return prior


class DriftTracker:
    """The drift estimate of one detector, block by block (offline and live alike).

    Samples are grouped in blocks of ``update_period`` seconds from the first sample's
    time. Within a block the estimate is fixed: every sample's adapted estimate is
    :math:`\\hat\\tau_d - \\Phi \\theta_{applied}` (:meth:`correct`, usable sample by
    sample); at the end of the block the block's samples update the estimate
    (:meth:`learn`). :func:`adapt_estimate` (offline) and the live detector run the
    same two methods, so ``monitor`` removes what ``detect`` removes.

    Parameters
    ----------
    names : the P column names (:func:`drift_regressor_names`).
    half : (n,) half-widths of the detector's static bounds [N m]: the joints' weights.
    settings : :class:`DriftSettings`. warmup : the detection warm-up [s].
    theta0, spread0 : the calibration's drift and spread (:func:`adapt_estimate`).
    detector : its label.
    """

    def __init__(
        self,
        names: list[str],
        half: np.ndarray,
        settings: DriftSettings,
        warmup: float,
        theta0: Any = None,
        spread0: Any = None,
        detector: str = "detector",
    ) -> None:
        P = len(names)
        self.names, self.st, self.warmup, self.detector = list(names), settings, warmup, detector
        self.prior = _priors(self.names, settings)
        self.w = 1.0 / np.maximum(np.asarray(half, dtype=float), 1e-9) ** 2
        self.th0 = np.zeros(P) if theta0 is None else np.asarray(theta0, dtype=float)
        if self.th0.shape != (P,):
            raise InputError(f"drift: {self.th0.size} calibration values for {P} drift columns")
        self.sp0 = np.zeros(P) if spread0 is None else np.asarray(spread0, dtype=float)
        if self.sp0.shape != (P,):
            raise InputError(f"drift: {self.sp0.size} calibration spreads for {P} drift columns")
        self.reset()

    def reset(self) -> None:
        """Start again (a new log, a reconnection): the calibration's drift."""
        P = len(self.names)
        self.A, self.b = np.zeros((P, P)), np.zeros(P)
        self.theta = self.th0.copy()
        self.cov_diag = 1.0 / self.prior
        self.applied = self.th0.copy()
        self.candidate = self.th0.copy()
        self.err0 = self.err1 = 0.0
        self.t0: float | None = None
        self.block = 0
        self.last_out = -np.inf
        self.frozen = 0.0
        self.first: dict[str, float] = {}
        self.spread = np.zeros(P)
        self.max_correction: np.ndarray | None = None

    def block_of(self, t: float) -> int:
        """The block index of time ``t`` (the first call sets the start)."""
        if self.t0 is None:
            self.t0 = float(t)
        return int(math.floor((float(t) - self.t0) / self.st.update_period + 1e-9))

    def correct(self, phi: np.ndarray, r: np.ndarray) -> np.ndarray:
        """Adapted estimate(s) ``r - phi theta_applied``; ``phi`` (..., n, P)."""
        a = r - np.einsum("...np,p->...n", phi, self.applied)
        if a.ndim == 1 or a.shape[0] == 1:  # one sample (the monitor): no reductions
            m = np.abs(r - a).reshape(-1)
            mc = self.max_correction
            self.max_correction = m if mc is None else np.maximum(mc, m)
            return a
        d = np.abs(r - a)
        m = d.reshape(-1, d.shape[-1]).max(axis=0) if d.size else d
        mc = self.max_correction
        self.max_correction = m if mc is None else np.maximum(mc, m)
        return a

    def learn(
        self,
        t: np.ndarray,
        phi: np.ndarray,
        r: np.ndarray,
        a: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
    ) -> None:
        """Update from one block's samples: times (m,), columns (m, n, P), raw and
        adapted estimates (m, n), bounds (m, n)."""
        st = self.st
        assert self.t0 is not None
        t_warm = self.t0 + self.warmup
        if t[-1] >= t_warm:  # the estimate in use after the warm-up
            self.spread = np.maximum(self.spread, np.abs(self.theta - self.th0))
        half = np.maximum(0.5 * (upper - lower), 1e-9)
        wide = st.gate * half
        out = np.any((a < lower - wide) | (a > upper + wide), axis=1)
        if out.any():
            self.last_out = float(t[out][-1])
        finite = np.all(np.isfinite(r), axis=1) & np.all(np.isfinite(phi), axis=(1, 2))
        warm = t < t_warm  # the warm-up: every sample is learnt (none is evaluated)
        ok = finite & (t >= self.t0 + st.settle)
        ok &= warm | (~out & (t - self.last_out > st.hold))
        if not ok.all() and t[-1] >= t_warm:
            self.frozen += float(t[-1] - t[0]) * float(np.mean(~ok))
        lam = math.exp(-(float(t[-1] - t[0]) + 1e-12) / st.time_constant)
        self.A *= lam
        self.b *= lam
        # prequential check of the candidate in use: its prediction error on this block
        # (before learning it) against the calibration's drift alone
        if ok.any():
            e0 = r[ok] - np.einsum("knp,p->kn", phi[ok], self.th0)
            e1 = r[ok] - np.einsum("knp,p->kn", phi[ok], self.candidate)
            self.err0 = lam * self.err0 + float(np.sum(e0**2 * self.w))
            self.err1 = lam * self.err1 + float(np.sum(e1**2 * self.w))
        else:
            self.err0 *= lam
            self.err1 *= lam
        if ok.any() and (t[-1] < t_warm or t[-1] - self.last_out > st.hold):
            Pk = phi[ok]  # (m, n, P)
            Wk = Pk * self.w[None, :, None]
            self.A += np.einsum("knp,knq->pq", Wk, Pk)
            self.b += np.einsum("knp,kn->p", Wk, r[ok])
            prior = self.prior
            H = self.A + np.diag(prior)
            try:
                new = np.linalg.solve(H, self.b + prior * self.th0)
                cov = np.diag(np.linalg.inv(H))
            except np.linalg.LinAlgError:
                new, cov = self.theta, self.cov_diag
            if t[-1] >= t_warm:  # rate limit after the warm-up
                d = np.einsum("knp,p->kn", phi, new - self.theta)
                lim = st.max_rate * st.update_period * half
                ratio = float(np.max(np.abs(d) / lim)) if d.size else 0.0
                if ratio > 1.0:
                    new = self.theta + (new - self.theta) / ratio
            self.theta, self.cov_diag = new, cov
            _significance(
                self.theta - self.th0, cov, self.names, st, float(t[-1]), self.first, self.sp0
            )
        # what is removed next: the change from the calibration shrunk (soft threshold)
        # by SHRINK standard deviations or by how far the estimate wandered on the
        # calibration runs themselves, whichever is larger: a change the data do not
        # support, or that the calibration's own conditions produce, removes nothing
        d = self.theta - self.th0
        sd = np.sqrt(np.maximum(self.cov_diag, 0.0))
        shrink = np.maximum(SHRINK * sd, self.sp0)
        self.candidate = self.th0 + np.sign(d) * np.maximum(np.abs(d) - shrink, 0.0)
        # removed only while it predicts the estimate better than no change does
        # (one block ahead, forgetting as the estimate): a wandering estimate is not used
        self.applied = self.candidate if self.err1 < self.err0 else self.th0

    def report(self, n: int) -> DriftReport:
        """The :class:`DriftReport` so far."""
        rep = _report(
            self.detector, self.theta - self.th0, self.cov_diag, self.names, n, self.st, self.first
        )
        rep.theta = self.theta.tolist()
        rep.spread = self.spread.tolist()
        mc = self.max_correction
        rep.max_correction = [] if mc is None else mc.tolist()
        rep.frozen_time = self.frozen
        return rep


def adapt_estimate(
    t: np.ndarray,
    estimate: np.ndarray,
    phi: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    tracker: DriftTracker,
) -> tuple[np.ndarray, DriftReport]:
    """Remove the estimated drift from a detector's estimate (causal, block-wise:
    :class:`DriftTracker`).

    Parameters
    ----------
    t : (N,) time [s]; estimate : (N, n) the observer's :math:`\\hat\\tau_d`;
    phi : (N, n, P) the drift columns already passed through the observer's response
        (:func:`drift_regressor`, filtered); lower, upper : (N, n) the bounds;
    tracker : a fresh :class:`DriftTracker` of the detector.

    Returns
    -------
    adapted : (N, n) the estimate minus the drift, report : :class:`DriftReport`.
    """
    t = np.asarray(t, dtype=float)
    r = np.asarray(estimate, dtype=float)
    N, n = r.shape
    adapted = np.empty_like(r)
    if N == 0:
        return adapted, tracker.report(n)
    tracker.block_of(t[0])
    blocks = np.floor((t - t[0]) / tracker.st.update_period + 1e-9).astype(int)
    edges = np.flatnonzero(np.diff(blocks)) + 1
    for sl in (slice(a, b) for a, b in zip([0, *edges], [*edges, N], strict=True)):
        a = tracker.correct(phi[sl], r[sl])
        adapted[sl] = a
        tracker.learn(t[sl], phi[sl], r[sl], a, lower[sl], upper[sl])
    return adapted, tracker.report(n)


def _significance(
    theta: np.ndarray,
    var: np.ndarray,
    names: list[str],
    st: DriftSettings,
    t: float,
    first: dict[str, float],
    spread: np.ndarray,
) -> None:
    sd = np.sqrt(np.maximum(var, 0.0))
    for k, name in enumerate(names):
        size = st.report_mass if name == "mass" else st.report_friction
        if name in ("mcx", "mcy", "mcz"):
            continue
        sig = abs(theta[k]) > max(size + spread[k], 4 * sd[k])
        if sig and name not in first:
            first[name] = t
        elif not sig and name in first:
            del first[name]


def _report(
    detector: str,
    theta: np.ndarray,
    var: np.ndarray,
    names: list[str],
    n: int,
    st: DriftSettings,
    first: dict[str, float],
) -> DriftReport:
    sd = np.sqrt(np.maximum(var, 0.0))
    fr = []
    for j in range(n):
        fr.append(
            {
                "joint": j + 1,
                "viscous": float(theta[2 * j] + theta[2 * j + 1]),
                "coulomb": float(theta[2 * j]),
                "viscous_std": float(math.hypot(sd[2 * j], sd[2 * j + 1])),
                "coulomb_std": float(sd[2 * j]),
            }
        )
    rep = DriftReport(detector=detector, friction=fr)
    if "mass" in names:
        k = names.index("mass")
        m = float(theta[k])  # the columns are -G(q): theta = delta pi
        com = None
        if abs(m) > 1e-6:
            com = [float(theta[k + i]) / m for i in (1, 2, 3)]
        rep.payload = {"mass": m, "mass_std": float(sd[k]), "com": com}
    joints_f: dict[str, list[int]] = {"lower": [], "higher": []}
    t_f = []
    for j in range(n):
        for c in _FRICTION_COLUMNS:
            key = f"{c}_{j + 1}"
            if key in first:
                th = theta[names.index(key)]
                lst = joints_f["lower" if th > 0 else "higher"]
                if j + 1 not in lst:
                    lst.append(j + 1)
                t_f.append(first[key])
    for sense, joints in joints_f.items():
        if not joints:
            continue
        sizes = ", ".join(
            f"joint {j}: {100 * max(abs(theta[2 * (j - 1)]), abs(theta[2 * (j - 1) + 1])):.0f} %"
            for j in joints
        )
        cause = (
            "friction lower than the model's (warm joints?)"
            if sense == "lower"
            else "friction higher than the model's (cold joints, wear, lubrication?)"
        )
        rep.findings.append(
            {
                "kind": "friction",
                "joints": joints,
                "size": sizes,
                "t": min(
                    first[f"{c}_{j}"]
                    for j in joints
                    for c in _FRICTION_COLUMNS
                    if f"{c}_{j}" in first
                ),
                "cause": cause,
                "action": "re-identify the friction (ursafe identify) if it persists",
            }
        )
    if "mass" in first and rep.payload is not None:
        m = rep.payload["mass"]
        rep.findings.append(
            {
                "kind": "payload",
                "joints": list(range(2, n + 1)),
                "size": f"{m:+.2f} kg",
                "t": first["mass"],
                "cause": (
                    "a payload the log does not declare" if m > 0 else "less payload than declared"
                ),
                "action": "check the payload setting (ursafe payload LOG --model MODEL)",
            }
        )
    return rep


def median_rate(t: np.ndarray) -> float:
    """The log's sample rate [Hz] from its median step."""
    dt = float(np.median(np.diff(np.asarray(t, dtype=float)))) if len(t) > 1 else 0.002
    return 1.0 / dt if dt > 0 else 500.0


def adapt_log(
    t: np.ndarray,
    q: np.ndarray,
    qd: np.ndarray,
    estimate: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    model: Any,
    observer: Any,
    settings: DriftSettings,
    *,
    warmup: float,
    detector: str = "detector",
    cache: dict[str, Any] | None = None,
    theta0: Any = None,
    spread0: Any = None,
    half: Any = None,
    rate_hz: float | None = None,
) -> tuple[np.ndarray, DriftReport]:
    """:func:`adapt_estimate` of one detector on one log, from its samples.

    ``cache`` (a dict kept by the caller for one log) holds the drift columns between
    detectors of the same log. ``half``: (n,) half-widths of the detector's static
    bounds (default: the median half-width of ``lower``, ``upper``). ``rate_hz``: the
    sample rate of the observer's disturbance rate (:func:`disturbance_rate`; default
    the log's median rate; ``detect`` and the monitor give the calibration's).
    """
    cache = {} if cache is None else cache
    shape = np.shape(estimate)
    lower = np.broadcast_to(np.asarray(lower, dtype=float), shape)
    upper = np.broadcast_to(np.asarray(upper, dtype=float), shape)
    if "phi" not in cache:
        cache["phi"] = drift_regressor(model, q, qd, payload=settings.payload)
    phi, mom, names = cache["phi"]
    key = f"rate:{id(observer)}"
    if key not in cache:
        hz = median_rate(t) if rate_hz is None else float(rate_hz)
        cache[key] = disturbance_rate(observer, model, hz, q0=q[0])
    if cache[key] is None:  # a band-pass observer: nothing slow reaches its estimate
        return np.asarray(estimate, dtype=float), DriftReport(
            detector=detector, note="not adapted: the estimate holds no constant part"
        )
    phif = filtered_columns(phi, mom, np.asarray(t, dtype=float), cache[key])
    if half is None:
        half = np.median(0.5 * (upper - lower), axis=0)
    tracker = DriftTracker(names, half, settings, warmup, theta0, spread0, detector)
    return adapt_estimate(t, estimate, phif, lower, upper, tracker)


def calibrate_drift(
    logs: list[tuple[Any, np.ndarray]],
    lower: np.ndarray,
    upper: np.ndarray,
    model: Any,
    observer: Any,
    settings: DriftSettings,
    *,
    warmup: float,
) -> tuple[list[np.ndarray], list[float] | None, list[float] | None]:
    """The drift of the calibration runs themselves, for the thresholds.

    Each collision-free ``(log, estimate)`` is adapted from zero; the mean of their
    final estimates is the calibration's drift ``theta_cal`` (the structured error the
    model has on this robot as calibrated); each log is then adapted again starting
    from ``theta_cal``. Returns the adapted estimates (what the bounds are fitted on)
    ``theta_cal`` and how far the estimate wandered from it on these runs (the
    thresholds file's ``drift`` ``theta`` and ``spread``).
    """
    finals = []
    for log, est in logs:
        _, rep = adapt_log(
            log.t, log.q, log.qd, est, lower, upper, model, observer, settings, warmup=warmup
        )
        if rep.note:  # not adapted (a band-pass observer)
            return [est for _, est in logs], None, None
        finals.append(np.asarray(rep.theta))
    theta_cal = np.mean(finals, axis=0)
    out = []
    spread = np.zeros_like(theta_cal)
    for log, est in logs:
        a, rep = adapt_log(
            log.t, log.q, log.qd, est, lower, upper, model, observer, settings,
            warmup=warmup, theta0=theta_cal,
        )  # fmt: skip
        out.append(a)
        spread = np.maximum(spread, rep.spread)
    return out, theta_cal.tolist(), spread.tolist()
