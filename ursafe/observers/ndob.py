"""Nonlinear disturbance observer, NDOB (Chen et al. 2000, Mohammadi et al. 2013;
paper §2.2.1, Eq. 14-21, §3.1.1).

With the auxiliary variable :math:`z = \\hat\\tau_d - \\psi(\\dot q)`,

.. math::
    \\dot z = -Lz + L\\left[\\hat C(q,\\dot q)\\dot q + \\hat F(\\dot q) + \\hat g(q)
              - \\tau - \\psi\\right]                                     \\qquad (18)

.. math:: \\psi = X^{-1}\\dot q = Y\\dot q, \\qquad L = Y\\hat M(q)^{-1}   \\qquad (19)

with the gain :math:`Y` of Eq. (21) or of the LMI of Eq. (20), which
:mod:`ursafe.observers.ndob_gain` computes (with the bounds :math:`\\xi \\ge
\\|\\dot M(q)\\|` and :math:`\\sigma_2 \\ge \\lambda_{max}(M(q))`). The error then obeys
:math:`\\dot{\\hat\\tau}_d = L(\\tau_d - \\hat\\tau_d)` (Eq. 14) with :math:`L = Y M^{-1}`.

Settings and fit
----------------
:class:`NonlinearDisturbanceObserver` stores its settings; :meth:`~ursafe.observers.
base.Observer.fit` (called by :func:`~ursafe.observers.make_observer`) computes the
bounds (:func:`~ursafe.observers.ndob_gain.ndob_bounds`) unless given and the gain:
analytic Eq. (21) (:func:`~ursafe.observers.ndob_gain.ndob_gain`, ``gain="analytic"``)
or the LMI of Eq. (20) solved with cvxpy + Clarabel
(:func:`~ursafe.observers.ndob_gain.ndob_lmi_gain`, ``gain="lmi"``;
docs/observer-tuning.md): ``beta`` may then be one rate per joint, ``Y`` is diagonal
(``structure="diagonal"``) or a full symmetric matrix, and :math:`L = Y\\hat M(q)^{-1}`,
:math:`\\psi = Y\\dot q`. The solved ``Y`` is part of
:attr:`NonlinearDisturbanceObserver.params`, so an observer rebuilt from its params
does not solve again. An observer not fitted refuses to :meth:`step` or
:meth:`replay` (:class:`~ursafe.errors.InputError`).

Discretisation
--------------
Eq. (18) is stiff for large :math:`L` (light wrist joints), so it is integrated by
implicit Euler, :math:`(I + \\Delta t L_k) z_k = z_{k-1} + \\Delta t L_k w_k` with
:math:`w = C\\dot q + F + g - \\tau - \\psi`; multiplied by :math:`M_k` this needs no
inverse of :math:`M`:

.. math:: (M_k + y\\Delta t\\, I) z_k = M_k z_{k-1} + y\\Delta t\\, w_k

(a symmetric positive definite solve; :math:`Y = yI`); for a matrix gain (LMI) the
same step is :math:`z_k = z_{k-1} + \\Delta t\\,Y(M_k + \\Delta t\\,Y)^{-1}(w_k - z_{k-1})`
(:math:`M_k + \\Delta t Y` is symmetric positive definite for a symmetric positive
definite :math:`Y`). Initialisation:
:math:`z(0) = -\\psi(\\dot q(0))`, so :math:`\\hat\\tau_d(0) = 0` (§3.1.1). In batch, all
:math:`A_k = (M_k + y\\Delta t I)^{-1}M_k = I - y\\Delta t(M_k + y\\Delta t I)^{-1}` and
:math:`b_k` are computed from one batched inverse, and the linear recurrence
:math:`z_k = A_k z_{k-1} + b_k` is solved by
:func:`~ursafe.observers._recurrence.linear_recurrence`.
"""

from __future__ import annotations

from typing import Any, cast

import numpy as np

from ursafe.errors import InputError
from ursafe.observers._recurrence import linear_recurrence, spd_solve
from ursafe.observers.base import LogTerms, Observer, scalar_param, vector_param
from ursafe.observers.dynamics import DynamicsModel
from ursafe.observers.ndob_gain import NdobLmi, ndob_bounds, ndob_gain, ndob_lmi_gain
from ursafe.observers.spd import spd_inverse
from ursafe.settings.choices import NDOB_GAINS

__all__ = [
    "NonlinearDisturbanceObserver",
    "ndob_refiltered",
    "ndob_unfiltered",
    "ndob_replay",
    "ndob_step",
]


def ndob_step(
    z: np.ndarray, M: np.ndarray, w: np.ndarray, y: float | np.ndarray, dt: float
) -> np.ndarray:
    """One implicit-Euler step of Eq. (18): solve :math:`(M + y\\Delta t I)z' = Mz + y\\Delta t w`.

    Parameters
    ----------
    z : (n,) auxiliary variable. M : (n, n) inertia now. w : (n,)
    :math:`C\\dot q + F + g - \\tau - \\psi` now. y : gain of :math:`Y = yI`, or the
    (n, n) symmetric positive definite matrix :math:`Y` (LMI gain). dt : step [s].

    Returns
    -------
    (n,) new ``z``.
    """
    if np.ndim(y) == 2:  # z' = z + dt Y (M + dt Y)^-1 (w - z)
        Yh = dt * np.asarray(y, dtype=float)
        return z + Yh @ spd_solve(M + Yh, w - z)
    h = y * dt
    A = M + h * np.eye(M.shape[0])
    return spd_solve(A, M @ z + h * w)


def ndob_coefficients(
    t: np.ndarray, M: np.ndarray, v: np.ndarray, qd: np.ndarray, y: float | np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The linear recurrence :math:`z_k = A_k z_{k-1} + b_k` of :func:`ndob_replay`.

    Returns
    -------
    a : (N, n, n), b : (N, n) (row 0 unused), z0 : (n,), psi : (N, n); the estimate
    is :math:`z + \\psi`.
    """
    N, n = v.shape
    eye = np.eye(n)
    a = np.empty((N, n, n))
    a[0] = eye
    b = np.zeros((N, n))
    if np.ndim(y) == 2:
        # matrix gain: A_k = I - hY(M_k + hY)^-1, b_k = hY(M_k + hY)^-1 (v_k - psi_k)
        Y = np.asarray(y, dtype=float)
        psi = qd @ Y.T
        if N > 1:
            h = np.diff(t)
            X = np.linalg.inv(M[1:] + h[:, None, None] * Y)  # (M_k + h_k Y)^-1
            HYX = h[:, None, None] * np.einsum("ij,kjl->kil", Y, X)  # h_k Y (M_k + h_k Y)^-1
            a[1:] = eye - HYX
            b[1:] = np.einsum("kij,kj->ki", HYX, v[1:] - psi[1:])
        return a, b, -psi[0], psi
    psi = y * qd
    if N > 1:
        h = y * np.diff(t)
        X = M[1:].copy()
        idx = np.arange(n)
        X[:, idx, idx] += h[:, None]
        X = spd_inverse(X)  # (M_k + h_k I)^-1, M_k + h_k I symmetric positive definite
        a[1:] = -h[:, None, None] * X  # A_k = (M_k + h I)^-1 M_k = I - h (M_k + h I)^-1
        a[1:, idx, idx] += 1.0
        b[1:] = h[:, None] * np.einsum("kij,kj->ki", X, v[1:] - psi[1:])
    return a, b, -psi[0], psi


def ndob_replay(
    t: np.ndarray, M: np.ndarray, v: np.ndarray, qd: np.ndarray, y: float | np.ndarray
) -> np.ndarray:
    """Batch NDOB over a log: estimates (N, n), row 0 = 0.

    ``v`` is :math:`C\\dot q + F + g - \\tau` (no psi), ``M`` the (N, n, n) inertia,
    ``y`` the scalar of :math:`Y = yI` or the (n, n) matrix :math:`Y`.
    """
    a, b, z0, psi = ndob_coefficients(t, M, v, qd, y)
    if v.shape[0] == 1:
        return np.zeros((1, v.shape[1]))
    return linear_recurrence(a, b, z0) + psi


def ndob_unfiltered(
    t: np.ndarray, tau_hat: np.ndarray, M: np.ndarray, Y: float | np.ndarray
) -> np.ndarray:
    """The disturbance each NDOB step saw: its estimate with Eq. (14) inverted.

    The NDOB's error obeys :math:`\\dot{\\hat\\tau}_d = Y M^{-1}(\\tau_d - \\hat\\tau_d)`
    (Eq. 14): a first-order filter whose gain :math:`L = Y M^{-1}` is not diagonal, so
    during the transient a disturbance on joint ``k`` also moves the estimates of the
    other joints. Inverting it along the log,

    .. math:: r_k = \\hat\\tau_{d,k} + M_k Y^{-1}
              (\\hat\\tau_{d,k} - \\hat\\tau_{d,k-1}) / \\Delta t_k

    is, for :math:`Y = yI`, exactly the input of the implicit-Euler step,
    :math:`C\\dot q + F + g - \\tau + M_k(\\dot q_k - \\dot q_{k-1})/\\Delta t_k`: the
    model residual of each sample, unfiltered and with no coupling (row 0: the estimate).

    Parameters
    ----------
    t : (N,) time [s]. tau_hat : (N, n) the NDOB's estimate. M : (N, n, n) the model's
    inertia along the log. Y : the gain, scalar ``y`` of :math:`Y = yI` or (n, n).

    Returns
    -------
    (N, n) :math:`r`.
    """
    x = np.asarray(tau_hat, dtype=float)
    N, n = x.shape
    Ym = float(Y) * np.eye(n) if np.ndim(Y) == 0 else np.asarray(Y, dtype=float)
    r = x.copy()
    if N > 1:
        h = np.diff(np.asarray(t, dtype=float))[:, None]
        dx = np.linalg.solve(Ym, (np.diff(x, axis=0) / h).T).T  # Y^-1 (x_k - x_{k-1}) / h
        r[1:] += np.einsum("kij,kj->ki", M[1:], dx)
    return r


def ndob_refiltered(
    t: np.ndarray, r: np.ndarray, M: np.ndarray, Y: float | np.ndarray, x0: np.ndarray
) -> np.ndarray:
    """The estimate an NDOB of gain ``Y`` makes of the disturbances ``r``: Eq. (14) in the
    implicit-Euler form of the replay, :math:`M_k Y^{-1}(\\hat\\tau_k - \\hat\\tau_{k-1})
    = \\Delta t_k (r_k - \\hat\\tau_k)`, i.e. :math:`\\hat\\tau_k = (I - H_k)
    \\hat\\tau_{k-1} + H_k r_k` with :math:`H_k = \\Delta t_k Y (M_k + \\Delta t_k Y)^{-1}`,
    from :math:`\\hat\\tau_0 = x_0` (for :math:`Y = yI`:
    :math:`(M_k + y\\Delta t_k)\\hat\\tau_k = M_k \\hat\\tau_{k-1} + y\\Delta t_k r_k`).

    With ``r`` from :func:`ndob_unfiltered` of an NDOB's estimate and that NDOB's own
    gain it gives the estimate back (to rounding); with another gain, the estimate that
    NDOB would have made on the same log.
    """
    x = np.asarray(r, dtype=float)
    N, n = x.shape
    Ym = float(Y) * np.eye(n) if np.ndim(Y) == 0 else np.asarray(Y, dtype=float)
    a = np.empty((N, n, n))
    a[0] = np.eye(n)
    b = np.zeros((N, n))
    if N > 1:
        h = np.diff(np.asarray(t, dtype=float))[:, None, None]
        HYX = (h * Ym) @ np.linalg.inv(M[1:] + h * Ym)  # h_k Y (M_k + h_k Y)^-1
        a[1:] = np.eye(n) - HYX  # = M_k (M_k + h_k Y)^-1
        b[1:] = np.einsum("kij,kj->ki", HYX, x[1:])
    return linear_recurrence(a, b, np.asarray(x0, dtype=float).copy())


def _gain_matrix(Y: Any, n: int) -> np.ndarray:
    """A given NDOB gain: (n,) diagonal or (n, n) symmetric positive definite."""
    try:
        a = np.asarray(Y, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"ndob.Y: expected {n} numbers or an {n}x{n} matrix, got {Y!r}") from None
    if a.shape == (n,):
        a = np.diag(a)
    if a.shape != (n, n):
        raise InputError(f"ndob.Y: expected {n} values or an {n}x{n} matrix, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputError("ndob.Y: non-finite value")
    if not np.allclose(a, a.T, rtol=1e-9, atol=1e-12 * max(1.0, float(np.max(np.abs(a))))):
        raise InputError("ndob.Y: the gain matrix must be symmetric")
    a = 0.5 * (a + a.T)
    if np.linalg.eigvalsh(a)[0] <= 0:
        raise InputError("ndob.Y: the gain matrix must be positive definite")
    return a


class NonlinearDisturbanceObserver(Observer):
    """NDOB, Eq. (17-21), analytic gain Eq. (21) or LMI gain Eq. (20), implicit Euler,
    :math:`z(0) = -\\psi`.

    Parameters
    ----------
    model : DynamicsModel
        The identified model.
    beta : float, or array_like (n,) with ``gain="lmi"``
        Minimum convergence rate :math:`\\beta` [1/s] (the paper uses 5 and 30); one
        rate per joint with the LMI gain.
    xi, sigma2 : float, optional
        Bounds of :math:`\\|\\dot M\\|` and :math:`\\lambda_{max}(M)`; computed by
        :func:`ndob_bounds` from ``q_min``, ``q_max``, ``qd_max`` when omitted.
    q_min, q_max, qd_max : array_like (n,), optional
        Joint and velocity limits for :func:`ndob_bounds` (``q_min``/``q_max`` default
        to :math:`\\pm\\pi`; ``qd_max`` is required unless ``xi`` is given).
    bound_samples, bound_seed : int
        Sampling of :func:`ndob_bounds` (and of the inertia matrices of the LMI).
    gain : {"analytic", "lmi"}
        ``"analytic"`` (default): :math:`Y = yI` of Eq. (21). ``"lmi"``: :math:`Y` from
        the LMI of Eq. (20) for the per-joint rates ``beta``
        (:func:`ursafe.observers.ndob_gain.ndob_lmi_gain`).
    structure : {"diagonal", "full"}
        LMI gain only: diagonal or full symmetric :math:`Y`.
    inertia : {"samples", "bound"}
        LMI gain only: the rate constraints use the sampled inertia matrices
        (``"samples"``) or the paper's bound :math:`\\sigma_2 I` (``"bound"``; with
        identical rates it gives Eq. 21 exactly).
    Y : array_like (n,) or (n, n), optional
        LMI gain only: the already solved gain (as in :attr:`params`); no LMI is solved.

    Attributes
    ----------
    beta, gain, structure, inertia : the settings (``beta`` checked).
    fitted : whether :meth:`fit` has run; the next attributes are None before.
    xi, sigma2 : the bounds used (given or computed). y : gain of :math:`Y = yI`
    (analytic), None for the LMI gain. Y : (n, n) gain matrix. lmi : the LMI solution
    (:class:`~ursafe.observers.ndob_gain.NdobLmi`) when the fit solved it, else None.
    z : auxiliary variable. psi : :math:`Y\\dot q` at the last sample.
    tau_d_hat : last estimate.
    """

    name = "ndob"
    positive = frozenset({"beta", "xi", "sigma2", "qd_max", "bound_samples"})
    nonnegative = frozenset({"bound_seed"})
    choices = {"gain": NDOB_GAINS}
    equations = "Eq. 14-21"
    terms_used = ("M", "v")
    fit_required = True
    coupled = True

    def __init__(
        self,
        model: DynamicsModel,
        beta: float = 30.0,
        xi: float | None = None,
        sigma2: float | None = None,
        q_min: Any = None,
        q_max: Any = None,
        qd_max: Any = None,
        bound_samples: int = 256,
        bound_seed: int = 0,
        gain: str = "analytic",
        structure: str = "diagonal",
        inertia: str = "samples",
        Y: Any = None,
    ) -> None:
        super().__init__(model)
        if gain not in NDOB_GAINS:
            raise InputError(f"ndob.gain: expected one of {', '.join(NDOB_GAINS)}, got {gain!r}")
        self.gain = gain
        if gain == "analytic":
            if np.ndim(beta) != 0:
                raise InputError(
                    "ndob.beta: the analytic gain (Eq. 21) takes one rate for all joints; "
                    "use gain=lmi for per-joint rates"
                )
            if Y is not None:
                raise InputError("ndob.Y: a gain matrix is only used with gain='lmi'")
            self.beta: float | np.ndarray = scalar_param(beta, "ndob.beta", positive=True)
        else:
            self.beta = vector_param(beta, self.n, "ndob.beta", positive=True)
        if qd_max is None and xi is None:
            raise InputError(
                "ndob: give xi (bound of |dM/dt|) or qd_max (velocity limits) to compute it"
            )
        # the settings; fit() computes the bounds and the gain from them
        self._xi = None if xi is None else scalar_param(xi, "ndob.xi", nonneg=True)
        self._sigma2 = (
            None if sigma2 is None else scalar_param(sigma2, "ndob.sigma2", positive=True)
        )
        self._box = (-np.pi if q_min is None else q_min, np.pi if q_max is None else q_max)
        self._qd_max = qd_max
        self._samples, self._seed = int(bound_samples), int(bound_seed)
        self.structure, self.inertia = structure, inertia
        self._Y = None if Y is None else _gain_matrix(Y, self.n)
        # fitted (None until fit())
        self.xi: float | None = None
        self.sigma2: float | None = None
        self.lmi: NdobLmi | None = (
            None  # the LMI solution (ursafe.observers.ndob_gain.NdobLmi) when solved
        )
        self.y: float | None = None
        self.Y: np.ndarray | None = None
        self._gain: float | np.ndarray | None = None  # scalar or matrix path
        self.z = np.zeros(self.n)
        self.psi = np.zeros(self.n)
        self.tau_d_hat = np.zeros(self.n)

    def _fit(self) -> None:
        """The bounds (unless given) and the gain: Eq. (21), the given ``Y`` or the LMI."""
        xi, sigma2 = self._xi, self._sigma2
        lo, hi = self._box
        if xi is None or sigma2 is None:
            xi_b, s2_b = ndob_bounds(
                self.model,
                lo,
                hi,
                0.0 if self._qd_max is None else self._qd_max,
                samples=self._samples,
                seed=self._seed,
            )
            xi = scalar_param(xi_b if xi is None else xi, "ndob.xi", nonneg=True)
            sigma2 = scalar_param(s2_b if sigma2 is None else sigma2, "ndob.sigma2", positive=True)
        self.xi, self.sigma2 = xi, sigma2
        self.lmi = None
        if self.gain == "analytic":
            self.y = ndob_gain(float(self.beta), self.xi, self.sigma2)  # one rate: a float
            self.Y = self.y * np.eye(self.n)
        elif self._Y is not None:
            self.y = None
            self.Y = self._Y
        else:
            self.lmi = ndob_lmi_gain(
                self.model,
                self.beta,
                xi=self.xi,
                sigma2=self.sigma2,
                q_min=lo,
                q_max=hi,
                structure=self.structure,
                inertia=self.inertia,
                samples=self._samples,
                seed=self._seed,
            )
            self.y = None
            self.Y = self.lmi.Y
        self._gain = self.y if self.y is not None else self.Y

    @property
    def params(self) -> dict[str, Any]:
        self.check_fitted()
        if self.gain == "analytic":
            return {"beta": self.beta, "xi": self.xi, "sigma2": self.sigma2}
        return {
            "gain": "lmi",
            "beta": np.asarray(self.beta).tolist(),
            "xi": self.xi,
            "sigma2": self.sigma2,
            "structure": self.structure,
            "inertia": self.inertia,
            "Y": np.asarray(self.Y).tolist(),
        }

    def _fitted_gain(self) -> float | np.ndarray:
        """The gain of Eq. (17): set by :meth:`fit`, which stepping and replay require."""
        return cast("float | np.ndarray", self._gain)

    def _psi(self, qd: np.ndarray) -> np.ndarray:
        return self.y * qd if self.y is not None else self.Y @ qd

    def _init(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        self.psi = self._psi(qd)
        self.z = -self.psi
        self.tau_d_hat = self.z + self.psi
        return self.tau_d_hat

    def _step(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, dt: float) -> np.ndarray:
        m = self.model
        M = np.asarray(m.mass_matrix_1(q), dtype=float)
        n = self.n
        v = (
            np.asarray(m.coriolis_1(q, qd), dtype=float).reshape(n)
            + self._f1(qd)
            + np.asarray(m.gravity_1(q), dtype=float).reshape(n)
            - tau
        )
        self.psi = self._psi(qd)
        self.z = ndob_step(self.z, M, v - self.psi, self._fitted_gain(), dt)
        self.tau_d_hat = self.z + self.psi
        return self.tau_d_hat

    def unfiltered(self, t: np.ndarray, tau_hat: np.ndarray, M: np.ndarray) -> np.ndarray | None:
        """:func:`ndob_unfiltered` with this observer's gain (isolation, force)."""
        self.check_fitted()
        return ndob_unfiltered(t, tau_hat, M, np.asarray(self.Y))

    def gain_for(self, beta: float) -> np.ndarray | None:
        """The gain matrix of the analytic Eq. (21) for another rate ``beta`` with this
        observer's bounds (None for an LMI gain, which has no such scaling)."""
        self.check_fitted()
        if self.gain != "analytic" or self.xi is None or self.sigma2 is None:
            return None
        return ndob_gain(float(beta), self.xi, self.sigma2) * np.eye(self.n)

    def _replay(self, t: np.ndarray, terms: LogTerms) -> np.ndarray:
        return ndob_replay(t, terms.M, terms.v, terms.qd, self._fitted_gain())

    def _replay_many(self, ts: list[np.ndarray], terms: list[LogTerms]) -> list[np.ndarray]:
        # log by log: the recurrence is dense (n x n per sample), its work is the chunks'
        # products, and one log's arrays stay small enough to be reused warm
        return [self._replay(t, tm) for t, tm in zip(ts, terms, strict=True)]
