"""The drift columns :math:`\\Phi(q, \\dot q)`: the model's friction and payload terms
whose change the drift estimate tracks, through the observer's own disturbance
response; for a whole log (:func:`drift_regressor`, :func:`filtered_columns`) and
one sample at a time (:class:`StreamingColumns`, the live detector)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from ursafe.observers.dynamics import DynamicsModel, RobotDynamics

__all__ = [
    "FRICTION_COLUMNS",
    "PAYLOAD_COLUMNS",
    "StreamingColumns",
    "disturbance_rate",
    "drift_regressor",
    "drift_regressor_names",
    "filtered_columns",
    "momentum_rate",
    "supports_drift",
]

#: Parameters per joint of the friction part (viscous, Coulomb).
FRICTION_COLUMNS = ("friction", "viscous")
#: The payload part: mass [kg] and first moments [kg m] of the last link.
PAYLOAD_COLUMNS = ("mass", "mcx", "mcy", "mcz")


def _friction_kw(model: DynamicsModel, q: Any) -> dict[str, Any]:
    """``{"q": q}`` for a posture-dependent friction (``friction_needs_q``), else ``{}``."""
    return {"q": q} if getattr(model, "friction_needs_q", False) else {}


def _friction_parts(
    model: RobotDynamics, qd: np.ndarray, q: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The model's viscous and Coulomb friction torques along ``qd`` (N, n) each
    (``qd`` may be one sample, (n,); ``q`` for a posture-dependent friction)."""
    fv, f0 = _friction_constants(model)
    viscous = qd * fv
    total = np.asarray(model.friction(qd, **_friction_kw(model, q)), dtype=float)
    coulomb = total - viscous - f0
    return viscous, coulomb


def _friction_constants(model: RobotDynamics) -> tuple[np.ndarray, np.ndarray]:
    """The model's viscous coefficients ``fv`` and offsets ``f0`` (n,) each (Eq. 3; zero
    for a parameter vector without friction)."""
    n = int(model.n)
    pi = np.asarray(model.pi, dtype=float)
    per = pi.size // n
    if per < 14:
        return np.zeros(n), np.zeros(n)
    return pi[per - 3 :: per][:n], pi[per - 1 :: per][:n]


def supports_drift(model: DynamicsModel) -> bool:
    """Whether ``model`` has the parameters the drift columns are made of (``pi`` with
    14 per joint: the inertial ten, rotor inertia and the Eq. 3 friction)."""
    pi = getattr(model, "pi", None)
    n = getattr(model, "n", None)
    return pi is not None and n is not None and np.size(pi) == 14 * int(n)


def drift_regressor_names(model: DynamicsModel, payload: bool = True) -> list[str]:
    """The names of :func:`drift_regressor`'s columns for ``model``."""
    n = int(model.n)
    cols = [f"{c}_{j + 1}" for j in range(n) for c in FRICTION_COLUMNS]
    robot = getattr(model, "robot", None)
    if payload and robot is not None and hasattr(robot, "gravity"):
        cols += list(PAYLOAD_COLUMNS)
    return cols


def _friction_columns(
    model: RobotDynamics, qd: np.ndarray, P: int, q: np.ndarray | None = None
) -> np.ndarray:
    """The drift columns (N, n, P) with the friction ones filled: joint j's friction
    scaled (column 2j) and its viscous share apart (2j + 1); the payload ones zero."""
    N, n = qd.shape
    viscous, coulomb = _friction_parts(model, qd, q)
    phi = np.zeros((N, n, P))
    idx = np.arange(n)
    phi[:, idx, 2 * idx] = viscous + coulomb
    phi[:, idx, 2 * idx + 1] = viscous
    return phi


def drift_regressor(
    model: RobotDynamics, q: np.ndarray, qd: np.ndarray, payload: bool = True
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
    phi = _friction_columns(model, qd, len(cols), q)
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
    observer: Any, model: DynamicsModel, rate_hz: float, q0: Any = None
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
    f = np.asarray(model.friction(qd[:1], **_friction_kw(model, q[:1])), dtype=float)[0]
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

    def __init__(self, model: RobotDynamics, payload: bool, rate: np.ndarray) -> None:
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
            f1 = self.model.friction_1(qd, **_friction_kw(self.model, q))
            coulomb = np.asarray(f1, dtype=float) - viscous - self._f0
            phi = np.zeros((n, len(self.names)))
            idx = self._idx
            phi[idx, 2 * idx] = viscous + coulomb
            phi[idx, 2 * idx + 1] = viscous
        else:
            phi = _friction_columns(self.model, qd[None], len(self.names), q[None])[0]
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
