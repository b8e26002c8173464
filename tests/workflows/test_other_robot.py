"""The whole identification road on a robot the project does not ship (general case).

A modified UR10e (another name, heavier forearm and wrist, longer upper arm) given by
``[model] urdf``: its model is derived and generated on the fly into URSAFE_CACHE,
simulated, and identified by `ursafe identify`'s library function.
"""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from ursafe.config import DEFAULT_URDF
from ursafe.workflows.identify import run_identify


def _modified_urdf(tmp_path):
    text = DEFAULT_URDF.read_text()
    text = text.replace('<robot name="ur10e">', '<robot name="ur10e_test_variant">')
    text = text.replace('<mass value="3.989"/>', '<mass value="5.2"/>')
    text = text.replace('<mass value="2.1"/>', '<mass value="2.6"/>')
    text = text.replace(
        '<origin xyz="-0.6127 0 0" rpy="0 0 0"/>', '<origin xyz="-0.65 0 0" rpy="0 0 0"/>'
    )
    p = tmp_path / "variant.urdf"
    p.write_text(text)
    return p


@pytest.mark.slow
def test_identify_a_robot_given_only_by_its_urdf(quick_config, tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("URSAFE_CACHE", str(tmp_path / "cache"))
    cfg = copy.deepcopy(quick_config)
    cfg["model"]["urdf"] = str(_modified_urdf(tmp_path))
    res = run_identify(cfg, tmp_path / "out", lambda m: None)
    from ursafe.model.generate import GENERATOR_VERSION

    generated = list((tmp_path / "cache").glob("model_*.py"))
    assert generated, "the model was not generated"
    # a module an older generator wrote is never reused: the version is in the name
    assert all(f.stem.endswith(f"_g{GENERATOR_VERSION}") for f in generated)
    model = json.loads(res.model_path.read_text())
    assert model["robot"] == "ur10e_test_variant"
    from ursafe.model import load_robot

    robot = load_robot(cfg["model"]["urdf"])
    assert robot.pi_urdf[14 * 2 + 9] == 5.2  # the forearm mass of the variant
    np.testing.assert_allclose(res.gains, res.truth["drive_gains"], rtol=0.1)
    val = json.loads((res.outdir / "validation.json").read_text())
    assert max(val["rre"]["pc"]) < 15.0  # % relative torque error on another trajectory
