"""The whole config as one typed object: :class:`Settings`, one attribute per section.

Built once from the merged config (:func:`ursafe.settings.load_settings`, or
:meth:`Settings.from_config` of a mapping) and passed down: a stage receives its
section (``settings.estimation``, ...), never the raw mapping.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from ursafe.settings.core import Section, setting
from ursafe.settings.detection import (
    DetectionSection,
    DriftSection,
    IsolationSection,
    ObserversSection,
    ThresholdsSection,
)
from ursafe.settings.pipeline import (
    EstimationSection,
    IdentifySection,
    ImportSection,
    ModelSection,
    ProcessingSection,
    SimulationSection,
    TrajectorySection,
)
from ursafe.settings.runs import (
    EvaluateSection,
    FleetSection,
    LiveSection,
    ReproduceSection,
    RosSection,
    RunSection,
    SimulateFleetSection,
)

__all__ = ["Settings", "SECTIONS"]


@dataclass(frozen=True)
class Settings(Section):
    """Every section of a config (defaults: the built-in ``configs/ur10e.toml``)."""

    NAME = ""
    DOC = "ursafe configuration (a user file is merged over configs/ur10e.toml)"

    model: ModelSection = setting(ModelSection)
    trajectory: TrajectorySection = setting(TrajectorySection)
    simulation: SimulationSection = setting(SimulationSection)
    import_: ImportSection = setting(ImportSection)
    processing: ProcessingSection = setting(ProcessingSection)
    estimation: EstimationSection = setting(EstimationSection)
    observers: ObserversSection = setting(ObserversSection)
    thresholds: ThresholdsSection = setting(ThresholdsSection)
    detection: DetectionSection = setting(DetectionSection)
    drift: DriftSection = setting(DriftSection)
    isolation: IsolationSection = setting(IsolationSection)
    identify: IdentifySection = setting(IdentifySection)
    run: RunSection = setting(RunSection)
    reproduce: ReproduceSection = setting(ReproduceSection)
    evaluate: EvaluateSection = setting(EvaluateSection)
    fleet: FleetSection = setting(FleetSection)
    simulate_fleet: SimulateFleetSection = setting(SimulateFleetSection)
    live: LiveSection = setting(LiveSection)
    ros: RosSection = setting(RosSection)

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any] | Settings, where: str = "config") -> Settings:
        """The settings of a merged config mapping (a :class:`Settings` is returned as is)."""
        if isinstance(cfg, Settings):
            return cfg
        table = {_field(k): v for k, v in cfg.items()}
        return cls.from_mapping(table, where)

    @classmethod
    def check(cls, table: Mapping[str, Any], where: str) -> None:
        super().check({_field(k): v for k, v in table.items()}, where)

    @classmethod
    def label(cls, key: str) -> str:
        return f"[{_key(key)}]"

    def to_mapping(self) -> dict[str, Any]:
        return {_key(k): v for k, v in super().to_mapping().items()}

    @classmethod
    def json_schema(cls) -> dict[str, Any]:
        node = super().json_schema()
        node["properties"] = {_key(k): v for k, v in node["properties"].items()}
        node["$schema"] = "https://json-schema.org/draft/2020-12/schema"
        node["title"] = "ursafe config"
        return node


def _field(key: str) -> str:
    return "import_" if key == "import" else key


def _key(field: str) -> str:
    return "import" if field == "import_" else field


def _sections(cls: type[Section], out: dict[str, type[Section]]) -> dict[str, type[Section]]:
    from ursafe.settings.core import _is_section, fields_of

    for tp, _spec, _default in fields_of(cls).values():
        if _is_section(tp):
            out[tp.NAME] = tp
            _sections(tp, out)
    return out


#: every section class by its dotted name ("estimation.drive_gain_prior", ...)
SECTIONS: dict[str, type[Section]] = _sections(Settings, {})
