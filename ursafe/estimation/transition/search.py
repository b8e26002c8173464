"""The coordinate search over the joints' transitions and the one-standard-error rule
that decides whether the data resolve each (module :mod:`ursafe.estimation.transition`)."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ursafe.errors import InputError
from ursafe.processing.filtering import Signals

if TYPE_CHECKING:
    from ursafe.model.base import BaseModel
from ursafe.estimation.transition.choice import (
    DELTA_GRID,
    EPS_GRID,
    MIN_GAIN,
    RESOLVED_SPAN,
    SE_RULE,
    VS_FRACTIONS,
    VS_REFINE,
    Candidate,
    TransitionChoice,
)
from ursafe.estimation.transition.crossval import (
    _CrossValidation,
    paired_se,
)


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
