"""Collision detection (paper §2.3, §3.4): thresholds, events, the Eq. 38 baseline.

* :mod:`~ursafe.detection.settings`: every ``[detection]`` / ``[thresholds]`` /
  ``[isolation]`` setting (:class:`DetectionSettings`);
* :mod:`~ursafe.detection.specs`: detector specs and dual detectors;
* :mod:`~ursafe.detection.thresholds`: everything about a detector's bounds --
  :mod:`~ursafe.detection.thresholds.bounds`, static and dynamic bounds
  (:class:`StaticThresholds`, :class:`DynamicThresholds`);
  :mod:`~ursafe.detection.thresholds.static`, :mod:`~ursafe.detection.thresholds.dynamic`,
  :mod:`~ursafe.detection.thresholds.false_alarm`: fitting them from collision-free runs;
  :mod:`~ursafe.detection.thresholds.fit`: the thresholds file of a set of detectors,
  read by :mod:`~ursafe.detection.thresholds.file`;
* :mod:`~ursafe.detection.events`: threshold crossings -> collision events, and their
  evaluation against ground-truth labels (delay, missed, false positives);
* :mod:`~ursafe.detection.baseline`: the controller's own estimate (Eq. 38);
* :mod:`~ursafe.detection.engine`: observers + thresholds + events on logs (used by
  the CLI), reporting a :class:`DetectionReport` (:mod:`~ursafe.detection.report`);
  its steps: :mod:`~ursafe.detection.selection` (which detectors, which model) and
  :mod:`~ursafe.detection.log_events` (one log's events), with the drift removed
  first (:mod:`~ursafe.detection.drift`) and the coverage stated
  (:mod:`~ursafe.detection.coverage`);
* :mod:`~ursafe.detection.campaign_plan`: the plan of an ``ursafe evaluate`` campaign;
* :mod:`~ursafe.detection.plots`: Figures 3-8.
"""

from ursafe.detection.baseline import BASELINE_NAME, ur_baseline
from ursafe.detection.engine import detect_log, detect_logs
from ursafe.detection.estimates import estimates_for_log, make_detector
from ursafe.detection.events import (
    Event,
    collision_intervals,
    combine_events,
    crossing_mask,
    detect_events,
    evaluate,
)
from ursafe.detection.report import DetectionReport
from ursafe.detection.settings import DetectionSettings
from ursafe.detection.specs import DetectorSpec, parse_spec
from ursafe.detection.thresholds.bounds import DynamicThresholds, StaticThresholds, Thresholds
from ursafe.detection.thresholds.file import parse_thresholds, read_thresholds
from ursafe.detection.thresholds.fit import build_thresholds
from ursafe.detection.thresholds.static import compute_thresholds

__all__ = [
    "BASELINE_NAME",
    "DetectionReport",
    "DetectionSettings",
    "DetectorSpec",
    "DynamicThresholds",
    "Event",
    "StaticThresholds",
    "Thresholds",
    "build_thresholds",
    "collision_intervals",
    "combine_events",
    "compute_thresholds",
    "crossing_mask",
    "detect_events",
    "detect_log",
    "detect_logs",
    "estimates_for_log",
    "evaluate",
    "make_detector",
    "parse_spec",
    "parse_thresholds",
    "read_thresholds",
    "ur_baseline",
]
