"""Drive gains from an unloaded / loaded pair of runs (Gautier & Briot 2014, paper Eq. 9-10).

The same trajectory is run without and with a payload of known mass m_l on the
flange. With currents I_u, I_l instead of torques, the unknowns are the base
parameters pi_b, the payload's unknown inertial parameters pi_lu (its inertia
and first moment, 9 values in the last link's frame) and the drive gains K::

    [ 0           ]   [ W_b(u)  0      -diag(I_u) ] [ pi_b  ]
    [ -W_lk m_l   ] = [ W_b(l)  W_lu   -diag(I_l) ] [ pi_lu ]        (Eq. 10, rearranged)
                                                    [ K     ]

Four solutions are computed: ordinary least squares, total least squares
(Gautier & Briot's answer to the bias of using the same q, qd, qdd on both
sides; it has no constraints and may give negative gains), the constrained
SDP (cvxpy + Clarabel): physically consistent links (Eq. 8) and payload, J, fv,
fc >= 0 and K > 0, and (the default) the output-error fit started from the SDP,
which treats the measured current as the noisy side (``I_j = y_j(theta) / K_j``) and
so removes the pull of the other three towards zero gains (:func:`_output_error`).

Standard deviations are cluster-robust (a sandwich estimate over 1 s blocks of
each run): the residuals of filtered 100 Hz-1 kHz signals are strongly correlated
in time and differ from joint to joint, and the textbook sigma^2 (A^T A)^-1, which
assumes independent samples of equal variance, understates the uncertainty of real
gains several times (both are stored). Neither captures a bias: when the payload
hardly changes a joint's torque compared with what the model leaves unexplained,
the least-squares gain of that joint is pulled towards zero (errors in the
current-side "regressor"; the output-error fit removes most of that pull). The
result therefore carries a per-joint payload signal ratio, RMS of the known-mass
payload torque over RMS residual of the loaded run, and a warning for every gain
that is poorly determined (ratio < 3 with a relative standard deviation above 5 %,
or OLS and SDP disagreeing by more than 25 %). A gain known from elsewhere
(datasheet, an earlier experiment) can be fixed: ``fixed={joint: value}``.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import cvxpy as cp
import numpy as np

from ursafe.errors import InputError
from ursafe.estimation.leastsquares import check_excitation
from ursafe.estimation.sdp import (
    drive_constraints,
    link_constraints,
    reduce_ls,
    solve_two_stage,
)
from ursafe.model.symbolic import PARAMS_PER_LINK
from ursafe.processing.filtering import Signals

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from ursafe.estimation.gain_prior import GainPrior
    from ursafe.estimation.transition import TransitionChoice
    from ursafe.model.base import BaseModel
    from ursafe.model.robot import Robot

PAYLOAD_NAMES = ["Ixx_l", "Ixy_l", "Ixz_l", "Iyy_l", "Iyz_l", "Izz_l", "hx_l", "hy_l", "hz_l"]


@dataclass
class DriveGainResult:
    """Drive gains K (N*m/A) with standard deviations and the other unknowns.

    ``methods`` holds every variant's gains: "oe", "sdp", "ols", "tls".
    """

    gains: np.ndarray
    std: np.ndarray
    method: str
    payload_mass: float
    payload_params: np.ndarray
    pi_b: np.ndarray
    methods: dict[str, np.ndarray] = field(default_factory=dict)
    cond: float = float("nan")
    std_iid: np.ndarray = field(default_factory=lambda: np.zeros(0))
    signal_ratio: np.ndarray = field(default_factory=lambda: np.zeros(0))
    fixed: dict[int, float] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    #: per joint where the gain comes from: "data", "prior" or "fixed"
    source: list[str] = field(default_factory=list)
    prior_mean: np.ndarray = field(default_factory=lambda: np.zeros(0))
    prior_std: np.ndarray = field(default_factory=lambda: np.zeros(0))
    prior_source: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {
            "drive_gains": self.gains.tolist(),
            "drive_gains_std": self.std.tolist(),
            "drive_gains_source": list(self.source),
            "prior": {
                "mean": self.prior_mean.tolist(),
                "std": self.prior_std.tolist(),
                "source": self.prior_source,
            }
            if self.prior_mean.size
            else None,
            "drive_gains_std_iid": self.std_iid.tolist(),
            "payload_signal_ratio": self.signal_ratio.tolist(),
            "fixed": {str(j + 1): v for j, v in self.fixed.items()},
            "warnings": list(self.warnings),
            "method": self.method,
            "payload_mass": self.payload_mass,
            "payload_params": dict(zip(PAYLOAD_NAMES, self.payload_params.tolist(), strict=True)),
            "methods": {k: v.tolist() for k, v in self.methods.items()},
            "cond": self.cond,
        }


def read_gains_file(
    path: str | os.PathLike[str] | None,
) -> tuple[np.ndarray | None, np.ndarray | None, list[str]]:
    """``(gains, std, sources)`` of a ``gains.json`` (:meth:`DriveGainResult.to_dict`).

    ``std`` is NaN where the file has none, ``sources`` empty when it names none;
    ``(None, None, [])`` without a file. Gains must be positive finite numbers
    (:class:`InputError` otherwise, as for a file without ``drive_gains``).
    """
    if path is None:
        return None, None, []
    from ursafe.io import read_json

    d = read_json(path, "drive-gains file")
    if not isinstance(d, dict) or "drive_gains" not in d:
        raise InputError(f"{path}: no 'drive_gains' in the drive-gains file")
    k = np.asarray(d["drive_gains"], dtype=float)
    if k.ndim != 1 or not np.all(np.isfinite(k)) or np.any(k <= 0):
        raise InputError(f"{path}: drive gains must be positive finite numbers, got {k}")
    std = np.asarray(d.get("drive_gains_std") or np.full(k.shape, np.nan), dtype=float)
    return k, std, list(d.get("drive_gains_source") or [])


def known_payload(
    robot: Robot,
    payload_mass: float,
    payload_com: ArrayLike | None = None,
    payload_inertia: ArrayLike | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The payload's known parameters in the last link's frame and which ones are unknown.

    Returns ``(p_known (10,), unknown (bool mask of the 10))``: the mass is always known;
    the centre of mass (tool-flange frame, as the UR controller's ``payload_cog``) makes
    the first moments known; the inertia about the centre of mass (tool-frame axes)
    makes the inertia known. Without a centre of mass the first moments and the inertia
    are unknowns (the paper's Eq. 10).
    """
    from ursafe.model import payload_params

    mask = np.zeros(10, dtype=bool)
    if payload_com is None:
        mask[:9] = True
        com = np.zeros(3)
    else:
        com = np.asarray(payload_com, dtype=float)
        if com.shape != (3,) or not np.all(np.isfinite(com)) or np.max(np.abs(com)) > 2.0:
            raise InputError(f"payload centre of mass: expected 3 numbers in m, got {payload_com}")
        mask[:6] = payload_inertia is None
    inertia = None if payload_inertia is None else np.asarray(payload_inertia, dtype=float)
    if inertia is not None and inertia.shape != (3, 3):
        raise InputError(f"payload inertia: expected a 3x3 matrix, got shape {inertia.shape}")
    pk = payload_params(
        payload_mass, com, inertia, tool_R=robot.chain.tool_R, tool_p=robot.chain.tool_p
    )
    pk[mask] = 0.0
    return pk, mask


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


def estimate_drive_gains(
    robot: Robot,
    base: BaseModel,
    unloaded: Signals,
    loaded: Signals,
    payload_mass: float,
    method: str = "oe",
    friction_eps: float | None = None,
    pi_ref: np.ndarray | None = None,
    regularization: float = 1e-3,
    min_gain: float = 1e-3,
    mass_bounds: Sequence[tuple[float | None, float | None]] | None = None,
    fixed: dict[int, float] | None = None,
    block_seconds: float = 1.0,
    payload_com: ArrayLike | None = None,
    payload_inertia: ArrayLike | None = None,
    transition: TransitionChoice | None = None,
    prior: GainPrior | None = None,
) -> DriveGainResult:
    """Identify drive gains by Gautier & Briot's method (paper Eq. 9-10).

    Parameters
    ----------
    unloaded, loaded : processed signals of the same trajectory without / with the payload
    payload_mass : known payload mass (kg)
    method : which variant to return as ``gains``: "oe" (default: output error, the
        current as the noisy side, started from the SDP; :func:`_output_error`), "sdp"
        (the constrained least squares of Eq. 10), "ols" or "tls"
    friction_eps : the Coulomb transition ``tanh(qd/eps)`` of every joint (when
        ``transition`` is None)
    mass_bounds : per-link (lower, upper) mass bounds for the SDP (see
        :func:`ursafe.estimation.estimate.urdf_mass_bounds`)
    fixed : {0-based joint: gain} gains known beforehand; they are not estimated
        (their standard deviation is 0) and every variant uses them
    block_seconds : length of the time blocks of the cluster-robust covariance
    payload_com : the payload's centre of mass in the tool-flange frame [m] (RTDE's
        ``payload_cog``); None: unknown (estimated, and joint 6 sees no known torque)
    payload_inertia : 3x3 inertia about the centre of mass [kg m^2]; None: unknown
    transition : per-joint Coulomb transitions
        (:class:`ursafe.estimation.transition.TransitionChoice`)
    prior : a :class:`ursafe.estimation.gain_prior.GainPrior`: gains the experiment
        cannot determine come from it, the others are combined with it (sources in
        ``result.source``); None: every gain from the data (the paper's method)
    """
    from ursafe.estimation.gain_prior import check_against_prior, combine, undetermined
    from ursafe.estimation.transition import fixed_choice

    if not payload_mass > 0:
        raise InputError(f"drive gains need a payload of known mass > 0 kg, got {payload_mass}")
    if method not in METHODS:
        raise InputError(f"drive-gain method must be one of {', '.join(METHODS)}, got {method!r}")
    n = robot.n
    fixed = _check_fixed(fixed, n, min_gain)
    if not block_seconds > 0:
        raise InputError(f"block_seconds must be > 0, got {block_seconds}")
    if transition is None:
        transition = fixed_choice(n, friction_eps)
    p_known, unknown = known_payload(robot, payload_mass, payload_com, payload_inertia)
    system = _system(robot, base, unloaded, loaded, p_known, unknown, transition)
    args = (robot, base, unloaded, loaded, payload_mass, method, pi_ref, regularization)
    kw: dict[str, Any] = dict(
        min_gain=min_gain, mass_bounds=mass_bounds, block_seconds=block_seconds
    )
    res = _solve(*args, system, p_known, unknown, fixed, **kw)
    if prior is None:
        res.source = ["fixed" if j in fixed else "data" for j in range(n)]
        return res
    undet = undetermined(res.signal_ratio, prior, fixed)
    det = [j for j in range(n) if j not in undet and j not in fixed]
    check_against_prior(res.methods["ols"], prior, det, payload_mass)
    post = combine(res.gains, res.std, prior, res.signal_ratio, fixed)
    if undet:
        # solve again with the undetermined gains at their prior: the other unknowns
        # must not absorb a gain that least squares pulled towards 0
        fixed2 = {**fixed, **{j: float(post.gains[j]) for j in undet}}
        if len(fixed2) < n:
            res2 = _solve(*args, system, p_known, unknown, fixed2, **kw)
            res2.signal_ratio = res.signal_ratio
            post = combine(res2.gains, res2.std, prior, res.signal_ratio, fixed)
            res2.methods["data_only"] = res.gains
            res = res2
        res.fixed = dict(fixed)
    res.gains = post.gains
    res.std = post.std
    res.source = post.source
    res.prior_mean = post.prior_mean
    res.prior_std = post.prior_std
    res.prior_source = prior.source
    res.warnings = [w for w in res.warnings if not any(f"joint {j + 1} " in w for j in undet)]
    for j in undet:
        res.warnings.append(
            f"drive gain of joint {j + 1} is not determined by this experiment (payload"
            f" signal ratio {res.signal_ratio[j]:.2g} < {prior.min_signal_ratio:g}): it comes"
            f" from the prior, {post.gains[j]:.4g} +- {post.std[j]:.2g} N*m/A"
        )
    res.warnings += [f"drive-gain prior of {x}" for x in post.notes]
    return res


def _solve(
    robot: Robot,
    base: BaseModel,
    unloaded: Signals,
    loaded: Signals,
    payload_mass: float,
    method: str,
    pi_ref: np.ndarray | None,
    regularization: float,
    system: tuple[np.ndarray, np.ndarray, int],
    p_known: np.ndarray,
    unknown: np.ndarray,
    fixed: dict[int, float],
    min_gain: float,
    mass_bounds: Sequence[tuple[float | None, float | None]] | None,
    block_seconds: float,
) -> DriveGainResult:
    n = robot.n
    A_full, rhs, nb = system
    ku = int(np.sum(unknown))
    n_s = A_full.shape[1] - (nb + ku + n)
    pay_names = [nm for nm, u in zip(PAYLOAD_NAMES, unknown[:9], strict=True) if u]
    names = [
        *base.names,
        *pay_names,
        *[f"K{j + 1}" for j in range(n)],
        *[f"fs{k + 1}" for k in range(n_s)],
    ]
    rhs_full = rhs
    k0 = nb + ku
    # fixed gains: their current columns move to the right-hand side
    free_k = [j for j in range(n) if j not in fixed]
    keep = list(range(k0)) + [k0 + j for j in free_k] + list(range(k0 + n, k0 + n + n_s))
    for j, kv in fixed.items():
        rhs = rhs - A_full[:, k0 + j] * kv
    A = A_full[:, keep]
    names = [names[i] for i in keep]
    cond = check_excitation(A, names, "drive-gain experiment (unloaded + loaded)")
    kf = slice(k0, k0 + len(free_k))
    # OLS with covariance
    Q, R = np.linalg.qr(A)
    x_ols = np.linalg.solve(R, Q.T @ rhs)
    res = rhs - A @ x_ols
    dof = A.shape[0] - A.shape[1]
    sigma2 = float(res @ res / dof)
    Rinv = np.linalg.inv(R)
    XtXi = Rinv @ Rinv.T
    std_iid = _expand(np.sqrt(np.diag(XtXi) * sigma2)[kf], free_k, n, 0.0)
    clusters = _clusters(unloaded.t, loaded.t, n, block_seconds)
    std = _expand(_cluster_std(A, res, XtXi, clusters)[kf], free_k, n, 0.0)
    k_ols = _expand(x_ols[kf], free_k, n, fixed)
    # TLS on column-scaled [A rhs]
    Ab = np.column_stack([A, rhs])
    sc = np.linalg.norm(Ab, axis=0)
    sc[sc == 0] = 1.0
    _, _, Vt = np.linalg.svd(Ab / sc, full_matrices=False)
    v = Vt[-1] / sc
    x_tls = -v[:-1] / v[-1]
    k_tls = _expand(x_tls[kf], free_k, n, fixed)
    # constrained SDP
    Rr, y, _ = reduce_ls(A_full, rhs_full)
    scale = max(float(np.linalg.norm(y)), 1e-12)
    K_map = base.mapping
    p = cp.Variable(robot.n_params)
    pl = cp.Variable(10)
    k = cp.Variable(n)
    parts = [K_map @ p, pl[np.flatnonzero(unknown)]] if ku else [K_map @ p]
    parts.append(k)
    if n_s:
        fsv = cp.Variable(n_s)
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
    # output error, started from the SDP: the current is the noisy side (see _output_error)
    methods = {"sdp": k_sdp, "ols": k_ols, "tls": k_tls}
    oe_failed = False
    if method == "oe":
        x_sdp = np.concatenate(
            [K_map @ np.asarray(p.value), np.asarray(pl.value)[np.flatnonzero(unknown)], k_sdp]
            + ([np.asarray(fsv.value)] if n_s else [])
        )
        nu, nl = unloaded.q.shape[0], loaded.q.shape[0]
        row_joint = np.concatenate([np.repeat(np.arange(n), nu), np.repeat(np.arange(n), nl)])
        k_oe, std_oe, std_oe_iid = _output_error(
            A_full, rhs_full, k0, row_joint, fixed, x_sdp, clusters
        )
        oe_failed = not np.all(np.isfinite(k_oe))
        if oe_failed:  # said in the warnings; the SDP's gains are the result
            method = "sdp"
        else:
            methods["oe"] = k_oe
            std, std_iid = std_oe, std_oe_iid
    chosen = methods[method]
    if method in ("sdp", "oe"):  # the output error keeps the SDP's base parameters
        pi_b = K_map @ np.asarray(p.value)
        pay_full = np.asarray(pl.value)
    else:
        xx = x_ols if method == "ols" else x_tls
        pi_b = xx[:nb]
        pay_full = p_known.copy()
        pay_full[np.flatnonzero(unknown)] = xx[nb : nb + ku]
    ratio = _signal_ratio(rhs_full, res, unloaded.q.shape[0], loaded.q.shape[0], n)
    return DriveGainResult(
        gains=chosen,
        std=std,
        method=method,
        payload_mass=payload_mass,
        payload_params=np.asarray(pay_full)[:9],
        pi_b=pi_b,
        methods=methods,
        cond=cond,
        std_iid=std_iid,
        signal_ratio=ratio,
        fixed=fixed,
        warnings=_warnings(methods, ratio, std, fixed, method)
        + (
            [
                "the drive-gain output-error fit did not converge to positive gains:"
                " the SDP's gains are used (method sdp)"
            ]
            if oe_failed
            else []
        ),
    )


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


#: the variants :func:`estimate_drive_gains` computes (``method`` picks the returned one)
METHODS = ("oe", "sdp", "ols", "tls")
#: how progress lines name the methods
METHOD_LABELS = {"oe": "output-error", "sdp": "SDP", "ols": "OLS", "tls": "TLS"}

#: a gain is reported as poorly determined below this payload signal ratio ...
MIN_SIGNAL_RATIO = 3.0
#: ... with a robust relative standard deviation above this, or when ...
MAX_REL_STD = 0.05
#: ... the OLS and SDP gains differ by more than this fraction
MAX_METHOD_SPREAD = 0.25


def parse_fixed_gains(
    spec: Mapping[Any, Any] | Sequence[Any], where: str, n: int | None = None
) -> dict[int, float]:
    """Fixed gains from ``["1=10.0", ...]`` (CLI) or ``{"1": 10.0}`` (TOML), 1-based joints.

    Returns ``{0-based joint: gain}``; a malformed entry (or, given the number of
    joints ``n``, a joint that does not exist or a non-positive gain) is an error
    naming ``where``.
    """
    items = list(spec.items()) if isinstance(spec, dict) else []
    if not isinstance(spec, dict):
        for s in spec:
            if "=" not in str(s):
                raise InputError(f"{where}: expected J=VALUE (e.g. 1=10.0), got {s!r}")
            joint, value = str(s).split("=", 1)
            items.append((joint, value))
    out: dict[int, float] = {}
    for j, v in items:
        try:
            if isinstance(v, bool):
                raise TypeError
            jj, vv = int(str(j).strip()), float(v)
        except (TypeError, ValueError):
            raise InputError(f"{where}: expected joint=gain numbers, got {j!r}={v!r}") from None
        if jj < 1:
            raise InputError(f"{where}: joints are numbered from 1, got {jj}")
        if jj - 1 in out:
            raise InputError(f"{where}: joint {jj} given twice")
        out[jj - 1] = vv
    if n is not None:
        try:
            _check_fixed(out, n)
        except InputError as exc:
            raise InputError(f"{where}: {exc}") from None
    return out


def _check_fixed(fixed: dict[int, float] | None, n: int, min_gain: float = 0.0) -> dict[int, float]:
    out: dict[int, float] = {}
    for j, v in (fixed or {}).items():
        if not (isinstance(j, int | np.integer) and 0 <= j < n):
            raise InputError(
                f"fixed drive gain: joint {j + 1 if isinstance(j, int) else j!r} does not"
                f" exist (the robot has {n} joints)"
            )
        if not (np.isfinite(v) and v > max(min_gain, 0.0)):
            raise InputError(f"fixed drive gain of joint {j + 1}: {v!r} is not a positive number")
        out[int(j)] = float(v)
    if len(out) == n:
        raise InputError("every drive gain is fixed: there is nothing to identify")
    return out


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


def _warnings(
    methods: dict[str, np.ndarray],
    ratio: np.ndarray,
    std: np.ndarray,
    fixed: dict[int, float],
    method: str = "sdp",
) -> list[str]:
    """One message per poorly determined gain (TLS, unconstrained, is shown, not judged).

    Poorly determined: OLS and SDP differ by more than MAX_METHOD_SPREAD (with the
    output error the returned gain and the SDP's too), or the payload signal ratio is
    below MIN_SIGNAL_RATIO and the robust relative standard deviation (of the returned
    ``method``'s gain) above MAX_REL_STD (a joint the known mass does not act on can
    still be pinned by the joints it shares parameters with; then its std is small).
    """
    out = []
    for j in range(ratio.shape[0]):
        if j in fixed:
            continue
        k_ols, k_tls, k_sdp = (float(methods[m][j]) for m in ("ols", "tls", "sdp"))
        k = float(methods[method][j])
        spread = abs(k_ols - k_sdp) / max(abs(k_sdp), 1e-12)
        rel_std = float(std[j]) / max(abs(k), 1e-12)
        why = []
        if ratio[j] < MIN_SIGNAL_RATIO and rel_std > MAX_REL_STD:
            why.append(
                f"the payload's known mass changes its torque by only {ratio[j]:.2g}x what"
                " the model leaves unexplained (least squares then pulls the gain towards 0)"
                if ratio[j] > 1e-6
                else "the payload's known mass does not act on this joint (only its unknown"
                " inertia does)"
            )
            why.append(f"relative standard deviation {100 * rel_std:.0f} %")
        if spread > MAX_METHOD_SPREAD:
            why.append(f"OLS and SDP differ by {100 * spread:.0f} %")
        if method == "oe" and abs(k - k_sdp) / max(abs(k_sdp), 1e-12) > MAX_METHOD_SPREAD:
            why.append(f"the output error and the SDP differ by {100 * abs(k / k_sdp - 1):.0f} %")
        if why:
            listed = f"OLS / TLS / SDP: {k_ols:.3g} / {k_tls:.3g} / {k_sdp:.3g}"
            if method == "oe":
                listed = f"OLS / TLS / SDP / OE: {k_ols:.3g} / {k_tls:.3g} / {k_sdp:.3g} / {k:.3g}"
            out.append(
                f"drive gain of joint {j + 1} is poorly determined by this experiment: "
                + "; ".join(why)
                + f" ({listed}). Use a"
                " heavier or more offset payload or a trajectory that moves this joint"
                f" more, or fix the gain if it is known (--fix-gain {j + 1}=VALUE)"
            )
    return out


def drive_gains_from_config(
    robot: Robot,
    base: BaseModel,
    unloaded: Signals,
    loaded: Signals,
    payload_mass: float,
    estimation: dict[str, Any],
    payload_com: ArrayLike | None = None,
    say: Callable[[str], None] | None = None,
    transition_runs: Sequence[Signals] | None = None,
) -> DriveGainResult:
    """Step 6a of ``ursafe identify`` with the config's ``[estimation]`` settings.

    The Coulomb transitions of the drive-gain problem are chosen on ``transition_runs``
    (default: the unloaded run; ``ursafe identify`` adds its simulated slow run, whose
    reversals resolve them) with the prior's gains
    (:func:`~ursafe.estimation.settings.early_transition`), then
    :func:`estimate_drive_gains` (``drive_gain_method``, ``mass_bounds``,
    ``fixed_drive_gains``, ``[estimation.drive_gain_prior]``) on the processed pair;
    ``say`` gets the progress of the transition search (a line per joint and sweep, with
    the time left), a line before the gains' fit and after it, and each warning. Check
    the pair first (:func:`~ursafe.estimation.payload_pair.check_pair`).
    """
    dg, _ = _fit_pair(
        robot,
        base,
        unloaded,
        loaded,
        payload_mass,
        estimation,
        payload_com=payload_com,
        say=say,
        transition_runs=transition_runs,
    )
    return dg


def drive_gains_of_logs(
    unloaded: str | os.PathLike[str],
    loaded: str | os.PathLike[str],
    payload_mass: float,
    cfg: dict[str, Any],
    output: str | os.PathLike[str],
    *,
    payload_com: str | None = None,
    payload_inertia: str | None = None,
    method: str | None = None,
    fixed: Sequence[str] = (),
    use_prior: bool = True,
    say: Callable[[str], None] | None = None,
) -> tuple[DriveGainResult, dict[str, Any]]:
    """``ursafe drive-gains``: the drive gains of an unloaded / loaded pair of logs,
    written to ``output`` (``gains.json``); returns the result and the file's content.

    The same fit as :func:`drive_gains_from_config` (step 6a of ``ursafe identify``),
    with the command's overrides: ``method`` (None: ``[estimation] drive_gain_method``),
    ``fixed`` (``J=VALUE`` entries of ``--fix-gain``; none: ``[estimation]
    fixed_drive_gains``), ``payload_com`` (``X,Y,Z``; None: ``[identify] payload_com``,
    else the loaded log's record), ``payload_inertia`` (``IXX,IYY,IZZ[,IXY,IXZ,IYZ]``;
    None: estimated) and ``use_prior`` (False: every gain from the data). A raw log is
    processed with the config's ``[processing]`` settings; the pair is checked
    (:func:`~ursafe.estimation.payload_pair.check_pair`). ``say`` gets the progress
    lines and, after the file is written, each warning.
    """
    from ursafe.estimation.payload_pair import check_pair, parse_com, parse_inertia
    from ursafe.io import write_json
    from ursafe.model import load_robot_config
    from ursafe.processing.filtering import signals
    from ursafe.processing.load import load_processed

    e = cfg.get("estimation", {})
    method = method or e.get("drive_gain_method", "oe")
    robot = load_robot_config(cfg)
    if fixed:
        fixed_gains = parse_fixed_gains(list(fixed), "--fix-gain", robot.n)
    else:
        fixed_gains = parse_fixed_gains(
            e.get("fixed_drive_gains", {}), "[estimation] fixed_drive_gains", robot.n
        )
    com = parse_com(payload_com) if payload_com else _config_com(cfg)
    inertia = parse_inertia(payload_inertia)
    base = robot.base(cfg["model"].get("base_seed", 0), cfg["model"].get("base_samples", 50))
    lu = load_processed(unloaded, cfg.get("processing"), say)
    ll = load_processed(loaded, cfg.get("processing"), say, payload_mass)
    com = check_pair(lu, ll, unloaded, loaded, payload_mass, com)
    su = signals(lu, str(unloaded))
    sl = signals(ll, str(loaded))
    res, trans = _fit_pair(
        robot,
        base,
        su,
        sl,
        payload_mass,
        e,
        payload_com=com,
        payload_inertia=inertia,
        method=method,
        fixed=fixed_gains,
        use_prior=use_prior,
        say=say,
        command=True,
    )
    d = res.to_dict()
    d["inputs"] = {"unloaded": str(unloaded), "loaded": str(loaded)}
    d["payload_com"] = com
    d["friction_transition"] = trans.to_dict()
    write_json(output, d)
    if say is not None:
        for w in res.warnings:
            say(f"warning: {w}")
    return res, d


def _config_com(cfg: dict[str, Any]) -> list[float] | None:
    """``[identify] payload_com`` of the config, or None."""
    from ursafe.estimation.payload_pair import parse_com

    v = cfg.get("identify", {}).get("payload_com") or None
    if v is None:
        return None
    return parse_com(",".join(str(x) for x in v), "[identify] payload_com")


def _fit_pair(
    robot: Robot,
    base: BaseModel,
    unloaded: Signals,
    loaded: Signals,
    payload_mass: float,
    estimation: dict[str, Any],
    *,
    payload_com: ArrayLike | None = None,
    payload_inertia: ArrayLike | None = None,
    method: str | None = None,
    fixed: dict[int, float] | None = None,
    use_prior: bool = True,
    transition_runs: Sequence[Signals] | None = None,
    say: Callable[[str], None] | None = None,
    command: bool = False,
) -> tuple[DriveGainResult, TransitionChoice]:
    """The drive-gain step shared by ``ursafe identify`` (:func:`drive_gains_from_config`)
    and ``ursafe drive-gains`` (:func:`drive_gains_of_logs`): the Coulomb transitions
    chosen with the prior's gains, then :func:`estimate_drive_gains`. ``method``,
    ``fixed``: None = the config's. ``command``: the progress lines of the command (a
    line before the search and before the fit; the caller reports the warnings),
    otherwise those of a workflow's step (indented: before and after the fit, with its
    time, and each warning).
    """
    import time

    from ursafe.estimation.estimate import urdf_mass_bounds
    from ursafe.estimation.settings import early_transition, gain_prior

    ec = estimation
    prior = gain_prior(ec, robot.n)
    if command and say is not None:
        say("identifying the Coulomb transitions on the unloaded run ...")
    early = early_transition(base, list(transition_runs or [unloaded]), ec, prior, say)
    method = method or ec.get("drive_gain_method", "oe")
    t0 = time.perf_counter()
    if say is not None:
        if command:
            say(
                "solving the drive-gain problem (OLS, TLS, SDP"
                + (", output error" if method == "oe" else "")
                + ") ..."
            )
        else:
            say(
                f"  drive gains: {METHOD_LABELS.get(method, method)} fit of the unloaded"
                " / loaded pair"
            )
    dg = estimate_drive_gains(
        robot,
        base,
        unloaded,
        loaded,
        payload_mass,
        method,
        None,
        robot.pi_urdf,
        mass_bounds=urdf_mass_bounds(robot, ec.get("mass_bounds", 0.0)),
        fixed=fixed
        if fixed is not None
        else parse_fixed_gains(
            ec.get("fixed_drive_gains", {}), "[estimation] fixed_drive_gains", robot.n
        ),
        payload_com=payload_com,
        payload_inertia=payload_inertia,
        transition=early,
        prior=prior if use_prior else None,
    )
    if say is not None and not command:
        say(f"  drive gains: done in {time.perf_counter() - t0:.1f} s")
        for w in dg.warnings:
            say(f"  warning: {w}")
    return dg, early
