"""Fitting the nonlinear joint friction after the linear identification (paper §2.1 Remark).

The paper identifies the linear friction ``fv qd + fc sign(qd) + f0`` together with
the rigid-body parameters and notes that a nonlinear model (a Stribeck effect)
can replace it afterwards, joint by joint, by nonlinear least squares (Gaz et
al., 2018). This module does that step on the residual torque

    r = K * current - Y_rb(q, qd, qdd) pi_rb

(measured torque minus the identified rigid-body and rotor model, friction columns
zeroed), preferably on the single-joint runs (one joint swings, the others hold).
The model fitted (Stribeck curve, ``hold`` or ``smooth`` Coulomb transition) is
:class:`ursafe.model.friction.FrictionModel`; see there for the formula.

* ``"smooth"``: ``eps`` is fitted (bounded below by ``eps_min``).
* ``"hold"`` (default): ``delta`` (the presliding distance) is fitted, then the
  memoryless ``eps`` with the curve fixed. The default is no play (docs/friction.md:
  a play of the log's position resolution made every joint worse).

The Stribeck velocity is bounded by half the largest fitted speed, so the Stribeck
term dies out inside the measured range and the curve is extrapolated beyond it
with the slope ``fv`` (as the linear model does), not with a fitted curvature.
"""

from __future__ import annotations

import datetime
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ursafe.errors import ExcitationError, InputError
from ursafe.estimation.friction_joint import LOSSES as LOSSES
from ursafe.estimation.friction_joint import (
    FitSettings,
    JointFit,
    fit_joint,
)
from ursafe.estimation.friction_joint import Segment as Segment
from ursafe.model.friction import (
    CURVE_PARAMS,
    FrictionModel,
    JointFriction,
    rigid_body_params,
)
from ursafe.model.symbolic import PARAMS_PER_LINK

if TYPE_CHECKING:
    from ursafe.estimation.model_file import IdentifiedModel
    from ursafe.model.robot import Robot
    from ursafe.processing.filtering import Signals

    #: a 1-D array, or a list of them (one per log)
    _Series = np.ndarray | Sequence[np.ndarray]
    #: one value, or one per series (a list or tuple)
    _Play = float | list[float] | tuple[float, ...] | None


def default_play(q: np.ndarray, t: np.ndarray | None = None) -> float:
    """Play half-width from the position resolution of a log's raw joint positions.

    The smallest step of the raw position that occurs at least 1 % of the time
    among the nonzero steps (the encoder or logging quantum: 1e-4 rad in the real
    UR logs), times 2: a back-and-forth of one count is noise, not motion. At
    least 1e-6 rad.
    """
    q = np.asarray(q, dtype=float)
    d = np.abs(np.diff(q))
    d = d[d > 1e-12]
    if d.size == 0:
        return 1e-6
    return float(max(2.0 * np.percentile(d, 1.0), 1e-6))


def residual_torque(robot: Robot, model: IdentifiedModel, sig: Signals) -> np.ndarray:
    """Measured torque (drive gain x current) minus the rigid-body model: (N, n)."""
    from ursafe.estimation.estimate import measured_torque

    tau = measured_torque(sig, model.drive_gains)
    return tau - robot.inverse_dynamics(
        sig.q, sig.qd, sig.qdd, rigid_body_params(model.pi, model.n)
    )


# ------------------------------------------------------------------------- fitting


# ---------------------------------------------------------------- whole-robot fit
@dataclass
class FrictionFit:
    """Result of :func:`fit_friction`: the model block and a per-joint summary."""

    model: FrictionModel
    fits: dict[int, JointFit]
    used: dict[int, list[str]]
    skipped: dict[int, str]

    def table(self) -> list[dict[str, Any]]:
        rows = []
        for j, jf in enumerate(self.model.joints):
            row: dict[str, Any] = {"joint": j + 1, "fitted": jf.fitted}
            row.update({k: getattr(jf, k) for k in (*CURVE_PARAMS, "eps", "delta", "play")})
            if j in self.fits:
                row.update(self.fits[j].to_dict())
                row["logs"] = self.used[j]
                row["diagnostics"] = dict(jf.diagnostics)
            else:
                row["reason"] = self.skipped.get(j, "")
            rows.append(row)
        return rows


def _moving(qd: np.ndarray, s: FitSettings) -> bool:
    return bool(
        np.sum(qd > s.moving_speed) >= s.min_samples
        and np.sum(qd < -s.moving_speed) >= s.min_samples
    )


def fit_friction(
    robot: Robot,
    model: IdentifiedModel,
    sigs: Sequence[Signals],
    names: Sequence[str] | None = None,
    joints: Sequence[int] | None = None,
    settings: FitSettings | None = None,
) -> FrictionFit:
    """Fit the nonlinear friction of every joint from processed logs.

    ``sigs`` are :class:`~ursafe.processing.filtering.Signals` (single-joint runs
    ideally; any processed log works). Joint j is fitted on the logs in which it
    moves in both directions (:class:`FitSettings` ``moving_speed``,
    ``min_samples``), on the residual torque of :func:`residual_torque`.
    ``joints`` (0-based) restricts the fit; a requested joint that no log excites is an
    :class:`ExcitationError`. Joints not fitted keep the linear friction.
    """
    s = settings or FitSettings()
    s.check()
    if not sigs:
        raise InputError("no logs given for the friction fit")
    names = list(names) if names is not None else [f"log {k + 1}" for k in range(len(sigs))]
    n = model.n
    plays = s.play
    if plays is not None and not np.isscalar(plays):
        plays = [float(v) for v in plays]  # type: ignore[union-attr]
        if len(plays) != n:
            raise InputError(f"play: expected {n} values, got {len(plays)}")
    req = None if joints is None else sorted(set(int(j) for j in joints))
    if req is not None and any(not 0 <= j < n for j in req):
        raise InputError(f"joints must be in 1..{n}")
    resid = [residual_torque(robot, model, g) for g in sigs]
    pi = np.asarray(model.pi, dtype=float).reshape(n, PARAMS_PER_LINK)
    joint_models: list[JointFriction] = []
    fits: dict[int, JointFit] = {}
    used: dict[int, list[str]] = {}
    skipped: dict[int, str] = {}
    for j in range(n):
        lin = JointFriction(
            fv=float(pi[j, 11]),
            fc=float(pi[j, 12]),
            f0=float(pi[j, 13]),
            eps=float(model.friction_eps or 0.0),
            transition="smooth",
            fitted=False,
        )
        if req is not None and j not in req:
            skipped[j] = "not requested"
            joint_models.append(lin)
            continue
        idx = [k for k, g in enumerate(sigs) if _moving(np.asarray(g.qd)[:, j], s)]
        if not idx:
            best = max(np.max(np.abs(np.asarray(g.qd)[:, j])) for g in sigs)
            msg = (
                f"joint {j + 1}: no log moves it in both directions faster than"
                f" {s.moving_speed} rad/s for {s.min_samples} samples each (max |qd| ="
                f" {best:.3g} rad/s)"
            )
            if req is not None:
                raise ExcitationError(msg)
            skipped[j] = msg
            joint_models.append(lin)
            continue
        if plays is None:
            pl = [default_play(np.asarray(sigs[k].q)[:, j]) for k in idx]
        elif np.isscalar(plays):
            pl = [float(plays)] * len(idx)  # type: ignore[arg-type]
        else:
            pl = [plays[j]] * len(idx)
        # one play per joint: the largest of its logs' resolutions
        pl = [max(pl)] * len(idx)
        fit = fit_joint(
            [np.asarray(sigs[k].qd)[:, j] for k in idx],
            [resid[k][:, j] for k in idx],
            [np.asarray(sigs[k].t) for k in idx],
            s,
            pl,
            where=f"joint {j + 1}",
        )
        fits[j] = fit
        used[j] = [names[k] for k in idx]
        joint_models.append(fit.joint)
    if not fits:
        raise ExcitationError(
            "no joint moves enough in the given logs to fit its friction: "
            + "; ".join(skipped.values())
        )
    prov = {
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "logs": names,
        "settings": {
            k: (list(v) if isinstance(v, tuple) else v)
            for k, v in vars(s).items()
            if k != "play" or v is not None
        },
    }
    fm = FrictionModel(joint_models, "stribeck", s.transition, prov)
    return FrictionFit(fm, fits, used, skipped)
