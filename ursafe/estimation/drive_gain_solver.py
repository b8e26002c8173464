"""The least-squares solutions of the drive-gain problem (Gautier & Briot 2014, Eq. 10).

:func:`~ursafe.estimation.drive_gains.estimate_drive_gains` stacks the unloaded and
the loaded run into one system (:func:`_system`), moves the fixed gains' current
columns to the right-hand side (:func:`free_system`) and solves it four ways:
ordinary least squares with cluster-robust standard deviations (:func:`ols_fit`),
total least squares (:func:`tls_fit`), the constrained SDP (:func:`sdp_fit`) and the
output-error fit started from the SDP (:func:`oe_fit`, :func:`_output_error`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import cvxpy as cp
import numpy as np

from ursafe.estimation.sdp import (
    drive_constraints,
    link_constraints,
    reduce_ls,
    solve_two_stage,
)
from ursafe.model.symbolic import PARAMS_PER_LINK

if TYPE_CHECKING:
    from ursafe.estimation.transition import TransitionChoice
    from ursafe.model.base import BaseModel
    from ursafe.model.robot import Robot
    from ursafe.processing.filtering import Signals

PAYLOAD_NAMES = ["Ixx_l", "Ixy_l", "Ixz_l", "Iyy_l", "Iyz_l", "Izz_l", "hx_l", "hy_l", "hz_l"]


def _system(
    robot: Robot,
    base: BaseModel,
    unloaded: Signals,
    loaded: Signals,
    p_known: np.ndarray,
    unknown: np.ndarray,
    transition: TransitionChoice | None,
) -> tuple[np.ndarray, np.ndarray, int]:
    from ursafe.estimation.transition import fixed_choice, stribeck_columns

    n = robot.n
    choice = transition if transition is not None else fixed_choice(n, None)
    Wu = choice.observation_matrix(base, unloaded)
    Wl = choice.observation_matrix(base, loaded)
    b6 = PARAMS_PER_LINK * (n - 1)
    cols = np.arange(b6, b6 + 10)
    Wpay = robot.observation_matrix(loaded.q, loaded.qd, loaded.qdd, cols, None)
    Du = _current_block(unloaded.current)
    Dl = _current_block(loaded.current)
    nb = base.n_base
    Su = stribeck_columns(choice, [unloaded], n)
    Sl = stribeck_columns(choice, [loaded], n)
    ku = int(np.sum(unknown))
    A = np.block(
        [
            [Wu, np.zeros((Wu.shape[0], ku)), -Du],
            [Wl, Wpay[:, unknown], -Dl],
        ]
    )
    if Su.size:
        A = np.column_stack([A, np.vstack([Su, Sl])])
    rhs = np.concatenate([np.zeros(Wu.shape[0]), -Wpay[:, ~unknown] @ p_known[~unknown]])
    return A, rhs, nb


def _current_block(current: np.ndarray) -> np.ndarray:
    N, n = current.shape
    D = np.zeros((n * N, n))
    for j in range(n):
        D[j * N : (j + 1) * N, j] = current[:, j]
    return D


@dataclass
class FreeSystem:
    """The stacked system with the fixed gains' current columns on the right-hand side.

    ``A`` has the columns of the unknowns still estimated (``names``): the base
    parameters, the payload's unknown parameters, the free gains (``free_k``, 0-based
    joints, from column ``k0``) and the ``n_s`` Stribeck columns.
    """

    A: np.ndarray
    rhs: np.ndarray
    names: list[str]
    free_k: list[int]
    k0: int
    n_s: int

    @property
    def gain_cols(self) -> slice:
        """The columns of ``A`` of the free gains."""
        return slice(self.k0, self.k0 + len(self.free_k))


def free_system(
    system: tuple[np.ndarray, np.ndarray, int],
    base_names: Sequence[str],
    unknown: np.ndarray,
    fixed: dict[int, float],
    n: int,
) -> FreeSystem:
    """Move the fixed gains' current columns of ``system`` (:func:`_system`) to its
    right-hand side.

    Parameters
    ----------
    system : ``(A, rhs, n_base)`` of the stacked unloaded / loaded runs
    base_names : the names of the base parameters
    unknown : bool mask of the payload's 10 parameters that are unknown
    fixed : {0-based joint: gain} of the gains known beforehand
    n : number of joints

    Returns
    -------
    FreeSystem
        The columns and names of the unknowns left to estimate.
    """
    A_full, rhs, nb = system
    ku = int(np.sum(unknown))
    n_s = A_full.shape[1] - (nb + ku + n)
    pay_names = [nm for nm, u in zip(PAYLOAD_NAMES, unknown[:9], strict=True) if u]
    names = [
        *base_names,
        *pay_names,
        *[f"K{j + 1}" for j in range(n)],
        *[f"fs{k + 1}" for k in range(n_s)],
    ]
    k0 = nb + ku
    free_k = [j for j in range(n) if j not in fixed]
    keep = list(range(k0)) + [k0 + j for j in free_k] + list(range(k0 + n, k0 + n + n_s))
    for j, kv in fixed.items():
        rhs = rhs - A_full[:, k0 + j] * kv
    return FreeSystem(A_full[:, keep], rhs, [names[i] for i in keep], free_k, k0, n_s)


@dataclass
class LeastSquaresFit:
    """Ordinary least squares of a :class:`FreeSystem`: the solution ``x`` (its
    columns), the residual, and every joint's gain with its cluster-robust and iid
    standard deviations (fixed gains: their value, standard deviation 0)."""

    x: np.ndarray
    res: np.ndarray
    gains: np.ndarray
    std: np.ndarray
    std_iid: np.ndarray


def ols_fit(
    fs: FreeSystem, fixed: dict[int, float], n: int, clusters: np.ndarray
) -> LeastSquaresFit:
    """Ordinary least squares (QR) of ``fs`` with iid and cluster-robust covariances.

    Parameters
    ----------
    fs : the system of the free unknowns
    fixed : {0-based joint: gain} of the fixed gains
    n : number of joints
    clusters : the cluster id of every row (:func:`_clusters`)

    Returns
    -------
    LeastSquaresFit
    """
    A, rhs, kf = fs.A, fs.rhs, fs.gain_cols
    Q, R = np.linalg.qr(A)
    x_ols = np.linalg.solve(R, Q.T @ rhs)
    res = rhs - A @ x_ols
    dof = A.shape[0] - A.shape[1]
    sigma2 = float(res @ res / dof)
    Rinv = np.linalg.inv(R)
    XtXi = Rinv @ Rinv.T
    std_iid = _expand(np.sqrt(np.diag(XtXi) * sigma2)[kf], fs.free_k, n, 0.0)
    std = _expand(_cluster_std(A, res, XtXi, clusters)[kf], fs.free_k, n, 0.0)
    k_ols = _expand(x_ols[kf], fs.free_k, n, fixed)
    return LeastSquaresFit(x_ols, res, k_ols, std, std_iid)


def tls_fit(fs: FreeSystem, fixed: dict[int, float], n: int) -> tuple[np.ndarray, np.ndarray]:
    """Total least squares of ``fs`` on the column-scaled ``[A rhs]``.

    Returns
    -------
    x : np.ndarray
        The solution (the columns of ``fs.A``).
    gains : np.ndarray (n,)
        Every joint's gain (fixed gains: their value).
    """
    A, rhs = fs.A, fs.rhs
    Ab = np.column_stack([A, rhs])
    sc = np.linalg.norm(Ab, axis=0)
    sc[sc == 0] = 1.0
    _, _, Vt = np.linalg.svd(Ab / sc, full_matrices=False)
    v = Vt[-1] / sc
    x_tls = -v[:-1] / v[-1]
    return x_tls, _expand(x_tls[fs.gain_cols], fs.free_k, n, fixed)


@dataclass
class SdpFit:
    """The constrained SDP's solution: the gains, the base parameters, the payload's
    10 parameters and the Stribeck coefficients (None without Stribeck columns)."""

    gains: np.ndarray
    pi_b: np.ndarray
    payload: np.ndarray
    stribeck: np.ndarray | None

    def x(self, unknown: np.ndarray) -> np.ndarray:
        """The solution in the columns of the full system (every gain's column)."""
        return np.concatenate(
            [self.pi_b, self.payload[np.flatnonzero(unknown)], self.gains]
            + ([self.stribeck] if self.stribeck is not None else [])
        )


def sdp_fit(
    robot: Robot,
    base: BaseModel,
    system: tuple[np.ndarray, np.ndarray, int],
    p_known: np.ndarray,
    unknown: np.ndarray,
    fixed: dict[int, float],
    n_s: int,
    pi_ref: np.ndarray | None,
    regularization: float,
    min_gain: float,
    mass_bounds: Sequence[tuple[float | None, float | None]] | None,
) -> SdpFit:
    """The constrained SDP of Eq. 10: physically consistent links and payload, the
    drive constraints, ``K >= min_gain``, the payload's known parameters and the fixed
    gains as equalities.

    Parameters
    ----------
    robot, base : the robot and its base parameters
    system : ``(A, rhs, n_base)`` of the stacked runs (every gain's column)
    p_known, unknown : the payload's known parameters and the mask of the unknown ones
    fixed : {0-based joint: gain} of the fixed gains
    n_s : number of Stribeck columns
    pi_ref, regularization : the reference parameters and weight of the second stage
        (:func:`~ursafe.estimation.sdp.solve_two_stage`)
    min_gain : the lower bound of every gain
    mass_bounds : per-link (lower, upper) mass bounds

    Returns
    -------
    SdpFit
    """
    A_full, rhs_full, _ = system
    n = robot.n
    ku = int(np.sum(unknown))
    Rr, y, _ = reduce_ls(A_full, rhs_full)
    scale = max(float(np.linalg.norm(y)), 1e-12)
    K_map = base.mapping
    p = cp.Variable(robot.n_params)
    pl = cp.Variable(10)
    k = cp.Variable(n)
    parts = [K_map @ p, pl[np.flatnonzero(unknown)]] if ku else [K_map @ p]
    parts.append(k)
    fsv = cp.Variable(n_s) if n_s else None
    if fsv is not None:
        parts.append(fsv)
    x = cp.hstack(parts)
    cost = cp.sum_squares(Rr @ x - y) / scale**2
    ref = np.zeros(robot.n_params) if pi_ref is None else pi_ref
    bodies = [PARAMS_PER_LINK * i for i in range(n)]
    cons = link_constraints(p, bodies) + drive_constraints(p, n, mass_bounds)
    cons += link_constraints(pl, [0]) + [k >= min_gain]
    cons += [pl[i] == float(p_known[i]) for i in np.flatnonzero(~unknown)]
    cons += [k[j] == kv for j, kv in fixed.items()]
    solve_two_stage(cost, p, ref, K_map, cons, regularization, "drive-gain SDP")
    k_sdp = np.asarray(k.value, dtype=float)
    for j, kv in fixed.items():  # exactly, not to the solver's tolerance
        k_sdp[j] = kv
    return SdpFit(
        gains=k_sdp,
        pi_b=K_map @ np.asarray(p.value),
        payload=np.asarray(pl.value),
        stribeck=None if fsv is None else np.asarray(fsv.value),
    )


def oe_fit(
    system: tuple[np.ndarray, np.ndarray, int],
    k0: int,
    sdp: SdpFit,
    unknown: np.ndarray,
    fixed: dict[int, float],
    runs: tuple[int, int],
    clusters: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The output-error fit (:func:`_output_error`) started from the SDP's solution.

    Parameters
    ----------
    system : ``(A, rhs, n_base)`` of the stacked runs (every gain's column)
    k0 : the first gain column
    sdp : the SDP's solution
    unknown : the mask of the payload's unknown parameters
    fixed : {0-based joint: gain} of the fixed gains
    runs : the number of samples of the unloaded and of the loaded run
    clusters : the cluster id of every row (:func:`_clusters`)

    Returns
    -------
    gains, std, std_iid : np.ndarray (n,)
        NaN when the fit does not converge to positive gains.
    """
    A_full, rhs_full, _ = system
    n = sdp.gains.shape[0]
    nu, nl = runs
    row_joint = np.concatenate([np.repeat(np.arange(n), nu), np.repeat(np.arange(n), nl)])
    return _output_error(A_full, rhs_full, k0, row_joint, fixed, sdp.x(unknown), clusters)


def _output_error(
    A: np.ndarray,
    rhs: np.ndarray,
    k0: int,
    row_joint: np.ndarray,
    fixed: dict[int, float],
    x0: np.ndarray,
    clusters: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Drive gains by output error: the measured current is the noisy side.

    Eq. (10) written per row as ``K_j I = y(theta) = A_theta theta - rhs`` puts the
    current in the regressor. The current carries everything the model leaves
    unexplained, so least squares (and the SDP) pull each gain towards zero by about
    ``1 / (1 + 1/r^2)`` for a payload signal ratio r (errors in variables; a weakly
    determined wrist lost 5-15 % in simulation). Here the current is the measured
    output, ``I_j = g_j y_j(theta)`` with ``g_j = 1 / K_j``, and the weighted residual
    ``w_j (I - g_j y_j(theta))`` is minimised over ``g`` and ``theta`` by
    Levenberg-Marquardt from ``x0`` (the SDP's solution); ``w_j`` is 1 / RMS of joint
    j's residual at ``x0``; ``row_joint`` is the joint of every row of ``A``. Fixed
    gains stay fixed. Returns the gains, their cluster-robust and their iid standard
    deviations (delta method from ``g``), NaN when the fit does not converge to
    positive gains. It has no physical consistency constraints; the base parameters
    stay the SDP's.
    """
    import scipy.optimize

    row_joint = np.asarray(row_joint, dtype=int)
    n = int(row_joint.max()) + 1
    kcols = [k0 + j for j in range(n)]
    rest = [i for i in range(A.shape[1]) if i not in kcols]
    Ar = A[:, rest]
    cur = -A[np.arange(A.shape[0]), k0 + row_joint]  # each row's own joint's current
    free = [j for j in range(n) if j not in fixed]
    g_all = 1.0 / np.asarray(x0[k0 : k0 + n], dtype=float)
    for j, kv in fixed.items():
        g_all[j] = 1.0 / kv
    theta0 = np.asarray(x0[rest], dtype=float)
    r0 = cur - g_all[row_joint] * (Ar @ theta0 - rhs)
    w = np.ones(n)
    for j in range(n):
        sd = float(np.sqrt(np.mean(r0[row_joint == j] ** 2)))
        w[j] = 1.0 / max(sd, 1e-12)
    wr = w[row_joint]
    nf = len(free)
    rows = np.arange(cur.size)
    col_of = np.full(n, -1)
    col_of[free] = np.arange(nf)

    def unpack(v: np.ndarray) -> np.ndarray:
        g = g_all.copy()
        g[free] = v[:nf]
        return g

    def fun(v: np.ndarray) -> np.ndarray:
        return wr * (cur - unpack(v)[row_joint] * (Ar @ v[nf:] - rhs))

    def jac(v: np.ndarray) -> np.ndarray:
        g = unpack(v)
        y = Ar @ v[nf:] - rhs
        J = np.zeros((cur.size, v.size))
        fr = col_of[row_joint] >= 0
        J[rows[fr], col_of[row_joint[fr]]] = -wr[fr] * y[fr]
        J[:, nf:] = -(wr * g[row_joint])[:, None] * Ar
        return J

    v0 = np.concatenate([g_all[free], theta0])
    sol = scipy.optimize.least_squares(fun, v0, jac=jac, method="lm", x_scale="jac")
    g = unpack(sol.x)
    if not (sol.success and np.all(np.isfinite(g)) and np.all(g > 0)):
        return np.full(n, np.nan), np.full(n, np.nan), np.full(n, np.nan)
    k = 1.0 / g
    for j, kv in fixed.items():
        k[j] = kv
    J = jac(sol.x)
    sc = np.maximum(np.linalg.norm(J, axis=0), 1e-300)
    Js = J / sc
    JtJi = np.linalg.pinv(Js.T @ Js) / np.outer(sc, sc)
    std_g = _cluster_std(J, sol.fun, JtJi, clusters)[:nf]
    sigma2 = float(sol.fun @ sol.fun) / max(J.shape[0] - J.shape[1], 1)
    std_g_iid = np.sqrt(np.maximum(np.diag(JtJi), 0.0) * sigma2)[:nf]
    std, std_iid = np.zeros(n), np.zeros(n)
    std[free] = std_g * k[free] ** 2  # |dK/dg| = 1/g^2 = K^2
    std_iid[free] = std_g_iid * k[free] ** 2
    return k, std, std_iid


def _expand(x: np.ndarray, free: list[int], n: int, fill: dict[int, float] | float) -> np.ndarray:
    """Gains of the free joints -> all n, the fixed ones from ``fill`` (dict or value)."""
    out = np.empty(n)
    for j in range(n):
        out[j] = fill.get(j, np.nan) if isinstance(fill, dict) else fill
    out[free] = x
    return out


def _clusters(t_u: np.ndarray, t_l: np.ndarray, n: int, block: float) -> np.ndarray:
    """Cluster id of every row of the stacked system (rows joint-major within each run)."""
    cu = np.floor((t_u - t_u[0]) / block).astype(int)
    cl = np.floor((t_l - t_l[0]) / block).astype(int) + cu.max() + 1
    # consecutive ids of the non-empty blocks only (a gap in the time stamps leaves
    # empty blocks, which would inflate the cluster count)
    _, ids = np.unique(np.concatenate([cu, cl]), return_inverse=True)
    return np.concatenate([np.tile(ids[: cu.size], n), np.tile(ids[cu.size :], n)])


def _cluster_std(A: np.ndarray, res: np.ndarray, XtXi: np.ndarray, cid: np.ndarray) -> np.ndarray:
    """Cluster-robust (sandwich) standard deviations of the least-squares solution.

    .. math:: V = (A^TA)^{-1}\\Big(\\sum_c A_c^Tr_c\\,r_c^TA_c\\Big)(A^TA)^{-1}

    with the small-sample factor :math:`\\frac{G}{G-1}\\frac{m-1}{m-p}` (G clusters,
    m rows, p unknowns). With fewer than 10 clusters the iid estimate is returned.
    """
    G = int(cid.max()) + 1
    m, k = A.shape
    if G < 10:
        return np.sqrt(np.diag(XtXi) * float(res @ res) / max(m - k, 1))
    S = np.zeros((G, k))
    np.add.at(S, cid, A * res[:, None])
    B = XtXi @ S.T
    var = np.einsum("ig,ig->i", B, B) * (G / (G - 1)) * ((m - 1) / max(m - k, 1))
    return np.sqrt(var)


def _signal_ratio(rhs: np.ndarray, res: np.ndarray, Nu: int, Nl: int, n: int) -> np.ndarray:
    """Per joint: RMS of the known-mass payload torque / RMS residual, loaded run."""
    pay = rhs[n * Nu :].reshape(n, Nl)
    r = res[n * Nu :].reshape(n, Nl)
    num = np.sqrt(np.mean(pay**2, axis=1))
    den = np.sqrt(np.mean(r**2, axis=1))
    return num / np.maximum(den, 1e-300)
