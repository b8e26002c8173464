"""Collision detection (paper §2.3, §3.4): thresholds, events, the Eq. 38 baseline.

* :mod:`~ursafe.detection.thresholds`: static per-joint bounds from collision-free runs;
* :mod:`~ursafe.detection.events`: threshold crossings -> collision events, and their
  evaluation against ground-truth labels (delay, missed, false positives);
* :mod:`~ursafe.detection.baseline`: the controller's own estimate (Eq. 38);
* :mod:`~ursafe.detection.pipeline`: observers + thresholds + events on logs (used by
  the CLI);
* :mod:`~ursafe.detection.plots`: Figures 3-8.
"""

from ursafe.detection.baseline import BASELINE_NAME, ur_baseline
from ursafe.detection.events import (
    Event,
    collision_intervals,
    combine_events,
    crossing_mask,
    detect_events,
    evaluate,
)
from ursafe.detection.thresholds import Thresholds, compute_thresholds

__all__ = [
    "BASELINE_NAME",
    "Event",
    "Thresholds",
    "collision_intervals",
    "combine_events",
    "compute_thresholds",
    "crossing_mask",
    "detect_events",
    "evaluate",
    "ur_baseline",
]
