"""What a detection result covered: the span and samples of a log actually evaluated.

A detector that reports "no collision" on a log it never looked at is the worst
failure of a safety monitor. Every detection result therefore says what it
evaluated, against the log (and, for an imported file, against the rows of the
source file), and a log that could not be evaluated well enough is an error
(:class:`~ursafe.errors.CoverageError`, exit code 3), never "no collision".

Definitions (documented in docs/formats.md, "Coverage"):

- the *evaluated window* starts after the warm-up, ``t >= t[0] + warmup``;
- a *gap* is a time step longer than ``max_gap_samples`` nominal steps (the median
  step of the log); the time inside gaps was not observed;
- *evaluated time* = evaluated window minus gaps; a detector's *evaluated samples*
  are the window's samples where its estimate (and its bounds) are finite;
- *coverage* = evaluated time / window length, times the share of the source
  file's rows the import kept (1 for a log that was not imported).

A log is refused when no sample is evaluated (shorter than the warm-up, or a
warm-up past its end) or when its coverage is below ``min_coverage``.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from ursafe.errors import CoverageError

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
        Coverage, see the module docstring (0..1).
    source_rows, kept_rows : int or None
        Rows of the imported source file and rows kept (``None`` if not imported).
    gaps : list of dict
        ``{"t": start, "duration": s, "missing": samples}`` per gap.
    per_detector : dict
        Label -> evaluated samples (finite estimates in the window).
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
    source_rows: int | None = None
    kept_rows: int | None = None
    gaps: list[dict[str, float]] = field(default_factory=list)
    per_detector: dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dict (the report's ``coverage`` entry)."""
        return asdict(self)

    def warnings(self, where: str) -> list[str]:
        """Warnings for the report: dropped import rows and gaps."""
        out = []
        if self.source_rows is not None and self.kept_rows is not None:
            dropped = self.source_rows - self.kept_rows
            if dropped:
                out.append(
                    f"{where}: the import kept {self.kept_rows} of {self.source_rows} rows "
                    f"({dropped} dropped); they were not evaluated"
                )
        for g in self.gaps:
            out.append(
                f"{where}: time gap of {g['duration']:.4g} s at t = {g['t']:.6g} s "
                f"(~{int(g['missing'])} samples missing, not evaluated)"
            )
        for lab, n in self.per_detector.items():
            if n < self.n_evaluated:
                out.append(
                    f"{where}: detector {lab!r} has {self.n_evaluated - n} non-finite "
                    "estimates in the evaluated window"
                )
        return out


def _import_rows(log: Any) -> tuple[int | None, int | None]:
    attrs = getattr(log, "attrs", None) or {}
    raw = attrs.get("import_report")
    if not raw:
        return None, None
    try:
        rep = json.loads(raw) if isinstance(raw, str) else dict(raw)
        return int(rep["total_rows"]), int(rep["kept_rows"])
    except (ValueError, KeyError, TypeError):
        return None, None


def log_coverage(
    log: Any,
    estimates: dict[str, np.ndarray],
    warmup: float,
    max_gap_samples: int = DEFAULT_MAX_GAP_SAMPLES,
) -> Coverage:
    """The :class:`Coverage` of a detection run on ``log`` with these estimates."""
    t = np.asarray(log.t, dtype=float)
    n = int(t.size)
    t0 = float(t[0]) if n else float("nan")
    t1 = float(t[-1]) if n else float("nan")
    start = t0 + max(float(warmup), 0.0)
    win = t >= start if n else np.zeros(0, dtype=bool)
    n_eval = int(win.sum())
    gaps: list[dict[str, float]] = []
    evaluated_time = 0.0
    window = max(t1 - start, 0.0) if n else 0.0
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
        evaluated_time = float(steps[~big].sum())
    frac_time = evaluated_time / window if window > 0 else (1.0 if n_eval else 0.0)
    source, kept = _import_rows(log)
    frac_rows = kept / source if source and kept is not None else 1.0
    per = {}
    for lab, est in estimates.items():
        e = np.asarray(est, dtype=float)
        if e.ndim == 2 and e.shape[0] == n:
            per[lab] = int(np.all(np.isfinite(e[win]), axis=1).sum())
        else:
            per[lab] = 0
    return Coverage(
        t_first=t0,
        t_last=t1,
        n_samples=n,
        warmup=float(warmup),
        t_evaluated_from=float(t[win][0]) if n_eval else float("nan"),
        n_evaluated=n_eval,
        evaluated_time=evaluated_time,
        window=window,
        fraction=float(min(frac_time, 1.0) * frac_rows) if n_eval else 0.0,
        source_rows=source,
        kept_rows=kept,
        gaps=gaps,
        per_detector=per,
    )


def require_coverage(cov: Coverage, where: str, min_coverage: float = DEFAULT_MIN_COVERAGE) -> None:
    """Raise :class:`~ursafe.errors.CoverageError` if ``cov`` is not enough to state a result."""
    if cov.n_evaluated == 0 or (cov.per_detector and min(cov.per_detector.values()) == 0):
        span = cov.t_last - cov.t_first if cov.n_samples else 0.0
        raise CoverageError(
            f"{where}: nothing was evaluated: the log spans {span:.4g} s ({cov.n_samples} "
            f"samples) and the warm-up is {cov.warmup:.4g} s; no result can be stated"
        )
    if cov.fraction < min_coverage:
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
        why = "; ".join(parts) or "too little of the log after the warm-up"
        raise CoverageError(
            f"{where}: only {100 * cov.fraction:.1f} % of the log could be evaluated "
            f"({why}; at least {100 * min_coverage:.0f} % is required, [detection] min_coverage)"
        )
