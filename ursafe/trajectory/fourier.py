"""The excitation-trajectory family of the paper's Eq. (4).

Per joint ``i`` (``τ = t - floor(t/T) T``, ``ω_f = 2π/T``)::

    q_i(t) = Σ_k [ a_ik/(ω_f k) sin(ω_f k τ) - b_ik/(ω_f k) cos(ω_f k τ) ]  +  Σ_m c_im τ^m

with ``k = 1..N`` and ``m = 0..5``. The Fourier coefficients ``a, b`` (6 × N) are
the free parameters; the quintic ``c`` is *solved*, not optimised, so that
``q(0) = q(T) = q0`` and ``qd = qdd = 0`` at both ends. With ``a, b`` in rad/s,
``qd_i = Σ_k a_ik cos(ω_f k τ) + b_ik sin(ω_f k τ) + p_i'(τ)``.

Everything is linear in the coefficients: ``d^m q_i/dt^m = δ_m0 q0_i + H_m(t) x_i``
with ``x_i = [a_i, b_i]`` (2N,) and the basis ``H_m`` of :func:`basis`. The
optimiser builds its linear constraints from that basis; :meth:`Trajectory.evaluate`
uses the very same basis, so what is checked is what is run.

The quintic is solved in normalised time ``s = τ/T`` (well conditioned for any
``T``); :attr:`Trajectory.c_pol` gives it in seconds, lowest power first (the
order of the paper's authors' ``c_pol``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from ursafe.errors import InputError

#: Number of joints of the arm.
N_JOINTS = 6
#: Highest time derivative that :func:`basis` supports analytically (the quintic
#: vanishes above order 5, the Fourier part never does).
MAX_ORDER = 8

# Solve d3, d4, d5 of P(s) = A + B s + C s^2/2 + d3 s^3 + d4 s^4 + d5 s^5 from
# P(1) = A, P'(1) = B, P''(1) = C:  M d = [-B - C/2, -C, 0].
_M_INV = np.linalg.inv(np.array([[1.0, 1.0, 1.0], [3.0, 4.0, 5.0], [6.0, 12.0, 20.0]]))


class Samples(NamedTuple):
    """A trajectory sampled on a time vector: ``t`` (n,), ``q``, ``qd``, ``qdd`` (n, 6)."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray


def _quintic_s(harmonics: int, period: float) -> np.ndarray:
    """Quintic coefficients in ``s = τ/T`` (6, 2N) cancelling each basis function's
    value, slope and curvature at both ends (``q0`` enters as the constant 1)."""
    n = harmonics
    wk = 2.0 * math.pi / period * np.arange(1, n + 1)
    # Fourier part of each unit coefficient at τ = 0: value F0, slope F1, curvature F2.
    f0 = np.concatenate([np.zeros(n), -1.0 / wk])
    f1 = np.concatenate([np.ones(n), np.zeros(n)])
    f2 = np.concatenate([np.zeros(n), wk])
    big_a = -f0
    big_b = -f1 * period
    big_c = -f2 * period**2
    d345 = _M_INV @ np.vstack([-big_b - big_c / 2.0, -big_c, np.zeros(2 * n)])
    return np.vstack([big_a, big_b, big_c / 2.0, d345])


def basis(
    t: np.ndarray, harmonics: int, period: float, order: int = 0, wrap: bool = True
) -> np.ndarray:
    """The ``order``-th time derivative of the trajectory basis at times ``t``.

    Returns ``H`` (n, 2N) with ``d^order q_i/dt^order (t) = δ_{order,0} q0_i + H @ [a_i, b_i]``.
    With ``wrap`` (default) ``t`` is reduced to ``τ = t - floor(t/T) T`` as in Eq. (4);
    ``wrap=False`` evaluates the formula on ``[0, T]`` literally (to test ``t = T``).
    """
    if not 0 <= order <= MAX_ORDER:
        raise ValueError(f"derivative order must be in 0..{MAX_ORDER}, got {order}")
    t = np.asarray(t, dtype=float).reshape(-1)
    tau = t - np.floor(t / period) * period if wrap else t
    n = harmonics
    wk = 2.0 * math.pi / period * np.arange(1, n + 1)
    arg = np.outer(tau, wk)
    s, c = np.sin(arg), np.cos(arg)
    # d^m/dt^m of sin(w t)/w and of -cos(w t)/w.
    sin_d = (s, c, -s, -c)[order % 4]
    cos_d = (c, -s, -c, s)[order % 4]
    scale = wk ** (order - 1)
    fourier = np.hstack([sin_d * scale, -cos_d * scale])
    # Quintic part: d^m/dτ^m Σ_j d_j (τ/T)^j = T^-m Σ_{j>=m} d_j j!/(j-m)! s^(j-m).
    d = _quintic_s(n, period)
    sn = tau / period
    poly = np.zeros((tau.size, 2 * n))
    for j in range(order, 6):
        fac = math.factorial(j) / math.factorial(j - order)
        poly += np.outer(fac * sn ** (j - order), d[j])
    return fourier + poly / period**order


def _as_coeffs(arr: Any, name: str, harmonics: int | None = None) -> np.ndarray:
    out = np.array(arr, dtype=float)
    if out.ndim == 1 and harmonics in (None, 1):
        out = out.reshape(N_JOINTS, -1) if out.size == N_JOINTS else out
    if out.ndim != 2 or out.shape[0] != N_JOINTS or out.shape[1] < 1:
        raise InputError(f"{name} must have shape (6, N), got {np.shape(arr)}")
    if harmonics is not None and out.shape[1] != harmonics:
        raise InputError(f"{name} has {out.shape[1]} harmonics, expected {harmonics}")
    if not np.all(np.isfinite(out)):
        raise InputError(f"{name} contains NaN or infinite values")
    return out


#: The longest period accepted [s]: an excitation trajectory runs seconds to minutes
#: (the paper: 30 s); a longer one is a corrupt file, not a design.
MAX_PERIOD = 3600.0


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A Fourier + quintic excitation trajectory (paper Eq. 4).

    ``a``, ``b``: (6, N) Fourier coefficients (rad/s); ``q0``: (6,) start/end pose;
    ``period``: T [s]. ``meta`` holds everything a trajectory file records besides
    the coefficients (limits, objective, cond, seed, provenance).
    """

    a: np.ndarray
    b: np.ndarray
    q0: np.ndarray
    period: float
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        a = _as_coeffs(self.a, "a")
        b = _as_coeffs(self.b, "b", a.shape[1])
        q0 = np.array(self.q0, dtype=float).reshape(-1)
        if q0.shape != (N_JOINTS,) or not np.all(np.isfinite(q0)):
            raise InputError(f"q0 must be 6 finite numbers, got {self.q0!r}")
        period = float(self.period)
        if not (math.isfinite(period) and period > 0):
            raise InputError(f"period must be a positive number of seconds, got {self.period!r}")
        if period > MAX_PERIOD:
            raise InputError(
                f"period {period:g} s is longer than {MAX_PERIOD:g} s: not an excitation "
                "trajectory (its samples would not fit in memory)"
            )
        for name, arr in (("a", a), ("b", b), ("q0", q0)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "period", period)

    # ------------------------------------------------------------------ basics
    @classmethod
    def from_vector(
        cls, x: np.ndarray, q0: np.ndarray, period: float, meta: dict[str, Any] | None = None
    ) -> Trajectory:
        """Build from the optimiser's vector ``x`` = rows ``[a_i, b_i]`` flattened (12 N,)."""
        x = np.asarray(x, dtype=float).reshape(N_JOINTS, -1)
        n = x.shape[1] // 2
        return cls(x[:, :n], x[:, n:], q0, period, dict(meta or {}))

    @property
    def vector(self) -> np.ndarray:
        """The optimiser's parameter vector: ``[a_i, b_i]`` per joint, flattened (12 N,)."""
        return np.hstack([self.a, self.b]).reshape(-1)

    @property
    def harmonics(self) -> int:
        """Number of harmonics N."""
        return int(self.a.shape[1])

    @property
    def wf(self) -> float:
        """Fundamental frequency ω_f = 2π/T [rad/s]."""
        return 2.0 * math.pi / self.period

    @property
    def c_pol(self) -> np.ndarray:
        """The quintic in seconds (6, 6): ``p_i(τ) = Σ_m c_pol[i, m] τ^m`` (lowest power first),
        including the constant ``q0``; ``q_i = Fourier_i + p_i``."""
        d = _quintic_s(self.harmonics, self.period)  # (6, 2N)
        c = (self.vector.reshape(N_JOINTS, -1) @ d.T) / self.period ** np.arange(6)
        c[:, 0] += self.q0
        return c

    def with_meta(self, **updates: Any) -> Trajectory:
        """A copy with ``meta`` updated."""
        meta = dict(self.meta)
        meta.update(updates)
        return Trajectory(self.a, self.b, self.q0, self.period, meta)

    # -------------------------------------------------------------- evaluation
    def derivative(self, t: Any, order: int, wrap: bool = True) -> np.ndarray:
        """``d^order q / dt^order`` at times ``t``: (n, 6) (``order`` 0..8)."""
        h = basis(np.asarray(t, dtype=float), self.harmonics, self.period, order, wrap)
        out = h @ np.hstack([self.a, self.b]).T
        if order == 0:
            out = out + self.q0
        return out

    def evaluate(self, t: Any, wrap: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(q, qd, qdd)`` at times ``t`` (scalar or (n,)), each (n, 6)."""
        t = np.asarray(t, dtype=float).reshape(-1)
        return tuple(self.derivative(t, m, wrap) for m in range(3))  # type: ignore[return-value]

    def slowed(self, factor: float) -> Trajectory:
        """The same path ``factor`` times slower: ``q_s(t) = q(t / factor)``.

        Eq. (4) with ``T_s = factor T`` (so ``w_f,s = w_f / factor``) and coefficients
        ``a / factor``, ``b / factor``: the position amplitudes ``a_l / (w_f l)`` are
        unchanged, velocities scale by ``1 / factor`` and accelerations by
        ``1 / factor^2``. It stays within any limits the original meets.
        """
        factor = float(factor)
        if not (math.isfinite(factor) and factor >= 1):
            raise InputError(f"slow-down factor must be a number >= 1, got {factor!r}")
        meta = {**self.meta, "slowed_by": factor}
        return Trajectory(self.a / factor, self.b / factor, self.q0, self.period * factor, meta)

    def sample(self, rate_hz: float, periods: int = 1) -> Samples:
        """Sample ``periods`` periods at ``rate_hz``, both ends included (t = 0 .. periods·T)."""
        if not (rate_hz > 0 and math.isfinite(rate_hz)):
            raise InputError(f"sample rate must be positive, got {rate_hz!r}")
        n = int(round(periods * self.period * rate_hz))
        t = np.arange(n + 1) / rate_hz
        q, qd, qdd = self.evaluate(t)
        return Samples(t, q, qd, qdd)

    def time_grid(self, dt: float) -> np.ndarray:
        """Grid on ``[0, T]`` with spacing at most ``dt``, both ends included."""
        return time_grid(self.period, dt)

    def __repr__(self) -> str:
        return f"Trajectory(N={self.harmonics}, T={self.period:g} s, q0={np.round(self.q0, 4)})"


def time_grid(period: float, dt: float) -> np.ndarray:
    """Uniform grid on ``[0, T]`` with spacing at most ``dt``, both ends included."""
    n = max(1, int(math.ceil(period / dt - 1e-9)))
    return np.linspace(0.0, period, n + 1)


def midpoint_grid(period: float, dt: float) -> np.ndarray:
    """Cell midpoints of a uniform partition of ``[0, T)`` with spacing at most ``dt``.

    Used for observation matrices: no duplicated end point (q(T) = q(0)) and no
    sample at the rest points ``t = 0, T`` where sign(qd) is undefined.
    """
    n = max(1, int(math.ceil(period / dt - 1e-9)))
    return (np.arange(n) + 0.5) * (period / n)
