"""The outcome of ``detect`` on one log: :class:`DetectionReport`.

One report per log: the file and the thresholds it was evaluated with, what was
evaluated (:class:`~ursafe.detection.coverage.Coverage`), every detector's events
(paper §3.4; the combined detection of all observers and of each dual detector),
the Eq. 38 baseline, the ground truth of simulated logs and the warnings -- or, for
a log that could not be evaluated, its error and exit code. :meth:`DetectionReport.to_dict`
is the JSON of ``ursafe detect --json`` and of the fleet's report files.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from ursafe.detection.coverage import Coverage, coverage_exit_code
from ursafe.detection.events import Event
from ursafe.errors import EXIT_COLLISION, EXIT_DRIFT, EXIT_OK

__all__ = ["DetectionReport"]


@dataclass
class DetectionReport:
    """What ``detect`` found on one log.

    Attributes
    ----------
    log : the log's name (its file). thresholds : the thresholds file it used.
    t_first, t_last, n_samples : the log's time span [s] and length.
    coverage : what was evaluated (:mod:`ursafe.detection.coverage`).
    detectors : label -> ``{"observer", "params", "threshold_kind", "n_events",
        "first_detection"}`` of every observer detector run.
    events : every observer detector's events, by start time.
    combined : those events combined (one detection = the first of any observer).
    combos : label ``FAST+SLOW`` -> its member labels. combo_events : label -> events.
    baseline : the Eq. 38 baseline's entry (None without target currents).
    ground_truth : detection against the log's collision labels (None without them).
    warnings : one line each.
    drift : one :class:`~ursafe.detection.drift.DriftReport` dict per observer detector
        (:mod:`ursafe.detection.drift`): the adapted friction and payload terms and the
        findings (joints, size, likely cause, action).
    payload : the payload the detection's model carries (``Payload.to_dict``) and where
        it came from.
    model_sha256 : fingerprint of the thresholds' model (None if not recorded).
    error, error_code : a log that could not be evaluated (then nothing else is set).
    """

    log: str
    thresholds: str = ""
    t_first: float = 0.0
    t_last: float = 0.0
    n_samples: int = 0
    coverage: Coverage | None = None
    detectors: dict[str, dict[str, Any]] = field(default_factory=dict)
    events: list[Event] = field(default_factory=list)
    combined: list[Event] = field(default_factory=list)
    combos: dict[str, list[str]] = field(default_factory=dict)
    combo_events: dict[str, list[Event]] = field(default_factory=dict)
    baseline: dict[str, Any] | None = None
    ground_truth: dict[str, Any] | None = None
    warnings: list[str] = field(default_factory=list)
    drift: list[dict[str, Any]] = field(default_factory=list)
    payload: dict[str, Any] | None = None
    model_sha256: str | None = None
    error: str | None = None
    error_code: int | None = None

    @classmethod
    def failed(cls, log: str, error: str, exit_code: int) -> DetectionReport:
        """The report of a log that could not be read or evaluated."""
        return cls(log=log, error=error, error_code=int(exit_code))

    @property
    def first_detection(self) -> float | None:
        """Start of the first combined event [s] (None: no detection)."""
        return self.combined[0].t_start if self.combined else None

    @property
    def exit_code(self) -> int:
        """1 if any detector found a collision, else 6 if drift was reported, else 0
        (:mod:`ursafe.errors`); 3 (not
        evaluated) when a labelled collision lies in a span that was not evaluated
        (:func:`~ursafe.detection.coverage.coverage_exit_code`); a failed log's own code."""
        if self.error_code is not None:
            return self.error_code
        found = bool(self.events) or any(self.combo_events.values())
        base = self.baseline or {}
        found = found or bool(base.get("thresholded") and base.get("events"))
        drift = any(d.get("findings") for d in self.drift)
        code = EXIT_COLLISION if found else (EXIT_DRIFT if drift else EXIT_OK)
        return coverage_exit_code(self.coverage, code)

    @property
    def drift_findings(self) -> list[dict[str, Any]]:
        """Every detector's drift findings, each with its ``detector``."""
        return [{**f, "detector": d["detector"]} for d in self.drift for f in d["findings"]]

    def to_dict(self) -> dict[str, Any]:
        """The report as JSON-able dict (``ursafe detect --json``)."""
        if self.error is not None:
            return {"log": self.log, "error": self.error, "exit_code": self.exit_code}
        return {
            "log": self.log,
            "thresholds": self.thresholds,
            "t_first": self.t_first,
            "t_last": self.t_last,
            "n_samples": self.n_samples,
            "coverage": None if self.coverage is None else self.coverage.to_dict(),
            "detectors": self.detectors,
            "events": [e.to_dict() for e in self.events],
            "combined": [e.to_dict() for e in self.combined],
            "first_detection": self.first_detection,
            "combos": {
                lab: {
                    "detectors": list(members),
                    "events": [e.to_dict() for e in self.combo_events[lab]],
                    "first_detection": (
                        self.combo_events[lab][0].t_start if self.combo_events[lab] else None
                    ),
                }
                for lab, members in self.combos.items()
            },
            "baseline": self.baseline,
            "ground_truth": self.ground_truth,
            "warnings": self.warnings,
            "drift": self.drift,
            "payload": self.payload,
        }
