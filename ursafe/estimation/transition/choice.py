"""Coulomb transition shapes and the identified choice per joint (the columns of W_b they
replace, and the friction block the observers use)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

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
