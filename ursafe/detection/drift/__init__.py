"""Drift told apart from a collision: an online estimate of the slowly varying model error.

A robot in production is not the robot of its calibration: its joints warm up (a
harmonic drive's friction falls by some 10-25 %), a tool nobody declared hangs on
the flange, the task runs at another speed. Each leaves a model error in the
observers' disturbance estimate :math:`\\hat\\tau_d` that is *slow, persistent and
shaped like the model's own terms*, while a contact is a torque
:math:`J(q)^T F` that starts and ends. This module estimates the first kind and
removes it before the thresholds, so that a change of conditions does not become a
collision event, and reports it as its own kind of result (:class:`DriftReport`).

Model of the drift (per joint :math:`j`, parameters :math:`\\theta`):

.. math::

    \\hat\\tau_{d,j} \\approx \\underbrace{\\theta_{v,j}\\, f_{v,j}\\dot q_j
    + \\theta_{c,j}\\, f_{c,j}\\,\\sigma(\\dot q_j)}_{\\text{friction change}}
    \\; - \\; \\sum_k G_{jk}(q)\\, \\Delta\\pi_k

where :math:`f_v, f_c` are the model's viscous and Coulomb friction (Eq. 3), so
:math:`\\theta_{v}, \\theta_{c}` are *relative* friction changes (0.2 = the joint's
friction is 20 % *lower* than the model's: :math:`\\tau_d = F_{model} - F_{true}`),
and :math:`G(q)` are the gravity columns of the last link's mass and first moments
(an undeclared payload :math:`\\Delta\\pi = (m, m c_x, m c_y, m c_z)`). Every column
passes through the observer's own disturbance response (a first-order filter of
the rate measured on the observer itself, :func:`disturbance_rate`), so that the
subtracted drift has the lag of the estimate it corrects.

Estimator (causal, the same offline and live): exponentially forgetting weighted
least squares with a zero-mean Gaussian prior (``prior_friction`` relative,
``prior_mass`` kg), updated every ``update_period`` seconds from the samples whose
*adapted* estimate lies inside the detection bounds, more than ``hold`` seconds
away from any sample outside them (a contact's samples are never learnt), with a
rate limit after the warm-up: one update may change the subtracted torque by at
most ``max_rate`` x ``update_period`` times the bound's half-width per joint. What it
cannot absorb: a contact whose torque rises faster than ``max_rate`` half-widths per
second is detected before it is learnt; a contact that builds up more slowly than
that over several ``time_constant`` (about ``1 / max_rate`` s per half-width), or a
vertical force at the tool that stays for minutes, is indistinguishable from a
payload and may be absorbed (docs/observers.md, "Drift").
"""

# the names beside __all__ (``name as name``) are the package's own too: the live
# detector, the thresholds and the documentation's numbers use them
from ursafe.detection.drift.adapt import adapt_log, calibrate_drift
from ursafe.detection.drift.adapt import median_rate as median_rate
from ursafe.detection.drift.columns import StreamingColumns as StreamingColumns
from ursafe.detection.drift.columns import (
    disturbance_rate,
    drift_regressor,
    filtered_columns,
    supports_drift,
)
from ursafe.detection.drift.columns import drift_regressor_names as drift_regressor_names
from ursafe.detection.drift.columns import momentum_rate as momentum_rate
from ursafe.detection.drift.report import DriftReport
from ursafe.detection.drift.settings import DriftSettings
from ursafe.detection.drift.tracker import SHRINK as SHRINK
from ursafe.detection.drift.tracker import DriftTracker, adapt_estimate

__all__ = [
    "supports_drift",
    "DriftReport",
    "DriftSettings",
    "DriftTracker",
    "adapt_estimate",
    "adapt_log",
    "calibrate_drift",
    "disturbance_rate",
    "drift_regressor",
    "filtered_columns",
]
