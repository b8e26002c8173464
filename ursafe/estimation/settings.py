"""The identification settings of a config (``[estimation]``): what the typed section
:class:`~ursafe.settings.pipeline.EstimationSection` says, turned into the stage's objects.

``friction_transition = "auto"`` (default): each joint's Coulomb transition is identified
from the data (:mod:`ursafe.estimation.transition`); ``"fixed"``: every joint
``tanh(qd / friction_eps)`` (``sign`` when 0), a stated override.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np

from ursafe.estimation.gain_prior import GainPrior
from ursafe.estimation.transition import TransitionChoice, fixed_choice, select_transition
from ursafe.processing.filtering import Signals

if TYPE_CHECKING:
    from ursafe.model.base import BaseModel
    from ursafe.settings.pipeline import EstimationSection


def transition_mode(ec: EstimationSection) -> tuple[str | None, float | None]:
    """``("auto", None)``, or ``(None, eps)`` for the configured override (eps None: sign)."""
    if ec.friction_transition == "auto":
        return "auto", None
    eps = ec.friction_eps
    return None, (float(eps) if eps and eps > 0 else None)


def gain_prior(ec: EstimationSection, n: int) -> GainPrior:
    """The drive-gain prior of ``[estimation.drive_gain_prior]``."""
    return GainPrior.from_config(ec.drive_gain_prior, n)


def early_transition(
    base: BaseModel,
    sigs: Sequence[Signals],
    ec: EstimationSection,
    prior: GainPrior,
    progress: Callable[[str], None] | None = None,
) -> TransitionChoice:
    """The transitions for the drive-gain problem, before the gains are known.

    Selected on the given (unloaded) runs with the prior's nominal gains: the rows of
    the joints must carry torques, not currents, since the rigid-body parameters they
    share only fit consistently scaled rows. The estimation selects again with the
    identified gains. ``progress`` gets the search's lines (:func:`select_transition`).
    """
    mode, eps = transition_mode(ec)
    if mode is None:
        return fixed_choice(base.robot.n, eps)
    k = np.asarray(prior.nominal, dtype=float)
    return select_transition(
        base,
        sigs,
        [s.current * k for s in sigs],
        progress=progress,
        label="Coulomb transitions for the drive gains",
    )
