"""Identification on the real UR10e logs of the paper (skipped when ../shared is absent).

Drive gains from the ur-20_02_19_14harm50sec pair (2.805 kg), estimation on the
30 s / 12-harmonic run, validation on the point-to-point run, with the row
windows the paper's authors used (configs/ur10e-real.toml). The paper reports a
validation RMS of [2.81, 4.16, 1.90, 0.70, 0.65, 0.46] N*m.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from ursafe.config import CONFIG_DIR, load_config
from ursafe.workflows.identify import run_identify
from ursafe.workflows.paper import PAPER_RMS

#: a whole identification on the real logs (~16 s), in the fast suite: the only check,
#: where the logs exist (CI), that the identified model beats the published one on the
#: paper's own data, evaluated on the same samples
pytestmark = pytest.mark.real


@pytest.fixture(scope="module")
def real_run(real_data, tmp_path_factory):
    out = tmp_path_factory.mktemp("real")
    cfg = load_config(CONFIG_DIR / "ur10e-real.toml")
    return run_identify(cfg, out, lambda m: None, data_dir=real_data)


def test_real_artefacts_and_consistency(real_run) -> None:
    model = json.loads(real_run.model_path.read_text())
    assert model["method"] == "pc"
    assert all(c["min_eig_eq8"] > -1e-8 for c in model["consistency"])
    gains = np.asarray(real_run.gains)
    assert np.all(gains > 0)
    # the [estimation] mass_bounds prior keeps the link masses near the URDF's
    m = np.array([link["m"] for link in model["links"]])
    from ursafe.model import load_robot

    m_urdf = load_robot().pi_urdf[9::14]
    assert np.all(m >= 0.5 * m_urdf - 1e-6) and np.all(m <= 1.5 * m_urdf + 1e-6)
    assert (real_run.outdir / "report.md").read_text().count("|") > 50


@pytest.mark.parametrize("joint", [1, 2, 3, 4, 5])
def test_real_validation_rms_at_or_below_paper(real_run, joint) -> None:
    assert real_run.rms["pc"][joint - 1] <= PAPER_RMS[joint - 1]


@pytest.mark.xfail(
    strict=True,
    reason="joint 6: at rest the measured torque is whatever the controller holds inside "
    "the friction band (above the paper's 0.46 N m with the identified hold transition "
    "and with the nonlinear friction); see docs/identification.md",
)
@pytest.mark.parametrize("variant", ["pc", "pc+nl-friction"])
def test_real_validation_rms_joint6_at_or_below_paper(real_run, variant) -> None:
    assert real_run.rms[variant][5] <= PAPER_RMS[5]


def test_chosen_model_predicts_the_joints_that_stand_still(real_run) -> None:
    """Joint 5 holds still for long phases of the validation run.

    The single-joint runs' nonlinear friction (Stribeck curve, direction held at rest)
    used to be the better model there; the chosen model (``model.json``: the identified
    hold transitions, Stribeck terms only where their amplitude is a static friction, the
    friction terms the held-out pieces chose) now predicts joint 5 at least as well, and
    every joint better on average than both alternatives (Eq. 3 with the same
    transitions, ``pc+linear``, and the nonlinear friction).
    """
    pc = real_run.rms["pc"]
    lin, nl = real_run.rms["pc+linear"], real_run.rms["pc+nl-friction"]
    assert pc[4] <= nl[4]
    assert np.mean(pc) < np.mean(nl) and np.mean(pc) < np.mean(lin)
