"""The excitation-trajectory optimiser: gradient, limits on a fine grid, determinism,
bad input and (slow) the paper's N = 12, T = 30 comparison."""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import pytest

from ursafe.config import load_config
from ursafe.errors import InputError
from ursafe.settings import Settings
from ursafe.trajectory import Limits, Trajectory, check_trajectory, import_mat
from ursafe.trajectory.fourier import midpoint_grid, time_grid
from ursafe.trajectory.optimize import (
    OptimizeSettings,
    _Constraints,
    _Objective,
    _random_start,
    base_model_from_config,
    condition_number,
    optimize_trajectory,
)

PAPER_COND = 93.27
PAPER_MAT = "trajectories/ptrnSrch_N12T30QR.mat"


@pytest.fixture(scope="module")
def cfg():
    return load_config()


@pytest.fixture(scope="module")
def limits(cfg) -> Limits:
    return Limits.from_mapping(cfg["trajectory"])


@pytest.fixture(scope="module")
def q0(cfg) -> np.ndarray:
    return np.array(cfg["trajectory"]["q0"])


@pytest.fixture(scope="module")
def regressor(cfg):
    return base_model_from_config(Settings.from_config(cfg).model)[0]


def smooth_regressor(q, qd, qdd):
    """A synthetic, smooth, well-conditioned stand-in with the same structure
    (trigonometric in q, quadratic in qd, linear in qdd): (n, 6, 24)."""
    n = q.shape[0]
    y = np.zeros((n, 6, 24))
    for i in range(6):
        j = (i + 1) % 6
        y[:, i, 4 * i] = qdd[:, i] * np.cos(q[:, j])
        y[:, i, 4 * i + 1] = np.sin(q[:, i]) + qd[:, i] * qd[:, j]
        y[:, i, 4 * i + 2] = qd[:, i]
        y[:, i, 4 * i + 3] = qdd[:, j] + np.cos(q[:, i]) * qd[:, i] ** 2
    return y


def _fd_grad(obj, x, h):
    g = np.empty_like(x)
    for k in range(x.size):
        e = np.zeros_like(x)
        e[k] = h
        g[k] = (obj.value(x + e) - obj.value(x - e)) / (2 * h)
    return g


@pytest.mark.parametrize("kind", ["cond", "logdet"])
def test_gradient_matches_finite_differences(kind, limits, q0):
    n, period = 3, 6.0
    obj = _Objective(smooth_regressor, q0, n, period, midpoint_grid(period, 0.2), kind)
    cons = _Constraints(q0, limits, n, period, time_grid(period, 0.1)[1:-1])
    x = _random_start(np.random.default_rng(3), n, cons, 0.7)
    g = obj.grad(x)
    fd = _fd_grad(obj, x, 1e-6)
    assert np.max(np.abs(g - fd)) <= 1e-6 * np.max(np.abs(fd))


def test_gradient_with_the_base_regressor(regressor, limits, q0):
    n, period = 3, 8.0
    obj = _Objective(regressor, q0, n, period, midpoint_grid(period, 0.2), "cond")
    cons = _Constraints(q0, limits, n, period, time_grid(period, 0.1)[1:-1])
    x = _random_start(np.random.default_rng(0), n, cons, 0.9)
    g = obj.grad(x)
    # The step must not carry any sample's qd across 0 (sign(qd) jumps) and cond(W)
    # is large at a random start (W^T W loses digits): h = 1e-5, tolerance 1e-3.
    h = 1e-5
    assert np.min(np.abs(obj._states(x)[1])) > 10 * h
    fd = _fd_grad(obj, x, h)
    assert np.max(np.abs(g - fd)) <= 1e-3 * np.max(np.abs(fd))


@pytest.fixture(scope="module")
def small_result(regressor, limits, q0):
    s = OptimizeSettings(harmonics=3, period=6.0, restarts=2, seed=1, maxiter=80)
    return optimize_trajectory(regressor, limits, q0, s), s


def test_small_optimisation_respects_every_limit(small_result, regressor, limits, q0):
    res, s = small_result
    traj = res.trajectory
    # independent brute-force check on a 1 ms grid, and the polished checker
    t = np.linspace(0, s.period, 6001)
    q, qd, qdd = traj.evaluate(t)
    assert np.all(q >= limits.q_min - 1e-12) and np.all(q <= limits.q_max + 1e-12)
    assert np.all(np.abs(qd) <= limits.qd_max * (1 + 1e-9))
    assert np.all(np.abs(qdd) <= limits.qdd_max * (1 + 1e-9))
    assert check_trajectory(traj, limits, dt=0.001).within_limits
    assert res.report.within_limits
    # boundary conditions hold by construction
    qe, qde, qdde = traj.evaluate([0.0, s.period], wrap=False)
    assert np.allclose(qe, q0, atol=1e-10) and np.allclose(qde, 0, atol=1e-10)
    assert np.allclose(qdde, 0, atol=1e-10)
    # the recorded cond is the cond of the result; it beats every random start
    assert res.cond == pytest.approx(condition_number(regressor, traj, s.grid_dt), rel=1e-9)
    cons = _Constraints(q0, limits, 3, s.period, time_grid(s.period, 0.1)[1:-1])
    rng = np.random.default_rng(123)
    start = Trajectory.from_vector(_random_start(rng, 3, cons, s.init_fill), q0, s.period)
    assert res.cond < condition_number(regressor, start, s.grid_dt)
    meta = traj.meta
    assert meta["seed"] == 1 and meta["objective"] == "cond" and meta["limits"] == limits
    prov = meta["provenance"]
    assert prov["tool"] == "ursafe" and prov["wall_time_s"] > 0 and len(prov["starts"]) == 2
    print(f"\nN=3 T=6: cond {res.cond:.2f} in {res.wall_time_s:.1f} s")


def test_same_seed_same_result(small_result, regressor, limits, q0):
    res, s = small_result
    again = optimize_trajectory(regressor, limits, q0, s)
    assert np.array_equal(again.trajectory.vector, res.trajectory.vector)
    assert again.cond == res.cond


def test_progress_goes_to_the_callback(regressor, limits, q0):
    lines: list[str] = []
    s = OptimizeSettings(harmonics=2, period=4.0, restarts=1, seed=0, maxiter=15)
    optimize_trajectory(regressor, limits, q0, s, progress=lines.append)
    assert lines[0].startswith("optimise N=2 T=4 s")
    assert any("start 1/1: cond" in ln for ln in lines)


def test_bad_input(regressor, limits, q0):
    q_out = q0.copy()
    q_out[3] = 0.3  # above q_max[3] = 0
    with pytest.raises(InputError, match="q0 of joint 4"):
        optimize_trajectory(regressor, limits, q_out, OptimizeSettings(harmonics=2, period=4.0))
    for kw in ({"harmonics": 0}, {"period": -1.0}, {"objective": "x"}, {"restarts": 0},
               {"grid_dt": 10.0}, {"margin": 0.7}):  # fmt: skip
        with pytest.raises(InputError):
            OptimizeSettings(**{"harmonics": 2, "period": 4.0, **kw}).validate()


@pytest.mark.slow
def test_n12_t30_beats_the_paper(real_data, regressor, limits, q0, cfg):
    paper = import_mat(real_data / PAPER_MAT)
    s = OptimizeSettings.from_config(
        Settings.from_config(cfg).trajectory, harmonics=12, period=30.0, seed=0
    )
    cond_paper = condition_number(regressor, paper, s.grid_dt)
    res = optimize_trajectory(regressor, limits, q0, s)
    assert res.report.within_limits
    assert check_trajectory(res.trajectory, limits, dt=0.002).within_limits
    print(f"\nN=12 T=30: ours cond {res.cond:.2f} in {res.wall_time_s:.0f} s; the paper's "
          f"trajectory {cond_paper:.2f} with our base regressor (paper: {PAPER_COND})")  # fmt: skip
    assert res.cond <= cond_paper


@pytest.fixture(scope="module")
def four_starts(regressor, limits, q0):
    """Four seeded starts, serial and without pruning: the reference of the tests below."""
    s = OptimizeSettings(harmonics=2, period=4.0, restarts=4, seed=2, maxiter=30, prune=False)
    return optimize_trajectory(regressor, limits, q0, s), s


@pytest.mark.slow
def test_parallel_starts_equal_the_serial_ones(four_starts, regressor, limits, q0):
    """Without pruning the starts do not depend on each other: two worker processes give
    the serial result exactly, start by start."""
    ref, s = four_starts
    par = optimize_trajectory(regressor, limits, q0, dataclasses.replace(s, workers=2))
    assert np.array_equal(par.trajectory.vector, ref.trajectory.vector)
    assert [st.cond for st in par.starts] == [st.cond for st in ref.starts]
    assert par.trajectory.meta["provenance"]["workers"] == 2
    assert ref.trajectory.meta["provenance"]["workers"] == 1


@pytest.mark.slow
def test_pruning_is_deterministic_and_keeps_what_it_does_not_stop(
    four_starts, regressor, limits, q0
):
    """A pruned run: the same result twice for a seed and a number of workers; the starts it
    did not stop are the unpruned run's, a stopped one is no better than its full run, and
    the best is the unpruned run's."""
    ref, s = four_starts
    runs = {1: [optimize_trajectory(regressor, limits, q0, dataclasses.replace(s, prune=True))]}
    s2 = dataclasses.replace(s, prune=True, workers=2)
    runs[2] = [optimize_trajectory(regressor, limits, q0, s2) for _ in range(2)]
    a, b = runs[2]
    assert np.array_equal(a.trajectory.vector, b.trajectory.vector)
    assert [st.status for st in a.starts] == [st.status for st in b.starts]
    for workers, (res, *_) in runs.items():
        for st, st_ref in zip(res.starts, ref.starts, strict=True):
            assert st.status in ("done", "stopped: cannot beat the best")
            if st.status == "done":
                assert st.cond == st_ref.cond
            else:  # stopped early: no better than where the full start ends
                assert st.objective >= st_ref.objective - 1e-12
        assert res.cond == ref.cond, workers
        assert res.report.within_limits
    assert any(st.status != "done" for st in runs[1][0].starts)  # it did prune


def test_time_budget_stops_and_keeps_a_valid_result(regressor, limits, q0):
    s = OptimizeSettings(harmonics=3, period=6.0, restarts=6, seed=3, maxiter=200,
                         time_budget=0.3, workers=2)  # fmt: skip
    res = optimize_trajectory(regressor, limits, q0, s)
    prov = res.trajectory.meta["provenance"]
    stopped = [st for st in res.starts if st.status == "stopped: time budget"]
    assert prov["starts_not_run"] + len(stopped) >= 1
    assert len(res.starts) + prov["starts_not_run"] == 6
    assert res.report.within_limits
    assert check_trajectory(res.trajectory, limits, dt=0.001).within_limits
    for kw in ({"workers": -1}, {"time_budget": 0.0}, {"time_budget": float("nan")}):
        with pytest.raises(InputError):
            OptimizeSettings(**{"harmonics": 2, "period": 4.0, **kw}).validate()


def test_workers_from_the_config(cfg):
    from ursafe.trajectory.optimize import resolve_workers

    s = OptimizeSettings.from_config(Settings.from_config(cfg).trajectory, harmonics=2, period=4.0)
    assert s.workers == cfg["trajectory"]["workers"] and s.time_budget is None
    assert resolve_workers(0, 8) == min(8, len(os.sched_getaffinity(0)))
    assert resolve_workers(5, 3) == 3 and resolve_workers(1, 8) == 1
    s = OptimizeSettings.from_config(
        Settings.from_config(cfg).trajectory.replace(time_budget=90.0), harmonics=2
    )
    assert s.time_budget == 90.0
