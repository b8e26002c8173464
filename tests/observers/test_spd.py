"""Batched inverses of small SPD matrices (:mod:`ursafe.observers.spd`) against LAPACK."""

from __future__ import annotations

import numpy as np
import pytest

from ursafe.observers.spd import spd_inverse


def _spd(rng: np.random.Generator, N: int, n: int, shift: float = 0.1) -> np.ndarray:
    B = rng.normal(size=(N, n, n))
    return B @ B.transpose(0, 2, 1) + shift * np.eye(n)


@pytest.mark.parametrize("n", [1, 2, 6, 7])
def test_equals_lapack_and_does_not_depend_on_the_chunk(n):
    rng = np.random.default_rng(100 + n)
    A = _spd(rng, 1000, n)
    ref = np.linalg.inv(A)
    scale = np.abs(ref).max(axis=(1, 2))[:, None, None]
    for chunk in (1, 7, 256, 4096):
        X = spd_inverse(A, chunk=chunk)
        assert np.all(np.abs(X - ref) <= 1e-12 * scale)
        assert np.array_equal(X, X.transpose(0, 2, 1))  # symmetric
    assert np.array_equal(spd_inverse(A, chunk=7), spd_inverse(A, chunk=4096))


def test_the_mass_matrix_plus_a_step_gain(tmp_path):
    """What the NDOB inverts: M(q) + h y I of the UR10e's inertia (rotor inertia in)."""
    from ursafe.estimation.model_file import load_model
    from ursafe.testing.models import write_paper_model

    model = load_model(write_paper_model(tmp_path / "model.json")).dynamics()
    rng = np.random.default_rng(7)
    q = rng.uniform(-np.pi, np.pi, (500, 6))
    M = model.mass_matrix(q) + 0.002 * 30.0 * np.eye(6)
    ref = np.linalg.inv(M)
    X = spd_inverse(M)
    assert np.abs(X - ref).max() <= 1e-12 * np.abs(ref).max()


def test_not_positive_definite_falls_back_to_lu():
    rng = np.random.default_rng(3)
    A = _spd(rng, 20, 6)
    A[4] = -np.eye(6)  # negative definite: LU's inverse
    A[9] = np.diag([1.0, 2.0, -3.0, 4.0, 5.0, 6.0])  # indefinite
    A[12, 2, 2] = np.nan  # not finite: NaN out, as LAPACK
    X = spd_inverse(A)
    good = [k for k in range(20) if k not in (12,)]
    assert np.allclose(X[good], np.linalg.inv(A[good]), rtol=1e-12, atol=1e-14)
    assert np.isnan(X[12]).any()
    with pytest.raises(np.linalg.LinAlgError):
        spd_inverse(np.zeros((3, 6, 6)))


def test_empty_batch():
    assert spd_inverse(np.zeros((0, 6, 6))).shape == (0, 6, 6)


def test_infinite_entries_and_the_upper_triangle_is_never_read():
    rng = np.random.default_rng(5)
    A = _spd(rng, 12, 6)
    A[3, 4, 1] = np.inf  # an infinite off-diagonal entry (lower triangle)
    A[6, 2, 2] = np.inf  # an infinite pivot
    with np.errstate(all="raise"):  # no warning escapes (the suite turns them into errors)
        X = spd_inverse(A)
    assert np.isfinite(X[[0, 1, 2, 4, 5, 7]]).all()
    B = _spd(rng, 12, 6)
    B[5] = -np.eye(6)  # through the fallback
    noisy = B.copy()
    iu = np.triu_indices(6, 1)
    noisy[:, iu[0], iu[1]] += rng.normal(size=(12, iu[0].size))  # the upper triangle
    assert np.array_equal(spd_inverse(noisy), spd_inverse(B))
