"""Markdown of the reproduction (``report.md`` of ``ursafe reproduce`` and
``ursafe reproduce-real``): Tables 1-5 and the figure sections, computed from the
run's artefacts, the paper's values (:mod:`ursafe.workflows.paper`) beside ours."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ursafe.workflows.case_study import Crossings
from ursafe.workflows.common import fmt_value, md_row
from ursafe.workflows.paper import (
    CPP_O2,
    PAPER_GAINS,
    PAPER_RMS,
    PAPER_TABLE2,
    PAPER_TABLE3,
    PAPER_TABLE4,
    PAPER_TABLE5,
)

if TYPE_CHECKING:
    from ursafe.workflows.identify import IdentifyResult


def paper_times(kind: str, rows: Mapping[str, Crossings]) -> list[str]:
    """The paper's Table 4 (hard) or 5 (soft) next to ours, on a common time origin.

    The paper's times are in its own log's time base (joints 1-4), ours in this log's:
    the absolute values cannot be compared, so both are also given relative to the
    earliest detection of their table (ms).
    """
    table = PAPER_TABLE4 if kind == "hard" else PAPER_TABLE5
    num = 4 if kind == "hard" else 5

    t0p = min(x for v in table.values() for x in v if x is not None)
    paper = "; ".join(f"{k}: " + ", ".join(fmt_value(x) for x in v) for k, v in table.items())
    paper_rel = "; ".join(
        f"{k}: " + ", ".join("–" if x is None else f"{1000 * (x - t0p):+.0f}" for x in v)
        for k, v in table.items()
    )
    ours_all = [x for v in rows.values() for x in v[0][:4] if x is not None]
    t0o = min(ours_all) if ours_all else None
    ours_rel = "; ".join(
        f"{k}: "
        + ", ".join(
            "–" if x is None or t0o is None else f"{1000 * (x - t0o):+.0f}" for x in v[0][:4]
        )
        for k, v in rows.items()
    )
    return [
        f"Paper (its Table {num}, real UR10e, joints 1-4, s in its own log's time base,"
        f" origin unknown): {paper}.",
        "",
        f"Relative to the earliest detection of each table (ms, joints 1-4): paper"
        f" (origin {t0p:.3f} s) {paper_rel}; ours"
        + (f" (origin {t0o:.3f} s) {ours_rel}." if t0o is not None else ": no detection."),
    ]


def tables_1_2(model_path: Path) -> tuple[list[str], list[str]]:
    """Markdown of Tables 1 (links) and 2 (drive gains, motor, friction) with std."""
    from ursafe.estimation.model_file import load_model
    from ursafe.io import read_json

    m = load_model(model_path)
    gains_doc = read_json(model_path.parent / "gains.json", "gains file")
    std_k = gains_doc.get("drive_gains_std", [float("nan")] * m.n)
    names = m.base_names
    std_of: dict[str, float] = {}
    for k, combo in enumerate(names):
        if " " not in combo and k < len(m.pi_b_std):  # the base parameter is the parameter
            std_of[combo] = float(m.pi_b_std[k])
    t1 = [
        md_row(["link", "Ixx", "Ixy", "Ixz", "Iyy", "Iyz", "Izz", "hx", "hy", "hz", "m"]),
        md_row(["---"] * 11),
    ]
    for i in range(m.n):
        b = 14 * i
        t1.append(md_row([i + 1, *[f"{m.pi[b + k]:.4g}" for k in range(10)]]))
    t2 = [
        md_row(
            [
                "joint",
                "K (N·m/A)",
                "J",
                "fv",
                "fc",
                "f0",
                "paper K",
                "paper J",
                "paper fv",
                "paper fc",
                "paper f0",
            ]
        ),
        md_row(["---"] * 11),
    ]
    for i in range(m.n):
        b = 14 * i
        cells = [i + 1, f"{m.drive_gains[i]:.3f} ± {std_k[i]:.3f}"]
        for k, nm in zip(
            (10, 11, 12, 13),
            (f"J{i + 1}", f"fv_{i + 1}", f"fc_{i + 1}", f"f0_{i + 1}"),
            strict=True,
        ):
            s = std_of.get(nm)
            cells.append(f"{m.pi[b + k]:.4f}" + (f" ± {s:.4f}" if s is not None else ""))
        cells += [f"{PAPER_GAINS[i]:.3f}"] + [f"{PAPER_TABLE2[c][i]:.4g}" for c in PAPER_TABLE2]
        t2.append(md_row(cells))
    return t1, t2


def detection_table(rows: Mapping[str, Crossings], n: int, t_on: float | None) -> list[str]:
    """Table 4 or 5: first detection per joint (s) of each detector, overall, and the
    delay from the contact's start ``t_on`` (ms) when known (simulated collisions)."""
    labels = list(rows)
    out = [md_row(["joint", *labels]), md_row(["---"] * (1 + len(labels)))]
    for j in range(n):
        out.append(md_row([j + 1, *[fmt_value(rows[lab][0][j]) for lab in labels]]))
    out.append(md_row(["**overall**", *[fmt_value(rows[lab][1]) for lab in labels]]))
    if t_on is not None:
        out.append(
            md_row(
                [
                    "delay (ms)",
                    *[
                        fmt_value(
                            None if (t_lab := rows[lab][1]) is None else 1000 * (t_lab - t_on), 0
                        )
                        for lab in labels
                    ],
                ]
            )
        )
    return out


def observer_lines(figures: Sequence[tuple[str, str]]) -> list[str]:
    """The section of Figures 3-6: ``(title, file name)`` of each tuning figure."""
    lines: list[str] = []
    for fig, name in figures:
        lines += [f"### {fig}", "", f"![{fig}]({name})", ""]
    return lines


def table_3(step: Mapping[str, float], batch: Mapping[str, float]) -> list[str]:
    """Table 3: measured streaming (ms) and batch (us/sample) times of each observer
    beside the paper's C++ times and its tuning judgement."""
    out = [
        md_row(
            [
                "observer",
                "streaming step (ms)",
                "batch (µs/sample)",
                "paper C++ (ms)",
                "C++ -O2 here (ms)",
                "batch vs -O2",
                "simplicity",
                "flexibility",
            ]
        ),
        md_row(["---"] * 8),
    ]
    for name, (paper, simp, flex) in PAPER_TABLE3.items():
        ratio = CPP_O2[name] * 1e3 / batch[name]
        out.append(
            md_row(
                [
                    name,
                    f"{step[name]:.4f}",
                    f"{batch[name]:.2f}",
                    paper,
                    CPP_O2[name],
                    f"{ratio:.2f}×",
                    simp,
                    flex,
                ]
            )
        )
    out += [
        "",
        "Simplicity/flexibility: the paper's judgement (Table 3), which this tool's"
        " tuning options bear out (one parameter for NDOB and filtered dynamics; a gain per"
        " joint for the momentum observer; covariances for Kalman; two-four matrices for"
        " sliding mode). Streaming: one `step()` per sample in Python; batch: `replay()`"
        " of the whole log, model terms included (best of 3). Ratio > 1: faster than the"
        " compiled C++ step. Measured during the reproduction run; `make bench`"
        " (docs/performance.md) times the same log with more repetitions.",
    ]
    return out


def report(
    what: str,
    ident: IdentifyResult,
    t1: list[str],
    t2: list[str],
    t3: list[str],
    lines_obs: list[str],
    fig_lines: list[str],
    val_png: str,
    fig1: str,
    command: str,
) -> str:
    """The whole report: identification (Figures 1-2, Tables 1-2), observers (Table 3,
    Figures 3-6) and collision detection (Tables 4-5, Figures 7-8). ``ident``: the
    identification of this run (its drive gains and validation RMS)."""
    n = len(ident.gains)
    lines = [
        f"# Reproduction of the paper's case study — {what}",
        "",
        f"Generated by `{command}`; every number below is computed in this run from"
        " the artefacts next to this file. The paper's values are quoted for comparison.",
        "",
        "## Identification",
        "",
        "### Figure 1: excitation trajectory",
        "",
        f"![Figure 1]({fig1})",
        "",
        "### Figure 2: validation (torque prediction on another trajectory)",
        "",
        md_row(["joint", *[f"RMS {m} (N·m)" for m in ident.rms], "paper RMS (real UR10e)"]),
        md_row(["---"] * (2 + len(ident.rms))),
    ]
    for j in range(n):
        lines.append(md_row([j + 1, *[f"{v[j]:.3f}" for v in ident.rms.values()], PAPER_RMS[j]]))
    lines += [
        "",
        f"![Figure 2]({val_png})",
        "",
        "### Table 1: identified link parameters (physically consistent estimate, link"
        " frames of configs/ur10e.urdf; the paper's are in its own URDF's frames)",
        "",
        *t1,
        "",
        "### Table 2: drive gains, rotor inertia and friction (± one standard"
        " deviation where the parameter is a base parameter by itself)",
        "",
        "Units: K in N·m/A; J (reflected rotor inertia) in kg·m²; viscous friction fv in"
        " N·m·s/rad; Coulomb friction fc and offset f0 in N·m (paper Eq. 3).",
        "",
        *t2,
        "",
        "## Observers",
        "",
        "### Table 3: computation time and tuning",
        "",
        *t3,
        "",
        *lines_obs,
        "## Collision detection",
        "",
        *fig_lines,
    ]
    return "\n".join(lines) + "\n"


#: Figure 1 of the real-log report: the paper's trajectory was run by its authors.
REAL_FIGURE_1 = (
    "### Figure 1: excitation trajectory\n\nThe paper's N = 12, T = 30 s"
    " trajectory was run by the authors (see `ursafe trajectory import`"
    " and docs/trajectory.md).\n"
)


def friction_lines(
    res: Mapping[tuple[str, str], tuple[np.ndarray, Crossings, int]], hard_name: str
) -> list[str]:
    """The real-log section comparing the linear and the nonlinear friction model:
    ``res[(detector, "linear" | "nonlinear")] = (band width, first detections, events)``."""
    if not res:
        return []
    out = [
        "### The observers with the nonlinear friction",
        "",
        "The same collision-free and collision logs through the observers of"
        ' `identify/model.json` ("linear": the friction the held-out runs chose) and of the'
        ' single-joint runs\' nonlinear friction ("nonlinear": Stribeck curve, direction held'
        " at rest; the identify report's alternative, `[estimation] friction_terms ="
        ' "nonlinear"`): width of the task-specific static band (upper - lower, N·m) and'
        " first detection per joint (s, log time).",
        "",
    ]
    keys = list(res)
    n = len(next(iter(res.values()))[0])
    head = [f"{spec} {label}" for spec, label in keys]
    out += [md_row(["band width, joint", *head]), md_row(["---"] * (1 + len(keys)))]
    for j in range(n):
        out.append(md_row([j + 1, *[fmt_value(float(res[k][0][j]), 2) for k in keys]]))
    out += ["", f"First detection on `{hard_name}`:", ""]
    out += [md_row(["joint", *head]), md_row(["---"] * (1 + len(keys)))]
    for j in range(n):
        out.append(md_row([j + 1, *[fmt_value(res[k][1][0][j]) for k in keys]]))
    out += [md_row(["**overall**", *[fmt_value(res[k][1][1]) for k in keys]])]
    out += [md_row(["events in the log", *[str(res[k][2]) for k in keys]]), ""]
    return out
