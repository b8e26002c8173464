"""Physically consistent estimation as a semidefinite program (paper Eq. 7-8).

The unknown is the complete standard parameter vector pi (paper Eq. 3); the
data see only its base combination ``pi_b = K pi`` (Sousa & Cortesao's bijection,
:class:`ursafe.model.base.BaseModel`), so the least-squares cost is written on
``K pi`` and the LMIs on the links' parameters::

    minimise  ||R (K pi) - Q^T T||^2 + lambda ||D (pi - pi_ref)||^2
    s.t.      Eq. (8) (or Eq. (7)) per link  >= eps I
              J_i >= 0, fv_i >= 0, fc_i >= 0, m_min <= m_i <= m_max (optional)

with ``W_b = Q R`` reduced once (the SDP sees a 58 x 58 problem whatever the log
length). A second stage picks, among all standard vectors that reach the optimal fit
(to a relative 1e-6), the one nearest the reference (the URDF) in the null
space of K (``D`` spans it), so the choice of the unidentifiable components
never biases the fit.

Solved with cvxpy and Clarabel.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import cvxpy as cp
import numpy as np

from ursafe.errors import SolverError
from ursafe.model.symbolic import PARAMS_PER_LINK


def _link_matrix(p: cp.Expression, b: int, kind: str) -> cp.Expression:
    Ixx, Ixy, Ixz, Iyy, Iyz, Izz = (p[b + k] for k in range(6))
    hx, hy, hz, m = (p[b + k] for k in range(6, 10))
    if kind == "physical":  # Eq. (8)
        tr = (Ixx + Iyy + Izz) / 2
        rows = [
            [tr - Ixx, -Ixy, -Ixz, hx],
            [-Ixy, tr - Iyy, -Iyz, hy],
            [-Ixz, -Iyz, tr - Izz, hz],
            [hx, hy, hz, m],
        ]
    elif kind == "semi-physical":  # Eq. (7)
        z = 0 * m
        rows = [
            [Ixx, Ixy, Ixz, z, hz, -hy],
            [Ixy, Iyy, Iyz, -hz, z, hx],
            [Ixz, Iyz, Izz, hy, -hx, z],
            [z, -hz, hy, m, z, z],
            [hz, z, -hx, z, m, z],
            [-hy, hx, z, z, z, m],
        ]
    else:
        raise ValueError(f"consistency must be 'physical' or 'semi-physical', got {kind!r}")
    return cp.bmat(rows)


def link_constraints(
    p: cp.Variable,
    bodies: list[int],
    kind: str = "physical",
    eps: float = 1e-6,
) -> list[cp.Constraint]:
    """LMIs of Eq. (8)/(7) for the 10-parameter blocks starting at indices ``bodies``."""
    cons = []
    for b in bodies:
        Mx = _link_matrix(p, b, kind)
        k = Mx.shape[0]
        S = cp.Variable((k, k), PSD=True)
        cons.append(Mx - eps * np.eye(k) == S)
    return cons


def drive_constraints(
    p: cp.Variable,
    n: int,
    mass_bounds: Sequence[tuple[float | None, float | None]] | None = None,
) -> list[cp.Constraint]:
    """J >= 0, fv >= 0, fc >= 0 per joint, optional per-link mass bounds."""
    cons = []
    for i in range(n):
        b = PARAMS_PER_LINK * i
        cons += [p[b + 10] >= 0, p[b + 11] >= 0, p[b + 12] >= 0]
        if mass_bounds is not None:
            lo, hi = mass_bounds[i]
            if lo is not None:
                cons.append(p[b + 9] >= lo)
            if hi is not None:
                cons.append(p[b + 9] <= hi)
    return cons


def solve(problem: cp.Problem, what: str) -> None:
    """Solve with Clarabel; raise :class:`SolverError` with a clear message on failure.

    Tight tolerances first (1e-9); when Clarabel stalls there (a near-active
    second-stage constraint does that), 1e-8 and then its defaults.
    """
    last = "no attempt"
    for tol in (1e-9, 1e-8, None):
        opts = {} if tol is None else {"tol_gap_abs": tol, "tol_gap_rel": tol, "tol_feas": tol}
        try:
            with warnings.catch_warnings():
                # "Solution may be inaccurate": reported through the status below instead
                warnings.simplefilter("ignore", UserWarning)
                problem.solve(solver=cp.CLARABEL, max_iter=500, **opts)
        except cp.error.SolverError as exc:
            last = f"the solver failed ({exc})"
            continue
        if problem.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
            return
        if problem.status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE, cp.UNBOUNDED):
            break
        last = f"status {problem.status}"
    if problem.status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE, cp.UNBOUNDED):
        raise SolverError(
            f"{what}: the SDP is {problem.status} (constraints cannot all hold: check the"
            " mass bounds and the data)"
        )
    raise SolverError(f"{what}: {last}")


@dataclass
class SDPResult:
    pi: np.ndarray
    pi_b: np.ndarray
    status: str
    cost: float


def null_space_basis(K_map: np.ndarray) -> np.ndarray:
    """Orthonormal basis (n_params, n_params - n_base) of the null space of K."""
    import scipy.linalg

    return scipy.linalg.null_space(K_map)


def reduce_ls(W: np.ndarray, T: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """QR-reduce a least-squares problem: ||W x - T||^2 = ||R x - y||^2 + c."""
    Q, R = np.linalg.qr(W)
    y = Q.T @ T
    c = float(T @ T - y @ y)
    return R, y, c


def estimate_pc(
    W: np.ndarray,
    T: np.ndarray,
    K_map: np.ndarray,
    n: int,
    pi_ref: np.ndarray | None = None,
    kind: str = "physical",
    regularization: float = 1e-6,
    mass_bounds: Sequence[tuple[float | None, float | None]] | None = None,
    eps: float = 1e-6,
) -> SDPResult:
    """Physically consistent estimate of the standard parameters from base data.

    Parameters
    ----------
    W : (m, n_base) base observation matrix (paper Eq. 5); T : (m,) torques
    K_map : (n_base, n_params) standard -> base mapping
    pi_ref : reference standard parameters for the regularisation (default 0)
    kind : "physical" (Eq. 8) or "semi-physical" (Eq. 7)
    """
    R, y, c = reduce_ls(W, T)
    n_params = K_map.shape[1]
    scale = max(float(np.linalg.norm(y)), 1e-12)
    p = cp.Variable(n_params)
    ref = np.zeros(n_params) if pi_ref is None else np.asarray(pi_ref, dtype=float)
    cost = cp.sum_squares(R @ (K_map @ p) - y) / scale**2
    bodies = [PARAMS_PER_LINK * i for i in range(n)]
    cons = link_constraints(p, bodies, kind, eps) + drive_constraints(p, n, mass_bounds)
    status, value = solve_two_stage(
        cost, p, ref, K_map, cons, regularization, "physically consistent estimation"
    )
    pi = np.asarray(p.value, dtype=float)
    return SDPResult(pi=pi, pi_b=K_map @ pi, status=status, cost=value)


def solve_two_stage(
    cost: cp.Expression,
    p: cp.Variable,
    ref: np.ndarray,
    K_map: np.ndarray,
    cons: list[cp.Constraint],
    regularization: float,
    what: str,
) -> tuple[str, float]:
    """Minimise ``cost``; then, if ``regularization`` > 0, move p towards ``ref`` in the
    null space of ``K_map`` while keeping the cost within a relative
    ``regularization`` of its optimum (the fit changes by that fraction of the
    residual at most). Returns (status, optimal cost)."""
    prob = cp.Problem(cp.Minimize(cost), cons)
    solve(prob, what)
    best = float(prob.value)
    status = prob.status
    if regularization > 0:
        D = null_space_basis(K_map)
        reg = cp.sum_squares(D.T @ (p - ref)) / max(float(ref @ ref), 1.0)
        slack = regularization * max(best, 1e-12) + 1e-12
        prob2 = cp.Problem(cp.Minimize(reg), [*cons, cost <= best + slack])
        try:
            solve(prob2, what + " (second stage)")
            status = f"{status}; second stage {prob2.status}"
        except SolverError:
            solve(prob, what)  # keep the first-stage solution
            status = f"{status}; second stage failed, null-space components not regularised"
    return status, best
