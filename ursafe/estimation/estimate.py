"""Parameter estimation from a processed log (paper §2.1 step 6, §3.2).

``estimate(robot, signals, drive_gains, method)`` builds the base observation
matrix W_b and the torque vector T = stack(K * current) (paper Eq. 5) and solves
by OLS (Eq. 6), WLS, or the physically consistent SDP (Eq. 7-8 through the
base <-> standard bijection). It returns an :class:`IdentifiedModel`.
"""

from __future__ import annotations

import datetime
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from ursafe import __version__
from ursafe.errors import InputError, SolverError
from ursafe.estimation.consistency import consistency_report
from ursafe.estimation.leastsquares import LSResult, estimate_ls
from ursafe.estimation.model_file import IdentifiedModel
from ursafe.estimation.transition import TransitionChoice
from ursafe.model.robot import stack_torque
from ursafe.processing.filtering import Signals
from ursafe.settings.choices import ESTIMATION_METHODS as METHODS

if TYPE_CHECKING:
    from ursafe.model.base import BaseModel
    from ursafe.model.robot import Robot


def urdf_mass_bounds(robot: Robot, fraction: float | None) -> list[tuple[float, float]] | None:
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


def run_weights(residual: np.ndarray, sizes: Sequence[int], n: int) -> np.ndarray:
    """Row weights ``1 / sigma`` per run and joint from a first fit's joint-major residual.

    Each run gets its own noise level (Gautier 1997's per-joint weighting, per run):
    a noisy run does not drown a clean one when several runs are stacked.
    """
    r = residual.reshape(n, -1)
    w = np.empty_like(r)
    a = 0
    for m in sizes:
        sd = np.sqrt(np.mean(r[:, a : a + m] ** 2, axis=1))
        w[:, a : a + m] = 1.0 / np.maximum(sd, 1e-9 * max(float(sd.max()), 1e-300))[:, None]
        a += m
    return w.ravel()


def _transition_choice(
    base: BaseModel,
    sigs: list[Signals],
    taus: list[np.ndarray],
    transition: TransitionChoice | str | None,
    friction_eps: float | None,
    n: int,
) -> TransitionChoice:
    """The Coulomb transitions: chosen on the runs (``"auto"``), the configured
    ``friction_eps`` of every joint (None) or the given choice."""
    from ursafe.estimation.transition import fixed_choice, select_transition

    if isinstance(transition, str):
        if transition != "auto":
            raise InputError(f"transition must be 'auto' or a choice, got {transition!r}")
        return select_transition(base, sigs, taus)
    if transition is None:
        return fixed_choice(n, friction_eps)
    return transition


def _without_stribeck(
    W: np.ndarray,
    T: np.ndarray,
    S: np.ndarray,
    sizes: list[int],
    n: int,
    method: str,
    choice: TransitionChoice,
    sigs: Sequence[Signals] = (),
) -> np.ndarray:
    """``T`` minus the Stribeck term of the columns ``S`` (its amplitudes, linear for the
    chosen vs, fitted by least squares on the stacked runs, weighted except for OLS,
    stored in ``choice.fs``); the rigid-body estimators then see what is left.

    A Stribeck term is static friction above the Coulomb level (``fs >= 0``: friction
    falls from ``fc + fs`` at rest to ``fc`` with speed). A joint whose amplitude comes
    out negative has no Stribeck effect in the data (its low-speed error is something
    else, such as the friction the controller holds at rest): its term is dropped from
    ``choice`` (the reason recorded) and the others are fitted again, as the physically
    consistent estimate bounds ``fv, fc >= 0``.
    """
    from ursafe.estimation.transition import Candidate, stribeck_columns

    while True:
        if not S.size:
            choice.fs = np.zeros(0)
            return T
        Wa = np.column_stack([W, S])
        x, *_ = np.linalg.lstsq(Wa, T, rcond=None)
        w0 = run_weights(T - Wa @ x, sizes, n)
        xw, *_ = np.linalg.lstsq(Wa * w0[:, None], T * w0, rcond=None)
        fs = np.asarray(xw[W.shape[1] :] if method != "ols" else x[W.shape[1] :])
        js = [j for j, c in enumerate(choice.joints) if c.vs]
        # the weighted fit decides for every estimator (one choice for OLS, WLS and pc)
        negative = [j for j, a in zip(js, xw[W.shape[1] :], strict=True) if a < 0]
        if not negative or not sigs:
            choice.fs = fs
            return T - S @ fs
        for j in negative:
            c = choice.joints[j]
            choice.joints[j] = Candidate(c.kind, c.width, None)
            if len(choice.reason) == n:
                choice.reason[j] += (
                    "; Stribeck term dropped: its amplitude came out negative (no static"
                    " friction above the Coulomb level)"
                )
        S = stribeck_columns(choice, sigs, n)


def _least_squares(
    W: np.ndarray,
    T: np.ndarray,
    n: int,
    method: str,
    sizes: list[int],
    names: list[str],
    where: str,
) -> tuple[LSResult, np.ndarray]:
    """OLS, or WLS weighted per run and joint (:func:`run_weights`; one run's WLS is
    the estimator's own): the result and the row weights (ones for OLS)."""
    if method == "ols" or (method == "wls" and len(sizes) == 1):
        return estimate_ls(W, T, n, method, names, where), np.ones_like(T)
    first = estimate_ls(W, T, n, "ols", names, where)
    w = run_weights(T - W @ first.values, sizes, n)
    ls = estimate_ls(W * w[:, None], T * w, n, "ols", names, where)
    ls.residual_rms = np.sqrt(np.mean((T - W @ ls.values).reshape(n, -1) ** 2, axis=1))
    ls.method = method
    return ls, w


def _with_transition(model: IdentifiedModel, choice: TransitionChoice, n: int) -> IdentifiedModel:
    """``model`` with the friction model of the identified transitions (a configured
    one leaves it as it is)."""
    from ursafe.estimation.transition import friction_block

    if choice.source == "config":
        return model
    model = model.with_friction_model(friction_block(choice, model.pi, n))
    model.extra["friction_transition"] = choice.to_dict()
    return model


def estimate(
    robot: Robot,
    sig: Signals | Sequence[Signals],
    drive_gains: np.ndarray | None,
    method: str = "pc",
    base_seed: int = 0,
    base_samples: int = 50,
    friction_eps: float | None = None,
    consistency: str = "physical",
    regularization: float = 1e-3,
    mass_bounds: Sequence[tuple[float | None, float | None]] | None = None,
    where: str = "log",
    provenance: dict[str, Any] | None = None,
    transition: TransitionChoice | str | None = None,
) -> IdentifiedModel:
    """Estimate the dynamic parameters from one or several processed runs.

    Parameters
    ----------
    sig : the processed signals of one run, or a list of runs: their equations
        (paper Eq. 5) are stacked, each run and joint weighted by ``1 / sigma`` of its
        own residual (WLS and pc; OLS is unweighted)
    method : "ols" (Eq. 6), "wls" (per-run, per-joint weighting) or "pc" (SDP with
        Eq. 8 LMIs; "semi-physical" consistency for Eq. 7)
    friction_eps : with ``transition`` None, the Coulomb friction of every joint as
        ``tanh(qd/eps)`` instead of ``sign(qd)`` when > 0 (a configured override;
        None or 0: sign)
    transition : "auto" to identify each joint's Coulomb transition from the data
        (:func:`ursafe.estimation.transition.select_transition`), or a
        :class:`TransitionChoice` found before (e.g. for the drive gains)

    Raises
    ------
    ExcitationError if the data cannot identify the base parameters;
    SolverError if the SDP fails (the OLS result is then in ``exc.fallback``).
    """
    from ursafe.estimation.transition import stack_rows, stribeck_columns

    if method not in METHODS:
        raise InputError(f"estimation method must be one of {METHODS}, got {method!r}")
    sigs = [sig] if isinstance(sig, Signals) else list(sig)
    if not sigs:
        raise InputError("estimate: no identification run given")
    n = robot.n
    base = robot.base(seed=base_seed, n_samples=base_samples)
    taus = [measured_torque(s, drive_gains) for s in sigs]
    choice = _transition_choice(base, sigs, taus, transition, friction_eps, n)
    W = stack_rows([choice.observation_matrix(base, s) for s in sigs], n)
    T = stack_rows([stack_torque(t) for t in taus], n)
    S = stribeck_columns(choice, sigs, n)
    sizes = [s.q.shape[0] for s in sigs]
    T = _without_stribeck(W, T, S, sizes, n, method, choice, sigs)
    ls, w = _least_squares(W, T, n, method, sizes, base.names, where)
    pi_b, std = ls.values, ls.std
    pi = base.to_standard(pi_b)
    extra: dict[str, Any] = {}
    eps_model = (friction_eps or None) if choice.source == "config" else None
    if method == "pc":
        try:
            from ursafe.estimation.sdp import estimate_pc  # cvxpy: loaded when used

            res = estimate_pc(
                W * w[:, None],
                T * w,
                base.mapping,
                n,
                pi_ref=robot.pi_urdf,
                kind=consistency,
                regularization=regularization,
                mass_bounds=mass_bounds,
            )
        except SolverError as exc:
            fallback = _model(robot, base, pi, pi_b, std, ls.cond, drive_gains, "ols", eps_model)
            exc.fallback = _with_transition(fallback, choice, n)  # type: ignore[attr-defined]
            raise
        pi, pi_b = res.pi, res.pi_b
        extra["sdp_status"] = res.status
        extra["ols_residual_rms"] = ls.residual_rms.tolist()
    prov = {
        "ursafe": __version__,
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "samples": int(sum(sizes)),
        "runs": len(sigs),
        "consistency": consistency if method == "pc" else None,
        "regularization": regularization if method == "pc" else None,
        **(provenance or {}),
    }
    model = _model(robot, base, pi, pi_b, std, ls.cond, drive_gains, method, eps_model)
    model.provenance = prov
    model.extra = extra
    return _with_transition(model, choice, n)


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


def _model(
    robot: Robot,
    base: BaseModel,
    pi: np.ndarray,
    pi_b: np.ndarray,
    std: np.ndarray,
    cond: float,
    gains: np.ndarray | None,
    method: str,
    friction_eps: float | None,
) -> IdentifiedModel:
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
        friction_eps=friction_eps,
        urdf=_urdf_ref(robot.chain.source),
        robot_type=robot.chain.name,
        tip=robot.chain.tool_name if robot.chain.tip_chosen else None,
        consistency=consistency_report(np.asarray(pi), robot.n),
    )
