"""Base parameters by pivoted QR (Gautier 1991) and the Sousa-Cortesao bijection."""

from __future__ import annotations

import numpy as np
import pytest

from ursafe.errors import InputError
from ursafe.model import load_robot
from ursafe.model.base import compute_base, random_samples
from ursafe.model.symbolic import PARAMS_PER_LINK


@pytest.fixture(scope="module")
def robot():
    return load_robot()


@pytest.fixture(scope="module")
def base(robot):
    return robot.base()


@pytest.fixture(scope="module")
def test_samples():
    rng = np.random.default_rng(99)
    return (
        rng.uniform(-np.pi, np.pi, (40, 6)),
        rng.uniform(-2, 2, (40, 6)),
        rng.uniform(-5, 5, (40, 6)),
    )


def test_count(base) -> None:
    assert base.n_base == 58
    assert base.n_base_rigid == 40
    assert int(base.friction_mask.sum()) == 18
    assert len(base.idx_base) + len(base.idx_dep) == 84
    assert sorted([*base.idx_base, *base.idx_dep]) == list(range(84))
    assert base.beta.shape == (58, 26)
    assert len(base.names) == 58


def test_friction_columns_are_all_base(base) -> None:
    """Each of fv, fc, f0 of each joint is its own independent base column."""
    friction = [PARAMS_PER_LINK * i + k for i in range(6) for k in (11, 12, 13)]
    assert set(friction) <= set(base.idx_base.tolist())
    assert set(base.idx_base[base.friction_mask].tolist()) == set(friction)
    rows = np.isin(base.idx_base, friction)
    # no rigid parameter mixes into a friction base parameter and vice versa
    assert np.all(base.beta[rows] == 0.0)


def test_same_count_from_two_sample_sets(robot) -> None:
    a = compute_base(robot, seed=1, n_samples=50)
    b = compute_base(robot, seed=2, n_samples=80)
    assert a.n_base == b.n_base == 58
    assert a.n_base_rigid == b.n_base_rigid == 40


def test_rank_of_stacked_regressor(robot, base) -> None:
    q, qd, qdd = random_samples(robot, 60, seed=5)
    W = robot.observation_matrix(q, qd, qdd)
    assert np.linalg.matrix_rank(W) == base.n_base
    Wb = base.observation_matrix(q, qd, qdd)
    assert Wb.shape == (360, 58)
    assert np.linalg.matrix_rank(Wb) == base.n_base  # the base columns are independent
    s = np.linalg.svd(Wb, compute_uv=False)
    assert s[-1] / s[0] > 1e-8


def test_base_regressor_reproduces_torque(robot, base, test_samples) -> None:
    q, qd, qdd = test_samples
    rng = np.random.default_rng(4)
    Y = robot.regressor(q, qd, qdd)
    Yb = base.regressor(q, qd, qdd)
    assert Yb.shape == (40, 6, 58)
    np.testing.assert_array_equal(Yb, Y[..., base.idx_base])
    for _ in range(5):
        pi = rng.normal(size=84)
        pi_b = base.to_base(pi)
        tau = Y @ pi
        np.testing.assert_allclose(Yb @ pi_b, tau, rtol=1e-9, atol=1e-9 * np.abs(tau).max())
        np.testing.assert_allclose(base.mapping @ pi, pi_b, rtol=1e-12, atol=1e-12)
    # the URDF parameters too (the torque stays the same on unseen samples)
    tau = robot.inverse_dynamics(q, qd, qdd, robot.pi_urdf)
    np.testing.assert_allclose(Yb @ base.to_base(robot.pi_urdf), tau, rtol=1e-9, atol=1e-9)
    # batch of parameter vectors
    P = rng.normal(size=(3, 84))
    np.testing.assert_allclose(base.to_base(P), P @ base.mapping.T, atol=1e-12)


def test_sousa_cortesao_bijection(robot, base, test_samples) -> None:
    q, qd, qdd = test_samples
    rng = np.random.default_rng(8)
    Y = robot.regressor(q, qd, qdd)
    Yb = base.regressor(q, qd, qdd)
    n_dep = len(base.idx_dep)
    for _ in range(5):
        pi_b = rng.normal(size=58)
        pi_d = rng.normal(size=n_dep)
        pi = base.to_standard(pi_b, pi_d)
        # any dependent parameters: same torque, and the map round-trips
        np.testing.assert_allclose(Y @ pi, Yb @ pi_b, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(base.to_base(pi), pi_b, atol=1e-12)
        np.testing.assert_array_equal(pi[base.idx_dep], pi_d)
    # and the other way round: (pi_b, pi_d) of a standard vector gives it back
    pi = rng.normal(size=84)
    np.testing.assert_allclose(base.to_standard(base.to_base(pi), pi[base.idx_dep]), pi, atol=1e-12)
    # pi_d omitted means zero
    pi0 = base.to_standard(pi_b)
    np.testing.assert_array_equal(pi0[base.idx_dep], 0.0)
    np.testing.assert_allclose(Y @ pi0, Yb @ pi_b, rtol=1e-9, atol=1e-9)


def test_column_choice_is_deterministic(robot, base) -> None:
    again = compute_base(robot, seed=0, n_samples=50)
    np.testing.assert_array_equal(again.idx_base, base.idx_base)
    np.testing.assert_array_equal(again.beta, base.beta)
    assert robot.base() is base  # cached per (seed, n_samples)


def test_column_choice_does_not_depend_on_rounding(robot, base) -> None:
    """Columns that enter the dynamics only together (J1 and Izz1, Ixx and Iyy of a link
    before a parallel axis) tie at the pivoting step; another machine's BLAS rounds
    differently. Perturbing W at the level of rounding (relative 1e-13, seeded) leaves
    the chosen columns as they are."""
    from ursafe.model.base import pivot_columns, random_samples

    q, qd, qdd = random_samples(robot, base.n_samples, base.seed)
    W = robot.observation_matrix(q, qd, qdd)
    rng = np.random.default_rng(11)
    for _ in range(5):
        noisy = W * (1 + 1e-13 * rng.standard_normal(W.shape))
        idx, _, _ = pivot_columns(noisy)
        np.testing.assert_array_equal(idx, base.idx_base)


def test_names_are_readable_combinations(robot, base) -> None:
    names = base.names
    assert names[0].startswith("J1 + Izz1 + ")  # the first joint's axis inertia
    assert "fv_1" in names and "f0_6" in names
    for k, name in enumerate(names):
        assert name.split()[0] == robot.param_names[base.idx_base[k]]
    d = base.to_dict()
    assert d["n_base"] == 58 and d["n_base_rigid"] == 40 and d["n_friction"] == 18
    assert d["combinations"] == names
    assert np.array(d["beta"]).shape == (58, 26)


def test_too_few_samples(robot) -> None:
    with pytest.raises(InputError, match=r"2 samples give 12 rows, fewer than the 84 columns"):
        compute_base(robot, n_samples=2)
