"""Disturbance observers of the paper's §2.2 and §3.1, streaming and batch.

==========  =============================================  ==========
name        observer                                       equations
==========  =============================================  ==========
momentum    :class:`MomentumObserver`                      Eq. 22-25
ndob        :class:`NonlinearDisturbanceObserver`          Eq. 14-21
sliding     :class:`SlidingModeObserver`                   Eq. 29-30
kalman      :class:`KalmanObserver`                        Eq. 26-28
filtered    :class:`FilteredDynamicsObserver`              Eq. 31-35
bandpass    :class:`BandPassObserver`                      Eq. 31-35 BP
==========  =============================================  ==========

Every observer estimates :math:`\\tau_d` of Eq. (13), the torque acting on each
joint besides the motor torque (positive along the joint's positive direction);
see :mod:`ursafe.observers.base` for the conventions, and
:mod:`ursafe.observers.dynamics` for the model interface.

>>> from ursafe.observers import make_observer, Pendulum1DoF
>>> obs = make_observer("momentum", Pendulum1DoF(), gain=20.0)
>>> tau_d = obs.replay(t, q, qd, tau)       # (N, 1); obs.step(...) for streaming
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from ursafe.errors import InputError
from ursafe.observers.bandpass import BandPassObserver
from ursafe.observers.base import LogTerms, Observer
from ursafe.observers.closed_form import Pendulum1DoF, TwoLinkPlanar
from ursafe.observers.dynamics import DynamicsModel, RobotDynamics
from ursafe.observers.filtered import FilteredDynamicsObserver
from ursafe.observers.inverse_dynamics import InverseDynamicsModel
from ursafe.observers.kalman import KalmanObserver
from ursafe.observers.momentum import MomentumObserver
from ursafe.observers.ndob import NonlinearDisturbanceObserver
from ursafe.observers.ndob_gain import ndob_bounds
from ursafe.observers.sliding import SlidingModeObserver

if TYPE_CHECKING:
    from ursafe.settings import Settings

#: Registry: name -> observer class.
OBSERVERS: dict[str, type[Observer]] = {
    "momentum": MomentumObserver,
    "ndob": NonlinearDisturbanceObserver,
    "sliding": SlidingModeObserver,
    "kalman": KalmanObserver,
    "filtered": FilteredDynamicsObserver,
    "bandpass": BandPassObserver,
}

__all__ = [
    "OBSERVERS",
    "BandPassObserver",
    "DynamicsModel",
    "FilteredDynamicsObserver",
    "InverseDynamicsModel",
    "KalmanObserver",
    "LogTerms",
    "MomentumObserver",
    "NonlinearDisturbanceObserver",
    "Observer",
    "Pendulum1DoF",
    "RobotDynamics",
    "SlidingModeObserver",
    "TwoLinkPlanar",
    "make_observer",
    "ndob_bounds",
    "observer_defaults",
]


def make_observer(name: str, model: DynamicsModel, **params: Any) -> Observer:
    """Build the observer ``name`` for ``model`` with tuning ``params``, fitted.

    The observer's settings are checked and stored, then :meth:`Observer.fit` computes
    what they imply (the NDOB's bounds and gain, Eq. 20-21), so the result is ready
    to :meth:`~Observer.step` and :meth:`~Observer.replay`.

    Parameters
    ----------
    name : {"momentum", "ndob", "sliding", "kalman", "filtered"}
    model : DynamicsModel
    **params
        Keyword arguments of the observer class (see each class); ``None`` values
        are dropped (= the class default).

    Raises
    ------
    InputError
        Unknown observer or parameter, or an invalid value.
    SolverError
        The NDOB's LMI gain (``gain="lmi"``, Eq. 20) is infeasible or failed.
    """
    try:
        cls = OBSERVERS[name]
    except KeyError:
        raise InputError(
            f"unknown observer {name!r}; choose one of: {', '.join(OBSERVERS)}"
        ) from None
    import inspect

    allowed = [p for p in inspect.signature(cls.__init__).parameters if p not in ("self", "model")]
    unknown = sorted(set(params) - set(allowed))
    if unknown:
        raise InputError(
            f"observer {name!r}: unknown parameter(s) {', '.join(unknown)}; "
            f"allowed: {', '.join(allowed)}"
        )
    return cls(model, **{k: v for k, v in params.items() if v is not None}).fit()


def observer_defaults(
    name: str, settings: Settings | Mapping[str, Any] | None = None
) -> dict[str, Any]:
    """Default tuning of observer ``name`` from the ``[observers.<name>]`` table.

    ``settings``: :class:`~ursafe.settings.Settings` (a loaded config mapping is
    converted, :func:`~ursafe.settings.as_settings`); the built-in
    ``configs/ur10e.toml`` when omitted. For the NDOB the joint and velocity limits
    of the ``[trajectory]`` section are added (for the bounds of Eq. 21) unless set.
    """
    from ursafe.settings import as_settings

    if name not in OBSERVERS:
        raise InputError(f"unknown observer {name!r}; choose one of: {', '.join(OBSERVERS)}")
    settings = as_settings(settings)
    params = settings.observers.table(name)
    if name == "ndob":
        traj = settings.trajectory
        for key in ("q_min", "q_max", "qd_max"):
            if key not in params:
                params[key] = list(getattr(traj, key))
    return params
