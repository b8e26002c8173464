"""What a detection result covered: the span and samples of a log actually evaluated.

A detector that reports "no collision" on a log it never looked at is the worst
failure of a safety monitor. Every detection result therefore says what it
evaluated, against the whole log (and, for an imported file, against the rows of
the source file), and a log that could not be evaluated well enough is an error
(:class:`~ursafe.errors.CoverageError`, exit code 3), never "no collision".

Definitions (documented in docs/formats.md, "Coverage"):

- the *whole log* is its span ``t[0] .. t[-1]``;
- the *evaluated window* starts after the warm-up, ``t >= t[0] + warmup``; the
  warm-up ``t[0] .. t[0] + warmup`` is *not evaluated* (the observers' transient);
- a *gap* is a time step longer than ``max_gap_samples`` nominal steps (the median
  step of the log); the time inside gaps was not observed;
- a shorter step of ``k`` nominal steps (rounded, ``k > 1``) has ``k - 1`` *missed
  samples*: the time stamps say they were sent and nothing evaluated them; such a step
  covers one nominal step, its other ``k - 1`` are not evaluated (:func:`step_cover`;
  the live monitor counts its stream the same way);
- *evaluated time* = evaluated window minus gaps and missed samples; a detector's
  *evaluated samples*
  are the window's samples where its estimate (and its bounds) are finite, its
  evaluated time the steps between two such samples;
- *coverage* (``fraction``, the one reported) = evaluated time / whole log span,
  times the share of the source file's rows the import kept (1 for a log that was
  not imported); per detector the same with its own evaluated time;
- *window coverage* (``window_fraction``, the one ``[detection] min_coverage``
  applies to) = evaluated time / evaluated window, times the same share: a log whose
  only unevaluated part is its warm-up has window coverage 1 whatever its length.

A log is refused (exit 3) when no detector of the thresholds file can run on it,
when no sample is evaluated (shorter than the warm-up, or a warm-up past its end),
or when its window coverage (or any detector's) is below ``min_coverage``. A
labelled collision (the ``collision`` dataset of simulated logs) that overlaps a
span that was not evaluated (warm-up, gap, a detector's non-finite estimate) is a
warning, and the log's result is "not evaluated" (exit 3): its ground truth says
there was something to see where nothing looked.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ursafe.errors import CoverageError

if TYPE_CHECKING:
    from ursafe.experiment.log import Log

#: Documented defaults (config ``[detection] min_coverage``, ``max_gap_samples``).
DEFAULT_MIN_COVERAGE = 0.9
DEFAULT_MAX_GAP_SAMPLES = 5


@dataclass
class Coverage:
    """The part of a log a detection result covers.

    Attributes
    ----------
    t_first, t_last : float
        The log's span [s].
    n_samples : int
        Samples in the log.
    warmup : float
        Warm-up [s]; samples before ``t_first + warmup`` are not evaluated.
    t_evaluated_from : float
        First evaluated instant [s] (``nan`` if none).
    n_evaluated : int
        Samples in the evaluated window.
    evaluated_time : float
        Evaluated window minus gaps [s].
    window : float
        Length of the evaluated window's span, ``t_last - (t_first + warmup)`` [s].
    fraction : float
        Coverage of the whole log, see the module docstring (0..1).
    window_fraction : float
        Coverage of the evaluated window (what ``min_coverage`` applies to, 0..1).
    source_rows, kept_rows : int or None
        Rows of the imported source file and rows kept (``None`` if not imported).
    gaps : list of dict
        ``{"t": start, "duration": s, "missing": samples}`` per gap.
    missed : int
        Samples missed in the evaluated window (the time stamps say they were sent):
        those of the short steps (2 to ``max_gap_samples`` nominal steps) and the
        gaps' ``missing``; none of them evaluated.
    per_detector : dict
        Label -> evaluated samples (finite estimates in the window).
    per_detector_fraction : dict
        Label -> that detector's coverage of the whole log (0..1).
    not_evaluated : list of dict
        ``{"t_from", "t_to", "reason", "detector"}`` per span that was not evaluated
        (``reason``: ``warm-up``, ``gap`` or ``non-finite estimate``; ``detector``:
        ``None`` for every detector, else the label).
    not_run : dict
        Label -> why that detector of the thresholds file could not run on this log.
    unevaluated_collisions : list of dict
        ``{"t_on", "t_off", "reason"}`` per labelled collision overlapping a span
        that was not evaluated (such a log's result is "not evaluated", exit 3).
    """

    t_first: float
    t_last: float
    n_samples: int
    warmup: float
    t_evaluated_from: float
    n_evaluated: int
    evaluated_time: float
    window: float
    fraction: float
    window_fraction: float = 0.0
    source_rows: int | None = None
    kept_rows: int | None = None
    gaps: list[dict[str, float]] = field(default_factory=list)
    missed: int = 0
    per_detector: dict[str, int] = field(default_factory=dict)
    per_detector_fraction: dict[str, float] = field(default_factory=dict)
    not_evaluated: list[dict[str, Any]] = field(default_factory=list)
    not_run: dict[str, str] = field(default_factory=dict)
    unevaluated_collisions: list[dict[str, Any]] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dict (the report's ``coverage`` entry)."""
        return asdict(self)

    def warnings(self, where: str) -> list[str]:
        """Warnings for the report: dropped import rows, gaps, hidden collisions."""
        out = []
        if self.source_rows is not None and self.kept_rows is not None:
            dropped = self.source_rows - self.kept_rows
            if dropped:
                out.append(
                    f"{where}: the import kept {self.kept_rows} of {self.source_rows} rows "
                    f"({dropped} dropped); they were not evaluated"
                )
        short = self.missed - int(sum(g["missing"] for g in self.gaps))
        if short > 0:
            out.append(
                f"{where}: {short} samples missed (time steps of a few periods), not evaluated"
            )
        for g in self.gaps:
            out.append(
                f"{where}: time gap of {g['duration']:.4g} s at t = {g['t']:.6g} s "
                f"(~{int(g['missing'])} samples missing, not evaluated)"
            )
        for lab, n in self.per_detector.items():
            if n < self.n_evaluated:
                out.append(
                    f"{where}: detector '{lab}' has {self.n_evaluated - n} non-finite "
                    "estimates in the evaluated window"
                )
        for lab, why in self.not_run.items():
            out.append(f"{where}: detector '{lab}' did not run: {why}")
        for c in self.unevaluated_collisions:
            out.append(
                f"{where}: the labelled collision at t = {c['t_on']:.3f} .. {c['t_off']:.3f} s "
                f"lies in a span that was not evaluated ({c['reason']}); the log's result is "
                "'not evaluated'"
            )
        return out


def step_cover(dt: float, inside: float, nominal: float, max_gap_samples: int) -> tuple[float, int]:
    """What one time step ``dt`` [s] between two samples covers: ``(time, missed)``.

    ``inside`` is the part of the step inside the evaluated window (``dt`` but for the
    step across the warm-up's end). A gap (longer than ``max_gap_samples`` nominal
    steps) covers nothing; a step of ``k = round(dt / nominal) > 1`` steps covers
    ``inside - (k - 1) nominal`` (not below 0) and has ``k - 1`` missed samples; any
    other step covers ``inside`` (the module docstring). The one definition of
    ``detect``'s coverage (:func:`log_coverage`, vectorised) and the live monitor's
    (sample by sample)."""
    if not nominal > 0:
        return inside, 0
    k = round(dt / nominal)
    if dt > max_gap_samples * nominal:
        return 0.0, int(max(k - 1, 0))
    if k > 1:
        return max(inside - (k - 1) * nominal, 0.0), int(k - 1)
    return inside, 0


def _import_rows(log: Log) -> tuple[int | None, int | None]:
    attrs = getattr(log, "attrs", None) or {}
    raw = attrs.get("import_report")
    if not raw:
        return None, None
    try:
        rep = json.loads(raw) if isinstance(raw, str) else dict(raw)
        return int(rep["total_rows"]), int(rep["kept_rows"])
    except (ValueError, KeyError, TypeError):
        return None, None


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """``(first, last)`` index of every run of True in ``mask``."""
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]])
    d = np.diff(m.astype(np.int8))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1, strict=True))


def log_coverage(
    log: Log,
    estimates: dict[str, np.ndarray],
    warmup: float,
    max_gap_samples: int = DEFAULT_MAX_GAP_SAMPLES,
    not_run: dict[str, str] | None = None,
) -> Coverage:
    """The :class:`Coverage` of a detection run on ``log`` with these estimates.

    Parameters
    ----------
    log : Log
        The log (``t``, optionally ``collision`` labels and an ``import_report``).
    estimates : dict
        Label -> (N, n) estimate of every detector that ran.
    warmup : float
        Warm-up [s] (not evaluated).
    max_gap_samples : int
        A step longer than this many nominal steps is a gap.
    not_run : dict, optional
        Label -> why a detector of the thresholds file could not run on this log.

    Returns
    -------
    Coverage
    """
    t = np.asarray(log.t, dtype=float)
    n = int(t.size)
    ev = _evaluated_time(t, warmup, max_gap_samples)
    source, kept = _import_rows(log)
    frac_rows = kept / source if source and kept is not None else 1.0
    per: dict[str, int] = {}
    per_frac: dict[str, float] = {}
    for lab, est in estimates.items():
        dc = _detector_coverage(lab, est, t, ev, frac_rows)
        per[lab], per_frac[lab] = dc.samples, dc.fraction
    ev.spans.sort(key=lambda s: (s["t_from"], s["t_to"]))
    return Coverage(
        t_first=ev.t0,
        t_last=ev.t1,
        n_samples=n,
        warmup=float(warmup),
        t_evaluated_from=float(t[ev.win][0]) if ev.n_eval else float("nan"),
        n_evaluated=ev.n_eval,
        evaluated_time=ev.evaluated_time,
        window=ev.window,
        fraction=_share(ev.evaluated_time, ev.span, ev.n_eval, frac_rows),
        window_fraction=_share(ev.evaluated_time, ev.window, ev.n_eval, frac_rows),
        source_rows=source,
        kept_rows=kept,
        gaps=ev.gaps,
        missed=ev.missed,
        per_detector=per,
        per_detector_fraction=per_frac,
        not_evaluated=ev.spans,
        not_run=dict(not_run or {}),
        unevaluated_collisions=_hidden_collisions(log, t, ev.spans, ev.start),
    )


@dataclass
class _EvaluatedTime:
    """The time base of a log's coverage (every detector's alike).

    Attributes
    ----------
    t0, t1 : the log's first and last time (nan for an empty log).
    start : the evaluated window's start (after the warm-up). win : (N,) its samples.
    n_eval : their number. span, window : the whole log's and the window's length [s].
    ok_steps : (N-1,) the evaluated part of each step [s] (gaps and missed samples out).
    evaluated_time : their sum [s]. gaps : the gaps. missed : missed samples.
    spans : the spans not evaluated so far (the warm-up, the gaps).
    """

    t0: float
    t1: float
    start: float
    win: np.ndarray
    n_eval: int
    span: float
    window: float
    ok_steps: np.ndarray
    evaluated_time: float
    gaps: list[dict[str, float]]
    missed: int
    spans: list[dict[str, Any]]


def _evaluated_time(t: np.ndarray, warmup: float, max_gap_samples: int) -> _EvaluatedTime:
    """The evaluated window of times ``t`` after ``warmup``, its gaps (steps beyond
    ``max_gap_samples`` nominal ones) and missed samples (:func:`step_cover`)."""
    n = int(t.size)
    t0 = float(t[0]) if n else float("nan")
    t1 = float(t[-1]) if n else float("nan")
    start = t0 + max(float(warmup), 0.0)
    win = t >= start if n else np.zeros(0, dtype=bool)
    n_eval = int(win.sum())
    gaps: list[dict[str, float]] = []
    spans: list[dict[str, Any]] = []
    span = max(t1 - t0, 0.0) if n else 0.0
    if n and warmup > 0:
        spans.append({"t_from": t0, "t_to": min(start, t1), "reason": "warm-up", "detector": None})
    window = max(t1 - start, 0.0) if n else 0.0
    steps = np.zeros(max(n - 1, 0))
    big = np.zeros(max(n - 1, 0), dtype=bool)
    if n >= 2:
        dt = np.diff(t)
        nominal = float(np.median(dt))
        limit = max_gap_samples * nominal
        # steps that lie inside the evaluated window (both ends at or after its start)
        in_win = t[1:] > start
        steps = np.where(in_win, np.minimum(dt, t[1:] - np.maximum(t[:-1], start)), 0.0)
        big = in_win & (dt > limit)
        for i in np.flatnonzero(big):
            gaps.append(
                {
                    "t": float(t[i]),
                    "duration": float(dt[i]),
                    "missing": float(round(dt[i] / nominal) - 1),
                }
            )
            spans.append(
                {"t_from": float(t[i]), "t_to": float(t[i + 1]), "reason": "gap", "detector": None}
            )
    ok_steps = np.where(big, 0.0, steps)
    missed = 0
    if n >= 2:  # short steps of several periods: their missed samples (step_cover)
        k = np.round(dt / nominal) if nominal > 0 else np.ones_like(dt)
        short = (t[1:] > start) & ~big & (k > 1)
        ok_steps = np.where(short, np.maximum(ok_steps - (k - 1) * nominal, 0.0), ok_steps)
        missed = int((k[short] - 1).sum()) + int(sum(g["missing"] for g in gaps))
    return _EvaluatedTime(
        t0, t1, start, win, n_eval, span, window, ok_steps, float(ok_steps.sum()), gaps,
        missed, spans,
    )  # fmt: skip


def _share(time: float, of: float, n_eval: int, frac_rows: float) -> float:
    """``time`` as a share of ``of`` (at most 1), times the share of the source rows
    kept; 0 when nothing was evaluated."""
    if not n_eval:
        return 0.0
    return float(min(time / of, 1.0) * frac_rows) if of > 0 else frac_rows


@dataclass
class _DetectorCoverage:
    """One detector's evaluated samples in the window and its coverage of the whole log."""

    samples: int
    fraction: float


def _detector_coverage(
    lab: str, est: np.ndarray, t: np.ndarray, ev: _EvaluatedTime, frac_rows: float
) -> _DetectorCoverage:
    """One detector's evaluated samples and coverage of the whole log; the spans where
    its estimate is not finite are added to ``ev.spans``."""
    n = int(t.size)
    e = np.asarray(est, dtype=float)
    if e.ndim == 2 and e.shape[0] == n:
        finite = np.all(np.isfinite(e), axis=1)
    else:
        finite = np.zeros(n, dtype=bool)
    both = finite[1:] & finite[:-1] if n >= 2 else np.zeros(0, dtype=bool)
    fraction = _share(float(ev.ok_steps[both].sum()), ev.span, ev.n_eval, frac_rows)
    for a, b in _runs(~finite & ev.win):
        ev.spans.append(
            {
                "t_from": float(t[a]),
                "t_to": float(t[b]),
                "reason": "non-finite estimate",
                "detector": lab,
            }
        )
    return _DetectorCoverage(int(finite[ev.win].sum()), fraction)


def _hidden_collisions(
    log: Log, t: np.ndarray, spans: list[dict[str, Any]], start: float
) -> list[dict[str, Any]]:
    """The labelled collisions (``log.collision``) that overlap a span not evaluated,
    with the reasons."""
    n = int(t.size)
    hidden: list[dict[str, Any]] = []
    collision = getattr(log, "collision", None)
    if collision is not None and n and np.shape(collision) == (n,):
        for a, b in _runs(np.asarray(collision) > 0):
            on, off = float(t[a]), float(t[b])
            why = [s for s in spans if on <= s["t_to"] and off >= s["t_from"]]
            # a span's end sample is evaluated for the warm-up (t >= start): strict there
            why = [s for s in why if not (s["reason"] == "warm-up" and on >= start)]
            if why:
                reasons = sorted({s["reason"] for s in why})
                hidden.append({"t_on": on, "t_off": off, "reason": ", ".join(reasons)})
    return hidden


def coverage_exit_code(coverage: Coverage | dict[str, Any] | None, found: int) -> int:
    """The exit code of an evaluated log's result: ``found`` (0 clear, 1 collision),
    or 3 (not evaluated) when a labelled collision lies in a span not evaluated."""
    from ursafe.errors import EXIT_NOT_EVALUATED, most_severe

    if coverage is None:
        return found
    hidden = (
        coverage.get("unevaluated_collisions")
        if isinstance(coverage, dict)
        else coverage.unevaluated_collisions
    )
    return most_severe([found, EXIT_NOT_EVALUATED]) if hidden else found


def format_spans(cov: Coverage | dict[str, Any], limit: int = 6) -> str:
    """``0.000 .. 1.000 s (warm-up); 4.100 .. 4.400 s (gap)`` for a summary line."""
    spans = cov["not_evaluated"] if isinstance(cov, dict) else cov.not_evaluated
    parts = []
    for s in spans[:limit]:
        who = f", {s['detector']}" if s.get("detector") else ""
        parts.append(f"{s['t_from']:.3f} .. {s['t_to']:.3f} s ({s['reason']}{who})")
    if len(spans) > limit:
        parts.append(f"and {len(spans) - limit} more")
    return "; ".join(parts) or "none"


def require_coverage(cov: Coverage, where: str, min_coverage: float = DEFAULT_MIN_COVERAGE) -> None:
    """Raise :class:`~ursafe.errors.CoverageError` if ``cov`` is not enough to state a result.

    Refused: no detector ran (``cov.per_detector`` empty: the reasons of
    ``cov.not_run`` are named), no sample evaluated, a detector with no finite
    estimate, or a window coverage (of the log, or of any detector) below
    ``min_coverage``.
    """
    if not cov.per_detector:
        why = "; ".join(f"'{lab}': {r}" for lab, r in cov.not_run.items())
        raise CoverageError(
            f"{where}: no detector could run on this log"
            + (f" ({why})" if why else " (the thresholds file holds none)")
            + "; nothing was evaluated, no result can be stated"
        )
    if cov.n_evaluated == 0 or min(cov.per_detector.values()) == 0:
        span = cov.t_last - cov.t_first if cov.n_samples else 0.0
        empty = [lab for lab, k in cov.per_detector.items() if k == 0]
        extra = (
            f" (detector(s) {', '.join(empty)} have no finite estimate)"
            if cov.n_evaluated and empty
            else ""
        )
        raise CoverageError(
            f"{where}: nothing was evaluated: the log spans {span:.4g} s ({cov.n_samples} "
            f"samples) and the warm-up is {cov.warmup:.4g} s{extra}; no result can be stated"
        )
    worst = min(cov.per_detector_fraction.values(), default=cov.fraction)
    ratio = cov.window_fraction / cov.fraction if cov.fraction > 0 else 1.0
    worst_window = min(worst * ratio, cov.window_fraction)
    if worst_window < min_coverage:
        parts = []
        if (
            cov.source_rows is not None
            and cov.kept_rows is not None
            and cov.kept_rows < cov.source_rows
        ):
            parts.append(f"the import kept {cov.kept_rows} of {cov.source_rows} rows")
        if cov.gaps:
            parts.append(
                f"{len(cov.gaps)} time gap(s) of {sum(g['duration'] for g in cov.gaps):.4g} s"
            )
        if worst_window < cov.window_fraction:
            lab = min(cov.per_detector_fraction, key=cov.per_detector_fraction.__getitem__)
            parts.append(f"detector '{lab}' has non-finite estimates")
        why = "; ".join(parts) or "too little of the log after the warm-up"
        raise CoverageError(
            f"{where}: only {100 * worst_window:.1f} % of the log after the warm-up could be "
            f"evaluated ({100 * cov.fraction:.1f} % of the whole log; {why}; at least "
            f"{100 * min_coverage:.0f} % is required, [detection] min_coverage)"
        )
