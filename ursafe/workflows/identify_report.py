"""Markdown summary of ``ursafe identify`` (``report.md``), every table computed from the
artefacts of the run, the paper's values (Table 2, Figure 2's RMS) quoted beside them."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from ursafe.workflows.common import md_row
from ursafe.workflows.paper import PAPER_GAINS, PAPER_RMS

if TYPE_CHECKING:
    from ursafe.workflows.identify import IdentifyResult


#: how the report names the drive-gain variants (``gains.json`` ``method``)
METHOD_NAMES = {"oe": "output-error", "sdp": "SDP", "ols": "OLS", "tls": "TLS"}


def identify_report(
    res: IdentifyResult, models: dict[str, Any], dg: Any, base: Any, source: str
) -> str:
    """Markdown summary of an identification run (tables computed from the artefacts)."""
    n = len(res.gains)
    lines = [
        "# ursafe identify — summary",
        "",
        f"Data: **{source}**. Base parameters: {base.n_base} ({base.n_base_rigid} rigid body +"
        f" rotor, {base.n_base - base.n_base_rigid} friction; paper: 40 + friction).",
        f"cond(W_b) of the identification run: {models['pc'].cond:.2f}"
        " (the paper's trajectory: 93.27).",
        "",
        "## Drive gains (N·m/A)",
        "",
        md_row(
            ["joint", "K", "std", "source", "OLS", "TLS", "signal ratio", "paper"]
            + (["truth"] if res.truth else [])
        ),
        md_row(["---"] * (8 + bool(res.truth))),
    ]
    for j in range(n):
        cells = [
            j + 1,
            f"{dg.gains[j]:.3f}",
            f"{dg.std[j]:.3f}",
            dg.source[j] if dg.source else "data",
            f"{dg.methods['ols'][j]:.3f}",
            f"{dg.methods['tls'][j]:.3f}",
            f"{dg.signal_ratio[j]:.2f}",
            f"{PAPER_GAINS[j]:.3f}",
        ]
        if res.truth:
            cells.append(f"{res.truth['drive_gains'][j]:.3f}")
        lines.append(md_row(cells))
    lines += [
        "",
        f"K: the {METHOD_NAMES.get(dg.method, dg.method)} estimate combined with the prior"
        " (source `data`), the prior (source `prior`: the payload does not determine this"
        " gain) or the user's value (`fixed`);"
        " std: posterior standard deviation (data: cluster-robust, 1 s blocks). Signal"
        " ratio: RMS of the payload's known torque (mass and, when stated, centre of mass)"
        " over the RMS residual of the loaded run; below the prior's min_signal_ratio"
        " the gain comes from the prior.",
    ]
    lines += [f"- **warning**: {w}" for w in dg.warnings]
    lines += [
        "",
        "Torques in N·m scale with the drive gains: where a gain differs from the"
        " paper's, the RMS below is not a like-for-like comparison.",
        "",
        "## Validation RMS of torque prediction (N·m)",
        "",
        md_row(["joint", *res.rms.keys(), "paper (real UR10e)"]),
        md_row(["---"] * (2 + len(res.rms))),
    ]
    for j in range(n):
        lines.append(md_row([j + 1, *[f"{v[j]:.3f}" for v in res.rms.values()], PAPER_RMS[j]]))
    floor = res.truth.get("validation_rms_current") if res.truth else None
    lines += [
        "",
        "## Validation RMS of current prediction (A)",
        "",
        "Measured current against the model's torque over its drive gain: a gain error"
        " cannot flatter the model here."
        + (" Ratio: over the simulator's true model on the same samples." if floor else ""),
        "",
        md_row(["joint", *res.rms_current.keys(), *(["truth", "ratio (main)"] if floor else [])]),
        md_row(["---"] * (1 + len(res.rms_current) + (2 if floor else 0))),
    ]
    main_m = next(iter(res.rms_current)) if res.rms_current else None
    for j in range(n):
        cells = [j + 1, *[f"{v[j]:.4f}" for v in res.rms_current.values()]]
        if floor and main_m:
            main_v = res.rms_current.get("pc", res.rms_current[main_m])[j]
            cells += [f"{floor[j]:.4f}", f"{main_v / floor[j]:.3f}"]
        lines.append(md_row(cells))
    trans = models["pc"].extra.get("friction_transition")
    if trans:
        lines += ["", "## Coulomb transition (identified, cross-validated)", ""]
        lines += [f"- joint {d['joint']}: {d['label']}" for d in trans["joints"]]
    pc = models["pc"]
    lines += [
        "",
        "## Identified parameters (physically consistent estimate)",
        "",
        md_row(["joint", "K (N·m/A)", "J (kg·m²)", "fv (N·m·s/rad)", "fc (N·m)", "f0 (N·m)"]),
        md_row(["---"] * 6),
    ]
    for j in range(n):
        b = 14 * j
        lines.append(
            md_row(
                [j + 1, f"{dg.gains[j]:.3f}", *[f"{pc.pi[b + k]:.4f}" for k in (10, 11, 12, 13)]]
            )
        )
    if res.truth:
        true_b = np.asarray(res.truth["pi_b"])
        err = np.abs(np.asarray(pc.pi_b) - true_b)
        k = int(np.argmax(err))
        rel = err / np.maximum(np.abs(true_b), 1e-9)
        lines += [
            "",
            "Base parameters against the simulator's truth (pc estimate): largest absolute"
            f" error {err[k]:.4g} on pi_b[{k}] = {base.names[k]} (true {true_b[k]:.4g}; units"
            " of that combination: kg·m², kg·m, kg, N·m·s/rad or N·m); median relative error"
            f" {100 * float(np.median(rel)):.1f} %.",
        ]
    lines += [
        "",
        "![validation](validation.png)",
        "",
        "Timings (s): " + ", ".join(f"{k} {v:.2f}" for k, v in res.timings.items()),
        "",
    ]
    return "\n".join(lines)
