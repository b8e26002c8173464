"""Single-sample model terms on plain floats (``robot.scalar``, the streaming path) and
the Coulomb direction of paper Eq. (3) they and the batch terms share."""

from __future__ import annotations

from collections.abc import Sequence
from types import ModuleType
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    #: a parameter vector, or a tuple of floats (ScalarModel's fast path)
    _Params = np.ndarray | tuple[float, ...]


def smooth_sign(qd: np.ndarray, friction_eps: float | None) -> np.ndarray:
    """The Coulomb direction of Eq. (3): sign(qd), or tanh(qd / friction_eps).

    ``friction_eps`` None means sign(qd) (the library's convention; 0 is accepted
    and means the sign too), a value > 0 the width of the smooth transition [rad/s].
    """
    if friction_eps is None or friction_eps <= 0:
        return np.sign(qd)
    return np.tanh(qd / friction_eps)


class ScalarModel:
    """Single-sample model terms on plain floats (the streaming path).

    Each call costs tens of microseconds, far less than a batch call on one sample.
    ``pi`` may be an array or a tuple of floats; pass a tuple (``robot.params_tuple(pi)``)
    to skip the conversion on every call.
    """

    def __init__(self, gen: ModuleType, n: int) -> None:
        self._g = gen
        self.n = n
        idx = np.zeros((n, n), dtype=int)
        for k, (i, j) in enumerate(gen.MASS_LOWER):
            idx[i, j] = idx[j, i] = k
        self._mass_idx = idx

    @staticmethod
    def _p(pi: np.ndarray | tuple[float, ...]) -> tuple[float, ...] | list[float]:
        return pi if isinstance(pi, tuple) else np.asarray(pi, dtype=float).tolist()

    def mass_matrix(self, q: ArrayLike, pi: _Params) -> np.ndarray:
        """M(q), (n, n)."""
        return np.array(self._g.mass_matrix_1(q, self._p(pi)))[self._mass_idx]

    def momentum(self, q: ArrayLike, qd: ArrayLike, pi: _Params) -> np.ndarray:
        """p = M(q) qd, (n,)."""
        return np.array(self._g.momentum_1(q, qd, self._p(pi)))

    def coriolis_transpose(self, q: ArrayLike, qd: ArrayLike, pi: _Params) -> np.ndarray:
        """C(q, qd)^T qd, (n,)."""
        return np.array(self._g.coriolis_transpose_1(q, qd, self._p(pi)))

    def observer_terms(
        self, q: Sequence[float], qd: Sequence[float], sg: Sequence[float], K: tuple[float, ...]
    ) -> list[float]:
        """M (n * n, row-major), p, C^T qd, g and friction of one sample as one flat list
        (the ``observer_terms_1`` kernel; ``K`` from :meth:`Robot.observer_constants`,
        ``sg`` the Coulomb direction, :func:`smooth_sign`)."""
        out: list[float] = self._g.observer_terms_1(q, qd, sg, K)
        return out

    def observer_inertia(self, q: Sequence[float], K: tuple[float, ...]) -> list[float]:
        """M (n * n, row-major) and g of one sample as one flat list (``observer_inertia_1``)."""
        out: list[float] = self._g.observer_inertia_1(q, K)
        return out

    def observer_momentum(
        self, q: Sequence[float], qd: Sequence[float], sg: Sequence[float], K: tuple[float, ...]
    ) -> list[float]:
        """p, C^T qd - g and friction of one sample as one flat list (``observer_momentum_1``)."""
        out: list[float] = self._g.observer_momentum_1(q, qd, sg, K)
        return out

    def observer_coriolis(
        self, q: Sequence[float], qd: Sequence[float], K: tuple[float, ...]
    ) -> list[float]:
        """C(q, qd) qd of one sample from the ``observer_coriolis_1`` kernel, (n,) list."""
        out: list[float] = self._g.observer_coriolis_1(q, qd, K)
        return out

    def payload_terms(self, q: ArrayLike, qd: ArrayLike) -> np.ndarray:
        """The last link's unit payload terms (2, 4, n) (:meth:`RobotModel.payload_terms`)."""
        return np.array(self._g.payload_terms_1(q, qd, ())).reshape(2, 4, self.n)

    def coriolis(self, q: ArrayLike, qd: ArrayLike, pi: _Params) -> np.ndarray:
        """C(q, qd) qd, (n,)."""
        return np.array(self._g.coriolis_1(q, qd, self._p(pi)))

    def gravity(self, q: ArrayLike, pi: _Params) -> np.ndarray:
        """g(q), (n,)."""
        return np.array(self._g.gravity_1(q, self._p(pi)))

    def friction(self, qd: ArrayLike, pi: _Params, friction_eps: float | None = None) -> np.ndarray:
        """fv qd + fc sign(qd) + f0 (see :func:`smooth_sign` for ``friction_eps``), (n,)."""
        qd = np.asarray(qd, dtype=float)
        return np.array(self._g.friction_1(qd, smooth_sign(qd, friction_eps), self._p(pi)))
