"""The friction terms on the real UR10e logs (skipped when ../shared is absent; slow).

One fold of the leave-one-run-out: the terms chosen on three identification runs by
their own leave-one-run-out (the fourth and the validation run take no part), the model
fitted with them, and its current error on the run held out and on the validation run
(rows of the paper's window) against the published model's on the same samples.
"""

from __future__ import annotations

import numpy as np
import pytest

from ursafe.config import CONFIG_DIR, load_config

pytestmark = [pytest.mark.real, pytest.mark.slow]

HELD_OUT = "ur-20_02_10-30sec_12harm.csv"


@pytest.fixture(scope="module")
def fold(real_data, reference_dir):
    from ursafe.estimation.estimate import measured_torque
    from ursafe.estimation.friction_terms import estimate_with_terms, select_terms
    from ursafe.estimation.transition import select_transition
    from ursafe.model import load_robot_config
    from ursafe.processing.filtering import ProcessingConfig, process, signals
    from ursafe.validation.crossval.config import _load, default_runs
    from ursafe.validation.published import load_published

    cfg = load_config(CONFIG_DIR / "ur10e-real.toml")
    pcfg = ProcessingConfig.from_dict(cfg.get("processing"))
    robot = load_robot_config(cfg)
    base = robot.base(0, 50)
    logs = {}
    for p in default_runs(real_data):
        logs[p.name] = _load(p, 0.0, [635, 3510] if p.name == HELD_OUT else None, "id")
    val = real_data / "validation" / "ur-20_01_17-ptp_10_points.csv"
    logs["validation"] = _load(val, 0.0, [700, 4200], "validation")
    sig = {k: signals(process(log, pcfg, where=k), k) for k, log in logs.items()}
    # the published model's gains stand in for the pair's (the ratio is per joint)
    pub = load_published(reference_dir)
    gains = np.asarray(pub.model.drive_gains, dtype=float)
    train = [k for k in sig if k not in (HELD_OUT, "validation")]
    sigs = [sig[k] for k in train]
    taus = [measured_torque(s, gains) for s in sigs]
    trans = select_transition(base, sigs, taus)
    terms = select_terms(base, sigs, taus, trans, train)
    model = estimate_with_terms(robot, sigs, gains, "wls", trans, terms)
    return robot, model, pub, sig, terms


def _ratio(fold, run: str) -> np.ndarray:
    from ursafe.validation.validate import validate

    robot, model, pub, sig, _ = fold
    ours = validate(robot, model, sig[run]).rms_current
    ref = validate(pub.robot, pub.model, sig[run]).rms_current
    return np.asarray(ours / ref)


def test_load_term_chosen_on_shoulder_and_elbow(fold) -> None:
    terms = fold[4]
    assert "load" in terms.joints[1] and "load" in terms.joints[2], terms.joints
    for j in (1, 2):  # the held-out evidence the choice rests on
        assert terms.scores[j]["+load"] < terms.scores[j]["transition only"]


@pytest.mark.parametrize("run", [HELD_OUT, "validation"])
def test_chosen_model_within_target_of_published(fold, run) -> None:
    """Joints 1-4 and 6 at or below the target; joint 5's error at rest is left (see
    docs/identification.md)."""
    r = _ratio(fold, run)
    assert np.all(r[[0, 1, 2, 3, 5]] <= 0.8), r
