"""Every detection setting, read once from the config: :class:`DetectionSettings`.

``ursafe thresholds``, ``ursafe detect``, ``ursafe evaluate``, the live monitor and
the workflows read the same ``[detection]``, ``[thresholds]`` and ``[isolation]``
values; their defaults live here (and in ``configs/ur10e.toml``, which states them).
The detectors and dual detectors a command runs when the user names none are chosen
here too (:meth:`DetectionSettings.threshold_detectors`,
:meth:`DetectionSettings.detect_combos`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from ursafe.detection.baseline import BASELINE_NAME
from ursafe.detection.coverage import DEFAULT_MAX_GAP_SAMPLES, DEFAULT_MIN_COVERAGE
from ursafe.detection.drift import DriftSettings
from ursafe.detection.isolation import IsolationSettings
from ursafe.detection.specs import DetectorSpec, parse_dual, parse_spec
from ursafe.detection.thresholds.bounds import DEFAULT_QDD_CUTOFF
from ursafe.detection.thresholds.static import OUTLIER_RATIO
from ursafe.errors import InputError
from ursafe.model.payload import Payload
from ursafe.settings import Settings
from ursafe.settings.detection import DetectionSection

if TYPE_CHECKING:
    from ursafe.experiment.log import Log

__all__ = ["DetectionSettings"]

#: config key -> field, per section (the thresholds keys that clash get a prefix)
_DETECTION_KEYS = {
    "observers": "observers",
    "baseline": "baseline",
    "dual": "dual",
    "merge_gap": "merge_gap",
    "warmup": "warmup",
    "min_samples": "min_samples",
    "tolerance": "tolerance",
    "min_coverage": "min_coverage",
    "max_gap_samples": "max_gap_samples",
}
_THRESHOLDS_KEYS = {
    "margin": "margin",
    "abs_margin": "abs_margin",
    "noise_margin": "noise_margin",
    "warmup": "threshold_warmup",
    "kind": "threshold_kind",
    "qdd_cutoff": "qdd_cutoff",
    "false_alarm_rate": "false_alarm_rate",
    "block": "block",
    "false_alarm_bootstrap": "false_alarm_bootstrap",
    "false_alarm_seed": "false_alarm_seed",
    "false_alarm_phases": "false_alarm_phases",
    "false_alarm_method": "false_alarm_method",
}


@dataclass(frozen=True)
class DetectionSettings:
    """The ``[detection]``, ``[thresholds]`` and ``[isolation]`` settings.

    Attributes
    ----------
    observers : detector specs of ``ursafe thresholds`` when none is given.
    baseline : add the Eq. 38 baseline ``ur`` when every log has target currents.
    dual : dual detectors ``"FAST,SLOW"``.
    merge_gap, warmup, min_samples : events (:func:`~ursafe.detection.events.detect_events`:
        merge gap [s], warm-up [s], debounce [samples]).
    tolerance : ground truth: an event may start this long after a collision [s]
        (:func:`~ursafe.detection.events.evaluate`).
    min_coverage, max_gap_samples : what must be evaluated
        (:mod:`ursafe.detection.coverage`).
    margin, abs_margin, threshold_warmup : static bounds (paper §3.4,
        :func:`~ursafe.detection.thresholds.static.compute_thresholds`: relative margin
        :math:`\\mu`, absolute margin [N m], warm-up [s]).
    noise_margin : static bounds (margin rule) widen by this many standard deviations
        of the estimate's high-frequency noise (measured on the collision-free logs,
        :func:`~ursafe.detection.thresholds.fit.hf_noise_std`): one run's extremes say
        little about the next run's (default 1; 0 = the paper's rule alone).
    drift : :class:`~ursafe.detection.drift.DriftSettings` (``[drift]``).
    payload : the payload detection and thresholds assume instead of the logs' own
        declaration (``[detection] payload_mass``, ``payload_com``, ``payload_inertia``;
        ``--payload-*``), None: the logs'.
    threshold_kind : ``"static"`` or ``"dynamic"`` for specs without ``@kind``.
    qdd_cutoff : acceleration cut-off of dynamic bounds [rad/s].
    false_alarm_rate, block, false_alarm_bootstrap, false_alarm_seed,
    false_alarm_phases, false_alarm_method : bounds for a stated false-alarm rate
        (:mod:`ursafe.detection.thresholds.false_alarm`; ``""`` = the margin rule).
    outlier_ratio : refuse collision-free runs with isolated outliers
        (:func:`~ursafe.detection.thresholds.static.check_outliers`); None = no check.
    isolation : contact link and force (:mod:`ursafe.detection.isolation`).
    """

    observers: tuple[str, ...] = ("ndob", "ndob:beta=5")
    baseline: bool = True
    dual: tuple[str, ...] = ()
    merge_gap: float = 0.2
    warmup: float = 1.0
    min_samples: int = 3
    tolerance: float = 0.5
    min_coverage: float = DEFAULT_MIN_COVERAGE
    max_gap_samples: int = DEFAULT_MAX_GAP_SAMPLES
    margin: float = 0.1
    abs_margin: float = 0.0
    noise_margin: float = 1.0
    threshold_warmup: float = 1.0
    threshold_kind: str = "static"
    qdd_cutoff: float = DEFAULT_QDD_CUTOFF
    false_alarm_rate: str = ""
    block: float = 0.0
    false_alarm_bootstrap: int = 200
    false_alarm_seed: int = 0
    false_alarm_phases: int = 1
    false_alarm_method: str = "auto"
    outlier_ratio: float | None = OUTLIER_RATIO
    isolation: IsolationSettings = field(default_factory=IsolationSettings)
    drift: DriftSettings = field(default_factory=DriftSettings)
    payload: Payload | None = None

    def __post_init__(self) -> None:
        put = object.__setattr__
        put(self, "observers", tuple(str(s) for s in self.observers))
        put(self, "dual", tuple(str(s) for s in self.dual))
        for name in ("merge_gap", "warmup", "tolerance", "min_coverage", "margin",
                     "abs_margin", "noise_margin", "threshold_warmup", "qdd_cutoff",
                     "block"):  # fmt: skip
            put(self, name, float(getattr(self, name)))
        for name in ("min_samples", "max_gap_samples", "false_alarm_bootstrap",
                     "false_alarm_seed", "false_alarm_phases"):  # fmt: skip
            put(self, name, int(getattr(self, name)))
        put(self, "baseline", bool(self.baseline))
        put(self, "threshold_kind", str(self.threshold_kind))
        put(self, "false_alarm_rate", str(self.false_alarm_rate))
        if self.threshold_kind not in ("static", "dynamic"):
            raise InputError(
                f"thresholds: kind must be static or dynamic, got {self.threshold_kind!r}"
            )
        if not self.block >= 0:
            raise InputError(
                f"block (--block, [thresholds] block) must be >= 0 s, got {self.block:g}"
            )
        if self.false_alarm_phases < 1:
            raise InputError(
                "phases (--phases, [thresholds] false_alarm_phases) must be >= 1, "
                f"got {self.false_alarm_phases}"
            )
        if self.false_alarm_rate.strip():
            from ursafe.detection.thresholds.false_alarm import parse_rate

            parse_rate(self.false_alarm_rate)

    @classmethod
    def from_config(cls, settings: Settings | None, **overrides: Any) -> DetectionSettings:
        """Settings from the typed config (``[detection]``, ``[thresholds]``,
        ``[isolation]``, ``[drift]``; None: the built-in default); ``overrides`` (fields)
        that are not None win."""
        settings = Settings() if settings is None else settings
        values: dict[str, Any] = {}
        for section, keys in (
            (settings.detection, _DETECTION_KEYS),
            (settings.thresholds, _THRESHOLDS_KEYS),
        ):
            values.update({f: getattr(section, k) for k, f in keys.items()})
        values["isolation"] = IsolationSettings.from_config(settings.isolation)
        values["drift"] = DriftSettings.from_config(settings.drift)
        values["payload"] = config_payload(settings.detection)
        values.update({k: v for k, v in overrides.items() if v is not None})
        return cls(**values)

    def replace(self, **changes: Any) -> DetectionSettings:
        """A copy with ``changes`` (None is a value here, e.g. ``outlier_ratio=None``)."""
        return dataclasses.replace(self, **changes)

    def margin_rule(self) -> DetectionSettings:
        """These settings with the paper's static margin rule (§3.4) for the thresholds,
        whatever ``[thresholds] kind`` and ``false_alarm_rate`` say (``ursafe run`` and
        the reproduction fit that rule)."""
        return self.replace(threshold_kind="static", false_alarm_rate="")

    @property
    def false_alarm_per_hour(self) -> float | None:
        """The stated false-alarm rate [1/h], or None for the margin rule."""
        if not self.false_alarm_rate.strip():
            return None
        from ursafe.detection.thresholds.false_alarm import parse_rate

        return parse_rate(self.false_alarm_rate)

    def threshold_detectors(
        self, observers: Sequence[str] = (), duals: Sequence[str] = ()
    ) -> tuple[list[DetectorSpec], list[list[str]]]:
        """``(specs, dual pairs)`` that ``ursafe thresholds`` fits.

        The given ``observers`` and ``duals``; with neither, the settings'
        ``observers`` and ``dual``; with ``duals`` only, just their members. The
        members of every pair are among the specs.
        """
        texts = list(observers) or ([] if duals else list(self.observers))
        pairs = [parse_dual(d) for d in (duals or ([] if observers else self.dual))]
        texts = list(dict.fromkeys([*texts, *(s for pair in pairs for s in pair)]))
        return [parse_spec(s) for s in texts], pairs

    def adds_baseline(
        self, observers: Sequence[str], duals: Sequence[str], logs: Sequence[Log]
    ) -> bool:
        """Whether ``ursafe thresholds`` also fits the Eq. 38 baseline: ``baseline`` is
        on, no detector was named and every log has target currents."""
        return (
            self.baseline
            and not observers
            and not duals
            and all(getattr(lg, "current_target", None) is not None for lg in logs)
        )

    def baseline_spec(self) -> DetectorSpec:
        """The Eq. 38 baseline detector."""
        return parse_spec(BASELINE_NAME)

    def detect_combos(
        self, thresholds: dict[str, Any], duals: Sequence[str] = ()
    ) -> list[list[str]] | None:
        """Dual detectors ``ursafe detect`` reports with a thresholds file.

        The given ``duals`` (each member must have thresholds); else the file's own
        ``dual`` list (None); else the settings' ``dual`` pairs the file can run.
        """
        dets = thresholds["detectors"]
        if duals:
            combos = [parse_dual(d) for d in duals]
            for c in combos:
                missing = [lab for lab in c if lab not in dets]
                if missing:
                    raise InputError(
                        f"--dual {','.join(c)}: no thresholds for "
                        f"{', '.join(map(repr, missing))} in {thresholds.get('_path')} "
                        f"(it has {', '.join(map(repr, dets))})"
                    )
            return combos
        if thresholds.get("dual"):
            return None  # the file's
        combos = [parse_dual(d) for d in self.dual]
        return [c for c in combos if all(lab in dets for lab in c)]


def config_payload(section: DetectionSection) -> Payload | None:
    """``[detection] payload_mass``, ``payload_com``, ``payload_inertia`` (None if the mass
    is < 0): the payload the detection assumes instead of the one the log declares."""
    mass = section.payload_mass
    com = section.payload_com or None
    inertia = section.payload_inertia or None
    if mass < 0:
        for k, v in (("payload_com", com), ("payload_inertia", inertia)):
            if v is not None:
                raise InputError(f"[detection] {k} is set but payload_mass is not (< 0)")
        return None
    try:
        return Payload(
            float(mass), tuple(com) if com is not None else (0.0, 0.0, 0.0), inertia, "config"
        )
    except (TypeError, ValueError) as exc:
        raise InputError(f"[detection] payload: {exc}") from None
