"""Markdown tables of a :class:`~ursafe.validation.crossval.CrossValidation`.

One table per identified model: a row per (fold, evaluated run), the ratio of the
model's current RMS over the reference's per joint (bold above the target), the pooled
rows; then every miss with its reason, and the RMS in amperes of both models.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from ursafe.validation.crossval import CrossValidation


def _row(cells: Iterable[Any]) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def _ratio(r: float, target: float) -> str:
    return f"**{r:.2f}**" if r > target else f"{r:.2f}"


def ratio_table(cv: CrossValidation, model: str) -> list[str]:
    """The ratio table of one model (lines of Markdown)."""
    n = len(cv.drive_gains)
    lines = [
        _row(["fold (held out)", "evaluated run", "samples", *[f"J{j + 1}" for j in range(n)]]),
        _row(["---"] * (3 + n)),
    ]
    for f, e in cv.evaluations():
        run = e.run + (" (held out)" if e.kind == "held-out" else "")
        cells = [_ratio(r, cv.target) for r in e.ratio[model]]
        lines.append(_row([f.held_out, run, e.samples, *cells]))
    for kind, label in (
        ("held-out", "every held-out run"),
        ("validation", "validation, every fold"),
    ):
        if kind in cv.pooled_ratio:
            cells = [_ratio(r, cv.target) for r in cv.pooled_ratio[kind][model]]
            lines.append(_row(["pooled", label, "", *cells]))
    return lines


def rms_table(cv: CrossValidation, kind: str) -> list[str]:
    """Pooled current RMS [A] of every model and the reference."""
    n = len(cv.drive_gains)
    labels = [*cv.models, cv.reference]
    lines = [_row(["model", *[f"J{j + 1}" for j in range(n)]]), _row(["---"] * (1 + n))]
    for m in labels:
        lines.append(_row([m, *[f"{v:.4f}" for v in cv.pooled[kind][m]]]))
    return lines


def render(cv: CrossValidation, info: dict[str, Any] | None = None, figure: str = "") -> str:
    """The whole report (Markdown)."""
    info = info or {}
    src = info.get("drive_gains_source")
    lines = [
        "# Leave-one-run-out cross-validation against the published model",
        "",
        f"Identification runs: {', '.join(f'`{r}`' for r in cv.runs)}; each fold fits on the"
        " others and is evaluated on the one held out and on the validation run(s)"
        f" {', '.join(f'`{v}`' for v in cv.validation)}.",
        "Ratio = the identified model's current RMS over the "
        f"{cv.reference} model's on the same samples (amperes: measured current against"
        f" τ̂/K, each model with its own drive gains); target ≤ {cv.target:g}, above it in bold.",
        "",
        "Drive gains (N·m/A): identified "
        + ", ".join(f"{g:.3f}" for g in cv.drive_gains)
        + (f" (source: {', '.join(src)})" if src else "")
        + f"; {cv.reference} "
        + ", ".join(f"{g:.4f}" for g in cv.reference_gains)
        + ".",
    ]
    rows = {k: w for k, w in (info.get("rows") or {}).items() if w}
    if rows:
        lines.append(
            "Row windows (1-based lines of the file): "
            + ", ".join(f"`{k}` {w[0]}–{w[1]}" for k, w in rows.items())
            + "; other runs whole."
        )
    for m in cv.models:
        ratio, fold, run, joint = cv.worst(m)
        verdict = "reached" if cv.met(m) else "**not reached**"
        lines += [
            "",
            f"## {m}: current RMS over the {cv.reference} model's",
            "",
            *ratio_table(cv, m),
            "",
            f"Target ≤ {cv.target:g} on every joint of every run: {verdict}"
            f" (worst {ratio:.2f}: joint {joint} on `{run}`, fold holding out `{fold}`).",
        ]
        misses = cv.misses(m)
        if misses:
            lines += ["", "Where the target is not reached, and why (computed from the data):", ""]
            lines += [f"- fold `{f}`, `{r}`, joint {j}: {line}" for f, r, j, _, line in misses]
    for kind, title in (("held-out", "held-out runs"), ("validation", "validation run(s)")):
        if kind in cv.pooled:
            lines += ["", f"## Pooled current RMS (A), {title}", "", *rms_table(cv, kind)]
    trans = [(f.held_out, f.transition) for f in cv.folds if f.transition]
    if trans:
        lines += ["", "## Coulomb transitions chosen per fold", ""]
        lines += [f"- `{h}` held out: " + "; ".join(t) for h, t in trans]
    terms = [(f.held_out, f.terms) for f in cv.folds if f.terms]
    if terms:
        lines += [
            "",
            "## Friction terms chosen per fold",
            "",
            f"Each fold's terms ({cv.models[0]}) chosen on its own training runs (their"
            " leave-one-run-out); the run held out and the validation runs take no part.",
            "",
        ]
        lines += [
            f"- `{h}` held out: " + "; ".join(f"joint {j + 1} {t}" for j, t in enumerate(labels))
            for h, labels in terms
        ]
    if figure:
        lines += ["", f"![ratios]({figure})"]
    lines.append("")
    return "\n".join(lines)
