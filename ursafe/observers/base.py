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

import copy
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from typing import Any, ClassVar, cast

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
    t : array_like, shape (N,), optional
        Time stamps [s]: needed by a friction model with memory (``friction_series``).

    Attributes (lazy)
    -----------------
    M : (N, n, n) inertia matrices; p : (N, n) momentum :math:`M\\dot q` (Eq. 22);
    u : (N, n) momentum input :math:`\\tau + C^T\\dot q - g - F` (Eq. 23, 26);
    v : (N, n) NDOB input :math:`C\\dot q + F + g - \\tau` (Eq. 18 without psi);
    gravity, friction : (N, n) :math:`g(q)` and :math:`F(\\dot q)`.

    Notes
    -----
    A model with the fused kernels (:class:`~ursafe.observers.RobotDynamics`) gives M
    and g in one pass (``observer_inertia``) and p and :math:`C^T\\dot q - g` in
    another (``observer_momentum``), each computed on the first access of one of its
    terms: an observer pays only for the terms it reads.

    The inputs are fixed at construction (read-only attributes), so a term, once
    computed, never goes stale: each is computed on first access and kept in one of
    two private caches, the terms of ``q``, ``qd`` only and those that hold the
    friction (which a friction model with memory computes along ``t``).
    :meth:`with_times` gives the same log with time stamps; it shares the first
    cache (and the second when the friction has no memory), and never changes
    ``self``. The arrays returned are shared: do not modify them.
    """

    def __init__(self, model: DynamicsModel, q: Any, qd: Any, tau: Any, t: Any = None) -> None:
        n = int(model.n)
        self._model = model
        self._q = as_batch(q, n, "q")
        self._qd = as_batch(qd, n, "qd")
        self._tau = as_batch(tau, n, "tau")
        N = self._q.shape[0]
        if self._qd.shape[0] != N or self._tau.shape[0] != N:
            raise InputError(
                f"q, qd, tau: sample counts differ ({N}, {self._qd.shape[0]}, {self._tau.shape[0]})"
            )
        self._n = n
        self._N = N
        self._t = None if t is None else check_times(t)
        if self._t is not None and self._t.shape[0] != N:
            raise InputError(f"t has {self._t.shape[0]} samples but q, qd, tau have {N}")
        #: terms of q, qd only: M, p, gravity and the fused kernel's output
        self._static: dict[str, Any] = {}
        #: the friction and the terms that hold it (u, v): along t for a model with memory
        self._timed: dict[str, Any] = {}

    # --- the inputs (read-only) ------------------------------------------------------
    @property
    def model(self) -> DynamicsModel:
        return self._model

    @property
    def q(self) -> np.ndarray:
        return self._q

    @property
    def qd(self) -> np.ndarray:
        return self._qd

    @property
    def tau(self) -> np.ndarray:
        return self._tau

    @property
    def t(self) -> np.ndarray | None:
        """Time stamps (N,), or None (:meth:`Observer.replay` supplies its own)."""
        return self._t

    @property
    def n(self) -> int:
        return self._n

    @property
    def N(self) -> int:
        return self._N

    def with_times(self, t: np.ndarray) -> LogTerms:
        """These terms with the time stamps ``t`` (checked, (N,)); ``self`` if it has some.

        The terms already computed are shared, except the friction and the terms that
        hold it when the model's friction has memory (``friction_series``): computed
        without ``t`` they would be the memoryless ones.
        """
        if self._N != t.shape[0]:
            raise InputError(f"t has {t.shape[0]} samples but the log has {self._N}")
        if self._t is not None:
            return self
        out = copy.copy(self)
        out._t = t
        if getattr(self._model, "friction_series", None) is not None:
            out._timed = {}
        return out

    # --- the terms (computed once) -----------------------------------------------------
    @staticmethod
    def _cached(cache: dict[str, Any], name: str, compute: Callable[[], Any]) -> Any:
        if name not in cache:
            cache[name] = compute()
        return cache[name]

    def _pass(self, name: str) -> dict[str, np.ndarray] | None:
        """The output of the model's fused kernel ``name`` (computed once), or None."""
        fn = getattr(self._model, name, None)
        if fn is None:
            return None

        def compute() -> dict[str, np.ndarray]:
            out = fn(self._q) if name == "observer_inertia" else fn(self._q, self._qd)
            shape = {"M": (self._N, self._n, self._n)}
            default = (self._N, self._n)
            return {
                k: np.asarray(v, dtype=float).reshape(shape.get(k, default)) for k, v in out.items()
            }

        return cast(dict[str, np.ndarray], self._cached(self._static, "_" + name, compute))

    @property
    def M(self) -> np.ndarray:
        fused = self._pass("observer_inertia")
        if fused is not None:
            return fused["M"]
        return self._cached(
            self._static,
            "M",
            lambda: np.asarray(self._model.mass_matrix(self._q), dtype=float).reshape(
                self._N, self._n, self._n
            ),
        )

    def _fused(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(p, C^T qd - g) from the model's fused kernel, when it has one."""

        def compute() -> tuple[np.ndarray, np.ndarray] | None:
            fn = getattr(self._model, "momentum_terms", None)
            if fn is None:
                return None
            p, n = fn(self._q, self._qd)
            return (
                np.asarray(p, dtype=float).reshape(self._N, self._n),
                np.asarray(n, dtype=float).reshape(self._N, self._n),
            )

        return self._cached(self._static, "_fused", compute)

    def _use_fused(self) -> bool:
        # with M already formed, p = M qd is cheaper than the fused kernel
        return "M" not in self._static and getattr(self._model, "momentum_terms", None) is not None

    @property
    def p(self) -> np.ndarray:
        fused = self._pass("observer_momentum")
        if fused is not None:
            return fused["p"]

        def compute() -> np.ndarray:
            if "M" in self._static:
                return np.einsum("nij,nj->ni", self.M, self._qd)
            if self._use_fused():  # the model has the fused kernel: _fused() is not None
                return cast(tuple[np.ndarray, np.ndarray], self._fused())[0]
            return momentum_batch(self._model, self._q, self._qd).reshape(self._N, self._n)

        return self._cached(self._static, "p", compute)

    @property
    def gravity(self) -> np.ndarray:
        fused = self._pass("observer_inertia")
        if fused is not None:
            return fused["g"]
        return self._cached(
            self._static,
            "gravity",
            lambda: np.asarray(self._model.gravity(self._q), dtype=float).reshape(self._N, self._n),
        )

    @property
    def friction(self) -> np.ndarray:
        def compute() -> np.ndarray:
            series = getattr(self._model, "friction_series", None)
            # a posture-dependent friction (RobotDynamics.friction_needs_q) takes q too
            kw = {"q": self._q} if getattr(self._model, "friction_needs_q", False) else {}
            if series is not None and self._t is not None:
                f = series(self._t, self._qd, **kw)
            else:
                f = self._model.friction(self._qd, **kw)
            return np.asarray(f, dtype=float).reshape(self._N, self._n)

        return self._cached(self._timed, "friction", compute)

    @property
    def u(self) -> np.ndarray:
        def compute() -> np.ndarray:
            kernel = self._pass("observer_momentum")
            if kernel is not None:
                return self._tau + kernel["ctg"] - self.friction
            if "_fused" in self._static or self._use_fused():
                fused = cast(tuple[np.ndarray, np.ndarray], self._fused())
                return self._tau + fused[1] - self.friction
            ct = np.asarray(self._model.coriolis_transpose(self._q, self._qd), dtype=float)
            return self._tau + ct.reshape(self._N, self._n) - self.gravity - self.friction

        return self._cached(self._timed, "u", compute)

    @property
    def v(self) -> np.ndarray:
        def compute() -> np.ndarray:
            c = np.asarray(self._model.coriolis(self._q, self._qd), dtype=float)
            return c.reshape(self._N, self._n) + self.friction + self.gravity - self._tau

        return self._cached(self._timed, "v", compute)


class Observer(ABC):
    """A disturbance observer: streaming :meth:`step`, :meth:`reset` and batch :meth:`replay`.

    Subclasses hold their state in attributes named after the paper's symbols
    (filterpy style) and wrap a pure step function of their module.

    Settings and fitting
    --------------------
    ``__init__`` only checks and stores the settings. What they imply and costs a
    computation (the NDOB's bounds and gain, Eq. 20-21) is computed by :meth:`fit`,
    which :func:`~ursafe.observers.make_observer` calls; an observer that needs it
    (:attr:`fit_required`) raises :class:`~ursafe.errors.InputError` from
    :meth:`step`, :meth:`replay` and :attr:`params` until it is fitted. The other
    observers are fitted at construction (:meth:`fit` does nothing).
    """

    #: Registry name (``make_observer(name, ...)``).
    name: ClassVar[str] = ""
    #: Paper equations implemented.
    equations: ClassVar[str] = ""
    #: The :class:`LogTerms` attributes the batch replay reads, in the order it reads them.
    terms_used: ClassVar[tuple[str, ...]] = ("p", "u")
    #: Whether :meth:`fit` must run before the observer is used.
    fit_required: ClassVar[bool] = False
    #: Whether the gain couples the joints' estimates (then :meth:`unfiltered` undoes its filter).
    coupled: ClassVar[bool] = False
    #: Constructor parameters that must be > 0 and >= 0 (each element of a per-joint list);
    #: the config check of ``[observers.NAME]`` reads them (:mod:`ursafe.configcheck`).
    positive: ClassVar[frozenset[str]] = frozenset()
    nonnegative: ClassVar[frozenset[str]] = frozenset()
    #: Constructor parameters that take one of named values.
    choices: ClassVar[dict[str, tuple[str, ...]]] = {}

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
        #: whether :meth:`fit` has computed what the settings imply
        self.fitted = not self.fit_required

    # --- API ---------------------------------------------------------------------
    def fit(self) -> Observer:
        """Compute what the settings imply (gains, bounds) from the model; returns ``self``.

        Deterministic (seeded): fitting again gives the same numbers. Does not
        change the streaming state.
        """
        self._fit()
        self.fitted = True
        return self

    def check_fitted(self) -> None:
        """Raise :class:`~ursafe.errors.InputError` unless :meth:`fit` has run."""
        if not self.fitted:
            raise InputError(
                f"{self.name}: the observer is not fitted; call fit() first "
                "(make_observer returns a fitted observer)"
            )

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
        self.check_fitted()
        q = np.asarray(q, dtype=float).reshape(self.n)
        qd = np.asarray(qd, dtype=float).reshape(self.n)
        tau = np.asarray(tau, dtype=float).reshape(self.n)
        if not self.initialized:
            if self._ftrack is not None:
                self._ftrack.reset()
                self._fric = self._ftrack.step(qd, 0.0, *self._fq(q))
            out = self._init(q, qd, tau)
            self.initialized = True
            return out.copy()
        dt = float(dt)
        if not dt > 0:
            raise InputError(f"{self.name}: dt must be > 0, got {dt}")
        if self._ftrack is not None:
            self._fric = self._ftrack.step(qd, dt, *self._fq(q))
        return self._step(q, qd, tau, dt).copy()

    def _fq(self, q: np.ndarray) -> tuple[np.ndarray, ...]:
        """``(q,)`` when the model's friction depends on the posture, else ``()``."""
        return (q,) if getattr(self.model, "friction_needs_q", False) else ()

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
        self.check_fitted()
        t = check_times(t)
        if terms is None:
            if q is None or qd is None or tau is None:
                raise InputError(f"{self.name}.replay: give q, qd, tau or terms")
            terms = LogTerms(self.model, q, qd, tau, t)
        return self._replay(t, terms.with_times(t))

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
        self.check_fitted()
        ts = [check_times(t) for t in ts]
        if not ts:
            return []
        return self._replay_many(ts, [tm.with_times(t) for t, tm in zip(ts, terms, strict=True)])

    def _replay_many(self, ts: list[np.ndarray], terms: list[LogTerms]) -> list[np.ndarray]:
        """Default: one log after the other (subclasses batch across logs)."""
        return [self._replay(t, tm) for t, tm in zip(ts, terms, strict=True)]

    def unfiltered(self, t: np.ndarray, tau_hat: np.ndarray, M: np.ndarray) -> np.ndarray | None:
        """The disturbance each step saw, this observer's filter undone, when its gain
        couples the joints (:attr:`coupled`); else None (the estimate is already per
        joint).

        Parameters
        ----------
        t : (N,) time [s]. tau_hat : (N, n) this observer's estimate along a log.
        M : (N, n, n) the model's inertia along the same log.
        """
        return None

    def __repr__(self) -> str:
        if not self.fitted:
            return f"{type(self).__name__}(not fitted)"
        ps = ", ".join(f"{k}={v}" for k, v in self.params.items())
        return f"{type(self).__name__}({ps})"

    # --- implementation -----------------------------------------------------------
    def _fit(self) -> None:  # noqa: B027 (a hook: most observers have nothing to fit)
        """Compute what the settings imply (subclasses with :attr:`fit_required`)."""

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
        fused = getattr(m, "ctg_1", None)  # C^T qd - g from one kernel (RobotDynamics)
        if fused is not None:
            return tau + np.asarray(fused(q, qd), dtype=float).reshape(self.n) - self._f1(qd, q)
        ct = np.asarray(m.coriolis_transpose_1(q, qd), dtype=float).reshape(self.n)
        g = np.asarray(m.gravity_1(q), dtype=float).reshape(self.n)
        return tau + ct - g - self._f1(qd, q)

    def _f1(self, qd: np.ndarray, q: np.ndarray | None = None) -> np.ndarray:
        """Friction of this sample (from this observer's tracker when the model has memory)."""
        if self._ftrack is not None and self._fric is not None:
            return self._fric
        kw = {"q": q} if getattr(self.model, "friction_needs_q", False) else {}
        return np.asarray(self.model.friction_1(qd, **kw), dtype=float).reshape(self.n)
