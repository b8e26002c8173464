"""A detector's thresholds: the bounds its estimate stays within without a collision
(paper §2.3, §3.4).

* :mod:`~ursafe.detection.thresholds.bounds`: the two kinds of bounds, static and
  dynamic (:class:`~ursafe.detection.thresholds.bounds.Thresholds`);
* :mod:`~ursafe.detection.thresholds.static`: static bounds from collision-free runs
  (the paper's margin rule, Figure 8);
* :mod:`~ursafe.detection.thresholds.dynamic`: bounds growing with the joint speed and
  acceleration;
* :mod:`~ursafe.detection.thresholds.false_alarm`: bounds for a stated false-alarm rate,
  and :mod:`~ursafe.detection.thresholds.false_alarm_check`, its check on the simulator;
* :mod:`~ursafe.detection.thresholds.fit`: the thresholds file of a set of detectors
  (:func:`~ursafe.detection.thresholds.fit.build_thresholds`), read by
  :mod:`~ursafe.detection.thresholds.file` (``ursafe-thresholds/1``).

The public names are exported by :mod:`ursafe.detection`.
"""
