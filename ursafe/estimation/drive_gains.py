"""Drive gains from an unloaded / loaded pair of runs (Gautier & Briot 2014, paper Eq. 9-10).

The same trajectory is run without and with a payload of known mass m_l on the
flange. With currents I_u, I_l instead of torques, the unknowns are the base
parameters pi_b, the payload's unknown inertial parameters pi_lu (its inertia
and first moment, 9 values in the last link's frame) and the drive gains K::

    [ 0           ]   [ W_b(u)  0      -diag(I_u) ] [ pi_b  ]
    [ -W_lk m_l   ] = [ W_b(l)  W_lu   -diag(I_l) ] [ pi_lu ]        (Eq. 10, rearranged)
                                                    [ K     ]

Three solutions are computed: ordinary least squares, total least squares
(Gautier & Briot's answer to the bias of using the same q, qd, qdd on both
sides; it has no constraints and may give negative gains), and the constrained
SDP (cvxpy + Clarabel): physically consistent links (Eq. 8) and payload, J, fv,
fc >= 0 and K > 0. Standard deviations come from the OLS covariance.
"""

from __future__ import annotations

from dataclasses import dataclass, field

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

PAYLOAD_NAMES = ["Ixx_l", "Ixy_l", "Ixz_l", "Iyy_l", "Iyz_l", "Izz_l", "hx_l", "hy_l", "hz_l"]


@dataclass
class DriveGainResult:
    """Drive gains K (N*m/A) with standard deviations and the other unknowns.

    ``methods`` holds every variant's gains: "sdp", "ols", "tls".
    """

    gains: np.ndarray
    std: np.ndarray
    method: str
    payload_mass: float
    payload_params: np.ndarray
    pi_b: np.ndarray
    methods: dict[str, np.ndarray] = field(default_factory=dict)
    cond: float = float("nan")

    def to_dict(self) -> dict:
        return {
            "drive_gains": self.gains.tolist(),
            "drive_gains_std": self.std.tolist(),
            "method": self.method,
            "payload_mass": self.payload_mass,
            "payload_params": dict(zip(PAYLOAD_NAMES, self.payload_params.tolist(), strict=True)),
            "methods": {k: v.tolist() for k, v in self.methods.items()},
            "cond": self.cond,
        }


def _system(robot, base, unloaded: Signals, loaded: Signals, payload_mass: float, eps):
    n = robot.n
    Wu = base.observation_matrix(unloaded.q, unloaded.qd, unloaded.qdd, eps)
    Wl = base.observation_matrix(loaded.q, loaded.qd, loaded.qdd, eps)
    b6 = PARAMS_PER_LINK * (n - 1)
    cols = np.arange(b6, b6 + 10)
    Wpay = robot.observation_matrix(loaded.q, loaded.qd, loaded.qdd, cols, eps)
    Du = _current_block(unloaded.current)
    Dl = _current_block(loaded.current)
    nb = base.n_base
    A = np.block(
        [
            [Wu, np.zeros((Wu.shape[0], 9)), -Du],
            [Wl, Wpay[:, :9], -Dl],
        ]
    )
    rhs = np.concatenate([np.zeros(Wu.shape[0]), -Wpay[:, 9] * payload_mass])
    return A, rhs, nb


def _current_block(current: np.ndarray) -> np.ndarray:
    N, n = current.shape
    D = np.zeros((n * N, n))
    for j in range(n):
        D[j * N : (j + 1) * N, j] = current[:, j]
    return D


def estimate_drive_gains(
    robot,
    base,
    unloaded: Signals,
    loaded: Signals,
    payload_mass: float,
    method: str = "sdp",
    sign_eps: float | None = None,
    pi_ref: np.ndarray | None = None,
    regularization: float = 1e-3,
    min_gain: float = 1e-3,
    mass_bounds: list[tuple[float | None, float | None]] | None = None,
) -> DriveGainResult:
    """Identify drive gains by Gautier & Briot's method (paper Eq. 9-10).

    Parameters
    ----------
    unloaded, loaded : processed signals of the same trajectory without / with the payload
    payload_mass : known payload mass (kg)
    method : which variant to return as ``gains``: "sdp" (default), "ols" or "tls"
    mass_bounds : per-link (lower, upper) mass bounds for the SDP (see
        :func:`ursafe.estimation.estimate.urdf_mass_bounds`)
    """
    if not payload_mass > 0:
        raise InputError(f"drive gains need a payload of known mass > 0 kg, got {payload_mass}")
    if method not in ("sdp", "ols", "tls"):
        raise InputError(f"drive-gain method must be sdp, ols or tls, got {method!r}")
    n = robot.n
    A, rhs, nb = _system(robot, base, unloaded, loaded, payload_mass, sign_eps)
    names = [*base.names, *PAYLOAD_NAMES, *[f"K{j + 1}" for j in range(n)]]
    cond = check_excitation(A, names, "drive-gain experiment (unloaded + loaded)")
    # OLS with covariance
    Q, R = np.linalg.qr(A)
    x_ols = np.linalg.solve(R, Q.T @ rhs)
    res = rhs - A @ x_ols
    dof = A.shape[0] - A.shape[1]
    sigma2 = float(res @ res / dof)
    Rinv = np.linalg.inv(R)
    std = np.sqrt(np.diag(Rinv @ Rinv.T) * sigma2)
    k_ols = x_ols[-n:]
    # TLS on column-scaled [A rhs]
    Ab = np.column_stack([A, rhs])
    sc = np.linalg.norm(Ab, axis=0)
    sc[sc == 0] = 1.0
    _, _, Vt = np.linalg.svd(Ab / sc, full_matrices=False)
    v = Vt[-1] / sc
    x_tls = -v[:-1] / v[-1]
    k_tls = x_tls[-n:]
    # constrained SDP
    Rr, y, _ = reduce_ls(A, rhs)
    scale = max(float(np.linalg.norm(y)), 1e-12)
    K_map = base.mapping
    p = cp.Variable(robot.n_params)
    pl = cp.Variable(10)
    k = cp.Variable(n)
    x = cp.hstack([K_map @ p, pl[:9], k])
    cost = cp.sum_squares(Rr @ x - y) / scale**2
    ref = np.zeros(robot.n_params) if pi_ref is None else pi_ref
    bodies = [PARAMS_PER_LINK * i for i in range(n)]
    cons = link_constraints(p, bodies) + drive_constraints(p, n, mass_bounds)
    cons += link_constraints(pl, [0]) + [pl[9] == payload_mass, k >= min_gain]
    solve_two_stage(cost, p, ref, K_map, cons, regularization, "drive-gain SDP")
    k_sdp = np.asarray(k.value, dtype=float)
    chosen = {"sdp": k_sdp, "ols": k_ols, "tls": k_tls}[method]
    if method == "sdp":
        pi_b = K_map @ np.asarray(p.value)
        pay = np.asarray(pl.value)[:9]
    else:
        xx = x_ols if method == "ols" else x_tls
        pi_b, pay = xx[:nb], xx[nb : nb + 9]
    return DriveGainResult(
        gains=chosen,
        std=std[-n:],
        method=method,
        payload_mass=payload_mass,
        payload_params=pay,
        pi_b=pi_b,
        methods={"sdp": k_sdp, "ols": k_ols, "tls": k_tls},
        cond=cond,
    )
