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
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ursafe.errors import InputError
from ursafe.estimation.drive_gain_checks import (
    MAX_METHOD_SPREAD as MAX_METHOD_SPREAD,
)
from ursafe.estimation.drive_gain_checks import (
    MAX_REL_STD as MAX_REL_STD,
)
from ursafe.estimation.drive_gain_checks import (
    METHOD_LABELS,
    _check_fixed,
    _warnings,
    parse_fixed_gains,
)
from ursafe.estimation.drive_gain_checks import (
    MIN_SIGNAL_RATIO as MIN_SIGNAL_RATIO,
)
from ursafe.estimation.drive_gain_solver import (
    PAYLOAD_NAMES,
    _clusters,
    _signal_ratio,
    _system,
    free_system,
    oe_fit,
    ols_fit,
    sdp_fit,
    tls_fit,
)
from ursafe.estimation.drive_gain_solver import _cluster_std as _cluster_std
from ursafe.estimation.drive_gain_solver import _output_error as _output_error
from ursafe.estimation.leastsquares import check_excitation
from ursafe.processing.filtering import Signals
from ursafe.settings.choices import DRIVE_GAIN_METHODS as METHODS

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from ursafe.estimation.gain_prior import GainPrior
    from ursafe.estimation.transition import TransitionChoice
    from ursafe.model.base import BaseModel
    from ursafe.model.robot import Robot
    from ursafe.settings import Settings
    from ursafe.settings.pipeline import EstimationSection, IdentifySection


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
    """Every variant of Eq. 10 (OLS, TLS, SDP and, for ``method="oe"``, the output
    error) on the stacked ``system`` (:func:`_system`); ``method``'s gains are the
    result's (the SDP's when the output error fails, said in the warnings)."""
    n = robot.n
    A_full, rhs_full, nb = system
    ku = int(np.sum(unknown))
    fs = free_system(system, base.names, unknown, fixed, n)
    cond = check_excitation(fs.A, fs.names, "drive-gain experiment (unloaded + loaded)")
    clusters = _clusters(unloaded.t, loaded.t, n, block_seconds)
    ols = ols_fit(fs, fixed, n, clusters)
    x_tls, k_tls = tls_fit(fs, fixed, n)
    sdp = sdp_fit(
        robot,
        base,
        system,
        p_known,
        unknown,
        fixed,
        fs.n_s,
        pi_ref,
        regularization,
        min_gain,
        mass_bounds,
    )
    # output error, started from the SDP: the current is the noisy side (see _output_error)
    methods = {"sdp": sdp.gains, "ols": ols.gains, "tls": k_tls}
    std, std_iid = ols.std, ols.std_iid
    nu, nl = unloaded.q.shape[0], loaded.q.shape[0]
    oe_failed = False
    if method == "oe":
        k_oe, std_oe, std_oe_iid = oe_fit(system, fs.k0, sdp, unknown, fixed, (nu, nl), clusters)
        oe_failed = not np.all(np.isfinite(k_oe))
        if oe_failed:  # said in the warnings; the SDP's gains are the result
            method = "sdp"
        else:
            methods["oe"] = k_oe
            std, std_iid = std_oe, std_oe_iid
    if method in ("sdp", "oe"):  # the output error keeps the SDP's base parameters
        pi_b, pay_full = sdp.pi_b, sdp.payload
    else:
        xx = ols.x if method == "ols" else x_tls
        pi_b = xx[:nb]
        pay_full = p_known.copy()
        pay_full[np.flatnonzero(unknown)] = xx[nb : nb + ku]
    ratio = _signal_ratio(rhs_full, ols.res, nu, nl, n)
    return DriveGainResult(
        gains=methods[method],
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


def drive_gains_from_config(
    robot: Robot,
    base: BaseModel,
    unloaded: Signals,
    loaded: Signals,
    payload_mass: float,
    estimation: EstimationSection,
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
    settings: Settings,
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

    e = settings.estimation
    method = method or e.drive_gain_method
    robot = load_robot_config(settings)
    if fixed:
        fixed_gains = parse_fixed_gains(list(fixed), "--fix-gain", robot.n)
    else:
        fixed_gains = parse_fixed_gains(
            e.fixed_drive_gains, "[estimation] fixed_drive_gains", robot.n
        )
    com = parse_com(payload_com) if payload_com else config_com(settings.identify)
    inertia = parse_inertia(payload_inertia)
    base = robot.base(settings.model.base_seed, settings.model.base_samples)
    lu = load_processed(unloaded, settings.processing, say)
    ll = load_processed(loaded, settings.processing, say, payload_mass)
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


def config_com(identify: IdentifySection) -> list[float] | None:
    """``[identify] payload_com`` of the config, or None."""
    from ursafe.estimation.payload_pair import parse_com

    v = identify.payload_com or None
    if v is None:
        return None
    return parse_com(",".join(str(x) for x in v), "[identify] payload_com")


def _fit_pair(
    robot: Robot,
    base: BaseModel,
    unloaded: Signals,
    loaded: Signals,
    payload_mass: float,
    estimation: EstimationSection,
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
    method = method or ec.drive_gain_method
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
        mass_bounds=urdf_mass_bounds(robot, ec.mass_bounds),
        fixed=fixed
        if fixed is not None
        else parse_fixed_gains(ec.fixed_drive_gains, "[estimation] fixed_drive_gains", robot.n),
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
