"""Common machinery of the disturbance observers: base class, inputs, batch model terms.

Sign convention
---------------
Every observer estimates the lumped disturbance :math:`\\tau_d` of the paper's
Eq. (13),

.. math:: \\hat M(q)\\ddot q + \\hat C(q,\\dot q)\\dot q + \\hat F(\\dot q) + \\hat g(q)
          = \\tau + \\tau_d, \\qquad \\tau_d = \\tau_{ext} - \\tau_{um},

i.e. the torque that **acts on the joint in addition to the motor torque**
:math:`\\tau` (= drive gain x current): a person pushing a joint in its positive
direction gives a positive estimate. Without collision the estimate is the
(negated) unmodelled dynamics, which the detection thresholds bound.

Streaming and batch
-------------------
``step(q, qd, tau, dt)`` processes one sample; the first call after
construction or :meth:`Observer.reset` initialises the observer under the
paper's "no collision" assumption (§3.1) and ignores ``dt``; later calls use
``dt = t_k - t_{k-1} > 0``. ``replay(t, q, qd, tau)`` runs a whole log and returns
the same numbers as calling ``step`` with ``dt = diff(t)`` (to rounding, ~1e-12),
but computes all model terms in batch first and then runs a vectorised
recurrence (see :mod:`ursafe.observers._recurrence`).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from functools import cached_property
from typing import Any, ClassVar

import numpy as np

from ursafe.errors import InputError
from ursafe.observers.dynamics import DynamicsModel, as_batch, momentum_batch

__all__ = ["LogTerms", "Observer", "check_times", "vector_param"]


def vector_param(
    value: Any, n: int, name: str, *, positive: bool = False, nonneg: bool = False
) -> np.ndarray:
    """A per-joint parameter as an (n,) float array (a scalar is broadcast).

    Raises
    ------
    InputError
        Wrong length, non-finite, or violating ``positive`` / ``nonneg``.
    """
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(
            f"{name}: expected a number or a list of {n} numbers, got {value!r}"
        ) from None
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.shape != (n,):
        raise InputError(f"{name}: expected {n} values (one per joint), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputError(f"{name}: non-finite value")
    if positive and np.any(a <= 0):
        raise InputError(f"{name}: every value must be > 0, got {a.tolist()}")
    if nonneg and np.any(a < 0):
        raise InputError(f"{name}: every value must be >= 0, got {a.tolist()}")
    return a


def scalar_param(value: Any, name: str, *, positive: bool = False, nonneg: bool = False) -> float:
    """A scalar parameter as a float (checked like :func:`vector_param`)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected a number, got {value!r}") from None
    if not np.isfinite(v):
        raise InputError(f"{name}: non-finite value")
    if positive and v <= 0:
        raise InputError(f"{name}: must be > 0, got {v}")
    if nonneg and v < 0:
        raise InputError(f"{name}: must be >= 0, got {v}")
    return v


def check_times(t: Any) -> np.ndarray:
    """Time vector as a float (N,) array, finite and strictly increasing; returns ``t``."""
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.shape[0] < 1:
        raise InputError(f"t: expected shape (N,) with N >= 1, got {t.shape}")
    if not np.all(np.isfinite(t)):
        raise InputError("t: non-finite time stamp")
    if t.shape[0] > 1:
        dt = np.diff(t)
        if np.any(dt <= 0):
            k = int(np.argmax(dt <= 0)) + 1
            raise InputError(
                f"t: time must be strictly increasing (t[{k}] = {t[k]} after {t[k - 1]})"
            )
    return t


class LogTerms:
    """Model terms of a whole log, computed in batch once and shared by observers.

    Parameters
    ----------
    model : DynamicsModel
        The model.
    q, qd, tau : array_like, shape (N, n)
        Joint positions, velocities and measured joint torques
        (:math:`\\tau = \\mathrm{diag}(K)\\,i`).

    Attributes (lazy)
    -----------------
    M : (N, n, n) inertia matrices; p : (N, n) momentum :math:`M\\dot q` (Eq. 22);
    u : (N, n) momentum input :math:`\\tau + C^T\\dot q - g - F` (Eq. 23, 26);
    v : (N, n) NDOB input :math:`C\\dot q + F + g - \\tau` (Eq. 18 without psi).
    """

    def __init__(self, model: DynamicsModel, q: Any, qd: Any, tau: Any, t: Any = None) -> None:
        n = int(model.n)
        self.model = model
        self.q = as_batch(q, n, "q")
        self.qd = as_batch(qd, n, "qd")
        self.tau = as_batch(tau, n, "tau")
        N = self.q.shape[0]
        if self.qd.shape[0] != N or self.tau.shape[0] != N:
            raise InputError(
                f"q, qd, tau: sample counts differ ({N}, {self.qd.shape[0]}, {self.tau.shape[0]})"
            )
        self.n = n
        self.N = N
        #: time stamps (N,): needed by a friction model with memory (``friction_series``);
        #: :meth:`Observer.replay` fills it in when it is None
        self.t = None if t is None else check_times(t)
        if self.t is not None and self.t.shape[0] != N:
            raise InputError(f"t has {self.t.shape[0]} samples but q, qd, tau have {N}")

    @cached_property
    def M(self) -> np.ndarray:
        return np.asarray(self.model.mass_matrix(self.q), dtype=float).reshape(
            self.N, self.n, self.n
        )

    @cached_property
    def _fused(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(p, C^T qd - g) from the model's fused kernel, when it has one."""
        fn = getattr(self.model, "momentum_terms", None)
        if fn is None:
            return None
        p, n = fn(self.q, self.qd)
        return (
            np.asarray(p, dtype=float).reshape(self.N, self.n),
            np.asarray(n, dtype=float).reshape(self.N, self.n),
        )

    def _use_fused(self) -> bool:
        # with M already formed, p = M qd is cheaper than the fused kernel
        return "M" not in self.__dict__ and getattr(self.model, "momentum_terms", None) is not None

    @cached_property
    def p(self) -> np.ndarray:
        if "M" in self.__dict__:
            return np.einsum("nij,nj->ni", self.M, self.qd)
        if self._use_fused():
            return self._fused[0]
        return momentum_batch(self.model, self.q, self.qd).reshape(self.N, self.n)

    @cached_property
    def gravity(self) -> np.ndarray:
        return np.asarray(self.model.gravity(self.q), dtype=float).reshape(self.N, self.n)

    @cached_property
    def friction(self) -> np.ndarray:
        series = getattr(self.model, "friction_series", None)
        if series is not None and self.t is not None:
            f = series(self.t, self.qd)
        else:
            f = self.model.friction(self.qd)
        return np.asarray(f, dtype=float).reshape(self.N, self.n)

    @cached_property
    def u(self) -> np.ndarray:
        if "_fused" in self.__dict__ or self._use_fused():
            return self.tau + self._fused[1] - self.friction
        ct = np.asarray(self.model.coriolis_transpose(self.q, self.qd), dtype=float)
        return self.tau + ct.reshape(self.N, self.n) - self.gravity - self.friction

    @cached_property
    def v(self) -> np.ndarray:
        c = np.asarray(self.model.coriolis(self.q, self.qd), dtype=float)
        return c.reshape(self.N, self.n) + self.friction + self.gravity - self.tau


def _with_times(t: np.ndarray, terms: LogTerms) -> LogTerms:
    """``terms`` checked against ``t`` and given the time stamps if it had none."""
    if terms.N != t.shape[0]:
        raise InputError(f"t has {t.shape[0]} samples but the log has {terms.N}")
    if terms.t is None:
        # the friction (and what holds it) may depend on the time stamps: a value
        # cached before they were known would be the memoryless one
        terms.t = t
        for name in ("friction", "u", "v"):
            terms.__dict__.pop(name, None)
    return terms


class Observer(ABC):
    """A disturbance observer: streaming :meth:`step`, :meth:`reset` and batch :meth:`replay`.

    Subclasses hold their state in attributes named after the paper's symbols
    (filterpy style) and wrap a pure step function of their module.
    """

    #: Registry name (``make_observer(name, ...)``).
    name: ClassVar[str] = ""
    #: Paper equations implemented.
    equations: ClassVar[str] = ""
    #: The :class:`LogTerms` attributes the batch replay reads, in the order it reads them.
    terms_used: ClassVar[tuple[str, ...]] = ("p", "u")

    def __init__(self, model: DynamicsModel) -> None:
        if not isinstance(model, DynamicsModel):
            raise InputError(
                f"{type(self).__name__}: model must implement DynamicsModel "
                f"(got {type(model).__name__})"
            )
        self.model = model
        self.n = int(model.n)
        self.initialized = False
        make = getattr(model, "friction_tracker", None)
        self._ftrack = make() if make is not None else None
        self._fric: np.ndarray | None = None

    # --- API ---------------------------------------------------------------------
    @property
    @abstractmethod
    def params(self) -> dict[str, Any]:
        """Resolved tuning parameters (JSON-able): ``make_observer(name, model, **params)``
        rebuilds the same observer."""

    def reset(self) -> None:
        """Forget the state: the next :meth:`step` initialises again."""
        self.initialized = False
        if self._ftrack is not None:
            self._ftrack.reset()

    def step(self, q: Any, qd: Any, tau: Any, dt: float) -> np.ndarray:
        """Process one sample and return the disturbance estimate :math:`\\hat\\tau_d`, (n,).

        Parameters
        ----------
        q, qd, tau : array_like, shape (n,)
            Joint positions [rad], velocities [rad/s], measured torques [N m].
        dt : float
            Time since the previous sample [s]; ignored on the first call.
        """
        q = np.asarray(q, dtype=float).reshape(self.n)
        qd = np.asarray(qd, dtype=float).reshape(self.n)
        tau = np.asarray(tau, dtype=float).reshape(self.n)
        if not self.initialized:
            if self._ftrack is not None:
                self._ftrack.reset()
                self._fric = self._ftrack.step(qd, 0.0)
            out = self._init(q, qd, tau)
            self.initialized = True
            return out.copy()
        dt = float(dt)
        if not dt > 0:
            raise InputError(f"{self.name}: dt must be > 0, got {dt}")
        if self._ftrack is not None:
            self._fric = self._ftrack.step(qd, dt)
        return self._step(q, qd, tau, dt).copy()

    def replay(
        self,
        t: Any,
        q: Any = None,
        qd: Any = None,
        tau: Any = None,
        terms: LogTerms | None = None,
    ) -> np.ndarray:
        """Estimates for a whole log, shape (N, n); equal to streaming :meth:`step`.

        Parameters
        ----------
        t : array_like, shape (N,)
            Time stamps [s], strictly increasing (any origin).
        q, qd, tau : array_like, shape (N, n)
            Joint positions, velocities and measured torques; may be omitted when
            ``terms`` is given.
        terms : LogTerms, optional
            Precomputed model terms (shared between several observers).

        Notes
        -----
        The replay does not change the streaming state (it starts from the
        initialisation, as after :meth:`reset`).
        """
        t = check_times(t)
        if terms is None:
            if q is None or qd is None or tau is None:
                raise InputError(f"{self.name}.replay: give q, qd, tau or terms")
            terms = LogTerms(self.model, q, qd, tau, t)
        return self._replay(t, _with_times(t, terms))

    def replay_many(self, ts: Sequence[Any], terms: Sequence[LogTerms]) -> list[np.ndarray]:
        """:meth:`replay` of several logs at once: one (N_i, n) array per log.

        The observers vectorise across logs (a leading batch axis, logs x joints), so
        the Python-level cost per time step is paid once for all logs; every result
        equals :meth:`replay` of its log alone (to rounding, ~1e-12 relative).

        Parameters
        ----------
        ts : sequence of (N_i,) time stamps, strictly increasing.
        terms : sequence of :class:`LogTerms` of the same logs (this observer's model).
        """
        if len(ts) != len(terms):
            raise InputError(f"{self.name}.replay_many: {len(ts)} time vectors, {len(terms)} logs")
        ts = [check_times(t) for t in ts]
        if not ts:
            return []
        return self._replay_many(ts, [_with_times(t, tm) for t, tm in zip(ts, terms, strict=True)])

    def _replay_many(self, ts: list[np.ndarray], terms: list[LogTerms]) -> list[np.ndarray]:
        """Default: one log after the other (subclasses batch across logs)."""
        return [self._replay(t, tm) for t, tm in zip(ts, terms, strict=True)]

    def __repr__(self) -> str:
        ps = ", ".join(f"{k}={v}" for k, v in self.params.items())
        return f"{type(self).__name__}({ps})"

    # --- implementation -----------------------------------------------------------
    @abstractmethod
    def _init(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray: ...

    @abstractmethod
    def _step(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, dt: float) -> np.ndarray: ...

    @abstractmethod
    def _replay(self, t: np.ndarray, terms: LogTerms) -> np.ndarray: ...

    # helpers for subclasses: single-sample model terms
    def _p1(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        fn = getattr(self.model, "momentum_1", None)
        if fn is not None:
            return np.asarray(fn(q, qd), dtype=float).reshape(self.n)
        return np.asarray(self.model.mass_matrix_1(q), dtype=float) @ qd

    def _u1(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        m = self.model
        ct = np.asarray(m.coriolis_transpose_1(q, qd), dtype=float).reshape(self.n)
        g = np.asarray(m.gravity_1(q), dtype=float).reshape(self.n)
        return tau + ct - g - self._f1(qd)

    def _f1(self, qd: np.ndarray) -> np.ndarray:
        """Friction of this sample (from this observer's tracker when the model has memory)."""
        if self._ftrack is not None and self._fric is not None:
            return self._fric
        return np.asarray(self.model.friction_1(qd), dtype=float).reshape(self.n)
