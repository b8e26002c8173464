"""The K-fold cross-validated score of a choice of transitions, per time block (the
rigid-body part projected out once per fold)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
import scipy.linalg

from ursafe.processing.filtering import Signals

if TYPE_CHECKING:
    from ursafe.model.base import BaseModel
from ursafe.estimation.transition.choice import (
    Candidate,
    TransitionChoice,
    coulomb_columns,
    stack_rows,
)


def _blocks(sigs: Sequence[Signals], block: float) -> np.ndarray:
    """Time block of every sample: consecutive blocks of ``block`` s, numbered over the runs."""
    out, offset = [], 0
    for s in sigs:
        b = np.floor((s.t - s.t[0]) / block).astype(int) + offset
        offset = int(b.max()) + 1
        out.append(b)
    return np.concatenate(out)


def _folds(sigs: Sequence[Signals], k: int, block: float) -> np.ndarray:
    """Fold of every sample: consecutive time blocks of ``block`` s dealt out round robin."""
    return _blocks(sigs, block) % k


def paired_se(a: np.ndarray, b: np.ndarray) -> float:
    """Standard error of ``sum(a) - sum(b)`` from the paired per-block differences.

    Parameters
    ----------
    a, b : numpy.ndarray
        Per-block held-out scores of two candidates on the same blocks (B,).

    Returns
    -------
    float
        ``sqrt(B) * std(a - b)`` (ddof 1): the blocks taken as independent, the
        differences paired so that what both candidates share (the noise, the other
        joints) cancels. 0 with fewer than two blocks.
    """
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    if d.size < 2:
        return 0.0
    return float(math.sqrt(d.size) * np.std(d, ddof=1))


class _Fold:
    """One cross-validation fold: the rigid-body part projected out of the training rows."""

    def __init__(
        self, W0: np.ndarray, T: np.ndarray, w: np.ndarray, train: np.ndarray, n: int
    ) -> None:
        self.n = n
        self.train, self.test = train, ~train
        rows_tr = np.tile(train, n)
        Wt = W0[rows_tr] * w[:, train].ravel()[:, None]
        # R of the QR of the column-scaled training W0 from its Gram matrix (Cholesky:
        # a p x p factorisation instead of a tall QR; the scaling keeps it well posed)
        self.scale = np.maximum(np.linalg.norm(Wt, axis=0), 1e-300)
        self.Ws = Wt / self.scale
        G = self.Ws.T @ self.Ws
        G[np.diag_indices_from(G)] *= 1 + 1e-12
        self.R = scipy.linalg.cholesky(G, lower=False)
        self.Tt = T.reshape(n, -1)[:, train] * w[:, train]
        self.QT = self._q(self.Ws.T @ self.Tt.ravel())
        self.ntr = int(train.sum())
        self.W0te = W0[np.tile(self.test, n)]
        self.Tte = T.reshape(n, -1)[:, self.test]
        self.wte = w[:, self.test]

    def _q(self, x: np.ndarray) -> np.ndarray:
        """Q0^T c from W0s^T c (Q0 = W0s R^-1)."""
        return scipy.linalg.solve_triangular(self.R, x, trans="T")

    def project(self, j: int, v: np.ndarray, wj: np.ndarray) -> np.ndarray:
        """Q0^T c for a column ``v`` (N,) of joint j (weighted)."""
        a = j * self.ntr
        return self._q(self.Ws[a : a + self.ntr].T @ (v[self.train] * wj[self.train]))

    def prepared(self, j: int, v: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A column's weighted training rows ``v[train] * w_j`` and its test rows ``u[test]``."""
        return v[self.train] * self.wtr[j], u[self.test]

    def errors(self, cols: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]]) -> np.ndarray:
        """Weighted squared test error per test sample (summed over the joints) of the
        fit with the extra columns.

        ``cols``: ``(joint, weighted training rows, Q0^T column, test rows as used for
        prediction)`` (:meth:`prepared`).
        """
        k = len(cols)
        A = np.column_stack([c[2] for c in cols])
        G = np.zeros((k, k))
        b = np.zeros(k)
        for a, (ja, wa, _, _) in enumerate(cols):
            b[a] = wa @ self.Tt[ja]
            for c in range(a, k):
                jc, wc, _, _ = cols[c]
                if jc == ja:
                    G[a, c] = G[c, a] = wa @ wc
        G -= A.T @ A
        b -= A.T @ self.QT
        G[np.diag_indices(k)] += 1e-10 * max(float(np.trace(G)) / k, 1e-300)
        x = np.linalg.solve(G, b)
        beta = scipy.linalg.solve_triangular(self.R, self.QT - A @ x) / self.scale
        pred = (self.W0te @ beta).reshape(self.n, -1)
        for (j, _, _, u), xj in zip(cols, x, strict=True):
            pred[j] += xj * u
        e = (self.Tte - pred) * self.wte
        return np.sum(e * e, axis=0)

    def score(self, cols: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]]) -> float:
        """Weighted test SSE of the fit with the extra columns (:meth:`errors` summed)."""
        return float(np.sum(self.errors(cols)))

    @property
    def wtr(self) -> np.ndarray:
        return self._wtr

    @wtr.setter
    def wtr(self, value: np.ndarray) -> None:
        self._wtr = value


class _CrossValidation:
    """The K-fold cross-validated score of a choice of transitions on the stacked runs.

    The weights are 1 / sigma per run and joint of a first fit (``mid``, the tanh of a
    mid-grid width, on every joint); the transition and Stribeck columns of every
    candidate and their projections per fold are computed once and cached.
    """

    def __init__(
        self,
        base: BaseModel,
        sigs: Sequence[Signals],
        torques: Sequence[np.ndarray],
        folds: int,
        block: float,
        mid: Candidate,
    ) -> None:
        n = base.robot.n
        self.n = n
        self.sigs = sigs
        ccols = coulomb_columns(base)
        keep = [i for i in range(base.n_base) if i not in ccols]
        W0 = stack_rows([base.observation_matrix(s.q, s.qd, s.qdd, None)[:, keep] for s in sigs], n)
        T = stack_rows([np.asarray(tq, dtype=float).T.ravel() for tq in torques], n)
        self.qd_all = np.concatenate([s.qd for s in sigs])  # (N, n)
        block_id = _blocks(sigs, block)
        fold_id = block_id % folds
        self.n_blocks = int(block_id.max()) + 1
        self.cache: dict[tuple[int, Candidate, bool], np.ndarray] = {}
        self.w = self._weights(W0, T, mid)
        self.folds = []
        for f in range(folds):
            fo = _Fold(W0, T, self.w, fold_id != f, n)
            fo.wtr = self.w[:, fold_id != f]
            self.folds.append(fo)
        self.test_blocks = [block_id[fold_id == f] for f in range(folds)]
        self.block_cache: dict[tuple[Candidate, ...], np.ndarray] = {}
        self.proj_cache: dict[tuple[int, Candidate, bool, int], tuple[np.ndarray, ...]] = {}

    def column(self, j: int, cand: Candidate, stri: bool = False, use: bool = False) -> np.ndarray:
        """Joint ``j``'s transition (``stri``: Stribeck) column of ``cand``, the columns
        as the filtered current sees them (fit and held-out score alike)."""
        src = self.sigs  # the same signals for the fit and the held-out score
        key = (j, Candidate(cand.kind, cand.width, cand.vs if stri else None), use)
        if key not in self.cache:
            if stri:
                one = TransitionChoice([Candidate("sign")] * self.n)
                one.joints = [*one.joints[:j], cand, *one.joints[j + 1 :]]
                self.cache[key] = np.concatenate([one.stribeck(s)[:, j] for s in src])
            else:
                shape = Candidate(cand.kind, cand.width)
                self.cache[key] = np.concatenate([shape.regressor_column(s, j) for s in src])
        return self.cache[key]

    def _weights(self, W0: np.ndarray, T: np.ndarray, mid: Candidate) -> np.ndarray:
        """1 / sigma per run and joint of the residual of the first fit with ``mid``."""
        n, N = self.n, self.qd_all.shape[0]
        C0 = np.zeros((n * N, n))
        for j in range(n):
            C0[j * N : (j + 1) * N, j] = self.column(j, mid)
        Wf = np.column_stack([W0, C0])
        sc = np.maximum(np.linalg.norm(Wf, axis=0), 1e-300)
        x = np.linalg.solve((Wf / sc).T @ (Wf / sc), (Wf / sc).T @ T) / sc
        r = (T - Wf @ x).reshape(n, N)
        w = np.empty((n, N))
        start = 0
        for s in self.sigs:
            sl = slice(start, start + s.t.size)
            sd = np.sqrt(np.mean(r[:, sl] ** 2, axis=1))
            w[:, sl] = 1.0 / np.maximum(sd, 1e-12 * max(sd.max(), 1e-300))[:, None]
            start += s.t.size
        return w

    def entry(
        self, j: int, cand: Candidate, stri: bool, f: int
    ) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
        """Joint ``j``'s column of ``cand`` prepared for fold ``f``'s score."""
        key = (j, cand, stri, f)
        if key not in self.proj_cache:
            fo = self.folds[f]
            v = self.column(j, cand, stri)
            wv, u_te = fo.prepared(j, v, self.column(j, cand, stri, use=True))
            self.proj_cache[key] = (wv, fo.project(j, v, self.w[j]), u_te)
        wv, proj, u_te = self.proj_cache[key]
        return (j, wv, proj, u_te)

    def block_scores(self, choice: list[Candidate]) -> np.ndarray:
        """The held-out weighted squared error of ``choice`` per time block (B,): each
        block is held out in exactly one fold, so the blocks add up to :meth:`score`."""
        key = tuple(choice)
        if key not in self.block_cache:
            out = np.zeros(self.n_blocks)
            for f, fo in enumerate(self.folds):
                cols = [self.entry(j, c, False, f) for j, c in enumerate(choice)]
                cols += [self.entry(j, c, True, f) for j, c in enumerate(choice) if c.vs]
                out += np.bincount(
                    self.test_blocks[f], weights=fo.errors(cols), minlength=self.n_blocks
                )
            self.block_cache[key] = out
        return self.block_cache[key]

    def score(self, choice: list[Candidate]) -> float:
        """The held-out weighted squared error of ``choice`` summed over the folds."""
        return float(np.sum(self.block_scores(choice)))
