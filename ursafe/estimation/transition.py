"""The Coulomb friction transition, identified per joint from the data (paper Eq. 3, §2.1).

The linear friction of Eq. (3), ``fv qd + fc sign(qd) + f0``, needs a model of the
Coulomb term near zero velocity. Instead of a configured constant, each joint's
transition is *selected from the identification data*, together with the other
parameters, by cross-validated prediction error:

* ``sign``  : ``c = sign(qd)`` (the paper's Eq. 3);
* ``tanh``  : ``c = tanh(qd / eps)``, ``eps`` on a log grid [rad/s];
* ``hold``  : the rate-independent presliding state of :mod:`ursafe.model.friction`
  (``c <- s + (c - s) exp(-|dx| / delta)``), ``delta`` on a log grid [rad];

optionally with a Stribeck term ``fs exp(-(qd / vs)^2) c`` (``vs`` on a grid, the best
refined, ``fs`` linear). For a given choice of every joint's transition the model is linear in all
parameters: the Coulomb column of joint ``i`` in W_b (Eq. 5) is ``c_i`` on joint i's
rows, and a Stribeck column is added. The search is coordinate descent over the
joints (two sweeps), each candidate scored by ``K``-fold cross-validation over time
blocks of the weighted least-squares fit (Frisch-Waugh-Lovell: the rigid-body part is
projected out once per fold, so a candidate costs one thin projection). The weights
are per run and joint, ``1 / sigma`` of a first fit's residual (each run with its own
noise level).

After the search every joint's choice is checked against the score's own uncertainty
(the one-standard-error rule, :func:`resolution`): the candidates whose held-out error
exceeds the best one's by at most one standard error of the paired per-block difference
are indistinguishable from it. When their widths span a wide range the data do not
resolve the joint's transition, and the arg-min (noise) is replaced by the median width
of the joints that are resolved (:func:`fallback_width`). A Stribeck term must gain more
than its standard error too. The decision is recorded per joint
(:attr:`TransitionChoice.resolved`, ``reason``, ``indistinguishable``, ``argmin``).

The result (:class:`TransitionChoice`) builds the observation matrix of any run
(:meth:`TransitionChoice.observation_matrix`) and the friction block the observers use
(:func:`friction_block`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.linalg

from ursafe.errors import InputError
from ursafe.model.symbolic import PARAMS_PER_LINK
from ursafe.processing.filtering import Signals

if TYPE_CHECKING:
    from ursafe.model.base import BaseModel
    from ursafe.model.friction import FrictionModel

KINDS = ("sign", "tanh", "hold")
#: tanh widths tried [rad/s] and hold widths [rad] (log grids wide enough for any arm)
EPS_GRID = tuple(float(x) for x in np.geomspace(5e-4, 0.2, 14))
DELTA_GRID = tuple(float(x) for x in np.geomspace(1e-5, 2e-2, 10))
#: Stribeck velocities tried, as fractions of the joint's 95th-percentile speed
VS_FRACTIONS = (0.02, 0.05, 0.1, 0.2, 0.35)
#: the best of them refined by factors 2^(k/4) for these k (quarter octaves)
VS_REFINE = (-3, -2, -1, 1, 2, 3)
#: a Stribeck term is kept only if it lowers the cross-validated error by this fraction
#: (an extra column always helps a little in-sample; 1 % is well above that)
MIN_GAIN = 1e-2
#: the one-standard-error rule: a candidate whose cross-validated score exceeds the best
#: one's by at most this many standard errors of the paired difference (over the time
#: blocks) is indistinguishable from it; a Stribeck term must gain more than this too
SE_RULE = 1.0
#: a joint's transition is resolved when the widths indistinguishable from the best span
#: at most this factor (three steps of the width grid)
RESOLVED_SPAN = 4.0


@dataclass(frozen=True)
class Candidate:
    """One joint's Coulomb transition: ``kind`` with ``width`` and an optional Stribeck ``vs``."""

    kind: str
    width: float = 0.0
    vs: float | None = None

    def direction(self, t: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Coulomb direction ``c`` in [-1, 1] along one run's velocity series."""
        from ursafe.model.friction import displacement, hold_state

        if self.kind == "sign":
            return np.sign(qd)
        if self.kind == "tanh":
            return np.tanh(qd / self.width)
        x = displacement(t, qd)
        return hold_state(x, self.width, float(np.sign(qd[0])))

    def regressor_column(self, sig: Signals, j: int) -> np.ndarray:
        """The Coulomb column of joint j as the processed current sees it.

        ``lowpass(c(v))`` with the current's own filter, ``v`` the velocity at the
        current's bandwidth (:meth:`Signals.coulomb_velocity`): the current is the
        low-passed motor torque, so a sharp transition in it is smeared by that filter,
        and ``c`` of the more strongly filtered velocity would look wider than the truth.
        Without a filter record: ``c(qd)``.
        """
        c = self.direction(sig.t, sig.coulomb_velocity()[:, j])
        return sig.filtered_like_current(c)

    def label(self) -> str:
        unit = {"tanh": " rad/s", "hold": " rad"}.get(self.kind, "")
        s = self.kind if self.kind == "sign" else f"{self.kind} {self.width:.3g}{unit}"
        return s + (f" + Stribeck vs {self.vs:.3g} rad/s" if self.vs else "")

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "width": self.width, "vs": self.vs}


@dataclass
class TransitionChoice:
    """Per-joint transitions, their cross-validated errors and the Stribeck amplitudes."""

    joints: list[Candidate]
    source: str = "data"
    cv_score: float = float("nan")
    baseline: dict[str, float] = field(default_factory=dict)
    fs: np.ndarray = field(default_factory=lambda: np.zeros(0))
    #: per joint the best-scoring tanh width (the memoryless stand-in of a hold joint)
    memoryless_eps: list[float] = field(default_factory=list)
    #: per joint the cross-validated score of every shape tried in the last sweep
    curves: list[dict[str, float]] = field(default_factory=list)
    #: per joint: do the data resolve the transition (the widths within one standard
    #: error of the best span at most :data:`RESOLVED_SPAN`)? Empty for a configured choice
    resolved: list[bool] = field(default_factory=list)
    #: per joint the decision in words (resolved, or which fallback replaced the arg-min)
    reason: list[str] = field(default_factory=list)
    #: per joint the (narrowest, widest) width within one standard error of the best, of
    #: the chosen kind's grid (tanh: rad/s, hold: rad; 0: sign is among them)
    indistinguishable: list[tuple[float, float]] = field(default_factory=list)
    #: per joint the label of the cross-validation's arg-min (before any fallback)
    argmin: list[str] = field(default_factory=list)

    def coulomb(self, sig: Signals) -> np.ndarray:
        """(N, n) Coulomb columns of one run (filtered like its current, see
        :meth:`Candidate.regressor_column`)."""
        return np.column_stack([c.regressor_column(sig, j) for j, c in enumerate(self.joints)])

    def stribeck(self, sig: Signals) -> np.ndarray:
        """(N, n) Stribeck columns ``exp(-(qd/vs)^2) c`` (0 for joints without)."""
        out = np.zeros((sig.q.shape[0], len(self.joints)))
        for j, cand in enumerate(self.joints):
            if cand.vs:
                shape = Candidate(cand.kind, cand.width)
                qd = sig.coulomb_velocity()[:, j]
                col = np.exp(-((qd / cand.vs) ** 2)) * shape.direction(sig.t, qd)
                out[:, j] = sig.filtered_like_current(col)
        return out

    @property
    def has_stribeck(self) -> bool:
        return any(c.vs for c in self.joints)

    def observation_matrix(self, base: BaseModel, sig: Signals) -> np.ndarray:
        """Base observation matrix W_b (Eq. 5) of ``sig`` with these Coulomb columns."""
        W = base.observation_matrix(sig.q, sig.qd, sig.qdd, None)
        return replace_coulomb(W, base, self.coulomb(sig))

    def to_dict(self) -> dict[str, Any]:
        return {
            "source": self.source,
            "joints": [
                {"joint": j + 1, **c.to_dict(), "label": c.label(), **self._decision(j)}
                for j, c in enumerate(self.joints)
            ],
            "cv_score": self.cv_score,
            "baseline": dict(self.baseline),
            "fs": self.fs.tolist(),
            "memoryless_eps": list(self.memoryless_eps),
            "rule": "one standard error" if self.resolved else None,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TransitionChoice:
        """The choice :meth:`to_dict` wrote (a model file's ``extra.friction_transition``).

        Files written before the uncertainty record (no ``resolved`` per joint) read as
        before: the decision lists stay empty.
        """
        js = d.get("joints") or []
        vs = [j.get("vs") for j in js]
        choice = cls(
            [
                Candidate(str(j["kind"]), float(j.get("width") or 0.0), v and float(v))
                for j, v in zip(js, vs, strict=True)
            ],
            source=str(d.get("source", "data")),
            cv_score=float(d.get("cv_score", float("nan"))),
            baseline={str(k): float(v) for k, v in (d.get("baseline") or {}).items()},
            fs=np.asarray(d.get("fs") or [], dtype=float),
            memoryless_eps=[float(x) for x in d.get("memoryless_eps") or []],
        )
        if js and all("resolved" in j for j in js):
            choice.resolved = [bool(j["resolved"]) for j in js]
            choice.reason = [str(j.get("reason", "")) for j in js]
            choice.indistinguishable = [
                (float(j["indistinguishable"][0]), float(j["indistinguishable"][1])) for j in js
            ]
            choice.argmin = [str(j.get("argmin", "")) for j in js]
        return choice

    def _decision(self, j: int) -> dict[str, Any]:
        """Joint ``j``'s uncertainty record for :meth:`to_dict` (empty for a configured
        choice: older files and readers see the keys they knew)."""
        if j >= len(self.resolved):
            return {}
        return {
            "resolved": bool(self.resolved[j]),
            "reason": self.reason[j],
            "indistinguishable": [float(x) for x in self.indistinguishable[j]],
            "argmin": self.argmin[j],
        }


def coulomb_columns(base: BaseModel) -> list[int]:
    """Index in W_b of each joint's Coulomb (fc) column."""
    idx = np.asarray(base.idx_base)
    out = []
    for j in range(base.robot.n):
        hit = np.flatnonzero(idx == PARAMS_PER_LINK * j + 12)
        if hit.size != 1:
            raise InputError(f"joint {j + 1}: no Coulomb column among the base parameters")
        out.append(int(hit[0]))
    return out


def replace_coulomb(W: np.ndarray, base: BaseModel, c: np.ndarray) -> np.ndarray:
    """W_b with joint i's Coulomb column set to ``c[:, i]`` on joint i's rows (in place)."""
    N, n = c.shape
    for j, col in enumerate(coulomb_columns(base)):
        W[:, col] = 0.0
        W[j * N : (j + 1) * N, col] = c[:, j]
    return W


def stack_rows(blocks: Sequence[np.ndarray], n: int) -> np.ndarray:
    """Stack several runs' joint-major arrays (n N_r, ...) into one joint-major array."""
    parts = [b.reshape(n, -1, *b.shape[1:]) for b in blocks]
    out = np.concatenate(parts, axis=1)
    return out.reshape(-1, *blocks[0].shape[1:])


def fixed_choice(n: int, friction_eps: float | None) -> TransitionChoice:
    """Every joint ``tanh(qd/friction_eps)`` (``sign`` when None or 0): a configured override."""
    cand = Candidate("tanh", float(friction_eps)) if friction_eps else Candidate("sign")
    return TransitionChoice(
        [cand] * n, source="config", memoryless_eps=[float(friction_eps or 0)] * n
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


@dataclass
class _Search:
    """The state of the coordinate search: the best choice so far and its score, each
    joint's best tanh width (score, width) and each joint's score per candidate."""

    choice: list[Candidate]
    best: float
    tanh_best: list[tuple[float, float]]
    curves: list[dict[str, float]]
    #: per joint the last Stribeck decision in words ("" before any)
    stribeck_note: list[str] = field(default_factory=list)

    def trial(self, j: int, c: Candidate) -> list[Candidate]:
        """The current choice with joint ``j``'s transition replaced by ``c``."""
        return [*self.choice[:j], c, *self.choice[j + 1 :]]


def _try_shapes(
    cv: _CrossValidation, s: _Search, j: int, shapes: list[Candidate], vs_now: float | None
) -> None:
    """Joint ``j``: every shape of the grid (with its current Stribeck velocity)."""
    s.tanh_best[j] = (math.inf, 0.01)
    for cand in shapes:
        c = Candidate(cand.kind, cand.width, vs_now)
        trial = s.trial(j, c)
        sc = cv.score(trial)
        s.curves[j][c.label()] = sc
        if cand.kind == "tanh" and sc < s.tanh_best[j][0]:
            s.tanh_best[j] = (sc, cand.width)
        if sc < s.best:
            s.best, s.choice = sc, trial


def _refine_width(cv: _CrossValidation, s: _Search, j: int, vs_now: float | None) -> None:
    """Joint ``j``: the best width refined between its grid neighbours (log steps of
    1/8 grid step)."""
    kind, width = s.choice[j].kind, s.choice[j].width
    if kind == "sign":
        return
    grid = EPS_GRID if kind == "tanh" else DELTA_GRID
    step = math.log(grid[1] / grid[0])
    for k in (-7, -6, -5, -4, -3, -2, -1, 1, 2, 3, 4, 5, 6, 7):
        c = Candidate(kind, width * math.exp(k * step / 8), vs_now)
        trial = s.trial(j, c)
        sc = cv.score(trial)
        if kind == "tanh" and sc < s.tanh_best[j][0]:
            s.tanh_best[j] = (sc, c.width)
        if sc < s.best:
            s.best, s.choice = sc, trial


def _try_stribeck(cv: _CrossValidation, s: _Search, j: int, vmax: float) -> None:
    """Joint ``j``: no Stribeck term or one at each of :data:`VS_FRACTIONS` of
    ``vmax``, the best velocity refined in quarter octaves (:data:`VS_REFINE`). A
    Stribeck term must earn its column: the best one is kept only if it
    lowers the held-out error by more than :data:`MIN_GAIN` *and* by more than
    :data:`SE_RULE` standard errors of the paired difference (:func:`paired_se`): a
    gain the data cannot tell from noise is no gain."""
    shape = Candidate(s.choice[j].kind, s.choice[j].width)
    plain = s.trial(j, shape)
    b0 = cv.block_scores(plain)
    options = []
    for vs in (f * vmax for f in VS_FRACTIONS):
        trial = s.trial(j, Candidate(shape.kind, shape.width, vs))
        options.append((cv.score(trial), trial))
    sc, trial = min(options, key=lambda o: o[0])
    vs0 = trial[j].vs or vmax
    for k in VS_REFINE:  # the best velocity refined in quarter octaves
        t = s.trial(j, Candidate(shape.kind, shape.width, vs0 * 2.0 ** (k / 4)))
        if (sc_t := cv.score(t)) < sc:
            sc, trial = sc_t, t
    s0 = float(b0.sum())
    gain, se = s0 - sc, paired_se(b0, cv.block_scores(trial))
    if gain > MIN_GAIN * s0 and gain > SE_RULE * se:
        s.best, s.choice = sc, trial
        note = "kept"
    else:
        s.best, s.choice = s0, plain
        note = "not kept"
    rel = 100.0 / max(s0, 1e-300)
    s.stribeck_note[j] = (
        f"Stribeck term {note}: gain {gain * rel:.2g} % of the held-out error, its standard"
        f" error {se * rel:.2g} %"
    )


@dataclass(frozen=True)
class Resolution:
    """One joint's uncertainty after the search.

    Attributes
    ----------
    resolved : bool
        The widths within one standard error of the best span at most
        :data:`RESOLVED_SPAN` (and do not reach the grid's widest width).
    span : tuple of float
        (narrowest, widest) width within one standard error, of the best candidate's
        kind (tanh: rad/s, hold: rad; 0 when ``sign`` is among them).
    tanh_span : tuple of float
        The same over the tanh candidates (and ``sign``, as 0) [rad/s]; NaN when none.
    best : Candidate
        The best-scoring candidate (the arg-min).
    """

    resolved: bool
    span: tuple[float, float]
    tanh_span: tuple[float, float]
    best: Candidate


def resolution(cands: Sequence[Candidate], blocks: Sequence[np.ndarray]) -> Resolution:
    """Do one joint's per-block held-out scores resolve its transition?

    The one-standard-error rule (Breiman et al. 1984; Hastie, Tibshirani & Friedman,
    *The Elements of Statistical Learning*, §7.10): a candidate is indistinguishable from
    the best when its score exceeds the best one's by at most :data:`SE_RULE` standard
    errors of the paired difference (:func:`paired_se`, over the time blocks).

    Parameters
    ----------
    cands : sequence of Candidate
        The candidates of the joint (the others' transitions fixed).
    blocks : sequence of numpy.ndarray
        Each candidate's held-out score per time block, the blocks in the same order.

    Returns
    -------
    Resolution
        Resolved when the widths of the best's kind within one standard error span at
        most :data:`RESOLVED_SPAN`; ``sign`` counts as the grid's narrowest width there
        (it is the limit of both kinds), and a range that reaches the grid's widest width
        is open, so not resolved.
    """
    tot = [float(np.sum(b)) for b in blocks]
    k_best = int(np.argmin(tot))
    near = [
        c
        for c, b, t in zip(cands, blocks, tot, strict=True)
        if t - tot[k_best] <= SE_RULE * paired_se(b, blocks[k_best])
    ]

    def span(kind: str) -> tuple[float, float]:
        w = [c.width for c in near if c.kind == kind] + [0.0 for c in near if c.kind == "sign"]
        return (min(w), max(w)) if w else (math.nan, math.nan)

    best = cands[k_best]
    kind = "hold" if best.kind == "hold" else "tanh"
    grid = DELTA_GRID if kind == "hold" else EPS_GRID
    lo, hi = span(kind)
    resolved = bool(hi < grid[-1] and hi <= RESOLVED_SPAN * max(lo, grid[0]))
    return Resolution(resolved, (lo, hi), span("tanh"), best)


def fallback_width(
    j: int, res: Sequence[Resolution], widths: Sequence[float]
) -> tuple[float | None, str]:
    """An unresolved joint's tanh width [rad/s] and the reason in words.

    Parameters
    ----------
    j : int
        The joint (0-based).
    res : sequence of Resolution
        Every joint's resolution.
    widths : sequence of float
        Every joint's tanh-equivalent width [rad/s] (its tanh width, a hold joint's
        best tanh width, the grid's narrowest for sign).

    Returns
    -------
    width : float or None
        The median width of the resolved joints (one arm's drives and gears: the same
        kind of Coulomb transition), clipped into joint ``j``'s own range within one
        standard error so that the data never reject it; without a resolved joint, the
        widest width within one standard error (the smoothest transition the data
        allow: the rule's simplest model). None when no tanh width is within one
        standard error (the data reject every memoryless shape: the arg-min stays).
    reason : str
        Which of the two, for the report.
    """
    lo, hi = res[j].tanh_span
    ok = [k for k, r in enumerate(res) if r.resolved and k != j]
    if math.isnan(hi):
        return None, "no tanh width within one standard error"
    if not ok:
        return hi, "the widest tanh width within one standard error (no joint resolved)"
    med = float(np.median([widths[k] for k in ok]))
    w = min(max(med, lo), hi)
    joints = ", ".join(str(k + 1) for k in ok)
    why = f"the median tanh width of the resolved joints {joints} ({med:.3g} rad/s)"
    return w, why + (", clipped to the range within one standard error" if w != med else "")


def _resolution(cv: _CrossValidation, s: _Search, j: int, shapes: list[Candidate]) -> Resolution:
    """Joint ``j``'s :func:`resolution` over the grid's shapes, its chosen one and the
    widths between the chosen one's grid neighbours (the steps of :func:`_refine_width`),
    each with its Stribeck velocity, the other joints at their choice."""
    now = s.choice[j]
    trials = [Candidate(c.kind, c.width, now.vs) for c in shapes] + [now]
    if now.kind != "sign":
        grid = EPS_GRID if now.kind == "tanh" else DELTA_GRID
        step = math.log(grid[1] / grid[0])
        trials += [
            Candidate(now.kind, now.width * math.exp(k * step / 8), now.vs)
            for k in (-7, -6, -5, -4, -3, -2, -1, 1, 2, 3, 4, 5, 6, 7)
        ]
    return resolution(trials, [cv.block_scores(s.trial(j, c)) for c in trials])


def _apply_uncertainty(
    cv: _CrossValidation,
    s: _Search,
    shapes: list[Candidate],
    vmax: np.ndarray,
    stribeck: bool,
) -> tuple[list[Resolution], list[str], list[str]]:
    """After the search: every joint's resolution (:func:`_resolution`, the joint set to
    the arg-min it finds, the other joints at their final choice); each
    unresolved joint's arg-min replaced by ``tanh`` of :func:`fallback_width` (its
    Stribeck term decided again on the new shape). Returns the resolutions, the reasons
    and the arg-min labels."""
    n = len(s.choice)
    res = []
    for j in range(n):  # the others at their final choice: the arg-min may have moved
        r = _resolution(cv, s, j, shapes)
        s.choice = s.trial(j, r.best)
        if r.best.kind == "tanh":
            s.tanh_best[j] = (math.nan, r.best.width)
        res.append(r)
    argmin = [c.label() for c in s.choice]
    widths = [
        c.width if c.kind == "tanh" else (s.tanh_best[j][1] if c.kind == "hold" else EPS_GRID[0])
        for j, c in enumerate(s.choice)
    ]
    reasons = []
    for j, r in enumerate(res):
        unit = "rad" if r.best.kind == "hold" else "rad/s"
        rng = f"{r.span[0]:.3g} to {r.span[1]:.3g} {unit}"
        if r.resolved:
            reasons.append(f"resolved: the widths within one standard error span {rng}")
            continue
        w, why = fallback_width(j, res, widths)
        if w is None:
            reasons.append(
                f"not resolved (the widths within one standard error span {rng}),"
                f" {why}: the arg-min kept"
            )
            continue
        s.choice = s.trial(j, Candidate("tanh", w, s.choice[j].vs))
        s.tanh_best[j] = (math.nan, w)
        if stribeck and s.choice[j].vs and vmax[j] > 0:
            _try_stribeck(cv, s, j, float(vmax[j]))
        reasons.append(
            f"not resolved (the widths within one standard error span {rng}): {why}"
            f" instead of the arg-min {argmin[j]}"
        )
    s.best = cv.score(s.choice)
    for j in range(n):
        if s.stribeck_note[j]:
            reasons[j] += f"; {s.stribeck_note[j]}"
    return res, reasons, argmin


def select_transition(
    base: BaseModel,
    sigs: Sequence[Signals],
    torques: Sequence[np.ndarray],
    folds: int = 4,
    block: float = 1.0,
    stribeck: bool = True,
    sweeps: int = 2,
    progress: Callable[[str], None] | None = None,
    label: str = "Coulomb transitions",
) -> TransitionChoice:
    """Choose every joint's Coulomb transition by K-fold cross-validation (see module doc).

    Parameters
    ----------
    base : the base model (W_b of Eq. 5)
    sigs : processed signals of one or several identification runs
    torques : the matching measured torques (N_r, n) (K * current, or currents: the
        choice is per joint and does not depend on a joint's gain)
    folds, block : K of the K-fold cross-validation and its time blocks [s]
    stribeck : also try a Stribeck term per joint
    progress : gets a line ``"  LABEL: joint j of n, sweep s of S (elapsed .., ~.. left)"``
        after each joint of each sweep (the search takes seconds to a minute)
    label : what the lines call the search
    """
    from ursafe.progress import eta

    t_start = time.perf_counter()
    n = base.robot.n
    if folds < 2:
        raise InputError(f"transition search: need >= 2 folds, got {folds}")
    mid = Candidate("tanh", 0.01)
    cv = _CrossValidation(base, sigs, torques, folds, block, mid)
    vmax = np.percentile(np.abs(cv.qd_all), 95, axis=0)
    choice = [mid] * n
    s = _Search(choice, cv.score(choice), [(math.inf, 0.01)] * n, [{} for _ in range(n)], [""] * n)
    baseline = {"tanh 0.01": s.best}
    shapes = (
        [Candidate("sign")]
        + [Candidate("tanh", e) for e in EPS_GRID]
        + [Candidate("hold", d) for d in DELTA_GRID]
    )
    for sweep in range(sweeps):
        for j in range(n):
            vs_now = s.choice[j].vs
            _try_shapes(cv, s, j, shapes, vs_now)
            _refine_width(cv, s, j, vs_now)
            if stribeck and vmax[j] > 0:
                _try_stribeck(cv, s, j, float(vmax[j]))
            if progress is not None:
                done = sweep * n + j + 1
                progress(
                    f"  {label}: joint {j + 1} of {n}, sweep {sweep + 1} of {sweeps} "
                    f"({eta(done, sweeps * n, time.perf_counter() - t_start)})"
                )
    res, reasons, argmin = _apply_uncertainty(cv, s, shapes, vmax, stribeck)
    for e in (0.0, 0.02):
        baseline[f"tanh {e}" if e else "sign"] = cv.score(
            [Candidate("tanh", e) if e else Candidate("sign")] * n
        )
    return TransitionChoice(
        s.choice, "data", s.best, baseline, memoryless_eps=[e for _, e in s.tanh_best],
        curves=s.curves, resolved=[r.resolved for r in res], reason=reasons,
        indistinguishable=[r.span for r in res], argmin=argmin,
    )  # fmt: skip


def stribeck_columns(choice: TransitionChoice, sigs: Sequence[Signals], n: int) -> np.ndarray:
    """Joint-major stacked Stribeck columns (n N, n_s) of the joints that have one."""
    js = [j for j, c in enumerate(choice.joints) if c.vs]
    if not js:
        return np.zeros((0, 0))
    blocks = []
    for s in sigs:
        S = choice.stribeck(s)
        N = S.shape[0]
        B = np.zeros((n * N, len(js)))
        for k, j in enumerate(js):
            B[j * N : (j + 1) * N, k] = S[:, j]
        blocks.append(B)
    return stack_rows(blocks, n)


def friction_block(choice: TransitionChoice, pi: np.ndarray, n: int) -> FrictionModel:
    """The :class:`~ursafe.model.friction.FrictionModel` of the identified transitions.

    ``fv, fc, f0`` from the standard parameters ``pi``, ``fs, vs`` from the search; a
    ``hold`` joint also stores the best-scoring ``tanh`` width as its memoryless ``eps``
    (for streaming callers without the motion history).
    """
    from ursafe.model.friction import FrictionModel, JointFriction

    r = np.asarray(pi, dtype=float).reshape(n, PARAMS_PER_LINK)
    joints = []
    fs_it = iter(choice.fs.tolist())
    for j, c in enumerate(choice.joints):
        fs = next(fs_it) if c.vs else 0.0
        jf = JointFriction(
            fv=float(r[j, 11]),
            fc=float(r[j, 12]),
            f0=float(r[j, 13]),
            fs=float(fs),
            vs=float(c.vs or 1.0),
            eps=float(c.width) if c.kind == "tanh" else float(choice.memoryless_eps[j]),
            delta=float(c.width) if c.kind == "hold" else 1e-4,
            transition="hold" if c.kind == "hold" else "smooth",
            fitted=True,
            diagnostics={"transition": c.label(), "source": choice.source},
        )
        joints.append(jf)
    trans = "hold" if all(c.kind == "hold" for c in choice.joints) else "smooth"
    return FrictionModel(joints, "stribeck", trans, {"identified": "transition search"})
