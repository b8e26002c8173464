"""The NDOB gain: analytic Eq. (21) and the LMI of Eq. (20) (paper §2.2.1, §3.3.1).

The observer itself (Eq. 17-19, its discretisation) is :mod:`ursafe.observers.ndob`;
this module computes its gain :math:`Y` (:math:`L = Y\\hat M(q)^{-1}`,
:math:`\\psi = Y\\dot q`) from the model. docs/observer-tuning.md has the derivations.

Analytic gain, Eq. (21)
-----------------------
For scaled-identity :math:`Y` and :math:`\\Gamma`, :func:`ndob_gain`:

.. math:: Y = \\tfrac12(\\xi + 2\\beta\\sigma_2) I                          \\qquad (21)

where :math:`\\beta` is the minimum convergence rate [1/s], :math:`\\xi \\ge
\\|\\dot M(q)\\|` and :math:`\\sigma_2 \\ge \\lambda_{max}(M(q))`.

How xi and sigma_2 are bounded
------------------------------
:func:`ndob_bounds` samples ``q`` uniformly in the joint limits (seeded): at every
sample :math:`\\sigma_2(q) = \\lambda_{max}(M(q))` and, by the triangle inequality
over :math:`\\dot M = \\sum_i (\\partial M/\\partial q_i)\\dot q_i`,
:math:`\\|\\dot M\\|_2 \\le \\sum_i \\|\\partial M/\\partial q_i\\|_2\\,\\dot q_{i,max}`
(central differences for the derivatives; a rigorous bound over the velocity box).
The maxima over the samples, times a safety factor (default 1.1, since a finite
sample under-estimates the supremum over ``q``), are ``sigma2`` and ``xi``.

NDOB gain by the LMI of Eq. (20) (§3.3.1)
-----------------------------------------
With :math:`L = YM^{-1}`, :math:`\\psi = Y\\dot q` (Eq. 19, :math:`Y = X^{-1}`) the error
:math:`e = \\tau_d - \\hat\\tau_d` obeys :math:`\\dot e = -YM^{-1}e`. For
:math:`V = e^TX^TMXe = \\varepsilon^TM\\varepsilon` (:math:`\\varepsilon = Xe`),

.. math:: \\dot V = -\\varepsilon^T(Y + Y^T - \\dot M)\\varepsilon
          \\le -\\varepsilon^T(Y + Y^T - \\xi I)\\varepsilon .

Eq. (20) is the Schur complement of :math:`Y + Y^T - \\xi I - Y^T\\Gamma Y \\succeq 0`,
which makes :math:`\\dot V \\le -e^T\\Gamma e`. :func:`ndob_lmi_gain` solves (cvxpy +
Clarabel), minimising :math:`\\mathrm{tr}\\,Y` (the smallest gains, i.e. the least noise
amplification, that meet the request), for symmetric :math:`Y` (diagonal or full):

* **per-joint rates** :math:`B = \\mathrm{diag}(\\beta_i)`: Eq. (20) with
  :math:`Y^T\\Gamma Y = 2 s B^{1/2}M(q_k)B^{1/2}`, i.e. the LMIs

  .. math:: Y + Y^T - \\xi I \\succeq 2 s B^{1/2} M(q_k) B^{1/2}, \\qquad
            Y + Y^T - \\xi I \\succeq 2 s \\beta_{min} M(q_k)

  at the sampled configurations :math:`q_k` (the samples of
  :func:`ndob_bounds`, safety factor ``s``). The second makes
  :math:`\\dot V \\le -2\\beta_{min}V`: every error decays at least at
  :math:`\\beta_{min}`. The first sets each joint's own rate: for decoupled inertia it
  reads :math:`y_i \\ge \\xi/2 + s\\beta_i m_{ii}`, i.e. joint ``i`` converges at
  :math:`y_i/m_{ii} \\ge \\beta_i`. With ``inertia="bound"`` :math:`M(q_k)` is replaced by
  the paper's bound :math:`\\sigma_2 I`; for identical rates the minimum is then exactly
  Eq. (21), :math:`Y = (\\xi/2 + \\beta\\sigma_2)I` (each diagonal entry of
  :math:`2Y - \\xi I \\succeq 2\\beta\\sigma_2 I` is at least :math:`2\\beta\\sigma_2`).
* **a given** :math:`\\Gamma` (the paper's literal form): Eq. (20) itself; feasible only
  if :math:`\\xi\\Gamma` is small enough (:math:`\\gamma\\xi \\le 1` for scalars).

The result reports a constant :math:`\\Gamma` with which Eq. (20) holds, the guaranteed
rate :math:`\\min_k\\lambda_{min}(Y - \\xi I/2, M(q_k))` (the decay of
:math:`\\sqrt V`), each joint's own rate :math:`(YM(q)^{-1})_{ii}` (range over the
samples) and the slowest frozen-inertia mode :math:`\\min\\mathrm{Re}\\,\\lambda(YM^{-1})`.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ursafe.errors import InputError, SolverError
from ursafe.observers.base import scalar_param, vector_param
from ursafe.observers.dynamics import DynamicsModel

if TYPE_CHECKING:
    import cvxpy as cp

__all__ = [
    "NdobLmi",
    "eq20_min_eigenvalue",
    "ndob_bounds",
    "ndob_gain",
    "ndob_lmi_from_defaults",
    "ndob_lmi_gain",
]


def ndob_gain(beta: float, xi: float, sigma2: float) -> float:
    """Scalar :math:`y` of :math:`Y = yI` from Eq. (21): :math:`0.5(\\xi + 2\\beta\\sigma_2)`."""
    return 0.5 * (xi + 2.0 * beta * sigma2)


def ndob_bounds(
    model: DynamicsModel,
    q_min: Any,
    q_max: Any,
    qd_max: Any,
    samples: int = 256,
    seed: int = 0,
    safety: float = 1.1,
    delta: float = 1e-5,
) -> tuple[float, float]:
    """Bounds ``(xi, sigma2)`` of :math:`\\|\\dot M\\|` and :math:`\\lambda_{max}(M)` for Eq. (21).

    Parameters
    ----------
    model : DynamicsModel
    q_min, q_max : (n,) joint limits [rad] of the sampled box.
    qd_max : (n,) velocity limits [rad/s].
    samples : number of random configurations (plus the box centre).
    seed : random seed (the result is deterministic).
    safety : factor >= 1 applied to both maxima.
    delta : central-difference step [rad] for :math:`\\partial M/\\partial q_i`.

    Returns
    -------
    xi, sigma2 : float
    """
    n = model.n
    vmax = vector_param(qd_max, n, "ndob.qd_max", nonneg=True)
    q = _configurations(n, q_min, q_max, samples, seed, "ndob bounds")
    if safety < 1:
        raise InputError("ndob bounds: safety must be >= 1")
    M = np.asarray(model.mass_matrix(q), dtype=float)
    sym = 0.5 * (M + M.transpose(0, 2, 1))
    sigma2 = float(np.max(np.linalg.eigvalsh(sym)[:, -1]))
    if sigma2 <= 0:
        raise InputError("ndob bounds: the mass matrix is not positive definite")
    bound = np.zeros(q.shape[0])
    for i in range(n):
        if vmax[i] == 0:
            continue
        dq = np.zeros(n)
        dq[i] = delta
        dM = (np.asarray(model.mass_matrix(q + dq)) - np.asarray(model.mass_matrix(q - dq))) / (
            2 * delta
        )
        dM = 0.5 * (dM + dM.transpose(0, 2, 1))
        bound += np.max(np.abs(np.linalg.eigvalsh(dM)), axis=1) * vmax[i]
    xi = float(np.max(bound))
    return safety * xi, safety * sigma2


@dataclass
class NdobLmi:
    """Result of :func:`ndob_lmi_gain`.

    Attributes
    ----------
    Y : (n, n) symmetric positive definite gain; :math:`L = YM^{-1}`, :math:`\\psi = Y\\dot q`.
    beta : (n,) requested rates [1/s] (None in the given-Gamma form).
    Gamma_given : the given :math:`\\Gamma` (None in the rate form).
    Gamma : (n, n) a constant :math:`\\Gamma` with which Eq. (20) holds for ``Y``.
    xi, sigma2, sigma1 : :math:`\\|\\dot M\\|` bound, :math:`\\max\\lambda_{max}(M)` (with
        safety) and :math:`\\min\\lambda_{min}(M)` over the samples.
    structure, inertia : the options. n_samples : sampled configurations. safety : ``s``.
    rate_guaranteed : :math:`\\min_k\\lambda_{min}(Y - \\xi I/2, M_k)` [1/s], the decay rate of
        :math:`\\sqrt V` (all errors converge at least this fast).
    rate_joint : (n, 2) min and max over the samples of :math:`(YM_k^{-1})_{ii}` [1/s].
    rate_mode : slowest frozen-inertia mode :math:`\\min_k\\min\\mathrm{Re}\\,\\lambda(YM_k^{-1})`.
    y_analytic : (n,) Eq. (21) :math:`\\xi/2 + \\beta_i\\sigma_2` for each requested rate.
    eq20_min_eig : smallest eigenvalue of the Eq. (20) matrix with ``Gamma`` (>= 0).
    status, solve_time : solver status and wall time [s].
    """

    Y: np.ndarray
    beta: np.ndarray | None
    Gamma_given: np.ndarray | None
    Gamma: np.ndarray
    xi: float
    sigma2: float
    sigma1: float
    structure: str
    inertia: str
    n_samples: int
    safety: float
    rate_guaranteed: float
    rate_joint: np.ndarray
    rate_mode: float
    y_analytic: np.ndarray | None
    eq20_min_eig: float
    status: str
    solve_time: float

    def L(self, M: Any) -> np.ndarray:
        """Observer gain :math:`L = YM^{-1}` for an inertia matrix (or a batch)."""
        M = np.asarray(M, dtype=float)
        return np.swapaxes(np.linalg.solve(M, np.swapaxes(self.Y, -1, -2)), -1, -2)

    def to_dict(self) -> dict[str, Any]:
        return {
            "Y": self.Y.tolist(),
            "beta": None if self.beta is None else self.beta.tolist(),
            "Gamma_given": None if self.Gamma_given is None else self.Gamma_given.tolist(),
            "Gamma": self.Gamma.tolist(),
            "xi": self.xi,
            "sigma2": self.sigma2,
            "sigma1": self.sigma1,
            "structure": self.structure,
            "inertia": self.inertia,
            "n_samples": self.n_samples,
            "safety": self.safety,
            "rate_guaranteed": self.rate_guaranteed,
            "rate_joint_min": self.rate_joint[:, 0].tolist(),
            "rate_joint_max": self.rate_joint[:, 1].tolist(),
            "rate_mode": self.rate_mode,
            "y_analytic": None if self.y_analytic is None else self.y_analytic.tolist(),
            "eq20_min_eig": self.eq20_min_eig,
            "status": self.status,
            "solve_time": self.solve_time,
        }


def eq20_min_eigenvalue(Y: Any, xi: float, Gamma: Any) -> float:
    """Smallest eigenvalue of :math:`\\begin{bmatrix}Y + Y^T - \\xi I & Y^T\\\\ Y &
    \\Gamma^{-1}\\end{bmatrix}` (Eq. 20 holds iff it is >= 0)."""
    Y = np.asarray(Y, dtype=float)
    G = np.asarray(Gamma, dtype=float)
    n = Y.shape[0]
    A = np.block([[Y + Y.T - xi * np.eye(n), Y.T], [Y, np.linalg.inv(G)]])
    return float(np.linalg.eigvalsh(0.5 * (A + A.T))[0])


def _configurations(
    n: int, q_min: Any, q_max: Any, samples: int, seed: int, where: str
) -> np.ndarray:
    """The sampled configurations of the bounds and of the LMI: the centre of the box
    ``q_min``-``q_max`` and ``samples`` uniform draws (seeded), shape (samples + 1, n)."""
    lo = vector_param(q_min, n, "ndob.q_min")
    hi = vector_param(q_max, n, "ndob.q_max")
    if np.any(hi < lo):
        raise InputError(f"{where}: q_max must be >= q_min on every joint")
    if samples < 1:
        raise InputError(f"{where}: samples must be >= 1")
    rng = np.random.default_rng(seed)
    return np.vstack([0.5 * (lo + hi), rng.uniform(lo, hi, size=(int(samples), n))])


def _sample_inertia(
    model: DynamicsModel, q_min: Any, q_max: Any, samples: int, seed: int
) -> np.ndarray:
    """The inertia matrices at the configurations :func:`ndob_bounds` samples."""
    n = int(model.n)
    q = _configurations(n, q_min, q_max, samples, seed, "ndob LMI")
    M = np.asarray(model.mass_matrix(q), dtype=float).reshape(-1, n, n)
    return 0.5 * (M + M.transpose(0, 2, 1))


def _spd(G: Any, n: int, name: str) -> np.ndarray:
    try:
        a = np.asarray(G, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected a number, {n} numbers or an {n}x{n} matrix") from None
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.shape == (n,):
        a = np.diag(a)
    if a.shape != (n, n) or not np.all(np.isfinite(a)):
        raise InputError(f"{name}: expected {n} finite values or an {n}x{n} matrix, got {G!r}")
    if not np.allclose(a, a.T):
        raise InputError(f"{name}: must be symmetric")
    a = 0.5 * (a + a.T)
    if np.linalg.eigvalsh(a)[0] <= 0:
        raise InputError(f"{name}: must be positive definite")
    return a


def ndob_lmi_gain(
    model: DynamicsModel,
    beta: Any = None,
    *,
    Gamma: Any = None,
    xi: float | None = None,
    sigma2: float | None = None,
    q_min: Any = -np.pi,
    q_max: Any = np.pi,
    qd_max: Any = None,
    structure: str = "diagonal",
    inertia: str = "samples",
    samples: int = 256,
    seed: int = 0,
    safety: float = 1.1,
    y_max: float | None = None,
) -> NdobLmi:
    """NDOB gain :math:`Y` from the LMI of Eq. (20) (cvxpy + Clarabel; module docstring).

    Parameters
    ----------
    model : DynamicsModel
    beta : float or array_like (n,)
        Requested convergence rate per joint [1/s] (the rate form), or None with ``Gamma``.
    Gamma : float, (n,) or (n, n), optional
        Solve Eq. (20) for this symmetric positive definite :math:`\\Gamma` instead.
    xi, sigma2 : float, optional
        Bounds of :math:`\\|\\dot M\\|` and :math:`\\lambda_{max}(M)`; computed by
        :func:`ndob_bounds` (which needs ``qd_max`` for ``xi``).
    q_min, q_max, qd_max : joint box and velocity limits of the bounds and samples.
    structure : ``"diagonal"`` or ``"full"`` (symmetric) :math:`Y`.
    inertia : ``"samples"`` (the sampled :math:`M(q_k)`) or ``"bound"`` (:math:`\\sigma_2 I`).
    samples, seed : configurations sampled (plus the box centre), as ``ndob_bounds``.
    safety : factor ``s >= 1`` on the sampled inertia in the rate constraints.
    y_max : optional bound :math:`Y \\preceq y_{max}I` (limits noise amplification).

    Raises
    ------
    InputError
        Bad rates, Gamma, options or bounds.
    SolverError
        The LMI is infeasible (e.g. Gamma too large for xi, or the rates need gains
        above ``y_max``) or the solver failed.
    """
    inp = _lmi_inputs(
        model, beta, Gamma, xi, sigma2, q_min, q_max, qd_max, structure, inertia, samples,
        seed, safety, y_max,
    )  # fmt: skip
    problem = _lmi_problem(inp, structure, inertia, safety)
    solution = _solve_lmi(problem, inp)
    return _lmi_result(solution, inp, structure, inertia, safety)


@dataclass
class _LmiInputs:
    """The checked inputs of :func:`ndob_lmi_gain`: the rates ``B`` or the given
    ``G_given`` (the other None), ``y_max``, the bounds ``xi`` and ``sigma2``, the
    sampled mass matrices ``Ms`` (K, n, n) and their smallest eigenvalue ``sigma1``."""

    n: int
    B: np.ndarray | None
    G_given: np.ndarray | None
    y_max: float | None
    xi: float
    sigma2: float
    Ms: np.ndarray
    sigma1: float


def _lmi_inputs(
    model: DynamicsModel,
    beta: Any,
    Gamma: Any,
    xi: float | None,
    sigma2: float | None,
    q_min: Any,
    q_max: Any,
    qd_max: Any,
    structure: str,
    inertia: str,
    samples: int,
    seed: int,
    safety: float,
    y_max: float | None,
) -> _LmiInputs:
    """Check the options of :func:`ndob_lmi_gain`, complete ``xi`` and ``sigma2`` by
    :func:`ndob_bounds` and sample the mass matrix.

    Raises
    ------
    InputError
        Bad rates, Gamma, options or bounds, or a mass matrix not positive definite.
    """
    n = int(model.n)
    if structure not in ("diagonal", "full"):
        raise InputError(f"ndob LMI: structure must be 'diagonal' or 'full', got {structure!r}")
    if inertia not in ("samples", "bound"):
        raise InputError(f"ndob LMI: inertia must be 'samples' or 'bound', got {inertia!r}")
    if (beta is None) == (Gamma is None):
        raise InputError("ndob LMI: give either the rates beta or the matrix Gamma")
    if scalar_param(safety, "ndob LMI: safety", positive=True) < 1:
        raise InputError(f"ndob LMI: safety must be >= 1, got {safety}")
    B = None if beta is None else vector_param(beta, n, "ndob.beta", positive=True)
    G_given = None if Gamma is None else _spd(Gamma, n, "ndob LMI: Gamma")
    if y_max is not None:
        y_max = scalar_param(y_max, "ndob LMI: y_max", positive=True)
    if xi is None or sigma2 is None:
        if xi is None and qd_max is None:
            raise InputError("ndob LMI: give xi (bound of |dM/dt|) or qd_max (velocity limits)")
        xb, sb = ndob_bounds(
            model,
            q_min,
            q_max,
            0.0 if qd_max is None else qd_max,
            samples=int(samples),
            seed=int(seed),
        )
        xi = xb if xi is None else xi
        sigma2 = sb if sigma2 is None else sigma2
    xi = scalar_param(xi, "ndob.xi", nonneg=True)
    sigma2 = scalar_param(sigma2, "ndob.sigma2", positive=True)
    Ms = _sample_inertia(model, q_min, q_max, int(samples), int(seed))
    lam = np.linalg.eigvalsh(Ms)
    sigma1 = float(np.min(lam[:, 0]))
    if sigma1 <= 0:
        raise InputError("ndob LMI: the mass matrix is not positive definite at some sample")
    return _LmiInputs(n, B, G_given, y_max, xi, sigma2, Ms, sigma1)


@dataclass
class _LmiProblem:
    """The semidefinite program of Eq. (20): the problem, its gain variable ``Yx``,
    the right-hand sides of the rate constraints (empty in the given-Gamma form) and
    the scale the constraints are divided by."""

    prob: cp.Problem
    Yx: cp.Expression
    rhs: list[np.ndarray]
    scale: float


def _lmi_problem(inp: _LmiInputs, structure: str, inertia: str, safety: float) -> _LmiProblem:
    """The LMI of Eq. (20) in cvxpy: minimal trace of :math:`Y` under the rate (or the
    given-Gamma) constraints and the optional bound ``y_max``."""
    import cvxpy as cp

    n, B, xi, sigma2, Ms = inp.n, inp.B, inp.xi, inp.sigma2, inp.Ms
    I = np.eye(n)
    Yx: cp.Expression
    if structure == "diagonal":
        yv = cp.Variable(n)
        Yx = cp.diag(yv)
    else:
        Yx = cp.Variable((n, n), symmetric=True)
    lhs = 2 * Yx - xi * I
    rhs: list[np.ndarray] = []
    if B is not None:
        b = np.sqrt(B)
        if inertia == "bound":
            rhs.append(2 * sigma2 * np.diag(B))
        else:
            W = 2 * safety * b[None, :, None] * Ms * b[None, None, :]
            rhs.extend(W)
            if np.ptp(B) > 0:
                rhs.extend(2 * safety * B.min() * Ms)
        scale = max(float(np.max(np.abs(np.asarray(rhs)))), xi, 1e-12)
        cons = [(lhs - 0.5 * (R + R.T)) / scale >> 0 for R in rhs]
    else:
        assert inp.G_given is not None
        Ginv = np.linalg.inv(inp.G_given)
        scale = max(xi, float(np.max(np.abs(Ginv))), 1e-12)
        big = cp.bmat([[lhs, Yx], [Yx, Ginv]])
        cons = [0.5 * (big + big.T) / scale >> 0]
    if inp.y_max is not None:
        cons.append((inp.y_max * I - Yx) / max(inp.y_max, 1e-12) >> 0)
    prob = cp.Problem(cp.Minimize(cp.trace(Yx) / scale), cons)
    return _LmiProblem(prob, Yx, rhs, scale)


@dataclass
class _LmiSolution:
    """The gain :math:`Y` the solver found (symmetrised, lifted onto the constraints),
    the solver's status and its time [s]."""

    Y: np.ndarray
    status: str
    solve_time: float


def _solve_lmi(problem: _LmiProblem, inp: _LmiInputs) -> _LmiSolution:
    """Solve the LMI (Clarabel) and lift :math:`Y` by the solver's residual so that
    every constraint holds to rounding.

    Raises
    ------
    SolverError
        The LMI is infeasible, the solver failed, or the solution is not positive
        definite or exceeds ``y_max``.
    """
    import cvxpy as cp

    prob, Yx, rhs, scale = problem.prob, problem.Yx, problem.rhs, problem.scale
    xi, y_max, G_given = inp.xi, inp.y_max, inp.G_given
    I = np.eye(inp.n)
    what = "ndob LMI (Eq. 20)"
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            prob.solve(
                solver=cp.CLARABEL,
                tol_gap_abs=1e-10,
                tol_gap_rel=1e-10,
                tol_feas=1e-10,
                max_iter=500,
            )
    except cp.error.SolverError as exc:
        raise SolverError(f"{what}: the solver failed ({exc})") from None
    solve_time = time.perf_counter() - t0
    if prob.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or Yx.value is None:
        if G_given is not None:
            hint = (
                f"Gamma too large for xi = {xi:.4g}: Eq. (20) needs roughly "
                f"lambda_max(Gamma) * xi <= 1 (here {np.linalg.eigvalsh(G_given)[-1] * xi:.3g})"
            )
        elif y_max is not None:
            hint = f"the requested rates need gains above y_max = {y_max:.4g}"
        else:
            hint = "check xi and the rates"
        raise SolverError(f"{what}: the LMI is {prob.status}: {hint}")
    Y = np.asarray(Yx.value, dtype=float)
    Y = 0.5 * (Y + Y.T)
    # lift Y by the solver's residual so that every constraint holds to rounding
    if inp.B is not None:
        viol = max(float(-np.linalg.eigvalsh(2 * Y - xi * I - R)[0]) for R in rhs)
        if viol > 0:
            Y = Y + (0.5 * viol + 1e-12 * scale) * I
    if np.linalg.eigvalsh(Y)[0] <= 0:
        raise SolverError(f"{what}: the solution is not positive definite")
    if y_max is not None and np.linalg.eigvalsh(Y)[-1] > y_max * (1 + 1e-6):
        raise SolverError(f"{what}: the requested rates need gains above y_max = {y_max:.4g}")
    return _LmiSolution(Y, str(prob.status), solve_time)


def _lmi_result(
    solution: _LmiSolution, inp: _LmiInputs, structure: str, inertia: str, safety: float
) -> NdobLmi:
    """The :class:`NdobLmi` of a solved gain: the constant :math:`\\Gamma` it certifies
    and its rates over the samples."""
    Y, B, G_given, Ms = solution.Y, inp.B, inp.G_given, inp.Ms
    xi, sigma2, sigma1 = inp.xi, inp.sigma2, inp.sigma1
    I = np.eye(inp.n)
    Yi = np.linalg.inv(Y)
    if G_given is not None:
        Gamma_c = G_given
    elif inertia == "bound":
        assert B is not None  # the rates are given when Gamma is not (checked above)
        Gamma_c = 2 * sigma2 * Yi @ np.diag(B) @ Yi
    else:  # s B^1/2 M_k B^1/2 >= s sigma1 B for every sample
        assert B is not None
        Gamma_c = 2 * safety * sigma1 * Yi @ np.diag(B) @ Yi
    Gamma_c = 0.5 * (Gamma_c + Gamma_c.T)
    # rates over the samples
    Ls = np.swapaxes(np.linalg.solve(Ms, np.broadcast_to(Y, Ms.shape)), -1, -2)  # Y M^-1
    diag = np.einsum("kii->ki", Ls)
    rate_joint = np.stack([diag.min(axis=0), diag.max(axis=0)], axis=1)
    rate_mode = float(np.min(np.linalg.eigvals(Ls).real))
    Lc = np.linalg.cholesky(Ms)  # M = Lc Lc^T: lambda(A, M) = lambda(Lc^-1 A Lc^-T)
    A = Y - 0.5 * xi * I
    Li = np.linalg.inv(Lc)
    rate_guaranteed = float(np.min(np.linalg.eigvalsh(Li @ A @ np.swapaxes(Li, -1, -2))[:, 0]))
    return NdobLmi(
        Y=Y,
        beta=B,
        Gamma_given=G_given,
        Gamma=Gamma_c,
        xi=xi,
        sigma2=sigma2,
        sigma1=sigma1,
        structure=structure,
        inertia=inertia,
        n_samples=int(Ms.shape[0]),
        safety=float(safety),
        rate_guaranteed=rate_guaranteed,
        rate_joint=rate_joint,
        rate_mode=rate_mode,
        y_analytic=None if B is None else np.array([ndob_gain(b_, xi, sigma2) for b_ in B]),
        eq20_min_eig=eq20_min_eigenvalue(Y, xi, Gamma_c),
        status=solution.status,
        solve_time=solution.solve_time,
    )


def ndob_lmi_from_defaults(
    model: DynamicsModel,
    defaults: Mapping[str, Any],
    beta: Any = None,
    *,
    Gamma: Any = None,
    xi: float | None = None,
    samples: int | None = None,
    structure: str = "diagonal",
    inertia: str = "samples",
    y_max: float | None = None,
) -> NdobLmi:
    """:func:`ndob_lmi_gain` with every setting not given taken from the NDOB's defaults.

    ``defaults`` is the ``[observers.ndob]`` table with the ``[trajectory]`` limits
    (:func:`ursafe.observers.observer_defaults` ``("ndob", config)``): ``xi``,
    ``sigma2``, ``q_min``, ``q_max`` (default :math:`\\pm\\pi`), ``qd_max``,
    ``bound_samples`` (default 256) and ``bound_seed`` (default 0), i.e. the same
    bounds and samples as the observer built from that config.
    """
    return ndob_lmi_gain(
        model,
        beta,
        Gamma=Gamma,
        xi=xi if xi is not None else defaults.get("xi"),
        sigma2=defaults.get("sigma2"),
        q_min=defaults.get("q_min", -np.pi),
        q_max=defaults.get("q_max", np.pi),
        qd_max=defaults.get("qd_max"),
        structure=structure,
        inertia=inertia,
        samples=int(samples if samples is not None else defaults.get("bound_samples", 256)),
        seed=int(defaults.get("bound_seed", 0)),
        y_max=y_max,
    )
