"""A stated prior for the drive gains and its combination with the payload experiment.

The payload experiment (paper Eq. 9-10) determines a joint's gain only where the
payload's known mass and centre of mass change that joint's torque well above what the
model leaves unexplained (the payload signal ratio, :mod:`ursafe.estimation.drive_gains`).
Elsewhere least squares pulls the gain towards 0 (errors in the current-side
"regressor"), and a gain that is wrong by 9x scales every N*m figure of that joint.
So every gain comes with a source:

* ``data``  : the payload signal ratio is at least ``min_signal_ratio``; the gain is the
  Gaussian posterior of the experiment's estimate (cluster-robust standard deviation)
  and the prior, ``k = (k_d / s_d^2 + k_p / s_p^2) / (1 / s_d^2 + 1 / s_p^2)``;
* ``prior`` : the experiment cannot determine it; the gain is the prior mean with the
  prior standard deviation, and the drive-gain problem is solved again with it fixed
  (so that the other unknowns do not absorb a collapsed gain);
* ``fixed`` : the user's own value (``fixed_drive_gains`` / ``--fix-gain``), std 0.

The prior (config ``[estimation.drive_gain_prior]``): a nominal gain per joint with a
relative standard deviation, and the drive size of each joint. Same-size drives of one
arm share their scale: the prior of an undetermined joint is its nominal value times the
mean ratio ``k_data / k_nominal`` of its same-size joints that the data do determine
(when there are any), so a robot whose drives all run 6 % above nominal gets that for
the undetermined one too. The built-in nominal values are the UR10e gains published with
the paper (its Table 2), with 10 % standard deviation; for another robot, state your own.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ursafe.errors import InputError

if TYPE_CHECKING:
    from ursafe.settings.pipeline import DriveGainPriorSection

#: the paper's Table 2 (UR10e), the built-in nominal values [N m / A]
UR10E_NOMINAL = (10.0, 10.6956, 8.4566, 9.0029, 9.48, 10.1232)
#: UR10e drive sizes (base, shoulder: size 4; elbow: size 3; wrists: size 2)
UR10E_DRIVE_SIZE = (4, 4, 3, 2, 2, 2)
#: below this payload signal ratio a gain is not taken from the data
MIN_SIGNAL_RATIO = 3.0
#: the data-determined gains may differ from the prior by this many prior stds on median
MAX_PRIOR_DEVIATION = 3.0


@dataclass
class GainPrior:
    """Nominal gains, their relative standard deviation and the drive size of each joint."""

    nominal: np.ndarray
    rel_std: np.ndarray
    drive_size: list[int]
    min_signal_ratio: float = MIN_SIGNAL_RATIO
    source: str = "built-in (UR10e, paper Table 2)"

    @property
    def std(self) -> np.ndarray:
        return self.nominal * self.rel_std

    @classmethod
    def from_config(cls, section: DriveGainPriorSection | None, n: int) -> GainPrior:
        """The prior of config ``[estimation.drive_gain_prior]`` (None: the built-in
        UR10e values, :data:`UR10E_NOMINAL`)."""
        where = "[estimation.drive_gain_prior]"
        if section is None:
            nominal: Any = list(UR10E_NOMINAL)
            rel_std: Any = 0.1
            drive_size: Any = UR10E_DRIVE_SIZE
            min_ratio: Any = MIN_SIGNAL_RATIO
            src = cls.source
        else:
            nominal, rel_std = section.nominal, section.rel_std
            drive_size, min_ratio = section.drive_size, section.min_signal_ratio
            src = "config"
        try:
            nom = np.asarray(nominal, dtype=float)
            rel = np.broadcast_to(np.asarray(rel_std, dtype=float), nom.shape)
            size = [int(x) for x in drive_size]
            ratio = float(min_ratio)
        except (TypeError, ValueError):
            raise InputError(f"{where}: expected numbers") from None
        if nom.shape != (n,) or len(size) != n:
            raise InputError(f"{where}: nominal and drive_size need {n} values each")
        if not (np.all(np.isfinite(nom)) and np.all(nom > 0)):
            raise InputError(f"{where} nominal: gains must be positive, got {nom.tolist()}")
        if not (np.all(rel > 0) and np.all(rel <= 0.5)):
            raise InputError(f"{where} rel_std must be in (0, 0.5], got {rel.tolist()}")
        if not ratio > 0:
            raise InputError(f"{where} min_signal_ratio must be > 0, got {ratio}")
        return cls(nom, np.array(rel, dtype=float), size, ratio, src)


@dataclass
class GainPosterior:
    """The gains with their standard deviation and source per joint."""

    gains: np.ndarray
    std: np.ndarray
    source: list[str]
    prior_mean: np.ndarray
    prior_std: np.ndarray
    notes: list[str] = field(default_factory=list)


def undetermined(signal_ratio: np.ndarray, prior: GainPrior, fixed: dict[int, float]) -> list[int]:
    """Joints whose gain the experiment cannot determine (ratio below the limit)."""
    return [
        j
        for j, r in enumerate(np.asarray(signal_ratio))
        if j not in fixed and not (np.isfinite(r) and r >= prior.min_signal_ratio)
    ]


def prior_means(
    prior: GainPrior, data_gains: np.ndarray, determined: list[int]
) -> tuple[np.ndarray, list[str]]:
    """Prior mean per joint: nominal, scaled by the same-size joints the data determine."""
    mean = prior.nominal.copy()
    notes = []
    for j in range(mean.size):
        mates = [i for i in determined if i != j and prior.drive_size[i] == prior.drive_size[j]]
        if mates:
            scale = float(np.mean([data_gains[i] / prior.nominal[i] for i in mates]))
            mean[j] = prior.nominal[j] * scale
            notes.append(
                f"joint {j + 1}: prior {mean[j]:.3g} = nominal x {scale:.3f}"
                f" (same-size drive(s) {', '.join(str(i + 1) for i in mates)})"
            )
    return mean, notes


def combine(
    data_gains: np.ndarray,
    data_std: np.ndarray,
    prior: GainPrior,
    signal_ratio: np.ndarray,
    fixed: dict[int, float],
) -> GainPosterior:
    """Posterior gains and sources (see the module docstring)."""
    n = data_gains.size
    undet = undetermined(signal_ratio, prior, fixed)
    det = [j for j in range(n) if j not in undet and j not in fixed]
    mean, notes = prior_means(prior, data_gains, det)
    notes = [x for x in notes if any(x.startswith(f"joint {j + 1}:") for j in undet)]
    pstd = mean * prior.rel_std
    gains = np.empty(n)
    std = np.empty(n)
    source = []
    for j in range(n):
        if j in fixed:
            gains[j], std[j] = fixed[j], 0.0
            source.append("fixed")
        elif j in undet:
            gains[j], std[j] = mean[j], pstd[j]
            source.append("prior")
        else:
            sd = max(float(data_std[j]), 1e-12)
            a, b = 1.0 / sd**2, 1.0 / pstd[j] ** 2
            gains[j] = (data_gains[j] * a + mean[j] * b) / (a + b)
            std[j] = (a + b) ** -0.5
            source.append("data")
    return GainPosterior(gains, std, source, mean, pstd, notes)


def check_against_prior(
    data_gains: np.ndarray, prior: GainPrior, determined: list[int], payload_mass: float
) -> None:
    """Refuse an experiment whose determined gains are all far off the prior.

    Every gain of the payload experiment scales with the stated payload mass, so a wrong
    mass (or a loaded and unloaded pair swapped: negative gains) shows as a common factor
    against the prior. More than ``MAX_PRIOR_DEVIATION`` prior standard deviations on
    median is an :class:`InputError`.
    """
    if not determined:
        return
    ratio = np.array([data_gains[j] / prior.nominal[j] for j in determined])
    med = float(np.median(ratio))
    lim = MAX_PRIOR_DEVIATION * float(np.median(prior.rel_std[determined]))
    if med <= 0:
        raise InputError(
            f"drive gains: the payload acts with the wrong sign (median gain / prior"
            f" {med:.2f}): are the unloaded and loaded logs swapped?"
        )
    if abs(med - 1.0) > lim:
        raise InputError(
            f"drive gains: the gains the payload determines are {med:.2f}x the prior on"
            f" median (limit 1 +- {lim:.2f}): is the payload mass ({payload_mass} kg) right?"
            " (or state this robot's own prior in [estimation.drive_gain_prior])"
        )
