"""The batch recursions of the Kalman and sliding-mode observers against their pure
per-sample step functions: the covariance recursion in segments with a warm-up
(``ursafe.observers.riccati``), the Kalman state recurrence in chunks
(``kalman_states``), the sliding-mode loop in the error (``sliding_replay``). Each equals
the sequential recursion to 1e-12 relative on random data (seeds fixed here), with
several logs at once, jittering time steps, short logs and any segment or warm-up."""

from __future__ import annotations

import numpy as np
import pytest

from ursafe.errors import InputError
from ursafe.observers import kalman as kalman_module
from ursafe.observers.kalman import (
    kalman_discretise,
    kalman_replay,
    kalman_replay_many,
    kalman_states,
    kalman_step,
)
from ursafe.observers.riccati import _steady_guesses, kalman_gains
from ursafe.observers.sliding import sliding_replay, sliding_replay_many, sliding_step

REL = 1e-12


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    """max |a - b| relative to max |b|."""
    return float(np.abs(a - b).max() / max(float(np.abs(b).max()), 1e-300))


def _log(rng: np.random.Generator, N: int, n: int) -> tuple[np.ndarray, ...]:
    """Time stamps (jittering around 100 Hz), inertia matrices, momenta and inputs."""
    t = 2.0 + np.concatenate([[0.0], np.cumsum(rng.choice([0.008, 0.01, 0.012], N - 1))])
    t[1:] += rng.uniform(0.0, 1e-4, N - 1)
    X = rng.normal(size=(N, n, n)) * 0.2 + np.diag(rng.uniform(0.5, 2.0, n))
    M = X @ X.transpose(0, 2, 1) + 0.1 * np.eye(n)
    p = np.cumsum(rng.normal(0.0, 0.02, (N, n)), axis=0) + rng.normal(0.0, 0.5, n)
    u = rng.normal(0.0, 2.0, (N, n)) + 3.0 * np.sin(t)[:, None]
    return t, M, p, u


def _riccati_loop(
    dt: np.ndarray, R: np.ndarray, P0: np.ndarray, Q_p: np.ndarray, Q_tau: np.ndarray
) -> np.ndarray:
    """The gains K^T of the streaming step's covariance recursion, sample by sample."""
    n = Q_p.size
    P, out = P0, []
    for k in range(dt.size):
        Phi, Qd = kalman_discretise(float(dt[k]), Q_p, Q_tau)
        Pp = Phi @ P @ Phi.T + Qd
        Kt = np.linalg.solve(Pp[:n, :n] + R[k], Pp[:n])
        P = Pp - Kt.T @ Pp[:n]
        P = 0.5 * (P + P.T)
        out.append(Kt)
    return np.array(out).reshape(dt.size, n, 2 * n)


def _kalman_loop(t, M, p, u, Q_p, Q_tau, R_qd, P0_tau) -> np.ndarray:
    """tau_d_hat of kalman_step (the observer's pure step function), sample by sample."""
    n = Q_p.size
    x = np.zeros(2 * n)
    x[:n] = p[0]
    P = np.zeros((2 * n, 2 * n))
    P[:n, :n] = (M[0] * R_qd) @ M[0].T
    P[n:, n:] = np.diag(P0_tau)
    out = [x[n:].copy()]
    for k in range(1, t.size):
        dt = float(t[k] - t[k - 1])
        Phi, Qd = kalman_discretise(dt, Q_p, Q_tau)
        R = (M[k] * R_qd) @ M[k].T
        x, P = kalman_step(x, P, 0.5 * (u[k - 1] + u[k]), p[k], R, Phi, Qd, dt)
        out.append(x[n:].copy())
    return np.array(out)


def _kalman_logs(seed: int, sizes: tuple[int, ...], n: int = 3):
    rng = np.random.default_rng(seed)
    logs = [_log(rng, N, n) for N in sizes]
    tuning = (
        rng.uniform(1e-3, 1e-2, n),  # Q_p
        rng.uniform(0.1, 100.0, n),  # Q_tau
        rng.uniform(1e-5, 1e-3, n),  # R_qd
        rng.uniform(0.1, 2.0, n),  # P0_tau
    )
    return logs, tuning


@pytest.mark.parametrize(
    ("segment", "warmup"),
    [(None, None), (None, 0), (16, 0), (16, 48), (50, None), (7, 3), (64, 5000), (1, 16)],
)
def test_kalman_gains_segments_with_warmup_equal_the_sequential_recursion(segment, warmup):
    """Any segment length and warm-up gives the per-sample recursion; several logs of
    different lengths (down to one and two samples) at once give each log's own."""
    logs, (Q_p, Q_tau, R_qd, P0_tau) = _kalman_logs(20260101, (900, 301, 2, 1, 40))
    dts, Rs, P0s = [], [], []
    for t, M, _, _ in logs:
        R = (M * R_qd) @ M.transpose(0, 2, 1)
        P0 = np.zeros((6, 6))
        P0[:3, :3] = R[0]
        P0[3:, 3:] = np.diag(P0_tau)
        dts.append(np.diff(t))
        Rs.append(R[1:])
        P0s.append(P0)
    gains, passes = kalman_gains(dts, Rs, P0s, Q_p, Q_tau, segment=segment, warmup=warmup)
    assert passes >= 1
    for dt, R, P0, g in zip(dts, Rs, P0s, gains, strict=True):
        assert g.shape == (dt.size, 3, 6)
        if dt.size:
            assert _rel(g, _riccati_loop(dt, R, P0, Q_p, Q_tau)) <= REL
    if warmup == 5000:  # every log is one segment
        assert passes == 1
    if warmup == 0 and segment == 16:  # no warm-up: the later passes do the work
        assert passes > 1


@pytest.mark.parametrize(("segment", "warmup"), [(7, 3), (16, 48), (1, 16), (100, None)])
def test_kalman_gains_of_one_log_equal_the_sequential_recursion(segment, warmup):
    """One log (pass 1 then reads and writes through strided views, warm-up gains
    landing on rows written again later), segments shorter or longer than the warm-up."""
    logs, (Q_p, Q_tau, R_qd, P0_tau) = _kalman_logs(123, (700,))
    t, M, _, _ = logs[0]
    R = (M * R_qd) @ M.transpose(0, 2, 1)
    P0 = np.zeros((6, 6))
    P0[:3, :3] = R[0]
    P0[3:, 3:] = np.diag(P0_tau)
    dt = np.diff(t)
    gains, _ = kalman_gains([dt], [R[1:]], [P0], Q_p, Q_tau, segment=segment, warmup=warmup)
    assert _rel(gains[0], _riccati_loop(dt, R[1:], P0, Q_p, Q_tau)) <= REL


def test_kalman_gains_warmup_enough_for_one_pass_and_too_short_for_it():
    """With a warm-up longer than the filter's memory the exact check passes at once
    (one pass); with a short one the later passes make the same gains."""
    logs, (Q_p, Q_tau, R_qd, P0_tau) = _kalman_logs(7, (3000,))
    t, M, _, _ = logs[0]
    R = (M * R_qd) @ M.transpose(0, 2, 1)
    P0 = np.zeros((6, 6))
    P0[:3, :3] = R[0]
    P0[3:, 3:] = np.diag(P0_tau)
    ref = _riccati_loop(np.diff(t), R[1:], P0, Q_p, Q_tau)
    long, p_long = kalman_gains([np.diff(t)], [R[1:]], [P0], Q_p, Q_tau, segment=300, warmup=600)
    short, p_short = kalman_gains([np.diff(t)], [R[1:]], [P0], Q_p, Q_tau, segment=300, warmup=16)
    assert p_long == 1 < p_short
    assert _rel(long[0], ref) <= REL
    assert _rel(short[0], ref) <= REL


def test_steady_guesses_are_the_fixed_point_of_the_recursion():
    """The warm-up's start guess is the steady state of the time-invariant filter: one
    more covariance step (predict and update) leaves it as it is."""
    rng = np.random.default_rng(5)
    n, C = 3, 4
    Q_p, Q_tau = rng.uniform(1e-3, 1e-2, n), rng.uniform(0.1, 10.0, n)
    X = rng.normal(size=(C, n, n))
    R = 1e-3 * (X @ X.transpose(0, 2, 1) + np.eye(n))
    dt = rng.uniform(0.008, 0.012, C)
    P = _steady_guesses(dt, R, Q_p, Q_tau)
    for c in range(C):
        Phi, Qd = kalman_discretise(float(dt[c]), Q_p, Q_tau)
        Pp = Phi @ P[c] @ Phi.T + Qd
        nxt = Pp - Pp[:, :n] @ np.linalg.solve(Pp[:n, :n] + R[c], Pp[:n])
        assert _rel(nxt, P[c]) <= 1e-9
        assert np.linalg.eigvalsh(P[c]).min() > 0


def test_kalman_gains_errors():
    dt = np.full(5, 0.01)
    R = np.zeros((5, 2, 2))
    P0 = np.zeros((4, 4))
    q = np.zeros(2)
    with pytest.raises(InputError, match="singular"):
        kalman_gains([dt], [R], [P0], q, q)  # S = 0
    with pytest.raises(InputError, match="warm-up"):
        kalman_gains([dt], [R + np.eye(2)], [P0], q, q, warmup=-1)
    with pytest.raises(InputError, match="segment"):
        kalman_gains([dt], [R + np.eye(2)], [P0], q, q, segment=0)
    assert kalman_gains([], [], [], q, q) == ([], 0)


def test_kalman_replay_equals_the_step_function():
    """The whole batch path (gains in segments, state in chunks) against kalman_step
    sample by sample; several logs at once against each log's own loop."""
    logs, tuning = _kalman_logs(31337, (1200, 77, 2, 1))
    ts, Ms, ps, us = ([lg[i] for lg in logs] for i in range(4))
    many = kalman_replay_many(ts, Ms, ps, us, *tuning)
    for (t, M, p, u), est in zip(logs, many, strict=True):
        ref = _kalman_loop(t, M, p, u, *tuning)
        assert est.shape == ref.shape == (t.size, 3)
        assert np.all(est[0] == 0.0)
        if t.size > 1:
            assert _rel(est, ref) <= REL
            assert _rel(kalman_replay(t, M, p, u, *tuning), ref) <= REL


@pytest.mark.parametrize("block", [5, 37, 1 << 14])
def test_kalman_states_equal_the_state_loop(monkeypatch, block):
    """The chunked state recurrence (in blocks of ``block`` steps) against the update
    of kalman_step with the same gains, for arbitrary gains and inputs."""
    monkeypatch.setattr(kalman_module, "STATE_BLOCK", block)
    rng = np.random.default_rng(4242)
    n, K = 2, 500
    G = rng.uniform(0.0, 0.3, (K, n, 2 * n))  # K^T: any gains of a stable update
    G[:, :, :n] = 0.3 * np.eye(n) + 0.05 * rng.normal(size=(K, n, n))
    dt = rng.uniform(0.005, 0.015, K)
    hu = rng.normal(0.0, 0.1, (K, n))
    y = rng.normal(0.0, 1.0, (K, n))
    x0 = np.concatenate([rng.normal(size=n), np.zeros(n)])
    x, ref = x0.copy(), [x0[n:].copy()]
    for k in range(K):
        Phi, _ = kalman_discretise(float(dt[k]), np.ones(n), np.ones(n))
        xp = Phi @ x
        xp[:n] += hu[k]
        x = xp + G[k].T @ (y[k] - xp[:n])
        ref.append(x[n:].copy())
    got = kalman_states(G, dt, hu, y, x0)
    assert got.shape == (K + 1, n)
    assert _rel(got, np.array(ref)) <= REL
    assert kalman_states(G[:0], dt[:0], hu[:0], y[:0], x0).shape == (1, n)


def _sliding_loop(t, p, u, T1, S1, T2, S2, eps) -> np.ndarray:
    """sigma of sliding_step (the observer's pure step function), sample by sample."""
    ph, sg = p[0].copy(), np.zeros(p.shape[1])
    out = [sg]
    for k in range(1, t.size):
        ph, sg = sliding_step(
            ph, sg, p[k - 1], u[k - 1], float(t[k] - t[k - 1]), T1, S1, T2, S2, eps
        )
        out.append(sg)
    return np.array(out)


@pytest.mark.parametrize("linear", [False, True])
def test_sliding_replay_equals_the_step_function(linear):
    """The loop in the error e = p_hat - p (Eq. 29, and Eq. 30 with its linear terms)
    against sliding_step; the batch of many logs (NumPy across logs) too."""
    rng = np.random.default_rng(99 + linear)
    n = 3
    S1 = rng.uniform(10.0, 40.0, n)
    T1 = 1.5 * np.sqrt(S1)
    T2 = rng.uniform(1.0, 5.0, n) if linear else np.zeros(n)
    S2 = rng.uniform(1.0, 10.0, n) if linear else np.zeros(n)
    logs = [_log(rng, N, n) for N in (2000, 500, 2, 1)]
    for t, _, p, u in logs:
        ref = _sliding_loop(t, p, u, T1, S1, T2, S2, 0.02)
        got = sliding_replay(t, p, u, T1, S1, T2, S2, 0.02)
        assert got.shape == ref.shape
        if t.size > 1:
            assert _rel(got, ref) <= REL
    # 20 logs x 3 joints: the NumPy batch path across logs
    batch = [_log(rng, N, n) for N in rng.integers(2, 400, 20)]
    many = sliding_replay_many(
        [b[0] for b in batch], [b[2] for b in batch], [b[3] for b in batch], T1, S1, T2, S2, 0.02
    )
    for (t, _, p, u), got in zip(batch, many, strict=True):
        assert _rel(got, _sliding_loop(t, p, u, T1, S1, T2, S2, 0.02)) <= REL
