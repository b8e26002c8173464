"""The drift found on one log (:class:`DriftReport`): what the estimate of
:class:`~ursafe.detection.drift.tracker.DriftTracker` says, and when each part of it
became significant."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from ursafe.detection.drift.columns import FRICTION_COLUMNS
from ursafe.detection.drift.settings import DriftSettings

__all__ = ["DriftReport", "build_report", "significance"]


@dataclass
class DriftReport:
    """The drift found on one log by one detector.

    Attributes
    ----------
    detector : str
    friction : list of dict
        Per joint: ``{"joint", "viscous", "coulomb", "viscous_std", "coulomb_std"}``,
        relative changes (0.2 = friction 20 % lower than the model's).
    payload : dict or None
        ``{"mass", "mass_std", "com"}`` of an undeclared payload (None without the
        payload columns).
    findings : list of dict
        What is reported: ``{"kind": "friction" | "payload", "joints", "size", "t",
        "cause", "action"}``; ``t`` is when it was first significant.
    max_correction : list of float
        Largest subtracted torque per joint [N m].
    frozen_time : float
        Time the estimate did not learn (contacts, their hold) [s].
    theta : list of float
        The final estimate of every drift column (calibration included).
    spread : list of float
        Largest distance of the estimate from its start (the calibration's drift)
        after the warm-up, per column.
    note : why the estimate was not adapted, if it was not.
    """

    detector: str
    friction: list[dict[str, float]] = field(default_factory=list)
    payload: dict[str, Any] | None = None
    findings: list[dict[str, Any]] = field(default_factory=list)
    max_correction: list[float] = field(default_factory=list)
    frozen_time: float = 0.0
    theta: list[float] = field(default_factory=list)
    spread: list[float] = field(default_factory=list)
    note: str = ""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def lines(self, where: str) -> list[str]:
        """One text line per finding."""
        out = []
        for f in self.findings:
            joints = ",".join(str(j) for j in f["joints"])
            out.append(
                f"{where}: drift ({self.detector}) from t = {f['t']:.3f} s, joint(s) {joints}: "
                f"{f['cause']} ({f['size']}); {f['action']}"
            )
        return out


def significance(
    theta: np.ndarray,
    var: np.ndarray,
    names: list[str],
    st: DriftSettings,
    t: float,
    first: dict[str, float],
    spread: np.ndarray,
) -> None:
    """Record in ``first`` (column name -> time) when each change of ``theta`` became
    significant at time ``t``, and forget the ones that no longer are: above the
    reported size plus the calibration's ``spread`` and 4 standard deviations."""
    sd = np.sqrt(np.maximum(var, 0.0))
    for k, name in enumerate(names):
        size = st.report_mass if name == "mass" else st.report_friction
        if name in ("mcx", "mcy", "mcz"):
            continue
        sig = abs(theta[k]) > max(size + spread[k], 4 * sd[k])
        if sig and name not in first:
            first[name] = t
        elif not sig and name in first:
            del first[name]


def build_report(
    detector: str,
    theta: np.ndarray,
    var: np.ndarray,
    names: list[str],
    n: int,
    st: DriftSettings,
    first: dict[str, float],
) -> DriftReport:
    """The :class:`DriftReport` of the change ``theta`` from the calibration (variance
    ``var``) of ``n`` joints: the friction and payload parts and the findings of the
    columns significant since ``first`` (:func:`significance`)."""
    sd = np.sqrt(np.maximum(var, 0.0))
    fr = []
    for j in range(n):
        fr.append(
            {
                "joint": j + 1,
                "viscous": float(theta[2 * j] + theta[2 * j + 1]),
                "coulomb": float(theta[2 * j]),
                "viscous_std": float(math.hypot(sd[2 * j], sd[2 * j + 1])),
                "coulomb_std": float(sd[2 * j]),
            }
        )
    rep = DriftReport(detector=detector, friction=fr)
    if "mass" in names:
        k = names.index("mass")
        m = float(theta[k])  # the columns are -G(q): theta = delta pi
        com = None
        if abs(m) > 1e-6:
            com = [float(theta[k + i]) / m for i in (1, 2, 3)]
        rep.payload = {"mass": m, "mass_std": float(sd[k]), "com": com}
    joints_f: dict[str, list[int]] = {"lower": [], "higher": []}
    t_f = []
    for j in range(n):
        for c in FRICTION_COLUMNS:
            key = f"{c}_{j + 1}"
            if key in first:
                th = theta[names.index(key)]
                lst = joints_f["lower" if th > 0 else "higher"]
                if j + 1 not in lst:
                    lst.append(j + 1)
                t_f.append(first[key])
    for sense, joints in joints_f.items():
        if not joints:
            continue
        sizes = ", ".join(
            f"joint {j}: {100 * max(abs(theta[2 * (j - 1)]), abs(theta[2 * (j - 1) + 1])):.0f} %"
            for j in joints
        )
        cause = (
            "friction lower than the model's (warm joints?)"
            if sense == "lower"
            else "friction higher than the model's (cold joints, wear, lubrication?)"
        )
        rep.findings.append(
            {
                "kind": "friction",
                "joints": joints,
                "size": sizes,
                "t": min(
                    first[f"{c}_{j}"]
                    for j in joints
                    for c in FRICTION_COLUMNS
                    if f"{c}_{j}" in first
                ),
                "cause": cause,
                "action": "re-identify the friction (ursafe identify) if it persists",
            }
        )
    if "mass" in first and rep.payload is not None:
        m = rep.payload["mass"]
        rep.findings.append(
            {
                "kind": "payload",
                "joints": list(range(2, n + 1)),
                "size": f"{m:+.2f} kg",
                "t": first["mass"],
                "cause": (
                    "a payload the log does not declare" if m > 0 else "less payload than declared"
                ),
                "action": "check the payload setting (ursafe payload LOG --model MODEL)",
            }
        )
    return rep
