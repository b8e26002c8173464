"""The trajectory stage from a config (ursafe.trajectory.design), without the CLI."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from ursafe.errors import InputError
from ursafe.settings import load_settings
from ursafe.settings.pipeline import TrajectorySection
from ursafe.trajectory import Limits, Trajectory, check_trajectory, save_trajectory
from ursafe.trajectory.design import (
    MAX_COND,
    SweepSettings,
    design_limits,
    limits_and_q0,
    load_reference,
    unusable_reason,
)


@pytest.fixture(scope="module")
def section() -> TrajectorySection:
    return load_settings().trajectory


def _small(q0, period=20.0) -> Trajectory:
    rng = np.random.default_rng(0)
    return Trajectory(0.01 * rng.standard_normal((6, 3)), 0.01 * rng.standard_normal((6, 3)),
                      q0, period)  # fmt: skip


def test_section_limits_and_q0(section) -> None:
    limits, q0 = limits_and_q0(section, "[trajectory]")
    assert limits == Limits.from_mapping(section.to_mapping())
    assert np.allclose(q0, section.q0)
    with pytest.raises(InputError, match="q0 of joint 2"):
        limits_and_q0(section.replace(q0=[0.0, 1.0, 0.0, 0.0, 0.0, 0.0]), "[trajectory]")


def test_design_limits_prefer_the_file(section) -> None:
    traj = _small(np.array(section.q0))
    own = Limits.from_section(section).scaled(0.5, traj.q0)
    with_own = traj.with_meta(limits=own)
    assert design_limits(with_own, section, "[trajectory]") == own
    cfg = Limits.from_section(section)
    assert design_limits(with_own, section, "[trajectory]", prefer_file=False) == cfg
    assert design_limits(traj, section, "[trajectory]") == cfg


def test_unusable_reason(section) -> None:
    limits = Limits.from_section(section)
    traj = _small(np.array(section.q0))
    rep = check_trajectory(traj, limits)
    assert rep.within_limits
    assert unusable_reason(SimpleNamespace(report=rep, cond=100.0)) is None
    assert "cond(W_b) = " in unusable_reason(SimpleNamespace(report=rep, cond=10 * MAX_COND))
    assert unusable_reason(SimpleNamespace(report=rep, cond=float("nan"))) is not None
    tight = check_trajectory(traj, limits.scaled(1e-3, traj.q0))
    assert not tight.within_limits
    assert unusable_reason(SimpleNamespace(report=tight, cond=100.0)) == "; ".join(
        tight.violations()[:2]
    )


def test_sweep_settings() -> None:
    s = SweepSettings.from_config(TrajectorySection())
    assert s.harmonics == [5, 8, 10, 12, 15] and s.periods == [20, 30, 40, 50]
    assert s.restarts == 1 and s.seed is None
    s = SweepSettings.from_config(
        TrajectorySection(sweep_harmonics=(3,), sweep_restarts=2),
        periods=[10.0],
        seed=4,
        restarts=None,
    )
    assert (s.harmonics, s.periods, s.restarts, s.seed) == ([3], [10.0], 2, 4)


def test_load_reference(tmp_path, section) -> None:
    traj = _small(np.array(section.q0), period=12.0)
    p = tmp_path / "t.json"
    save_trajectory(p, traj)
    ref, period = load_reference(p)
    assert period == 12.0
    t = np.linspace(0.0, 12.0, 7)
    for a, b in zip(ref(t), traj.evaluate(t), strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
    with pytest.raises(InputError, match="trajectory file not found"):
        load_reference(tmp_path / "missing.json")
