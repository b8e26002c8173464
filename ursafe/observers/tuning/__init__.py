"""Tuning the observers from logs (paper §3.3): what the observers' settings are made from.

* :mod:`ursafe.observers.tuning.kalman`: the Kalman observer's covariances from
  single-joint logs (:func:`~ursafe.observers.tuning.kalman.tune_kalman`, behind
  ``ursafe tune kalman``);
* :mod:`ursafe.observers.tuning.segments`: a tuning log's moving joint, its
  constant-velocity segments, and the tuning's settings
  (:class:`~ursafe.observers.tuning.segments.KalmanTuningSettings`);
* :mod:`ursafe.observers.tuning.toml`: a result as an ``[observers.kalman]`` config block.

The NDOB's gain is designed where the observer is (:mod:`ursafe.observers.ndob_gain`:
the analytic Eq. 21 and the LMI gain), since the observer computes it when it is fitted.
"""

from __future__ import annotations

from ursafe.observers.tuning.kalman import tune_kalman
from ursafe.observers.tuning.segments import KalmanTuningSettings
from ursafe.observers.tuning.toml import kalman_toml

__all__ = ["KalmanTuningSettings", "kalman_toml", "tune_kalman"]
