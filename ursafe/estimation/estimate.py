"""Parameter estimation from a processed log (paper §2.1 step 6, §3.2).

``estimate(robot, signals, drive_gains, method)`` builds the base observation
matrix W_b and the torque vector T = stack(K * current) (paper Eq. 5) and solves
by OLS (Eq. 6), WLS, or the physically consistent SDP (Eq. 7-8 through the
base <-> standard bijection). It returns an :class:`IdentifiedModel`.
"""

from __future__ import annotations

import datetime
from typing import Any

import numpy as np

from ursafe import __version__
from ursafe.errors import InputError, SolverError
from ursafe.estimation.consistency import consistency_report
from ursafe.estimation.leastsquares import estimate_ls
from ursafe.estimation.model_file import IdentifiedModel
from ursafe.estimation.sdp import estimate_pc
from ursafe.model.robot import stack_torque
from ursafe.processing.filtering import Signals

METHODS = ("ols", "wls", "pc")


def urdf_mass_bounds(robot, fraction: float | None) -> list[tuple[float, float]] | None:
    """Per-link mass bounds ``m_urdf (1 -+ fraction)``; None when ``fraction`` is 0/None.

    A prior for the SDP: physical consistency alone lets unidentifiable masses take
    any value the LMIs allow (hundreds of kg when another error, e.g. a drive gain,
    squeezes a link's inertia); the manufacturer's masses within +-50 % rule that out
    without touching the fit of identifiable combinations.
    """
    if not fraction:
        return None
    if not 0 < fraction < 1:
        raise InputError(f"mass_bounds must be a fraction in (0, 1), got {fraction}")
    m = np.asarray(robot.pi_urdf)[9::14]
    return [(float(x * (1 - fraction)), float(x * (1 + fraction))) for x in m]


def measured_torque(sig: Signals, drive_gains: np.ndarray | None) -> np.ndarray:
    """Joint torque: measured torque if the log has it and no gains are given, else K * current."""
    if drive_gains is None:
        if sig.torque is None:
            raise InputError("no drive gains given and the log measures no torque")
        return np.asarray(sig.torque)
    k = np.asarray(drive_gains, dtype=float)
    if k.shape != (sig.current.shape[1],):
        raise InputError(f"drive gains: expected {sig.current.shape[1]} values, got {k.shape}")
    return sig.current * k


def estimate(
    robot,
    sig: Signals,
    drive_gains: np.ndarray | None,
    method: str = "pc",
    base_seed: int = 0,
    base_samples: int = 50,
    sign_eps: float | None = None,
    consistency: str = "physical",
    regularization: float = 1e-3,
    mass_bounds=None,
    where: str = "log",
    provenance: dict[str, Any] | None = None,
) -> IdentifiedModel:
    """Estimate the dynamic parameters from processed signals.

    Parameters
    ----------
    method : "ols" (Eq. 6), "wls" (per-joint weighting) or "pc" (SDP with Eq. 8 LMIs;
        "semi-physical" consistency for Eq. 7)
    sign_eps : Coulomb friction as tanh(qd/eps) instead of sign(qd) when > 0

    Raises
    ------
    ExcitationError if the data cannot identify the base parameters;
    SolverError if the SDP fails (the OLS result is then in ``exc.fallback``).
    """
    if method not in METHODS:
        raise InputError(f"estimation method must be one of {METHODS}, got {method!r}")
    base = robot.base(seed=base_seed, n_samples=base_samples)
    tau = measured_torque(sig, drive_gains)
    W = base.observation_matrix(sig.q, sig.qd, sig.qdd, sign_eps)
    T = stack_torque(tau)
    ls = estimate_ls(W, T, robot.n, "wls" if method == "wls" else "ols", base.names, where)
    pi_b, std = ls.values, ls.std
    pi = base.to_standard(pi_b)
    extra: dict[str, Any] = {}
    if method == "pc":
        w = np.ones_like(T)
        try:
            res = estimate_pc(
                W * w[:, None],
                T * w,
                base.mapping,
                robot.n,
                pi_ref=robot.pi_urdf,
                kind=consistency,
                regularization=regularization,
                mass_bounds=mass_bounds,
            )
        except SolverError as exc:
            fallback = _model(robot, base, pi, pi_b, std, ls.cond, drive_gains, "ols", sign_eps)
            exc.fallback = fallback  # type: ignore[attr-defined]
            raise
        pi, pi_b = res.pi, res.pi_b
        extra["sdp_status"] = res.status
        extra["ols_residual_rms"] = ls.residual_rms.tolist()
    prov = {
        "ursafe": __version__,
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "samples": int(sig.q.shape[0]),
        "consistency": consistency if method == "pc" else None,
        "regularization": regularization if method == "pc" else None,
        **(provenance or {}),
    }
    model = _model(robot, base, pi, pi_b, std, ls.cond, drive_gains, method, sign_eps)
    model.provenance = prov
    model.extra = extra
    return model


def _urdf_ref(source: str) -> str:
    """The URDF as model.json records it: relative to configs/ when it lives there
    (so the file stays valid on another machine), else the path as given."""
    from pathlib import Path

    from ursafe.config import CONFIG_DIR

    p = Path(source).resolve()
    try:
        return str(p.relative_to(CONFIG_DIR.resolve()))
    except ValueError:
        return str(p)


def _model(robot, base, pi, pi_b, std, cond, gains, method, sign_eps) -> IdentifiedModel:
    g = np.ones(robot.n) if gains is None else np.asarray(gains, dtype=float)
    return IdentifiedModel(
        pi=np.asarray(pi),
        drive_gains=g,
        method=method,
        pi_b=np.asarray(pi_b),
        pi_b_std=np.asarray(std),
        base_seed=base.seed,
        base_samples=base.n_samples,
        idx_base=base.idx_base.tolist(),
        base_names=list(base.names),
        cond=float(cond),
        friction_eps=sign_eps,
        urdf=_urdf_ref(robot.chain.source),
        robot=robot.chain.name,
        tip=robot.chain.tool_name if robot.chain.tip_chosen else None,
        consistency=consistency_report(np.asarray(pi), robot.n),
    )
