"""The dynamic model as the disturbance observers see it (paper Eq. 13, 22-23, 36-37).

Every observer of :mod:`ursafe.observers` needs only a few terms of the rigid-body
model with friction

.. math:: \\hat M(q)\\ddot q + \\hat C(q, \\dot q)\\dot q + \\hat F(\\dot q) + \\hat g(q)
          = \\tau + \\tau_d                                     \\qquad (13)

namely :math:`M(q)`, :math:`C(q,\\dot q)\\dot q` (NDOB only), :math:`C^T(q,\\dot q)\\dot q`,
:math:`g(q)` and :math:`F(\\dot q)`. :class:`DynamicsModel` is that interface: batch
methods over ``N`` samples for the offline replay of a whole log and single-sample
``*_1`` methods for the streaming step. Three implementations:

* :class:`RobotDynamics` adapts the project's generated UR10e model
  (:mod:`ursafe.model`, ``robot.mass_matrix(q, pi)`` ...) with an identified
  parameter vector ``pi`` bound in;
* :class:`~ursafe.observers.inverse_dynamics.InverseDynamicsModel` builds every
  term from an inverse-dynamics function alone (e.g. a recursive Newton-Euler
  algorithm), with the paper's finite-difference form of :math:`C^T\\dot q` (Eq. 37);
* :class:`~ursafe.observers.closed_form.Pendulum1DoF` and
  :class:`~ursafe.observers.closed_form.TwoLinkPlanar` are closed-form models for
  tests and benchmarks.

The last two take the single-sample methods from their batch ones
(:class:`SingleFromBatch`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

from ursafe.errors import InputError

if TYPE_CHECKING:
    from ursafe.model.friction import FrictionModel
    from ursafe.model.robot import Robot

__all__ = [
    "DynamicsModel",
    "RobotDynamics",
    "SingleFromBatch",
    "as_batch",
    "momentum_batch",
]


@runtime_checkable
class DynamicsModel(Protocol):
    """Model terms of Eq. (13) for an ``n``-joint robot.

    Batch methods take ``q``, ``qd`` of shape ``(N, n)`` and return arrays with a
    leading sample axis; the ``*_1`` methods take one sample, shape ``(n,)``, and
    are the fast path of the streaming observers.

    Attributes
    ----------
    n : int
        Number of joints.

    Notes
    -----
    A model may also provide ``momentum(q, qd)`` / ``momentum_1(q, qd)``
    (:math:`p = M(q)\\dot q`, Eq. 22) when that is cheaper than forming ``M``;
    :func:`momentum_batch` uses it when present, and
    ``momentum_terms(q, qd)`` returning :math:`(p,\\; C^T\\dot q - g)` in one pass,
    which :class:`~ursafe.observers.base.LogTerms` prefers for the momentum-based
    observers' batch replay. ``observer_inertia(q)`` (a dict of ``M`` and ``g``) and
    ``observer_momentum(q, qd)`` (``p`` and ``ctg`` = :math:`C^T\\dot q - g`), one
    fused pass each, are preferred by :class:`~ursafe.observers.base.LogTerms` when
    present, and ``ctg_1(q, qd)`` by the streaming step.
    """

    n: int

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """:math:`M(q)`, shape (N, n, n)."""
        ...

    def coriolis(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """:math:`C(q, \\dot q)\\dot q`, shape (N, n) (used by the NDOB, Eq. 18)."""
        ...

    def coriolis_transpose(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """:math:`C^T(q, \\dot q)\\dot q`, shape (N, n) (Eq. 23)."""
        ...

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """:math:`g(q)`, shape (N, n)."""
        ...

    def friction(self, qd: np.ndarray) -> np.ndarray:
        """:math:`F(\\dot q)`, shape (N, n)."""
        ...

    def mass_matrix_1(self, q: np.ndarray) -> np.ndarray:
        """:math:`M(q)` of one sample, shape (n, n)."""
        ...

    def coriolis_1(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """:math:`C(q, \\dot q)\\dot q` of one sample, shape (n,)."""
        ...

    def coriolis_transpose_1(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """:math:`C^T(q, \\dot q)\\dot q` of one sample, shape (n,)."""
        ...

    def gravity_1(self, q: np.ndarray) -> np.ndarray:
        """:math:`g(q)` of one sample, shape (n,)."""
        ...

    def friction_1(self, qd: np.ndarray) -> np.ndarray:
        """:math:`F(\\dot q)` of one sample, shape (n,)."""
        ...


def as_batch(x: Any, n: int, name: str) -> np.ndarray:
    """``x`` as a finite float array of shape (N, n) (a single (n,) sample gets N = 1).

    Raises
    ------
    InputError
        Wrong shape or non-finite values (the message names ``name``).
    """
    a = np.asarray(x, dtype=float)
    if a.ndim == 1 and a.shape[0] == n:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != n:
        raise InputError(f"{name}: expected shape (N, {n}), got {np.shape(x)}")
    if not np.all(np.isfinite(a)):
        k, j = np.argwhere(~np.isfinite(a))[0]
        raise InputError(f"{name}: non-finite value at sample {k}, joint {j + 1}")
    return a


def momentum_batch(model: DynamicsModel, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """Generalised momentum :math:`p = M(q)\\dot q` (Eq. 22), shape (N, n)."""
    fn = getattr(model, "momentum", None)
    if fn is not None:
        return np.asarray(fn(q, qd), dtype=float)
    M = model.mass_matrix(q)
    return np.einsum("nij,nj->ni", M, qd)


# --------------------------------------------------------------------------------------
# adapter of the project's generated model
# --------------------------------------------------------------------------------------
class RobotDynamics:
    """The project's generated robot model with an identified parameter vector bound in.

    Parameters
    ----------
    robot : ursafe.model.Robot
        The robot (``robot.mass_matrix(q, pi)``, ``robot.coriolis_transpose(q, qd, pi)``,
        ... and their single-sample versions in ``robot.scalar``; see
        ``docs/dev/contract.md``).
    pi : array_like, shape (robot.n_params,)
        Standard parameter vector (inertial, rotor inertia and friction).
    friction_eps : float or None, optional
        None (or 0): :math:`\\mathrm{sign}(\\dot q)`. When > 0, the Coulomb term uses
        :math:`\\tanh(\\dot q/\\epsilon)` instead of
        :math:`\\mathrm{sign}(\\dot q)`: at standstill the filtered velocity is noise and
        a hard sign makes the estimate jump by :math:`\\pm f_c`.
    friction_model : ursafe.model.friction.FrictionModel, optional
        Nonlinear friction (Stribeck curve, friction direction held at rest; the
        ``friction_model`` block of ``model.json``) replacing the linear
        :math:`f_v\\dot q + f_c\\,\\mathrm{sign}(\\dot q) + f_0` of ``pi``. Its hold state
        depends on the motion history: observers use :meth:`friction_series` in batch
        and one :meth:`friction_tracker` each when streaming, so that both agree;
        :meth:`friction` / :meth:`friction_1` give its memoryless smooth form.
    """

    def __init__(
        self,
        robot: Robot,
        pi: Any,
        friction_eps: float | None = None,
        friction_model: FrictionModel | None = None,
    ) -> None:
        self.robot = robot
        self.n = int(robot.n)
        p = np.asarray(pi, dtype=float)
        n_params = int(getattr(robot, "n_params", p.size))
        if p.shape != (n_params,) or not np.all(np.isfinite(p)):
            raise InputError(
                f"parameter vector: expected {n_params} finite values, got shape {p.shape}"
            )
        self.pi = p
        self.friction_eps = None if friction_eps is None else float(friction_eps)
        # the scalar path is fastest with plain floats
        ptuple = getattr(robot, "params_tuple", None)
        self._pt = ptuple(p) if ptuple is not None else tuple(p.tolist())
        self._s = robot.scalar
        # the observer kernels' constants (robot.observer_constants), if it has them
        consts = getattr(robot, "observer_constants", None)
        self._K: tuple[float, ...] | None = consts(p) if consts is not None else None
        #: the last sample's scalar kernel results (M and g; p, C^T qd - g and F; C qd;
        #: the friction), so that every observer of this model calls each kernel once
        self._memo_in, self._memo_mom = _LastSample(), _LastSample()
        self._memo_cor, self._memo_fric = _LastSample(), _LastSample()
        #: fv, fc, f0 per joint (the linear friction of pi) as floats
        self._fric: tuple[list[float], list[float], list[float]] | None = None
        if self._K is not None and p.size == 14 * self.n:
            r = p.reshape(self.n, 14)
            self._fric = (r[:, 11].tolist(), r[:, 12].tolist(), r[:, 13].tolist())
        if friction_model is not None and int(friction_model.n) != self.n:
            raise InputError(
                f"friction model: {friction_model.n} joints, but the robot has {self.n}"
            )
        self.friction_model = friction_model
        #: the payload bound into ``pi`` (:meth:`with_payload`), None for the model's own
        self.payload: Any = None
        #: the model without the payload (:meth:`with_payload` replaces, never stacks)
        self._unloaded: RobotDynamics | None = None

    def with_payload(self, payload: Any) -> RobotDynamics:
        """The same model with ``payload`` (:class:`~ursafe.model.payload.Payload`) added
        to the last link's inertial parameters (paper Eq. 3 order).

        The payload is added to the identified parameters of the model *as identified*
        (without a payload): calling it again replaces the payload, it does not add a
        second one.
        """
        from ursafe.model.payload import with_payload

        base = self if self._unloaded is None else self._unloaded
        out = RobotDynamics(
            self.robot,
            with_payload(base.pi, self.robot, payload),
            friction_eps=self.friction_eps,
            friction_model=self.friction_model,
        )
        out.payload = payload
        out._unloaded = base
        return out

    # batch: the generated observer kernels (robot.observer_*, recursions over the
    # links, one fused pass each) when the robot has them
    def observer_terms(self, q: np.ndarray, qd: np.ndarray) -> dict[str, np.ndarray]:
        """``M``, ``p``, ``ct`` (:math:`C^T\\dot q`), ``g`` and, without a friction
        model, ``friction`` of N samples from one fused pass (``robot.observer_terms``)."""
        if self._K is None:
            return {
                "M": self.mass_matrix(q),
                "p": self.momentum(q, qd),
                "ct": self.coriolis_transpose(q, qd),
                "g": self.gravity(q),
            }
        t = self.robot.observer_terms(q, qd, friction_eps=self.friction_eps, constants=self._K)
        out = {"M": t.M, "p": t.p, "ct": t.ct, "g": t.g, "friction": t.friction}
        if self.friction_model is not None:
            del out["friction"]
        return out

    def observer_inertia(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """``M`` and ``g`` of N samples from one fused pass (``robot.observer_inertia``)."""
        if self._K is None:
            return {"M": self.mass_matrix(q), "g": self.gravity(q)}
        M, g = self.robot.observer_inertia(q, constants=self._K)
        return {"M": M, "g": g}

    def observer_momentum(self, q: np.ndarray, qd: np.ndarray) -> dict[str, np.ndarray]:
        """``p`` and ``ctg`` (:math:`C^T\\dot q - g`) of N samples from one fused pass
        (``robot.observer_momentum``): the momentum observers' terms."""
        p, ctg = self.momentum_terms(q, qd)
        return {"p": p, "ctg": ctg}

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        if self._K is None:
            return self.robot.mass_matrix(q, self.pi)
        return self.robot.observer_inertia(q, constants=self._K)[0]

    def momentum(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        if self._K is not None:
            return self.robot.observer_momentum(q, qd, constants=self._K)[0]
        fn = getattr(self.robot, "momentum", None)
        if fn is None:
            return np.einsum("nij,nj->ni", self.mass_matrix(q), qd)
        return fn(q, qd, self.pi)

    def momentum_terms(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:math:`p = M\\dot q` and :math:`C^T\\dot q - g` in one fused pass (Eq. 22-23)."""
        if self._K is not None:
            p, ctg, _ = self.robot.observer_momentum(q, qd, constants=self._K)
            return p, ctg
        fn = getattr(self.robot, "momentum_terms", None)
        if fn is None:
            return self.momentum(q, qd), self.coriolis_transpose(q, qd) - self.gravity(q)
        return fn(q, qd, self.pi)

    def coriolis(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        if self._K is not None:
            return self.robot.observer_coriolis(q, qd, constants=self._K)
        return self.robot.coriolis(q, qd, self.pi)

    def coriolis_transpose(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        if self._K is not None:
            return self.robot.observer_terms(q, qd, constants=self._K).ct
        return self.robot.coriolis_transpose(q, qd, self.pi)

    def gravity(self, q: np.ndarray) -> np.ndarray:
        if self._K is not None:
            return self.robot.observer_inertia(q, constants=self._K)[1]
        return self.robot.gravity(q, self.pi)

    @property
    def friction_needs_q(self) -> bool:
        """Whether the friction depends on the posture (a ``friction_model`` with a
        load-dependent Coulomb or a posture term): then the observers pass ``q`` to
        :meth:`friction`, :meth:`friction_series`, :meth:`friction_1` and the tracker."""
        fm = self.friction_model
        memo = self.__dict__.get("_needs_q")
        if memo is None or memo[0] is not fm:  # evaluated once per friction model
            memo = (fm, bool(fm is not None and getattr(fm, "needs_posture", False)))
            self.__dict__["_needs_q"] = memo
        return bool(memo[1])

    def _q_for_friction(self, q: Any) -> Any:
        if q is None:
            raise InputError(
                "friction: the model's friction depends on the posture; pass q (the "
                "observers do when friction_needs_q)"
            )
        return np.asarray(q, dtype=float)

    def friction(self, qd: np.ndarray, q: np.ndarray | None = None) -> np.ndarray:
        if self.friction_model is not None:
            if self.friction_needs_q:
                qa = self._q_for_friction(q)
                return self.friction_model.torque(qd, qa, self.gravity(np.atleast_2d(qa)))
            return self.friction_model.torque(qd)
        return self.robot.friction(qd, self.pi, friction_eps=self.friction_eps)

    def friction_series(
        self, t: np.ndarray, qd: np.ndarray, q: np.ndarray | None = None
    ) -> np.ndarray:
        """Friction along a log (the nonlinear model's hold state follows the motion)."""
        if self.friction_model is not None:
            if self.friction_needs_q:
                qa = self._q_for_friction(q)
                return self.friction_model.series(t, qd, qa, self.gravity(qa))
            return self.friction_model.series(t, qd)
        return self.friction(qd)

    def friction_tracker(self) -> Any:
        """A new streaming friction evaluator (``step(qd, dt)``; ``step(qd, dt, q)``
        when :attr:`friction_needs_q`), or None (memoryless)."""
        if self.friction_model is None:
            return None
        if self.friction_needs_q:
            return _PostureTracker(self.friction_model.tracker(), self)
        return self.friction_model.tracker()

    # single sample (plain-float lists are several times faster in generated code).
    # With the observer kernels each *_1 term comes from one scalar kernel call whose
    # result is kept for the sample (the last q, or q and qd): M and g from
    # observer_inertia_1, p and C^T qd - g from observer_momentum_1, so the calls of
    # a step (and of every observer sharing this model) compute each kernel once.
    def _inertia1(self, q: list[float]) -> list[float]:
        K = self._K
        assert K is not None
        return self._memo_in.get(q, lambda: self._s.observer_inertia(q, K))

    def _momentum1(self, q: list[float], qd: list[float]) -> list[float]:
        K = self._K
        assert K is not None
        return self._memo_mom.get(
            (q, qd), lambda: self._s.observer_momentum(q, qd, _sign1(qd, self.friction_eps), K)
        )

    def mass_matrix_1(self, q: np.ndarray) -> np.ndarray:
        if self._K is None:
            return self._s.mass_matrix(_floats(q), self._pt)
        n = self.n
        return np.array(self._inertia1(_floats(q))[: n * n]).reshape(n, n)

    def gravity_1(self, q: np.ndarray) -> np.ndarray:
        if self._K is None:
            return self._s.gravity(_floats(q), self._pt)
        n = self.n
        return np.array(self._inertia1(_floats(q))[n * n :])

    def momentum_1(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        if self._K is not None:
            return np.array(self._momentum1(_floats(q), _floats(qd))[: self.n])
        fn = getattr(self._s, "momentum", None)
        if fn is None:
            return self.mass_matrix_1(q) @ np.asarray(qd, dtype=float)
        return fn(_floats(q), _floats(qd), self._pt)

    def ctg_1(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """:math:`C^T\\dot q - g` of one sample (the momentum observers' input, Eq. 23)."""
        if self._K is not None:
            n = self.n
            return np.array(self._momentum1(_floats(q), _floats(qd))[n : 2 * n])
        return self.coriolis_transpose_1(q, qd) - self.gravity_1(q)

    def coriolis_1(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        if self._K is not None:
            ql, qdl, K = _floats(q), _floats(qd), self._K
            return np.array(
                self._memo_cor.get((ql, qdl), lambda: self._s.observer_coriolis(ql, qdl, K))
            )
        return self._s.coriolis(_floats(q), _floats(qd), self._pt)

    def coriolis_transpose_1(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        if self._K is not None:
            n = self.n
            sg = _sign1(_floats(qd), self.friction_eps)
            out = self._s.observer_terms(_floats(q), _floats(qd), sg, self._K)
            return np.array(out[n * n + n : n * n + 2 * n])
        return self._s.coriolis_transpose(_floats(q), _floats(qd), self._pt)

    def friction_1(self, qd: np.ndarray, q: np.ndarray | None = None) -> np.ndarray:
        if self.friction_model is not None:
            if self.friction_needs_q:
                qa = self._q_for_friction(q).reshape(self.n)
                return self.friction_model.torque(
                    np.asarray(qd, dtype=float), qa, self.gravity_1(qa)
                )
            return self.friction_model.torque(np.asarray(qd, dtype=float))
        if self._fric is not None:  # plain floats, in the order of robot.friction
            qdl, (fv, fc, f0) = _floats(qd), self._fric
            return np.array(
                self._memo_fric.get(
                    qdl,
                    lambda: [
                        a * x + b * s + c
                        for a, x, b, s, c in zip(
                            fv, qdl, fc, _sign1(qdl, self.friction_eps), f0, strict=True
                        )
                    ],
                )
            )
        return self._s.friction(
            np.asarray(qd, dtype=float), self._pt, friction_eps=self.friction_eps
        )


class _PostureTracker:
    """The streaming friction of a posture-dependent friction model: the model's
    :class:`~ursafe.model.friction.FrictionTracker` given the sample's gravity torque
    (``step(qd, dt, q)``; the gravity from the dynamics' own single-sample kernel)."""

    def __init__(self, inner: Any, dyn: RobotDynamics) -> None:
        self.inner = inner
        self.dyn = dyn

    def reset(self) -> None:
        self.inner.reset()

    def step(self, qd: Any, dt: float, q: Any = None) -> np.ndarray:
        qa = self.dyn._q_for_friction(q).reshape(self.dyn.n)
        out: np.ndarray = self.inner.step(qd, dt, qa, self.dyn.gravity_1(qa))
        return out


class _LastSample:
    """One kernel's result for the last sample's inputs (plain-float lists, compared by
    value): the observers of one model share a sample's kernel calls."""

    __slots__ = ("key", "value")

    def __init__(self) -> None:
        self.key: Any = None
        self.value: Any = None

    def get(self, key: Any, compute: Callable[[], list[float]]) -> list[float]:
        if self.key is None or self.key != key:
            self.value = compute()
            self.key = key
        out: list[float] = self.value
        return out


def _floats(x: Any) -> list[float]:
    return x.tolist() if isinstance(x, np.ndarray) else [float(v) for v in x]


def _sign1(qd: list[float], friction_eps: float | None) -> list[float]:
    """The Coulomb direction of one sample in plain floats (as :func:`smooth_sign`)."""
    if friction_eps is None or friction_eps <= 0:
        return [1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0) for x in qd]
    return [math.tanh(x / friction_eps) for x in qd]


# --------------------------------------------------------------------------------------
# the single-sample methods of a batch-only model
# --------------------------------------------------------------------------------------
class SingleFromBatch:
    """The ``*_1`` single-sample methods of :class:`DynamicsModel` from the batch ones."""

    def mass_matrix_1(self, q: np.ndarray) -> np.ndarray:
        return self.mass_matrix(q)[0]  # type: ignore[attr-defined]

    def coriolis_1(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return self.coriolis(q, qd)[0]  # type: ignore[attr-defined]

    def coriolis_transpose_1(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return self.coriolis_transpose(q, qd)[0]  # type: ignore[attr-defined]

    def gravity_1(self, q: np.ndarray) -> np.ndarray:
        return self.gravity(q)[0]  # type: ignore[attr-defined]

    def friction_1(self, qd: np.ndarray) -> np.ndarray:
        return self.friction(qd)[0]  # type: ignore[attr-defined]
