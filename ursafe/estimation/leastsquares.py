"""Step 6 of the identification: least-squares estimation (paper Eq. 5-6).

OLS ``pi_b = (W_b^T W_b)^-1 W_b^T T`` (Eq. 6) and WLS with per-joint noise
weighting (Gautier 1997: each joint's rows divided by that joint's residual
standard deviation from a first OLS pass). Standard deviations follow from
``sigma^2 (W^T W)^-1`` with ``sigma^2 = ||T - W pi||^2 / (m - p)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ursafe.errors import ExcitationError

#: Above this condition number of the column-scaled W the data cannot identify the model.
MAX_COND = 1e6


@dataclass
class LSResult:
    """Result of a least-squares estimate.

    Attributes
    ----------
    values : (p,) estimated parameters
    std : (p,) standard deviations
    sigma2 : residual variance (weighted problem)
    cond : condition number of W (paper: cond(W_b))
    residual_rms : per-joint RMS of T - W pi (unweighted), (n,)
    method : "ols" or "wls"
    joint_sigma : per-joint residual std used as weights (WLS), (n,)
    """

    values: np.ndarray
    std: np.ndarray
    sigma2: float
    cond: float
    residual_rms: np.ndarray
    method: str
    joint_sigma: np.ndarray = field(default_factory=lambda: np.zeros(0))


def check_excitation(W: np.ndarray, names: list[str] | None = None, where: str = "data") -> float:
    """Condition number of W; raises :class:`ExcitationError` when it cannot identify.

    Columns are scaled to unit norm first so that the check does not depend on
    units; an all-zero column (a parameter the motion never excites) is reported
    by name.
    """
    norms = np.linalg.norm(W, axis=0)
    scale = norms.max() if norms.size else 1.0
    dead = np.flatnonzero(norms <= 1e-9 * max(scale, 1e-300))
    if dead.size:
        cols = [names[i] if names else str(i) for i in dead[:8]]
        more = "" if dead.size <= 8 else f" and {dead.size - 8} more"
        raise ExcitationError(
            f"{where}: insufficient excitation: cond(W_b) = inf, the motion does not excite"
            f" {', '.join(cols)}{more} (a static log or too few joints moving?)"
        )
    s = np.linalg.svd(W / norms, compute_uv=False)
    cond_scaled = s[0] / s[-1] if s[-1] > 0 else np.inf
    if not np.isfinite(cond_scaled) or cond_scaled > MAX_COND:
        raise ExcitationError(
            f"{where}: insufficient excitation: cond(W_b) = {cond_scaled:.3g} after column"
            f" scaling (limit {MAX_COND:.0e}); excite every joint (an optimised trajectory)"
        )
    s_raw = np.linalg.svd(W, compute_uv=False)
    return float(s_raw[0] / s_raw[-1])


def _solve(W: np.ndarray, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    Q, R = np.linalg.qr(W)
    x = np.linalg.solve(R, Q.T @ T)
    Rinv = np.linalg.inv(R)
    return x, Rinv @ Rinv.T


def estimate_ls(
    W: np.ndarray,
    T: np.ndarray,
    n_joints: int,
    method: str = "ols",
    names: list[str] | None = None,
    where: str = "data",
) -> LSResult:
    """OLS (paper Eq. 6) or per-joint weighted least squares.

    Parameters
    ----------
    W : (n_joints * N, p) observation matrix, rows grouped by joint (paper Eq. 5)
    T : (n_joints * N,) torques stacked the same way
    method : "ols" or "wls"
    """
    if method not in ("ols", "wls"):
        raise ValueError(f"method must be 'ols' or 'wls', got {method!r}")
    m, p = W.shape
    if m <= p:
        raise ExcitationError(f"{where}: {m} equations for {p} unknowns")
    cond = check_excitation(W, names, where)
    x, cov = _solve(W, T)
    res = T - W @ x
    joint_res = res.reshape(n_joints, -1)
    rms = np.sqrt(np.mean(joint_res**2, axis=1))
    if method == "ols":
        sigma2 = float(res @ res / (m - p))
        return LSResult(x, np.sqrt(np.diag(cov) * sigma2), sigma2, cond, rms, "ols")
    sig = np.sqrt(np.sum(joint_res**2, axis=1) / (joint_res.shape[1] - p / n_joints))
    sig = np.maximum(sig, 1e-12 * max(sig.max(), 1e-300))
    w = np.repeat(1.0 / sig, joint_res.shape[1])
    xw, covw = _solve(W * w[:, None], T * w)
    resw = (T - W @ xw) * w
    sigma2 = float(resw @ resw / (m - p))
    rms_w = np.sqrt(np.mean((T - W @ xw).reshape(n_joints, -1) ** 2, axis=1))
    return LSResult(xw, np.sqrt(np.diag(covw) * sigma2), sigma2, cond, rms_w, "wls", sig)
