"""The default `ursafe identify` on simulated robots it was not tuned on (slow).

Each case is a UR10e whose friction, rotor inertia and drive gains are perturbed by a
seed the test chooses, with its own Coulomb transition (tanh scale 0.002-0.05 rad/s or
a Stribeck curve) and a payload whose centre of mass is on or off the joint-6 axis.
The default pipeline (the built-in experiment with its slow run, processing, drive
gains with the prior, the identified transition, pc) must predict the validation run's
currents nearly as well as the true model (same samples, same prediction path), and its
drive gains must be right where the payload determines them and the prior's where it
does not.
"""

from __future__ import annotations

import numpy as np
import pytest

from ursafe.config import load_config
from ursafe.workflows.identify import run_identify

#: the current-prediction RMS of the identified model over the true model's
MAX_RATIO = 1.10


def _perturbed(seed: int, friction: str, com: list[float]) -> dict:
    cfg = load_config()
    rng = np.random.default_rng(seed)
    sim = cfg["simulation"]

    def pert(key: str, rel: float) -> list[float]:
        return [float(x) * (1 + rng.uniform(-rel, rel)) for x in sim[key]]

    sim.update(
        drive_gains=pert("drive_gains", 0.08),
        rotor_inertia=pert("rotor_inertia", 0.2),
        viscous=pert("viscous", 0.2),
        coulomb=pert("coulomb", 0.2),
        payload_com=com,
        seed=seed,
    )
    if friction == "stribeck":
        sim.update(
            friction="stribeck",
            friction_eps=0.003,
            stribeck_fs=[0.3 * c for c in sim["coulomb"]],
            stribeck_vs=0.08,
        )
    else:
        sim["friction_eps"] = float(friction)
    return cfg


CASES = [
    pytest.param((31, "0.002", [0.06, 0.04, 0.05]), id="tanh0.002-offaxis"),
    pytest.param((32, "0.01", [0.0, 0.0, 0.05]), id="tanh0.01-onaxis"),
    pytest.param((33, "0.05", [0.06, 0.04, 0.05]), id="tanh0.05-offaxis"),
    pytest.param((34, "stribeck", [0.05, -0.03, 0.04]), id="stribeck-offaxis"),
]


@pytest.fixture(scope="module", params=CASES)
def case(request, tmp_path_factory):
    seed, friction, com = request.param
    cfg = _perturbed(seed, friction, com)
    out = tmp_path_factory.mktemp(f"robot{seed}")
    res = run_identify(cfg, out, progress=lambda _m: None)
    import json

    gains = json.loads((out / "gains.json").read_text())
    return cfg, res, gains


@pytest.mark.slow
def test_drive_gains_right_or_from_the_prior(case) -> None:
    cfg, res, gains = case
    k_true = np.asarray(cfg["simulation"]["drive_gains"])
    k = np.asarray(gains["drive_gains"])
    ratio = np.asarray(gains["payload_signal_ratio"])
    limit = cfg["estimation"]["drive_gain_prior"]["min_signal_ratio"]
    for j, src in enumerate(gains["drive_gains_source"]):
        if ratio[j] >= limit:
            assert src == "data"
            assert abs(k[j] / k_true[j] - 1) <= 0.03, (j + 1, k[j], k_true[j])
        else:
            assert src == "prior"
            assert abs(k[j] - k_true[j]) <= gains["drive_gains_std"][j], (j + 1, k[j])
            assert gains["drive_gains_std"][j] <= 0.1 * k[j] + 1e-12
        assert k[j] >= 0.5 * k_true[j]
    com = cfg["simulation"]["payload_com"]
    on_axis = abs(com[0]) < 1e-9 and abs(com[1]) < 1e-9
    assert (gains["drive_gains_source"][5] == "prior") == on_axis


@pytest.mark.slow
def test_current_prediction_near_the_true_model(case) -> None:
    _, res, _ = case
    floor = np.asarray(res.truth["validation_rms_current"])
    ratio = np.asarray(res.rms_current["pc"]) / floor
    assert np.all(ratio <= MAX_RATIO), np.round(ratio, 3)
