"""The named choices of the config, each defined once.

The section classes (:mod:`ursafe.settings.pipeline`, :mod:`ursafe.settings.detection`,
:mod:`ursafe.settings.runs`) declare them on their fields; the code that acts on a choice
imports the same tuple (``ursafe.estimation.estimate.METHODS`` is
:data:`ESTIMATION_METHODS`, and so on), so a new choice is added in one place.
"""

from __future__ import annotations

#: ``[trajectory] objective``: the paper's cond(W_b) or log det of the information
OBJECTIVES = ("cond", "logdet")
#: ``[simulation] integrator``
INTEGRATORS = ("semi-implicit", "rk4")
#: the simulator's friction law (``[simulation] friction``)
FRICTIONS = ("tanh", "stribeck")
#: ``[estimation] method`` (paper §2.1: OLS, WLS, the physically consistent SDP of Eq. 8)
ESTIMATION_METHODS = ("ols", "wls", "pc")
#: ``[estimation] consistency`` (Eq. 8 physical, Eq. 7 semi-physical)
CONSISTENCIES = ("physical", "semi-physical")
#: ``[estimation] friction_transition``
FRICTION_TRANSITIONS = ("auto", "fixed")
#: ``[estimation] friction_terms``: the terms beyond Eq. 3 chosen per joint by held-out
#: error, none (Eq. 3 with the identified transition), or the single-joint runs'
#: nonlinear friction
FRICTION_TERMS = ("auto", "linear", "nonlinear")
#: ``[estimation] drive_gain_method``
DRIVE_GAIN_METHODS = ("oe", "sdp", "ols", "tls")
#: ``[observers.ndob] gain``: Eq. 21 or the LMI of Eq. 20
NDOB_GAINS = ("analytic", "lmi")
#: ``[thresholds] kind``
THRESHOLD_KINDS = ("static", "dynamic")
#: ``[thresholds] false_alarm_method``
FALSE_ALARM_METHODS = ("auto", "combined", "union")
#: ``[isolation] signal``
ISOLATION_SIGNALS = ("decoupled", "estimate")
#: ``[identify] source``
IDENTIFY_SOURCES = ("simulate", "logs")
#: ``[evaluate] thresholds``
EVALUATE_THRESHOLDS = ("task", "global")
#: ``[fleet] format`` of the events table
EVENT_FORMATS = ("csv", "parquet")
#: ``[live] client``
LIVE_CLIENTS = ("socket", "ur_rtde")
#: ``[ros] effort``: what the bag's effort field holds
ROS_EFFORTS = ("current", "torque")
