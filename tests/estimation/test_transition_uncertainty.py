"""The Coulomb-transition selection that knows its own uncertainty.

The fast tests check the selection rule on synthetic score curves whose answer is known
(a flat curve must give the fallback, a sharp one the arg-min; a Stribeck term that gains
less than its standard error is not kept). The slow test identifies simulated UR10e arms
whose truths it perturbs by seed, end to end as `ursafe identify` does, from one run of
the paper's 30 s trajectory (trajectories/N12T30.json) without a slow run, and compares
the validation currents with the true model's own.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ursafe.estimation.transition import (
    EPS_GRID,
    MIN_GAIN,
    Candidate,
    Resolution,
    TransitionChoice,
    fallback_width,
    fixed_choice,
    paired_se,
    resolution,
)
from ursafe.estimation.transition.search import _Search, _try_stribeck

#: the shapes of one joint as the search tries them (sign and the tanh grid)
SHAPES = [Candidate("sign"), *(Candidate("tanh", e) for e in EPS_GRID)]
#: time blocks of the synthetic score curves (a 30 s run in 1 s blocks)
BLOCKS = 30


def _curves(spread: float, seed: int, best: float = 0.01) -> list[np.ndarray]:
    """Per-block held-out scores of :data:`SHAPES` (sign at half the grid's narrowest
    width): a common part (the noise every candidate shares) and, per block, a parabola
    in log width about the block's own preferred width, ``best`` times a log-normal
    factor of log-std ``spread``. The sum is a parabola about ``best``; how much the
    blocks disagree (``spread``) is what decides whether the data resolve it."""
    rng = np.random.default_rng(seed)
    common = rng.uniform(5.0, 15.0, BLOCKS)
    m = math.log(best) + spread * rng.normal(size=BLOCKS)
    out = []
    for c in SHAPES:
        x = math.log(c.width if c.kind == "tanh" else EPS_GRID[0] / 2)
        out.append(common + 0.01 * (x - m) ** 2 + 1e-4 * rng.normal(size=BLOCKS))
    return out


def test_paired_se_is_the_standard_error_of_the_summed_difference() -> None:
    a = np.array([1.0, 2.0, 4.0, 3.0])
    b = np.array([0.5, 2.5, 3.0, 3.0])
    d = a - b
    assert paired_se(a, b) == pytest.approx(2.0 * np.std(d, ddof=1))
    assert paired_se(a, a) == 0.0
    assert paired_se(a[:1], b[:1]) == 0.0


def test_a_sharp_score_curve_resolves_the_width_and_keeps_the_arg_min() -> None:
    blocks = _curves(spread=0.2, seed=1)
    r = resolution(SHAPES, blocks)
    k = int(np.argmin([b.sum() for b in blocks]))
    assert r.resolved and r.best == SHAPES[k]
    assert r.best.kind == "tanh" and 0.007 < r.best.width < 0.015
    lo, hi = r.span
    assert lo <= r.best.width <= hi <= 4.0 * lo


def test_a_flat_score_curve_is_not_resolved_and_gets_the_fallback() -> None:
    """Nothing systematic between the widths: the arg-min is noise, the rule says so and
    the fallback takes the median width of the joints that are resolved."""
    flat = resolution(SHAPES, _curves(spread=3.0, seed=2))
    assert not flat.resolved
    lo, hi = flat.tanh_span
    assert hi / max(lo, EPS_GRID[0]) > 4.0
    sharp = [resolution(SHAPES, _curves(0.2, k, w)) for k, w in ((3, 0.008), (4, 0.012))]
    assert all(r.resolved for r in sharp)
    res = [flat, *sharp]
    widths = [flat.best.width, sharp[0].best.width, sharp[1].best.width]
    w, why = fallback_width(0, res, widths)
    assert w == pytest.approx(np.median(widths[1:]))
    assert "resolved joints 2, 3" in why


def test_the_fallback_stays_inside_what_the_data_allow() -> None:
    best = Candidate("tanh", 0.001)
    narrow = Resolution(False, (0.0, 0.003), (0.0, 0.003), best)
    other = Resolution(True, (0.008, 0.012), (0.008, 0.012), Candidate("tanh", 0.01))
    w, why = fallback_width(0, [narrow, other], [0.001, 0.01])
    assert w == pytest.approx(0.003) and "clipped" in why
    # no joint resolved: the widest width within one standard error (the smoothest)
    w, why = fallback_width(0, [narrow, narrow], [0.001, 0.001])
    assert w == pytest.approx(0.003) and "widest" in why
    # no tanh width within one standard error: no fallback, the arg-min stays
    hold = Resolution(False, (1e-4, 1e-3), (math.nan, math.nan), Candidate("hold", 3e-4))
    assert fallback_width(0, [hold, other], [0.005, 0.01])[0] is None


class _FakeCV:
    """Per-block scores of a one-joint choice: the plain shape ``base``; with a Stribeck
    term (any velocity) ``base - gain / B`` plus a zero-mean part of std ``noise`` per
    block (the blocks disagree about the gain; the total gain is exactly ``gain``)."""

    def __init__(self, noise: float, seed: int) -> None:
        rng = np.random.default_rng(seed)
        self.base = rng.uniform(5.0, 15.0, BLOCKS)
        z = rng.normal(size=BLOCKS)
        self.e = noise * (z - z.mean()) / z.std(ddof=1)
        self.gain = 0.0

    def block_scores(self, choice: list[Candidate]) -> np.ndarray:
        if choice[0].vs:
            return self.base - self.gain / BLOCKS + self.e
        return self.base.copy()

    def score(self, choice: list[Candidate]) -> float:
        return float(self.block_scores(choice).sum())


@pytest.mark.parametrize(
    ("gain_fraction", "noise", "kept"),
    [(0.05, 0.01, True), (0.05, 4.0, False), (0.5 * MIN_GAIN, 1e-6, False)],
    ids=["clear-gain", "gain-within-its-se", "below-min-gain"],
)  # the scores add up to about 300, the gain's standard error is sqrt(B) * noise
def test_a_stribeck_term_must_clear_its_standard_error(
    gain_fraction: float, noise: float, kept: bool
) -> None:
    cv = _FakeCV(noise, seed=5)
    cv.gain = gain_fraction * float(cv.base.sum())
    s = _Search([Candidate("tanh", 0.01)], math.inf, [(math.inf, 0.01)], [{}], [""])
    _try_stribeck(cv, s, 0, vmax=1.0)  # type: ignore[arg-type]
    assert bool(s.choice[0].vs) == kept, s.stribeck_note[0]
    assert ("not kept" in s.stribeck_note[0]) != kept


def test_the_decision_is_in_the_json_and_a_configured_choice_has_none() -> None:
    ch = TransitionChoice(
        [Candidate("tanh", 0.01), Candidate("tanh", 0.009)],
        cv_score=12.5,
        resolved=[False, True],
        reason=["not resolved: ...", "resolved: ..."],
        indistinguishable=[(0.0, 0.05), (0.008, 0.011)],
        argmin=["tanh 0.0012 rad/s", "tanh 0.009 rad/s"],
    )
    d = json.loads(json.dumps(ch.to_dict()))
    assert [j["resolved"] for j in d["joints"]] == [False, True]
    assert d["joints"][0]["indistinguishable"] == [0.0, 0.05]
    assert d["joints"][0]["argmin"] == "tanh 0.0012 rad/s"
    assert d["rule"] == "one standard error"
    # a configured override carries the keys older files have, and no decision
    old = fixed_choice(2, 0.02).to_dict()
    assert set(old["joints"][0]) == {"joint", "kind", "width", "vs", "label"}
    assert old["rule"] is None
    # read back (the identify pipeline's later estimates rebuild the choice from it)
    back = TransitionChoice.from_dict(d)
    assert back.joints == ch.joints and back.to_dict() == d
    # a file written before the record: read as before, no decision
    for j in old["joints"]:
        j.pop("resolved", None)
    legacy = TransitionChoice.from_dict({k: v for k, v in old.items() if k != "rule"})
    assert legacy.joints == [Candidate("tanh", 0.02)] * 2 and legacy.resolved == []


# ------------------------------------------------------------------ end to end (slow)
#: the current-prediction RMS of the identified model over the true model's, every joint
MAX_RATIO = 1.10
#: relative error of every drive gain the payload determines
MAX_GAIN_ERROR = 0.01
#: every joint's identified tanh width within this factor of the truth's (either way)
MAX_WIDTH_FACTOR = 2.0
#: (seed, Stribeck truth): the seed draws the perturbations and the transition's width;
#: on the first two, joint 1's cross-validation arg-min is several times sharper than the
#: truth (noise of a flat score curve: the width check fails without the rule), the other
#: joints' widths are resolved; on the third the Stribeck velocity's grid alone (without
#: its refinement) leaves two joints above the ratio
ARMS = [(204, False), (201, False), (108, True)]
#: more arms of the same draw, identified the same way (seeds taken in order, not chosen
#: by their result); the two that miss are recorded as such: on 301 (a Stribeck truth)
#: joints 3 and 4 choose a Stribeck velocity near 1.7 times the truth's and joints 3-5
#: reach 1.11-1.15; on 304 every transition is resolved within 1.2 times the truth's
#: width and joint 2 still reaches 1.13 in every estimator (OLS too): the rigid-body
#: parameters of one 30 s run, not the transition
MORE_ARMS = [(101, False), (102, True), (103, False), (121, False), (302, False), (303, True)]
MISSED_ARMS = [(301, True), (304, False)]


def _arm(seed: int, stribeck: bool) -> dict[str, Any]:
    """A UR10e config whose truth is perturbed by ``seed``: drive gains, rotor inertia,
    friction, a tanh transition width log-uniform in 0.002-0.05 rad/s (and a Stribeck
    curve), identified from one run of the paper's 30 s trajectory without a slow run."""
    from ursafe.config import load_config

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
        seed=seed,
    )
    sim["friction_eps"] = float(np.exp(rng.uniform(np.log(0.002), np.log(0.05))))
    if stribeck:
        sim.update(
            friction="stribeck",
            stribeck_fs=[0.3 * c for c in sim["coulomb"]],
            stribeck_vs=float(rng.uniform(0.04, 0.1)),
        )
    cfg["identify"].update(trajectory="N12T30.json", periods=1, slow_run=0)
    return cfg


_MISS = pytest.mark.xfail(
    strict=True, reason="a known miss of one 30 s run (see MISSED_ARMS): reported, not hidden"
)
_ALL = [
    *(pytest.param(s, st, id=f"arm{s}") for s, st in ARMS + MORE_ARMS),
    *(pytest.param(s, st, id=f"arm{s}", marks=_MISS) for s, st in MISSED_ARMS),
]


@pytest.mark.slow
@pytest.mark.parametrize(("seed", "stribeck"), _ALL)
def test_identified_arm_predicts_every_joint_near_the_truth(
    seed: int, stribeck: bool, tmp_path: Path
) -> None:
    from ursafe.workflows.identify import run_identify

    cfg = _arm(seed, stribeck)
    assert 0.002 <= cfg["simulation"]["friction_eps"] <= 0.05
    res = run_identify(cfg, tmp_path, progress=lambda _m: None)
    floor = np.asarray(res.truth["validation_rms_current"])
    ratio = np.asarray(res.rms_current["pc"]) / floor
    model = json.loads(res.model_path.read_text())
    trans = model["extra"]["friction_transition"]
    labels = [(j["label"], j["resolved"]) for j in trans["joints"]]
    assert np.all(ratio <= MAX_RATIO), (np.round(ratio, 3).tolist(), labels)
    eps = cfg["simulation"]["friction_eps"]
    for j in trans["joints"]:
        if j["kind"] == "tanh" and not stribeck:  # with a Stribeck curve the width trades
            # off against the Stribeck term and is no estimate of the truth's on its own
            assert 1 / MAX_WIDTH_FACTOR <= j["width"] / eps <= MAX_WIDTH_FACTOR, (eps, labels)
    gains = json.loads((tmp_path / "gains.json").read_text())
    k_true = np.asarray(cfg["simulation"]["drive_gains"])
    err = np.abs(np.asarray(gains["drive_gains"]) / k_true - 1)
    acted = np.asarray(gains["drive_gains_source"]) == "data"
    assert acted.any() and np.all(err[acted] <= MAX_GAIN_ERROR), np.round(100 * err, 2)


def test_the_identify_report_shows_each_joints_decision() -> None:
    from types import SimpleNamespace

    from ursafe.workflows.identify_report import _parameters_section

    ch = TransitionChoice(
        [Candidate("tanh", 0.01), Candidate("tanh", 0.009)],
        resolved=[False, True],
        reason=["not resolved (...): the median tanh width of the resolved joints 2", "resolved"],
        indistinguishable=[(0.0, 0.05), (0.008, 0.011)],
        argmin=["tanh 0.0012 rad/s", "tanh 0.009 rad/s"],
    )
    pc = SimpleNamespace(extra={"friction_transition": ch.to_dict()}, pi=np.ones(28))
    res = SimpleNamespace(gains=[1.0, 1.0], truth={})
    lines = _parameters_section(res, pc, SimpleNamespace(gains=np.ones(2)), None)  # type: ignore[arg-type]
    assert "- joint 1: tanh 0.01 rad/s (not resolved (...): the median tanh width" in "\n".join(
        lines
    )
    assert "- joint 2: tanh 0.009 rad/s (resolved)" in lines
    assert any("instead of the arg-min" in x for x in lines)
    # a model file written before the rule: the transition lines as they were
    old = fixed_choice(2, 0.02).to_dict()
    pc.extra["friction_transition"] = old
    lines = _parameters_section(res, pc, SimpleNamespace(gains=np.ones(2)), None)  # type: ignore[arg-type]
    assert "- joint 1: tanh 0.02 rad/s" in lines
    assert not any("arg-min" in x for x in lines)
