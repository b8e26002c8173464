"""The payload on the flange, estimated from a short motion and checked against its declaration.

A wrong payload setting (mass or centre of mass on the pendant) is the commonest cause
of false protective stops: every model-based observer then sees the payload's missing
gravity and inertia as an external torque. With the identified model of the unloaded
robot (``model.json``) a log of any motion with the payload on gives the payload's ten
inertial parameters by linear least squares: the payload adds to the last link only
(paper Eq. 3), so

.. math:: \\tau_m - \\hat\\tau_0(q, \\dot q, \\ddot q) = Y_6(q, \\dot q, \\ddot q)\\,
          \\Delta\\pi_6 + e

with :math:`\\tau_m = K i` the measured torque (drive gains of the model),
:math:`\\hat\\tau_0` the model's own prediction (rigid body and friction, filtered like
the current as in the validation) and :math:`Y_6` the ten rigid-body columns of the
last link in the generated regressor (:meth:`ursafe.model.Robot.regressor_T`):
:math:`\\Delta\\pi_6 = [I_{xx}\\,I_{xy}\\,I_{xz}\\,I_{yy}\\,I_{yz}\\,I_{zz}\\;h_x\\,h_y\\,h_z\\;m]`
in the last link's frame, the inertia about the link origin.

The fit is weighted per joint (1 / RMS residual of a first fit). Standard deviations are
cluster-robust (a sandwich over time blocks of ``block`` seconds, all joints of a block
in one cluster): the residual of 10 Hz-filtered signals is correlated over tens of
samples, and the textbook :math:`\\sigma^2 (A^TA)^{-1}` would understate the uncertainty
several times. The centre of mass :math:`c = h / m` (tool0 frame) and the inertia about
it, :math:`I_c = I_o - (|h|^2 1 - h h^T) / m`, get theirs by first-order error
propagation. An inertia element counts as identified when its standard deviation is
below ``inertia_rel_std`` of the payload's mean principal moment (a third of the trace of
the estimated :math:`I_c`); a short motion rarely excites the inertia of a compact
payload (a 5 kg sphere of 5 cm radius has 0.005 kg m^2), and then the result says it is
not identifiable instead of printing a number.
If the ten columns are rank-deficient together (the motion does not excite the
inertia at all) the payload is fitted as a point mass (mass and first moment, the
inertia about the centre of mass zero); if the mass and first moment are not
determined either, it is an :class:`~ursafe.errors.ExcitationError` (exit 4).

The comparison with the declared payload (the log's ``payload_mass`` / ``payload_com``
attributes or the caller's values) judges each of mass and centre of mass twice: is the
difference *significant* (more than ``z`` standard deviations of the estimate) and is
it *material* (more than the tolerance, ``mass_tol`` kg or ``mass_rel_tol`` of the
declared mass, ``com_tol`` m)? The verdict is ``"wrong"`` when one is both,
``"consistent"`` when neither is wrong and the estimate is precise enough to have seen a
material error (``z`` standard deviations within the tolerance), else
``"inconclusive"``; ``"not declared"`` when there is nothing to compare with. The
standard deviations hold the noise, not a model error: the tolerance is what keeps a
precise estimate with a small model bias from calling a right setting wrong.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ursafe.errors import ExcitationError, InputError
from ursafe.estimation.payload_fit import MAX_COND as MAX_COND
from ursafe.estimation.payload_fit import (
    PayloadFit,
    PayloadSystem,
    _jacobian,
    _tool,
    fit_payload,
    payload_from_params,
    payload_system,
)
from ursafe.model.payload import Payload, log_payload

if TYPE_CHECKING:
    from ursafe.estimation.model_file import IdentifiedModel
    from ursafe.experiment.log import Log
    from ursafe.model.robot import Robot
    from ursafe.processing.filtering import Signals
    from ursafe.settings.pipeline import ProcessingSection

__all__ = [
    "PARAM_NAMES",
    "PayloadCheck",
    "PayloadCheckSettings",
    "check_payload",
    "declared_payload",
    "payload_from_params",
]

#: the last link's ten rigid-body parameters (paper Eq. 3 order), last link frame
PARAM_NAMES = ["Ixx", "Ixy", "Ixz", "Iyy", "Iyz", "Izz", "hx", "hy", "hz", "m"]
#: the inertia elements about the centre of mass, as reported (tool0 axes)
INERTIA_NAMES = ["Ixx", "Iyy", "Izz", "Ixy", "Ixz", "Iyz"]
_INERTIA_IDX = [(0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)]

VERDICTS = ("consistent", "wrong", "inconclusive", "not declared")


@dataclass(frozen=True)
class PayloadCheckSettings:
    """Tolerances and statistics of :func:`check_payload`.

    Attributes
    ----------
    z : float
        A difference is significant beyond ``z`` standard deviations of the estimate.
    mass_tol : float
        Material mass difference [kg] (at least; see ``mass_rel_tol``).
    mass_rel_tol : float
        ... or this fraction of the declared mass, whichever is larger.
    com_tol : float
        Material distance of the centre of mass [m].
    inertia_rel_std : float
        An inertia element about the centre of mass is reported as identified when its
        standard deviation is below this fraction of the mean principal moment.
    block : float
        Cluster length of the robust standard deviations [s] (shortened for short logs
        so that there are at least 20 clusters, never below 0.25 s).
    min_duration : float
        Shortest processed motion accepted [s].
    """

    z: float = 3.0
    mass_tol: float = 0.1
    mass_rel_tol: float = 0.05
    com_tol: float = 0.01
    inertia_rel_std: float = 0.1
    block: float = 1.0
    min_duration: float = 2.0

    def __post_init__(self) -> None:
        for name in ("z", "mass_tol", "com_tol", "inertia_rel_std", "block", "min_duration"):
            v = float(getattr(self, name))
            if not np.isfinite(v) or v <= 0:
                raise InputError(f"payload check: {name} must be > 0, got {v}")
        if not 0 <= self.mass_rel_tol < 1:
            raise InputError(
                f"payload check: mass_rel_tol must be in [0, 1), got {self.mass_rel_tol}"
            )


@dataclass
class PayloadCheck:
    """The estimated payload, its standard deviations, the comparison and diagnostics.

    ``com`` and ``com_std`` are in the tool0 frame [m] (None when the estimated mass is
    not significantly above zero: no centre of mass to speak of); ``inertia`` is about
    the centre of mass in tool0 axes [kg m^2], ``inertia_identified`` per element of
    :data:`INERTIA_NAMES` (``Ixx Iyy Izz Ixy Ixz Iyz``); ``params`` / ``params_std`` the
    ten parameters of :data:`PARAM_NAMES` in the last link's frame.
    """

    where: str
    mass: float
    mass_std: float
    com: np.ndarray | None
    com_std: np.ndarray | None
    com_cov: np.ndarray | None
    inertia: np.ndarray | None
    inertia_std: np.ndarray | None
    inertia_identified: list[bool]
    params: np.ndarray
    params_std: np.ndarray
    fit: str  # "full" (ten parameters) or "point mass" (inertia about the CoM zero)
    declared: Payload | None
    declared_com_known: bool
    declared_source: str
    verdict: str
    reasons: list[str] = field(default_factory=list)
    comparison: dict[str, Any] = field(default_factory=dict)
    diagnostics: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    @property
    def estimate(self) -> Payload:
        """The estimate as a :class:`~ursafe.model.payload.Payload` (identified inertia only
        when every element is; a non-positive mass is no payload)."""
        if self.mass <= 0 or self.com is None:
            return Payload(source="estimate")
        inertia = (
            tuple(tuple(float(v) for v in row) for row in self.inertia)
            if self.inertia is not None and all(self.inertia_identified)
            else None
        )
        com = (float(self.com[0]), float(self.com[1]), float(self.com[2]))
        return Payload(self.mass, com, inertia, "estimate")

    def inertia_elements(self) -> list[tuple[str, float, float, bool]]:
        """``(name, value, std, identified)`` of each element of :data:`INERTIA_NAMES`
        (empty without an estimated centre of mass)."""
        if self.inertia is None or self.inertia_std is None:
            return []
        return [
            (
                name,
                float(self.inertia[i, j]),
                float(self.inertia_std[k]),
                bool(self.inertia_identified[k]),
            )
            for k, (name, (i, j)) in enumerate(zip(INERTIA_NAMES, _INERTIA_IDX, strict=True))
        ]

    def to_dict(self) -> dict[str, Any]:
        elems = self.inertia_elements()
        inertia = (
            {nm: {"value": v, "std": s, "identified": ok} for nm, v, s, ok in elems}
            if elems
            else None
        )
        return {
            "log": self.where,
            "estimate": {
                "mass": self.mass,
                "mass_std": self.mass_std,
                "com": None if self.com is None else self.com.tolist(),
                "com_std": None if self.com_std is None else self.com_std.tolist(),
                "inertia": inertia,
                "inertia_frame": "about the centre of mass, tool0 axes",
                "fit": self.fit,
                "params": dict(zip(PARAM_NAMES, self.params.tolist(), strict=True)),
                "params_std": dict(zip(PARAM_NAMES, self.params_std.tolist(), strict=True)),
                "params_frame": "last link, inertia about its origin (paper Eq. 3)",
            },
            "declared": None
            if self.declared is None
            else {
                "mass": self.declared.mass,
                "com": list(self.declared.com) if self.declared_com_known else None,
                "source": self.declared_source,
            },
            "verdict": self.verdict,
            "reasons": list(self.reasons),
            "comparison": self.comparison,
            "diagnostics": self.diagnostics,
            "notes": list(self.notes),
        }


# --------------------------------------------------------------------------- declaration


def declared_payload(
    log: Log,
    where: str = "log",
    mass: float | None = None,
    com: Any = None,
    log_declares: bool = True,
) -> tuple[Payload | None, bool, str]:
    """The payload to compare with: ``(payload or None, com known, source)``.

    ``mass`` / ``com`` (e.g. ``--declared-mass`` / ``--declared-com``) override what the
    log declares (its ``payload_mass`` and ``payload_com`` attributes, read by
    :func:`ursafe.model.payload.log_payload`). ``log_declares`` False (a CSV log, which
    records no payload) leaves only the given values. A log with ``payload_mass`` 0
    declares "no payload"; a mass without a centre of mass is compared on its mass.
    """
    from_log = log_payload(log, where) if log_declares else None
    log_com = None
    if from_log is not None and (getattr(log, "attrs", None) or {}).get("payload_com") is not None:
        log_com = from_log.com
    if mass is None and from_log is None:
        if com is not None:
            raise InputError(f"{where}: --declared-com without a declared mass (--declared-mass)")
        return None, False, "none"
    m = float(mass) if mass is not None else float(from_log.mass)  # type: ignore[union-attr]
    c = com if com is not None else log_com
    source = "given" if mass is not None or com is not None else "log"
    if mass is not None and com is None and log_com is not None:
        source = "given (mass), log (centre of mass)"
    if mass is None and com is not None:
        source = "log (mass), given (centre of mass)"
    com_known = c is not None
    try:
        cc = [float(v) for v in c] if c is not None else [0.0, 0.0, 0.0]
        if len(cc) != 3:
            raise ValueError(f"centre of mass: expected 3 values, got {len(cc)}")
        p = Payload(m, (cc[0], cc[1], cc[2]), None, source)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{where}: declared payload: {exc}") from None
    return p, com_known, source


# --------------------------------------------------------------------------- the check


def _signals(
    model: IdentifiedModel,
    log: Log,
    where: str,
    processing: ProcessingSection | None,
    say: Callable[[str], None] | None,
) -> Signals:
    """The processed signals of ``log``: processed here (with the model's processing
    settings, else ``processing``) when it is a raw log, ``say`` told so in one line."""
    from ursafe.processing.filtering import ProcessingConfig, process, signals

    if "qdd" in getattr(log, "extras", {}):
        return signals(log, where)
    pr = (model.provenance or {}).get("processing")
    if isinstance(pr, dict):
        src = "the [processing] settings the model was identified with"
    else:
        pr = processing.to_mapping() if processing is not None else {}
        src = "the [processing] settings of the config"
    known = set(ProcessingConfig.__dataclass_fields__)
    cfg = ProcessingConfig.from_dict({k: v for k, v in pr.items() if k in known})
    if say is not None:
        say(f"{where}: a raw log, processed here with {src} (as `ursafe process` would)")
    return signals(process(log, cfg, where=where), where)


def _check_motion(log: Log, where: str) -> None:
    """Raise :class:`~ursafe.errors.ExcitationError` when the robot of ``log`` does not
    move (max |qd| at most 0.02 rad/s)."""
    qd_raw = np.asarray(log.qd, dtype=float)
    rest = 0.02
    if qd_raw.size == 0 or float(np.max(np.abs(qd_raw))) <= rest:
        vmax = float(np.max(np.abs(qd_raw))) if qd_raw.size else 0.0
        raise ExcitationError(
            f"{where}: the robot does not move (max |qd| = {vmax:.3g} rad/s): estimating a "
            "payload needs a motion with it (e.g. the validation trajectory)"
        )


@dataclass
class PayloadEstimate:
    """Mass, centre of mass and inertia of the fitted parameters, with their standard
    deviations (``com*`` and ``inertia*`` None when the mass is not significant) and the
    notes on what is not identified."""

    mass: float
    mass_std: float
    com: np.ndarray | None
    com_std: np.ndarray | None
    com_cov: np.ndarray | None
    inertia: np.ndarray | None
    inertia_std: np.ndarray | None
    identified: list[bool]
    notes: list[str]


def _estimate(
    fit: PayloadFit, st: PayloadCheckSettings, tool_R: np.ndarray, tool_p: np.ndarray
) -> PayloadEstimate:
    """The payload of ``fit`` in the tool0 frame, standard deviations by first-order
    error propagation (module docstring)."""
    x, cov, std = fit.x, fit.cov, fit.std
    m_hat, m_std = float(x[9]), float(std[9])
    notes: list[str] = []
    if not m_hat > max(st.z * m_std, 1e-3):
        notes.append(
            f"estimated mass {m_hat:.3g} kg is not significantly above zero (std {m_std:.2g} kg):"
            " no payload detected, no centre of mass"
        )
        return PayloadEstimate(m_hat, m_std, None, None, None, None, None, [False] * 6, notes)

    def conv(v: np.ndarray) -> np.ndarray:
        _, c, Ic = payload_from_params(v, tool_R, tool_p)
        return np.concatenate([c, [Ic[i, j] for i, j in _INERTIA_IDX]])

    _, c_, Ic_ = payload_from_params(x, tool_R, tool_p)
    J = _jacobian(conv, x)
    C = J @ cov @ J.T
    com, com_cov = c_, C[:3, :3]
    com_std = np.sqrt(np.maximum(np.diag(com_cov), 0.0))
    identified = [False] * 6
    if fit.fit == "full":
        inertia_std = np.sqrt(np.maximum(np.diag(C)[3:], 0.0))
        scale = float(np.trace(Ic_)) / 3.0
        identified = [bool(scale > 0 and s < st.inertia_rel_std * scale) for s in inertia_std]
    else:
        inertia_std = np.full(6, np.inf)
    if not all(identified):
        names = [nm for nm, ok in zip(INERTIA_NAMES, identified, strict=True) if not ok]
        notes.append(
            "inertia about the centre of mass not identifiable from this motion"
            f" ({', '.join(names)}: std above {100 * st.inertia_rel_std:g} % of the mean"
            " principal moment)"
        )
    return PayloadEstimate(m_hat, m_std, com, com_std, com_cov, Ic_, inertia_std, identified, notes)


def _diagnostics(ps: PayloadSystem, fit: PayloadFit) -> dict[str, Any]:
    """Residual RMS per joint of the unloaded model and with the estimate, the payload
    signal ratio, the condition numbers and the parameters' relative standard deviations."""
    x, std = fit.x, fit.std
    fitted = (ps.A @ x).reshape(ps.n, ps.N)
    rms0 = np.sqrt(np.mean(ps.r**2, axis=0))
    rms_est = np.sqrt(np.mean((ps.r.T - fitted) ** 2, axis=1))
    return {
        "samples": int(ps.N),
        "duration": ps.duration,
        "cluster_block_s": ps.block,
        "cond": ps.cond,
        "cond_mass_com": ps.cond_mass_com,
        "rms_unloaded_model": rms0.tolist(),
        "rms_estimated_payload": rms_est.tolist(),
        "payload_signal_ratio": (
            np.sqrt(np.mean(fitted**2, axis=1)) / np.maximum(rms_est, 1e-12)
        ).tolist(),
        "param_rel_std": (std / np.maximum(np.abs(x), 1e-12)).tolist(),
    }


def _declared_rms(
    ps: PayloadSystem,
    declared: Payload,
    com_known: bool,
    com: np.ndarray | None,
    tool_R: np.ndarray,
    tool_p: np.ndarray,
) -> np.ndarray:
    """Residual RMS per joint with the declared payload (only its mass declared: at the
    estimated centre of mass)."""
    pdecl = declared.params(tool_R, tool_p)
    if not com_known:  # only the mass: the declared CoM at the estimate's
        pdecl = (
            Payload(declared.mass, tuple(com), None).params(tool_R, tool_p)
            if com is not None
            else pdecl
        )
    return np.sqrt(np.mean((ps.r.T - (ps.A @ pdecl).reshape(ps.n, ps.N)) ** 2, axis=1))


def check_payload(
    model: IdentifiedModel,
    log: Log,
    where: str = "log",
    declared: Payload | None = None,
    declared_com_known: bool = True,
    declared_source: str = "given",
    settings: PayloadCheckSettings | None = None,
    processing: ProcessingSection | None = None,
    say: Callable[[str], None] | None = None,
    robot: Robot | None = None,
) -> PayloadCheck:
    """Estimate the payload of ``log`` with the unloaded ``model`` and compare it.

    Parameters
    ----------
    model : IdentifiedModel
        The identified model of the robot *without* payload (``model.json``).
    log : Log
        A raw or processed log of a motion with the payload on (a raw one is processed
        with the model's processing settings, else with ``processing``).
    where : str
        Name of the log for messages.
    declared : Payload or None
        The payload to compare with (:func:`declared_payload`); None: no comparison.
    declared_com_known : bool
        False when only the declared mass is known (the centre of mass is not compared).
    settings : PayloadCheckSettings
        Tolerances and statistics.
    processing : dict
        ``[processing]`` settings for a raw log when the model records none.
    say : callable
        Told, in one line, when the log is processed here.
    robot : Robot
        The model's robot (default ``model.robot()``).

    Raises
    ------
    InputError
        A log of another robot, a log that is too short.
    ExcitationError
        A log without motion, or a motion that does not determine the mass and centre
        of mass (the last link's columns rank-deficient).
    """
    st = settings or PayloadCheckSettings()
    model.check_log_robot(log, where)
    _check_motion(log, where)
    robot = robot if robot is not None else model.robot()
    sig = _signals(model, log, where, processing, say)
    ps = payload_system(model, robot, sig, where, st.min_duration, st.block)
    tool_R, tool_p = _tool(robot)
    fit = fit_payload(ps)
    est = _estimate(fit, st, tool_R, tool_p)
    diag = _diagnostics(ps, fit)
    verdict: str = "not declared"
    reasons: list[str] = []
    comp: dict[str, Any] = {}
    if declared is not None:
        rms_decl = _declared_rms(ps, declared, declared_com_known, est.com, tool_R, tool_p)
        diag["rms_declared_payload"] = rms_decl.tolist()
        verdict, reasons, comp = _compare(
            st, declared, declared_com_known, est.mass, est.mass_std, est.com, est.com_cov
        )
    return PayloadCheck(
        where=where,
        mass=est.mass,
        mass_std=est.mass_std,
        com=est.com,
        com_std=est.com_std,
        com_cov=est.com_cov,
        inertia=est.inertia,
        inertia_std=est.inertia_std,
        inertia_identified=est.identified,
        params=fit.x,
        params_std=fit.std,
        fit=fit.fit,
        declared=declared,
        declared_com_known=declared_com_known,
        declared_source=declared_source if declared is not None else "none",
        verdict=verdict,
        reasons=reasons,
        comparison=comp,
        diagnostics=diag,
        notes=fit.notes + est.notes,
    )


def _compare(
    st: PayloadCheckSettings,
    declared: Payload,
    com_known: bool,
    m_hat: float,
    m_std: float,
    com: np.ndarray | None,
    com_cov: np.ndarray | None,
) -> tuple[str, list[str], dict[str, Any]]:
    """Verdict, its reasons and the numbers of the comparison (module docstring)."""
    wrong: list[str] = []
    unresolved: list[str] = []
    skipped: list[str] = []
    comp: dict[str, Any] = {}
    dm = m_hat - declared.mass
    tol_m = max(st.mass_tol, st.mass_rel_tol * declared.mass)
    z_m = abs(dm) / m_std if m_std > 0 else float("inf")
    comp["mass"] = {
        "difference": dm,
        "std": m_std,
        "z": z_m,
        "tolerance": tol_m,
        "significant": bool(z_m > st.z),
        "material": bool(abs(dm) > tol_m),
    }
    if z_m > st.z and abs(dm) > tol_m:
        wrong.append(
            f"mass: estimated {m_hat:.3f} kg, declared {declared.mass:.3f} kg: {dm:+.3f} kg"
            f" ({z_m:.1f} std, beyond the tolerance {tol_m:.3g} kg)"
        )
    elif st.z * m_std > tol_m:
        unresolved.append(f"mass: std {m_std:.3g} kg too large to confirm it within {tol_m:.3g} kg")
    if declared.mass > 0 and com_known:
        if com is None or com_cov is None:
            unresolved.append("centre of mass: not estimated (no significant mass)")
            comp["com"] = None
        else:
            dc_vec = com - np.asarray(declared.com)
            dist = float(np.linalg.norm(dc_vec))
            u = dc_vec / dist if dist > 0 else np.array([1.0, 0.0, 0.0])
            s_dir = float(np.sqrt(max(u @ com_cov @ u, 0.0)))
            s_max = float(np.sqrt(max(np.linalg.eigvalsh(com_cov)[-1], 0.0)))
            z_c = dist / s_dir if s_dir > 0 else float("inf")
            comp["com"] = {
                "difference": dc_vec.tolist(),
                "distance": dist,
                "std_along": s_dir,
                "z": z_c,
                "tolerance": st.com_tol,
                "significant": bool(z_c > st.z),
                "material": bool(dist > st.com_tol),
            }
            if z_c > st.z and dist > st.com_tol:
                wrong.append(
                    "centre of mass: estimated ("
                    + ", ".join(f"{v:.4f}" for v in com)
                    + ") m, declared ("
                    + ", ".join(f"{v:.4f}" for v in declared.com)
                    + f") m: {100 * dist:.1f} cm apart ({z_c:.1f} std, beyond the tolerance"
                    f" {100 * st.com_tol:.3g} cm)"
                )
            elif st.z * s_max > st.com_tol:
                unresolved.append(
                    f"centre of mass: std up to {100 * s_max:.2g} cm, too large to confirm it"
                    f" within {100 * st.com_tol:.3g} cm"
                )
    elif declared.mass > 0:
        comp["com"] = None
        skipped.append("centre of mass: not declared, not compared")
    if wrong:
        return "wrong", wrong + skipped, comp
    if unresolved:
        return "inconclusive", unresolved + skipped, comp
    what = "mass and centre of mass" if declared.mass > 0 and com_known else "mass"
    return "consistent", [f"{what} within the tolerances of the estimate", *skipped], comp
