"""The stages' own settings classes agree with the config sections they are built from.

A stage class (``SimulationSettings``, ``ProcessingConfig``, ...) can also be made
directly in Python; its field defaults must be the section's, or a script and a config
would silently run different settings.
"""

from __future__ import annotations

import dataclasses

import pytest

from ursafe.detection.campaign_plan import CampaignSettings
from ursafe.detection.drift import DriftSettings
from ursafe.detection.isolation import IsolationSettings
from ursafe.experiment.simulate import SimulationSettings
from ursafe.fleet.workflow import FleetSettings
from ursafe.processing.filtering import ProcessingConfig
from ursafe.settings import fields_of
from ursafe.settings.detection import DriftSection, IsolationSection
from ursafe.settings.pipeline import ProcessingSection, SimulationSection, TrajectorySection
from ursafe.settings.runs import EvaluateSection, FleetSection, SimulateFleetSection
from ursafe.trajectory.optimize import OptimizeSettings
from ursafe.workflows.fleet_sim import FleetSimSettings

PAIRS = [
    (SimulationSettings, SimulationSection, set()),
    (ProcessingConfig, ProcessingSection, set()),
    (DriftSettings, DriftSection, set()),
    (IsolationSettings, IsolationSection, set()),
    (FleetSettings, FleetSection, set()),
    (FleetSimSettings, SimulateFleetSection, set()),
    (CampaignSettings, EvaluateSection, set()),
    # the optimiser runs one start in-process unless told (the config's 0 = every core),
    # and has no time budget (None) where the config writes 0
    (OptimizeSettings, TrajectorySection, {"workers", "time_budget"}),
]


def _defaults(cls: type) -> dict:
    out = {}
    for f in dataclasses.fields(cls):
        if f.default is not dataclasses.MISSING:
            out[f.name] = f.default
        elif f.default_factory is not dataclasses.MISSING:
            out[f.name] = f.default_factory()
    return out


def _plain(v):
    return list(v) if isinstance(v, tuple | list) else v


@pytest.mark.parametrize("stage, section, differ", PAIRS, ids=lambda x: getattr(x, "__name__", ""))
def test_shared_fields_have_the_sections_defaults(stage, section, differ) -> None:
    mine = _defaults(stage)
    theirs = {k: d for k, (_t, _s, d) in fields_of(section).items()}
    shared = sorted(set(mine) & set(theirs) - differ)
    assert shared, f"{stage.__name__} shares no field with {section.__name__}"
    wrong = {k: (mine[k], theirs[k]) for k in shared if _plain(mine[k]) != _plain(theirs[k])}
    assert not wrong, f"{stage.__name__} defaults differ from [{section.NAME}]: {wrong}"
