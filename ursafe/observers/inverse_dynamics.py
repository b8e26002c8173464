"""A dynamic model from an inverse-dynamics function only (paper §3.1, Eq. 36-37):
:class:`InverseDynamicsModel`, one implementation of
:class:`~ursafe.observers.dynamics.DynamicsModel`."""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal

import numpy as np

from ursafe.errors import InputError
from ursafe.observers.dynamics import SingleFromBatch, as_batch

__all__ = ["InverseDynamicsModel"]


class InverseDynamicsModel(SingleFromBatch):
    """Every observer term from an inverse-dynamics function (e.g. an RNEA) only.

    With :math:`\\mathrm{rnea}_g(q, \\dot q, \\ddot q) = M\\ddot q + C\\dot q + g` and
    :math:`\\mathrm{rnea}_0` the same without gravity:

    * :math:`M(q)` column by column, :math:`M e_j = \\mathrm{rnea}_0(q, 0, e_j)`;
    * :math:`g(q) = \\mathrm{rnea}_g(q, 0, 0)`, :math:`C\\dot q = \\mathrm{rnea}_0(q, \\dot q, 0)`;
    * :math:`C^T\\dot q = \\dot M\\dot q - C\\dot q` with :math:`\\dot M = \\sum_i
      (\\partial M/\\partial q_i)\\dot q_i` (Eq. 36) by finite differences, the paper's
      Eq. (37):

      .. math:: C^T\\dot q \\approx \\sum_{i=1}^n \\frac{\\dot q_i}{\\delta}
                \\left(\\mathrm{rnea}_0(q + \\delta e_i, 0, \\dot q) - p_0\\right)
                - \\mathrm{rnea}_0(q, \\dot q, 0),
                \\qquad p_0 = \\mathrm{rnea}_0(q, 0, \\dot q).

      The paper writes the step as :math:`1/\\Delta q_i`; the factor :math:`\\dot q_i`
      of Eq. (36) is written out here. ``scheme="directional"`` uses the single
      directional difference :math:`\\dot M\\dot q \\approx (\\mathrm{rnea}_0(q + \\delta
      \\dot q, 0, \\dot q) - p_0)/\\delta` (one call instead of ``n``).

    Parameters
    ----------
    rnea : callable
        ``rnea(q, qd, qdd) -> tau`` of the rigid body **without friction**, gravity
        included. With ``vectorized=True`` it takes and returns (N, n) arrays,
        otherwise one (n,) sample at a time.
    n : int
        Number of joints.
    friction : callable, optional
        ``friction(qd) -> F`` (same vectorisation as ``rnea``); zero if omitted.
    rnea0 : callable, optional
        The same inverse dynamics without gravity; if omitted it is
        ``rnea(q, qd, qdd) - rnea(q, 0, 0)`` (one extra call).
    vectorized : bool
        Whether the callables accept batches.
    delta : float
        Finite-difference step [rad]; forward differences have an error
        :math:`O(\\delta)`, central :math:`O(\\delta^2)`.
    central : bool
        Central instead of forward differences (twice the calls).
    scheme : {"eq37", "directional"}
        Per-joint sum of Eq. (37), or one directional difference.
    """

    def __init__(
        self,
        rnea: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray],
        n: int,
        friction: Callable[[np.ndarray], np.ndarray] | None = None,
        rnea0: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray] | None = None,
        vectorized: bool = False,
        delta: float = 1e-6,
        central: bool = False,
        scheme: Literal["eq37", "directional"] = "eq37",
    ) -> None:
        if not callable(rnea):
            raise InputError("InverseDynamicsModel: rnea must be callable")
        if scheme not in ("eq37", "directional"):
            raise InputError(f"InverseDynamicsModel: unknown scheme {scheme!r}")
        if not delta > 0:
            raise InputError("InverseDynamicsModel: delta must be > 0")
        self.n = int(n)
        self._rnea = rnea
        self._rnea0 = rnea0
        self._fric = friction
        self.vectorized = bool(vectorized)
        self.delta = float(delta)
        self.central = bool(central)
        self.scheme = scheme

    # --- raw calls on (N, n) batches -----------------------------------------------
    def _call(self, fn: Callable[..., np.ndarray], *args: np.ndarray) -> np.ndarray:
        if self.vectorized:
            return np.asarray(fn(*args), dtype=float).reshape(args[0].shape)
        out = np.empty_like(args[0])
        for k in range(args[0].shape[0]):
            out[k] = fn(*(a[k] for a in args))
        return out

    def _id_g(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        return self._call(self._rnea, q, qd, qdd)

    def _id_0(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        if self._rnea0 is not None:
            return self._call(self._rnea0, q, qd, qdd)
        z = np.zeros_like(q)
        return self._id_g(q, qd, qdd) - self._id_g(q, z, z)

    def _mdot_qd(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        z = np.zeros_like(q)
        h = self.delta
        if self.scheme == "directional":
            step = h * qd
            if self.central:
                return (self._id_0(q + step, z, qd) - self._id_0(q - step, z, qd)) / (2 * h)
            return (self._id_0(q + step, z, qd) - self._id_0(q, z, qd)) / h
        acc = np.zeros_like(q)
        p0 = None if self.central else self._id_0(q, z, qd)
        for i in range(self.n):
            dq = np.zeros_like(q)
            dq[:, i] = h
            if self.central:
                d = (self._id_0(q + dq, z, qd) - self._id_0(q - dq, z, qd)) / (2 * h)
            else:
                d = (self._id_0(q + dq, z, qd) - p0) / h
            acc += qd[:, i : i + 1] * d
        return acc

    # --- batch API -------------------------------------------------------------------
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        q = as_batch(q, self.n, "q")
        z = np.zeros_like(q)
        M = np.empty((q.shape[0], self.n, self.n))
        for j in range(self.n):
            e = np.zeros_like(q)
            e[:, j] = 1.0
            M[:, :, j] = self._id_0(q, z, e)
        return 0.5 * (M + M.transpose(0, 2, 1))

    def coriolis(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        q, qd = as_batch(q, self.n, "q"), as_batch(qd, self.n, "qd")
        return self._id_0(q, qd, np.zeros_like(q))

    def coriolis_transpose(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        q, qd = as_batch(q, self.n, "q"), as_batch(qd, self.n, "qd")
        return self._mdot_qd(q, qd) - self._id_0(q, qd, np.zeros_like(q))

    def gravity(self, q: np.ndarray) -> np.ndarray:
        q = as_batch(q, self.n, "q")
        z = np.zeros_like(q)
        return self._id_g(q, z, z)

    def friction(self, qd: np.ndarray) -> np.ndarray:
        qd = as_batch(qd, self.n, "qd")
        if self._fric is None:
            return np.zeros_like(qd)
        return self._call(self._fric, qd)
