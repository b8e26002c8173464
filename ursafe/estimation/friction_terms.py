"""Friction terms beyond Eq. 3, kept per joint only where they predict held-out runs.

The linear friction of the paper (Eq. 3) with the Coulomb transition chosen from the
data (:mod:`ursafe.estimation.transition`, which also offers the presliding ``hold``
state: the stiction held at rest, fitted with the other parameters) leaves on the
real UR10e logs an error that varies slowly and follows the posture. Candidate terms,
each a set of extra columns of the observation matrix on joint ``j``'s rows (linear in
their parameters, identified with the rest):

* ``load``: load-dependent Coulomb friction (Hamon, Gautier & Garrec 2010: the gear's
  Coulomb friction grows with the torque it transmits),

  .. math:: \\tau_{f,j} \\mathrel{+}= f_{l,j}\\,|g_j(q)|\\,c_j(\\dot q_j),

  ``g_j`` the gravity torque of a first fit (the load the gear carries at low speed,
  computable from ``q`` alone, so every observer can evaluate it), ``c_j`` the joint's
  Coulomb direction (its identified transition);
* ``quadratic``: a quadratic viscous term :math:`f_{q,j}\\,\\dot q_j |\\dot q_j|`;
* ``posture``: a posture-dependent term in the joint's own angle,
  :math:`\\sum_{k=1}^{2} a_{k,j} \\sin(k q_j) + b_{k,j} \\cos(k q_j)` (a gravity-like
  error the rigid-body model cannot express);
* ``no-stribeck``: the transition search's Stribeck term removed (it is chosen on time
  blocks of the training runs; here it must also predict a run it was not fitted on).

A slowly varying offset (a constant per run) is no candidate: it cannot be predicted on
a run the fit has not seen (docs/identification.md).

Selection (:func:`select_terms`): leave-one-run-out over the given runs (a single run
is cut into :data:`SINGLE_RUN_PIECES` contiguous pieces held out in turn). Greedy per
joint: in each round every term not yet chosen is added on every joint, all folds are
fitted, and each joint keeps the term that lowers its pooled held-out torque error the
most, by more than :data:`MIN_GAIN`; rounds stop when no joint gains. The choice
(:class:`TermChoice`) records per joint the held-out RMS of every alternative tried.
:func:`estimate_with_terms` fits the model with the chosen terms.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ursafe.errors import InputError
from ursafe.estimation.transition import Candidate, TransitionChoice, stack_rows
from ursafe.model.symbolic import PARAMS_PER_LINK
from ursafe.processing.filtering import Signals
from ursafe.settings.choices import FRICTION_TERMS

if TYPE_CHECKING:
    from ursafe.estimation.model_file import IdentifiedModel
    from ursafe.model.base import BaseModel
    from ursafe.model.robot import Robot
    from ursafe.settings.pipeline import EstimationSection

#: the candidate terms (module docstring)
TERMS = ("load", "quadratic", "posture", "no-stribeck")
#: ``[estimation] friction_terms``: chosen by held-out runs, none (Eq. 3 with the
#: identified transition), or the nonlinear friction of the single-joint runs
MODES = FRICTION_TERMS
#: a term is kept on a joint only if it lowers that joint's pooled held-out squared
#: error by at least this fraction
MIN_GAIN = 0.02
#: greedy rounds at most (one term per joint and round)
MAX_ROUNDS = 4
#: a single identification run is cut into this many pieces for the held-out score
SINGLE_RUN_PIECES = 4
#: posture harmonics (sin k q, cos k q for k = 1..POSTURE_ORDER)
POSTURE_ORDER = 2
#: label of the alternative without extra terms
BASELINE = "transition only"


def friction_terms_mode(ec: EstimationSection) -> str:
    """``[estimation] friction_terms`` (default ``"auto"``; its choices are checked with the
    config, :data:`~ursafe.settings.choices.FRICTION_TERMS`)."""
    return ec.friction_terms


@dataclass
class TermChoice:
    """Per joint the chosen terms and the held-out RMS [N m] of every alternative tried.

    ``scores[j]`` maps an alternative's label (:data:`BASELINE`, ``"+load"``, ...,
    ``"chosen"``) to joint j's pooled held-out torque RMS; ``source`` says what was held
    out.
    """

    joints: list[tuple[str, ...]]
    scores: list[dict[str, float]] = field(default_factory=list)
    source: str = ""
    runs: list[str] = field(default_factory=list)

    @property
    def any(self) -> bool:
        return any(self.joints)

    def label(self, j: int) -> str:
        return " + ".join(self.joints[j]) if self.joints[j] else BASELINE

    def to_dict(self) -> dict[str, Any]:
        return {
            "source": self.source,
            "runs": list(self.runs),
            "joints": [
                {"joint": j + 1, "terms": list(t), "label": self.label(j), "scores": self.scores[j]}
                for j, t in enumerate(self.joints)
            ],
        }


def without_stribeck(choice: TransitionChoice, joints: Sequence[int]) -> TransitionChoice:
    """A copy of ``choice`` with the Stribeck term of ``joints`` (0-based) removed."""
    out = copy.deepcopy(choice)
    out.joints = [
        Candidate(c.kind, c.width, None) if j in joints else c for j, c in enumerate(out.joints)
    ]
    return out


def _friction_base_columns(base: BaseModel) -> list[int]:
    idx = np.asarray(base.idx_base)
    return [i for i, k in enumerate(idx) if k % PARAMS_PER_LINK in (11, 12, 13)]


def term_columns(
    term: str, sig: Signals, j: int, cand: Candidate, g_j: np.ndarray | None
) -> np.ndarray:
    """Joint ``j``'s columns (N, m) of ``term`` on one run, as the filtered current sees
    them (the raw columns through the current's low-pass, like the Coulomb column)."""
    v = sig.coulomb_velocity()[:, j]
    if term == "load":
        if g_j is None:
            raise InputError("the load term needs the gravity torque of a first fit")
        c = Candidate(cand.kind, cand.width).direction(sig.t, v)
        raw = (np.abs(g_j) * c)[:, None]
    elif term == "quadratic":
        raw = (v * np.abs(v))[:, None]
    elif term == "posture":
        q = np.asarray(sig.q)[:, j]
        raw = np.column_stack(
            [f((k + 1) * q) for k in range(POSTURE_ORDER) for f in (np.sin, np.cos)]
        )
    else:
        raise InputError(f"unknown friction term {term!r} (known: {TERMS[:3]})")
    return np.asarray(sig.filtered_like_current(raw))


class _Runs:
    """The stacked pieces of the selection and their cached matrices: per run the base
    observation matrix with the transition's Coulomb columns, the Stribeck columns, the
    gravity basis and the measured torque."""

    def __init__(
        self,
        base: BaseModel,
        sigs: Sequence[Signals],
        torques: Sequence[np.ndarray],
        choice: TransitionChoice,
    ) -> None:
        self.base = base
        self.n = base.robot.n
        self.sigs = list(sigs)
        self.choice = choice
        fr = _friction_base_columns(base)
        self.W, self.S, self.Wg, self.T = [], [], [], []
        for s, tq in zip(self.sigs, torques, strict=True):
            self.W.append(choice.observation_matrix(base, s))
            self.S.append(choice.stribeck(s))
            Wg = base.observation_matrix(s.q, np.zeros_like(s.qd), np.zeros_like(s.qdd), None)
            Wg[:, fr] = 0.0
            self.Wg.append(Wg)
            self.T.append(np.asarray(tq, dtype=float))
        self._cols: dict[tuple[int, int, str, int], np.ndarray] = {}

    def columns(self, r: int, j: int, term: str, g: np.ndarray | None, key: int) -> np.ndarray:
        """Run r's columns of ``term`` on joint j (cached per gravity ``key``)."""
        k = (r, j, term, key if term == "load" else -1)
        if k not in self._cols:
            gj = None if g is None else g[:, j]
            self._cols[k] = term_columns(term, self.sigs[r], j, self.choice.joints[j], gj)
        return self._cols[k]


@dataclass
class _Fit:
    """A weighted least-squares fit: the parameters and the column layout."""

    x: np.ndarray
    pb: np.ndarray
    layout: list[tuple[int, str]]  # (joint, term or "stribeck") of each extra column
    gkey: int


def _design(
    R: _Runs,
    runs: Sequence[int],
    terms: Sequence[tuple[str, ...]],
    stri: Sequence[bool],
    gravity: dict[int, np.ndarray] | None,
    gkey: int,
) -> tuple[np.ndarray, list[tuple[int, str]]]:
    """The stacked extra columns (Stribeck and terms) of ``runs``, joint-major."""
    n = R.n
    layout: list[tuple[int, str]] = []
    for j in range(n):
        if stri[j]:
            layout.append((j, "stribeck"))
        for t in terms[j]:
            m = 2 * POSTURE_ORDER if t == "posture" else 1
            layout += [(j, t)] * m
    if not layout:
        return np.zeros((n * sum(R.sigs[r].t.size for r in runs), 0)), layout
    blocks = []
    for r in runs:
        N = R.sigs[r].t.size
        B = np.zeros((n * N, len(layout)))
        a = 0
        for j in range(n):
            if stri[j]:
                B[j * N : (j + 1) * N, a] = R.S[r][:, j]
                a += 1
            for t in terms[j]:
                g = None if gravity is None else gravity[r]
                C = R.columns(r, j, t, g, gkey)
                B[j * N : (j + 1) * N, a : a + C.shape[1]] = C
                a += C.shape[1]
        blocks.append(B)
    return stack_rows(blocks, n), layout


def _wls(A: np.ndarray, T: np.ndarray, sizes: list[int], n: int) -> np.ndarray:
    from ursafe.estimation.estimate import run_weights

    sc = np.maximum(np.linalg.norm(A, axis=0), 1e-300)
    x, *_ = np.linalg.lstsq(A / sc, T, rcond=None)
    w = run_weights(T - (A / sc) @ x, sizes, n)
    xw, *_ = np.linalg.lstsq((A / sc) * w[:, None], T * w, rcond=None)
    return np.asarray(xw / sc)


def _fit(
    R: _Runs,
    runs: Sequence[int],
    terms: Sequence[tuple[str, ...]],
    stri: Sequence[bool],
    first: dict[tuple[int, ...], np.ndarray],
) -> tuple[_Fit, dict[int, np.ndarray]]:
    """The fit on ``runs`` with ``terms`` (the gravity of the load term from the first
    fit without terms on the same runs, cached in ``first``); returns the fit and the
    gravity per run of the first fit (every run of ``R``)."""
    n = R.n
    key = tuple(runs)
    sizes = [R.sigs[r].t.size for r in runs]
    W = stack_rows([R.W[r] for r in runs], n)
    T = stack_rows([R.T[r].T.ravel() for r in runs], n)
    p = W.shape[1]
    if key not in first:
        B0, _ = _design(R, runs, [()] * n, [c.vs is not None for c in R.choice.joints], None, 0)
        first[key] = _wls(np.column_stack([W, B0]), T, sizes, n)[:p]
    pb0 = first[key]
    gkey = hash(key)
    gravity = {r: (R.Wg[r] @ pb0).reshape(n, -1).T for r in range(len(R.sigs))}
    B, layout = _design(R, runs, terms, stri, gravity, gkey)
    x = _wls(np.column_stack([W, B]), T, sizes, n)
    return _Fit(x, x[:p], layout, gkey), gravity


def _predict(
    R: _Runs,
    f: _Fit,
    r: int,
    terms: Sequence[tuple[str, ...]],
    stri: Sequence[bool],
    gravity: dict[int, np.ndarray],
) -> np.ndarray:
    """Run r's predicted torque (N, n) of fit ``f``."""
    B, _ = _design(R, [r], terms, stri, gravity, f.gkey)
    A = np.column_stack([R.W[r], B])
    return np.asarray((A @ f.x).reshape(R.n, -1).T)


def _pieces(sig: Signals, k: int) -> list[Signals]:
    """``sig`` cut into ``k`` contiguous pieces of equal length."""
    N = sig.t.size
    edges = np.linspace(0, N, k + 1).astype(int)
    out = []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        kw: dict[str, Any] = {}
        for f in dataclasses.fields(sig):
            v = getattr(sig, f.name)
            if isinstance(v, np.ndarray) and v.shape[:1] == (N,):
                kw[f.name] = v[a:b]
        out.append(dataclasses.replace(sig, **kw))
    return out


def _held_out_sse(
    R: _Runs,
    terms: Sequence[tuple[str, ...]],
    stri: Sequence[bool],
    first: dict[tuple[int, ...], np.ndarray],
) -> tuple[np.ndarray, int]:
    """Per joint the held-out squared torque error summed over the leave-one-run-out
    folds of ``R``, and the number of held-out samples."""
    m = len(R.sigs)
    sse = np.zeros(R.n)
    count = 0
    for k in range(m):
        train = [r for r in range(m) if r != k]
        f, grav = _fit(R, train, terms, stri, first)
        e = R.T[k] - _predict(R, f, k, terms, stri, grav)
        sse += np.sum(e * e, axis=0)
        count += e.shape[0]
    return sse, count


def select_terms(
    base: BaseModel,
    sigs: Sequence[Signals],
    torques: Sequence[np.ndarray],
    choice: TransitionChoice,
    names: Sequence[str] | None = None,
    terms: Sequence[str] = TERMS,
    progress: Callable[[str], None] | None = None,
) -> TermChoice:
    """Choose each joint's extra friction terms by their held-out error (module doc).

    Parameters
    ----------
    base : the base model (W_b of Eq. 5)
    sigs, torques : the identification runs (processed) and their measured torques
        (N_r, n); one run is cut into :data:`SINGLE_RUN_PIECES` pieces
    choice : the Coulomb transitions (chosen before, on the same runs)
    names : the runs' names (for the record)
    terms : the candidates tried (a subset of :data:`TERMS`)
    """
    bad = [t for t in terms if t not in TERMS]
    if bad:
        raise InputError(f"unknown friction terms {bad} (known: {TERMS})")
    names = list(names) if names is not None else [f"run {k + 1}" for k in range(len(sigs))]
    if not sigs:
        raise InputError("select_terms: no identification run given")
    if len(sigs) == 1:
        pieces = _pieces(sigs[0], SINGLE_RUN_PIECES)
        tq = np.asarray(torques[0])
        edges = np.linspace(0, tq.shape[0], SINGLE_RUN_PIECES + 1).astype(int)
        tqs = [tq[a:b] for a, b in zip(edges[:-1], edges[1:], strict=True)]
        source = f"{SINGLE_RUN_PIECES} contiguous pieces of one run, each held out in turn"
        R = _Runs(base, pieces, tqs, choice)
    else:
        source = f"leave-one-run-out over {len(sigs)} runs"
        R = _Runs(base, sigs, torques, choice)
    n = R.n
    first: dict[tuple[int, ...], np.ndarray] = {}
    cur_terms: list[tuple[str, ...]] = [()] * n
    cur_stri = [c.vs is not None for c in choice.joints]
    sse, count = _held_out_sse(R, cur_terms, cur_stri, first)
    rms = lambda s: np.sqrt(s / max(count, 1))  # noqa: E731
    scores: list[dict[str, float]] = [{BASELINE: float(v)} for v in rms(sse)]
    for rnd in range(MAX_ROUNDS):
        trials: dict[str, tuple[np.ndarray, list[tuple[str, ...]], list[bool]]] = {}
        for t in terms:
            tt, ts = list(cur_terms), list(cur_stri)
            touched = False
            for j in range(n):
                if t == "no-stribeck":
                    if ts[j]:
                        ts[j], touched = False, True
                elif t not in tt[j]:
                    tt[j], touched = (*tt[j], t), True
            if not touched:
                continue
            s_t, _ = _held_out_sse(R, tt, ts, first)
            trials[t] = (s_t, tt, ts)
            if rnd == 0:
                for j in range(n):
                    scores[j]["+" + t] = float(rms(s_t)[j])
        changed = False
        new_terms, new_stri = list(cur_terms), list(cur_stri)
        for j in range(n):
            best_t, best_s = None, sse[j] * (1 - MIN_GAIN)
            for t, (s_t, tt, ts) in trials.items():
                if (tt[j] != cur_terms[j] or ts[j] != cur_stri[j]) and s_t[j] < best_s:
                    best_t, best_s = t, s_t[j]
            if best_t is not None:
                _, tt, ts = trials[best_t]
                new_terms[j], new_stri[j] = tt[j], ts[j]
                changed = True
        if progress is not None:
            progress(f"  friction terms: round {rnd + 1}: {[' + '.join(x) for x in new_terms]}")
        if not changed:
            break
        cur_terms, cur_stri = new_terms, new_stri
        sse, _ = _held_out_sse(R, cur_terms, cur_stri, first)
    joints = []
    for j in range(n):
        js = tuple(cur_terms[j])
        if choice.joints[j].vs is not None and not cur_stri[j]:
            js = (*js, "no-stribeck")
        joints.append(js)
        scores[j]["chosen"] = float(rms(sse)[j])
    return TermChoice(joints, scores, source, names)


def _amplitudes(
    base: BaseModel,
    sigs: Sequence[Signals],
    torques: Sequence[np.ndarray],
    choice: TransitionChoice,
    terms: TermChoice,
) -> tuple[list[dict[str, list[float]]], list[np.ndarray]]:
    """The terms' parameters fitted with the rest (WLS on every run) and per run the
    torque (N, n) they explain."""
    R = _Runs(base, sigs, torques, choice)
    n = R.n
    tt = [tuple(t for t in js if t != "no-stribeck") for js in terms.joints]
    stri = [c.vs is not None for c in choice.joints]
    runs = list(range(len(sigs)))
    f, grav = _fit(R, runs, tt, stri, {})
    p = f.pb.size
    amp: list[dict[str, list[float]]] = [{} for _ in range(n)]
    for (j, t), v in zip(f.layout, f.x[p:], strict=True):
        if t != "stribeck":
            amp[j].setdefault(t, []).append(float(v))
    explained = []
    for r in runs:
        B, layout = _design(R, [r], tt, stri, grav, f.gkey)
        keep = np.array([t != "stribeck" for _, t in layout], dtype=bool)
        e = B[:, keep] @ f.x[p:][keep] if keep.any() else np.zeros(B.shape[0])
        explained.append(e.reshape(n, -1).T)
    return amp, explained


def estimate_with_terms(
    robot: Robot,
    sigs: Sequence[Signals],
    drive_gains: np.ndarray,
    method: str,
    choice: TransitionChoice,
    terms: TermChoice,
    **kwargs: Any,
) -> IdentifiedModel:
    """:func:`~ursafe.estimation.estimate.estimate` with the chosen friction terms.

    The terms' parameters are fitted with the rigid-body, transition and Stribeck
    parameters by weighted least squares on the stacked runs (the Stribeck term's own
    treatment, :func:`~ursafe.estimation.estimate.estimate`), their torque removed from
    the measured one, and the estimator (``method``) fits the rest. The model's
    ``friction_model`` carries them (``fl``, ``fq``, ``fp`` of
    :class:`~ursafe.model.friction.JointFriction`); ``extra["friction_terms"]`` the choice
    and its held-out scores. ``kwargs`` go to ``estimate``.
    """
    from ursafe.estimation.estimate import estimate, measured_torque
    from ursafe.model.friction import FrictionModel, JointFriction

    gains = np.asarray(drive_gains, dtype=float)
    drop = [j for j, js in enumerate(terms.joints) if "no-stribeck" in js]
    ch = without_stribeck(choice, drop)
    if not any(t != "no-stribeck" for js in terms.joints for t in js):
        model = estimate(robot, list(sigs), gains, method, transition=ch, **kwargs)
        amp: list[dict[str, list[float]]] = [{} for _ in range(robot.n)]
    else:
        base = robot.base(kwargs.get("base_seed", 0), kwargs.get("base_samples", 50))
        taus = [measured_torque(s, gains) for s in sigs]
        amp, explained = _amplitudes(base, sigs, taus, ch, terms)
        adj = [
            dataclasses.replace(s, current=np.asarray(s.current) - e / gains)
            for s, e in zip(sigs, explained, strict=True)
        ]
        model = estimate(robot, adj, gains, method, transition=ch, **kwargs)
    fm = model.friction_model
    if fm is None:  # a configured transition: the linear friction as a friction model
        r = np.asarray(model.pi, dtype=float).reshape(robot.n, PARAMS_PER_LINK)
        fm = FrictionModel(
            [
                JointFriction(
                    fv=float(r[j, 11]),
                    fc=float(r[j, 12]),
                    f0=float(r[j, 13]),
                    eps=float(model.friction_eps or 0.0),
                    transition="smooth",
                    fitted=False,
                )
                for j in range(robot.n)
            ],
            transition="smooth",
        )
    for j, jf in enumerate(fm.joints):
        a = amp[j]
        jf.fl = float(a["load"][0]) if "load" in a else 0.0
        jf.fq = float(a["quadratic"][0]) if "quadratic" in a else 0.0
        jf.fp = tuple(a["posture"]) if "posture" in a else ()
        jf.diagnostics["terms"] = terms.label(j)
    fm.provenance = {**fm.provenance, "terms": "chosen by held-out runs"}
    model = model.with_friction_model(fm)
    model.extra["friction_terms"] = {**terms.to_dict(), "amplitudes": amp}
    return model


def report_lines(model: IdentifiedModel) -> list[str]:
    """The identify report's section on the friction terms (empty without a choice):
    per joint the chosen terms and the held-out RMS of every alternative tried."""
    ft = (model.extra or {}).get("friction_terms")
    if not ft:
        return []
    alts: list[str] = []
    for d in ft["joints"]:
        alts += [k for k in d["scores"] if k not in alts]
    lines = [
        "",
        "## Friction terms chosen per joint by held-out error",
        "",
        f"Held out: {ft['source']}. Held-out torque RMS (N·m) of each alternative; "
        f"a term is kept when it lowers the joint's error by at least {100 * MIN_GAIN:g} %.",
        "",
        "| joint | chosen | " + " | ".join(alts) + " |",
        "| --- | --- | " + " | ".join("---" for _ in alts) + " |",
    ]
    for d in ft["joints"]:
        cells = [f"{d['scores'][a]:.4f}" if a in d["scores"] else "" for a in alts]
        lines.append(f"| {d['joint']} | {d['label']} | " + " | ".join(cells) + " |")
    return lines
