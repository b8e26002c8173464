"""model.json: one reader and writer (IdentifiedModel), files round-trip byte for byte."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ursafe.errors import InputError
from ursafe.estimation.model_file import IdentifiedModel, load_model, resolve_friction_eps
from ursafe.io import write_json
from ursafe.model.friction import FrictionModel, JointFriction
from ursafe.settings import Settings

ROOT = Path(__file__).resolve().parents[2]
WRITTEN = sorted((ROOT / "docs").glob("results*/identify/model*.json"))


@pytest.mark.parametrize("path", WRITTEN, ids=lambda p: f"{p.parent.parent.name}/{p.name}")
def test_written_models_round_trip_byte_for_byte(path, tmp_path) -> None:
    m = load_model(path)
    out = tmp_path / path.name
    m.save(out)
    assert out.read_bytes() == path.read_bytes()
    assert "friction_model" not in m.extra  # typed, not a dict in extra


def test_friction_model_is_typed_and_written_under_extra(tmp_path) -> None:
    n = 6
    pi = np.zeros(14 * n)
    pi[10::14] = 0.1
    fm = FrictionModel([JointFriction(fv=1.0, fc=0.5, f0=0.0) for _ in range(n)])
    m = IdentifiedModel(pi=pi, drive_gains=np.ones(n), method="ols")
    m.extra = {"sdp_status": "optimal", "friction_transition": {"joints": []}}
    nl = m.with_friction_model(fm)
    assert m.friction_model is None and nl.friction_model is not fm
    d = nl.to_dict()
    assert list(d["extra"]) == ["sdp_status", "friction_model", "friction_transition"]
    p = tmp_path / "m.json"
    nl.save(p)
    back = load_model(p)
    assert isinstance(back.friction_model, FrictionModel) and back.path == p
    assert back.friction_model.to_dict() == fm.to_dict()
    with pytest.raises(InputError, match="joints"):
        m.with_friction_model(FrictionModel(fm.joints[:2]))


def test_sign_convention_is_none(tmp_path) -> None:
    p = tmp_path / "m.json"
    write_json(p, {"pi": [0.0] * 84, "drive_gains": [1.0] * 6, "friction_eps": 0.0})
    m = load_model(p)
    assert m.friction_eps is None  # 0 on disk: the sign
    assert resolve_friction_eps(m, Settings.from_config({"observers": {"friction_eps": 0}})) is None
    assert m.dynamics().friction_eps is None
    assert m.dynamics(0.02).friction_eps == 0.02
