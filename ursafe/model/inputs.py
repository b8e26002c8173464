"""Checks of the model functions' inputs: sample arrays and parameter vectors
(:class:`ursafe.model.robot.Robot`)."""

from __future__ import annotations

import numpy as np

from ursafe.errors import InputError


def _as_batch(x: np.ndarray, n: int, name: str) -> tuple[np.ndarray, bool]:
    """``x`` as (N, n) finite floats and whether it was one sample (n,)."""
    a = np.asarray(x, dtype=float)
    single = a.ndim == 1
    if single:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != n:
        raise InputError(f"{name}: expected shape (N, {n}) or ({n},), got {np.shape(x)}")
    if not np.all(np.isfinite(a)):
        bad = np.argwhere(~np.isfinite(a))[0]
        raise InputError(f"{name}: non-finite value at sample {bad[0]}, joint {bad[1] + 1}")
    return a, single


def _check_pi(pi: np.ndarray, n_params: int) -> tuple[float, ...]:
    """A finite parameter vector of ``n_params`` values as a tuple of floats."""
    p = np.asarray(pi, dtype=float)
    if p.shape != (n_params,):
        raise InputError(f"parameter vector: expected shape ({n_params},), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise InputError("parameter vector: non-finite values")
    return tuple(p.tolist())


def _need_pi(pi: np.ndarray | None) -> np.ndarray:
    """``pi``, which the call needs (InputError when None)."""
    if pi is None:
        raise InputError("give the parameter vector pi or its constants")
    return pi
