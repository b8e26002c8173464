"""Figure of a :class:`~ursafe.validation.crossval.CrossValidation`: the ratios as bars.

One panel per identified model; per joint a group of bars, one per (fold, evaluated
run), height = the model's current RMS over the reference's; a dashed line at the
target, a solid one at 1 (as good as the reference).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ursafe.validation.crossval import CrossValidation


def plot_crossval(cv: CrossValidation, path: str | os.PathLike[str]) -> None:
    """Write the bar chart to ``path`` (PNG, PDF or SVG by the suffix), atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ursafe.io import atomic_path

    n = len(cv.drive_gains)
    cases = [(f.held_out, e) for f, e in cv.evaluations()]
    k = len(cases)
    width = 0.8 / max(k, 1)
    fig, axes = plt.subplots(len(cv.models), 1, figsize=(10, 3.2 * len(cv.models) + 1.6))
    axes = np.atleast_1d(axes)
    colors = plt.get_cmap("tab20")(np.linspace(0, 1, max(k, 2)))
    x = np.arange(n)
    for ax, m in zip(axes, cv.models, strict=True):
        for i, (held, e) in enumerate(cases):
            label = f"{e.run} (held out)" if e.kind == "held-out" else f"{e.run}, fold {held}"
            ax.bar(x - 0.4 + (i + 0.5) * width, e.ratio[m], width, color=colors[i], label=label)
        ax.axhline(cv.target, color="k", ls="--", lw=1, label=f"target {cv.target:g}")
        ax.axhline(1.0, color="0.4", lw=0.8)
        ax.set_xticks(x, [f"joint {j + 1}" for j in range(n)])
        ax.set_ylabel(f"{m} / {cv.reference}\ncurrent RMS")
        ax.set_title(f"{m}: leave-one-run-out, current RMS over the {cv.reference} model's")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.tight_layout(rect=(0, 0.06 + 0.012 * k, 1, 1))
    fig.legend(handles, labels, loc="lower center", ncol=2, fontsize=7, frameon=False)
    fmt = (Path(path).suffix.lstrip(".") or "png").lower()
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=110, format=fmt)
    finally:
        plt.close(fig)
