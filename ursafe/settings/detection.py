"""The sections of detection: observers, thresholds, detection, drift and isolation
(paper §2.2, §3.1, §3.3, §3.4).

The ``[observers.NAME]`` tables hold an observer's constructor arguments; they are
checked against the observer class itself (its parameters and the constraints it
declares, :mod:`ursafe.configcheck`), so here they are free tables.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ursafe.errors import InputError
from ursafe.settings.choices import FALSE_ALARM_METHODS, ISOLATION_SIGNALS, THRESHOLD_KINDS
from ursafe.settings.core import Section, setting

__all__ = [
    "ObserversSection",
    "ThresholdsSection",
    "DetectionSection",
    "DriftSection",
    "IsolationSection",
]

_LINK = (lambda v: v in (1, 2, 3, 4, 5, 6, 7), "1..7")


@dataclass(frozen=True)
class ObserversSection(Section):
    NAME = "observers"
    DOC = "Disturbance observers (paper §2.2, §3.1, §3.3); one table per observer."

    friction_eps: float = setting(
        0.01, "tanh(qd/eps) for the Coulomb sign when model.json has none", unit="rad/s", ge=0
    )
    momentum: dict[str, Any] = setting(
        {"gain": [90.0, 50.0, 50.0, 90.0, 90.0, 40.0]}, "momentum observer (Eq. 25)", eq="Eq. 25"
    )
    ndob: dict[str, Any] = setting(
        {"beta": 30.0, "gain": "analytic", "bound_samples": 256, "bound_seed": 0},
        "nonlinear disturbance observer",
        eq="Eq. 17-21",
    )
    sliding: dict[str, Any] = setting(
        {"S1": [20.0, 30.0, 20.0, 30.0, 20.0, 30.0], "S2": 0.0, "T2": 0.0, "eps": 0.02},
        "super-twisting observer",
        eq="Eq. 29-30",
    )
    kalman: dict[str, Any] = setting(
        {"Q_p": 0.01, "Q_tau": 1000.0, "R_qd": 1e-4, "P0_tau": 1.0}, "Kalman filter", eq="Eq. 26-28"
    )
    filtered: dict[str, Any] = setting({"cutoff": 20.0}, "filtered dynamics", eq="Eq. 35")
    bandpass: dict[str, Any] = setting(
        {"low": 1.0, "high": 60.0}, "band-pass filtered dynamics", eq="Eq. 35"
    )

    @classmethod
    def _check_value(
        cls, key: str, value: Any, tp: Any, spec: Any, default: Any, where: str
    ) -> None:
        """An observer's table: only that it is a table here; its keys and values are
        checked against the observer class (:func:`ursafe.configcheck.check_config`)."""
        if key == "friction_eps":
            super()._check_value(key, value, tp, spec, default, where)
        elif not isinstance(value, dict):
            raise InputError(f"{where}: [observers.{key}] must be a table, got {value!r}")

    def table(self, name: str) -> dict[str, Any]:
        """The ``[observers.NAME]`` table (empty for an observer without one)."""
        value = getattr(self, name, None)
        return dict(value) if isinstance(value, dict) else {}


@dataclass(frozen=True)
class ThresholdsSection(Section):
    NAME = "thresholds"
    DOC = "Static and dynamic bounds, and the stated false-alarm rate (paper §3.4)."

    margin: float = setting(0.1, "ub = max + margin |max| + abs_margin", ge=0, eq="§3.4")
    abs_margin: float = setting(0.0, "added to every bound", unit="N m", ge=0)
    noise_margin: float = setting(
        1.0, "+ this many std of the estimate's high-frequency noise", ge=0
    )
    warmup: float = setting(1.0, "skipped at the start of each collision-free log", unit="s", ge=0)
    kind: str = setting(
        "static", "static, or dynamic: c0 + c1 |qd| + c2 |qdd| per joint", choices=THRESHOLD_KINDS
    )
    qdd_cutoff: float = setting(
        30.0, "causal acceleration estimate of the dynamic bounds", unit="rad/s", gt=0
    )
    false_alarm_rate: str = setting("", "e.g. '1/10h': bounds for this rate; '' = the margin rule")
    block: float = setting(
        0.0, "block length of the false-alarm fit (0 = one per log)", unit="s", ge=0
    )
    false_alarm_bootstrap: int = setting(
        200, "bootstrap resamples of the stated rate's interval", ge=0
    )
    false_alarm_seed: int = setting(0, "seed of the bootstrap", ge=0)
    false_alarm_phases: int = setting(1, "phases per block: one fit per phase of the task", ge=1)
    false_alarm_method: str = setting(
        "auto", "combined | union | auto", choices=FALSE_ALARM_METHODS
    )


@dataclass(frozen=True)
class DetectionSection(Section):
    NAME = "detection"
    DOC = "Events from the estimates and the bounds; what a log must cover."

    observers: tuple[str, ...] = setting(("ndob", "ndob:beta=5"), "the detectors (Tables 4-5)")
    baseline: bool = setting(
        True, "add the Eq. 38 baseline when the logs have target currents", eq="Eq. 38"
    )
    merge_gap: float = setting(0.2, "crossings closer than this are one event", unit="s", ge=0)
    warmup: float = setting(1.0, "crossings at the start of a log are ignored", unit="s", ge=0)
    min_samples: int = setting(3, "consecutive samples out of band for an event", ge=1)
    tolerance: float = setting(
        0.5, "an event may start this long after a collision", unit="s", ge=0
    )
    min_coverage: float = setting(
        0.9, "share of a log that must be evaluated, else exit 3", gt=0, le=1
    )
    max_gap_samples: int = setting(5, "a step longer than this many nominal steps is a gap", ge=1)
    dual: tuple[str, ...] = setting((), "dual detectors 'FAST,SLOW'")
    payload_mass: float = setting(
        -1.0, "the payload the observers' model carries; < 0: each log's", unit="kg"
    )
    payload_com: tuple[float, ...] = setting(
        (), "its centre of mass in tool0 ([] = the flange)", unit="m"
    )
    payload_inertia: tuple[float, ...] = setting(
        (), "about its centre of mass (Ixx Iyy Izz Ixy Ixz Iyz); [] = a point mass", unit="kg m^2"
    )


@dataclass(frozen=True)
class DriftSection(Section):
    NAME = "drift"
    DOC = "Drift told apart from a collision: an online friction and payload estimate."

    enabled: bool = setting(True, "estimate and remove the drift")
    time_constant: float = setting(10.0, "forgetting of the estimate", unit="s", gt=0)
    update_period: float = setting(0.05, "one update per block of this length", unit="s", gt=0)
    settle: float = setting(0.1, "the observer's own start not learnt", unit="s", ge=0)
    hold: float = setting(0.5, "not learnt after a sample beyond the gate", unit="s", ge=0)
    gate: float = setting(1.0, "bound half-widths beyond the bounds still learnt", ge=0)
    max_rate: float = setting(
        0.5, "bound half-widths per second the removed torque may change", unit="1/s", gt=0
    )
    prior_friction: float = setting(0.3, "prior std of a relative friction change", gt=0)
    prior_mass: float = setting(3.0, "prior std of an undeclared payload", unit="kg", gt=0)
    payload: bool = setting(True, "estimate an undeclared payload too")
    report_friction: float = setting(
        0.06, "a relative friction change is reported beyond this", ge=0
    )
    report_mass: float = setting(
        0.5, "an undeclared payload is reported beyond this", unit="kg", ge=0
    )


@dataclass(frozen=True)
class IsolationSection(Section):
    NAME = "isolation"
    DOC = "Which link was hit and how hard."

    z: float = setting(3.0, "a joint is loaded beyond mean +- z sigma", gt=0)
    weak_z: float = setting(2.0, "joints between weak_z and z sigma: a weak wrist signal", gt=0)
    contact_link: int = setting(
        7, "link of the force estimate (6 = last link, 7 = tool0)", check=_LINK
    )
    contact_point: tuple[float, ...] = setting(
        (0.0, 0.0, 0.0), "contact point in that link's frame", unit="m", nonempty=True
    )
    force_smooth: float = setting(0.1, "centred average of the force estimate", unit="s", ge=0)
    signal: str = setting(
        "decoupled", "NDOB: its decoupled estimate, or the estimate", choices=ISOLATION_SIGNALS
    )
    rate: float = setting(30.0, "bandwidth of the decoupled estimate", unit="1/s", gt=0)
    force_beta: float = setting(
        30.0, "the force from an NDOB of this rate (0: the detector's)", unit="1/s", ge=0
    )
