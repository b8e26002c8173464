"""The settings of the drift estimate (config ``[drift]``, :mod:`ursafe.detection.drift`)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

from ursafe.errors import InputError

if TYPE_CHECKING:
    from ursafe.settings.detection import DriftSection

__all__ = ["DriftSettings"]


@dataclass(frozen=True)
class DriftSettings:
    """Settings of the drift estimate (config ``[drift]``).

    Attributes
    ----------
    enabled : bool
        Estimate and remove the drift (default True).
    time_constant : float
        Forgetting time constant of the estimator [s] (the data of the last few
        ``time_constant`` seconds count), > 0.
    update_period : float
        The estimate is updated every this many seconds [s], > 0.
    settle : float
        Samples of the first ``settle`` seconds of a log (or after a reconnection) are
        not learnt: the observer's own transient [s].
    hold : float
        Samples within ``hold`` seconds of a sample outside the bounds are not learnt [s].
    gate : float
        After the warm-up, a sample is learnt while its adapted estimate stays within
        the bounds widened by ``gate`` half-widths on each side (0: the bounds
        themselves): a model error the warm-up did not resolve keeps being learnt, a
        contact (far outside) freezes the estimate.
    max_rate : float
        After the warm-up, one second of updates changes the subtracted torque by at
        most ``max_rate`` bound half-widths per joint [1/s].
    prior_friction : float
        Prior standard deviation of a relative friction change (0.3 = 30 %).
    prior_mass : float
        Prior standard deviation of an undeclared payload mass [kg]; its first
        moments get ``prior_mass x 0.2 m``.
    payload : bool
        Include the undeclared-payload columns (default True).
    report_friction : float
        A relative friction change is reported above this size (and 4 standard
        deviations).
    report_mass : float
        An undeclared payload is reported above this mass [kg] (and 4 standard
        deviations).
    """

    enabled: bool = True
    time_constant: float = 10.0
    update_period: float = 0.05
    settle: float = 0.1
    hold: float = 0.5
    max_rate: float = 0.5
    gate: float = 1.0
    prior_friction: float = 0.3
    prior_mass: float = 3.0
    payload: bool = True
    report_friction: float = 0.06
    report_mass: float = 0.5

    def __post_init__(self) -> None:
        positive = ("time_constant", "update_period", "max_rate", "prior_friction", "prior_mass")
        for name in positive:
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise InputError(f"[drift] {name} must be a number > 0, got {v!r}")
        for name in ("settle", "hold", "gate", "report_friction", "report_mass"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise InputError(f"[drift] {name} must be a number >= 0, got {v!r}")

    @classmethod
    def from_config(cls, section: DriftSection) -> DriftSettings:
        """From the typed ``[drift]`` section."""
        return cls(**{name: getattr(section, name) for name in cls.__dataclass_fields__})

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)
