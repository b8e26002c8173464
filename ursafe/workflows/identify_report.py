"""Markdown summary of ``ursafe identify`` (``report.md``), every table computed from the
artefacts of the run, the paper's values (Table 2, Figure 2's RMS) quoted beside them."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ursafe.workflows.common import md_row
from ursafe.workflows.paper import PAPER_COND, PAPER_GAINS, PAPER_RMS, PAPER_ROBOT

if TYPE_CHECKING:
    from ursafe.estimation.drive_gains import DriveGainResult
    from ursafe.estimation.model_file import IdentifiedModel
    from ursafe.model.base import BaseModel
    from ursafe.workflows.identify import IdentifyResult


#: how the report names the drive-gain variants (``gains.json`` ``method``)
METHOD_NAMES = {"oe": "output-error", "sdp": "SDP", "ols": "OLS", "tls": "TLS"}


def _pct_range(ratios: list[float]) -> str:
    """``+14 % to +24 %`` (one decimal when the range is narrow), ``+3 %`` when one."""
    pct = [100.0 * (r - 1.0) for r in ratios]
    lo, hi = min(pct), max(pct)
    nd = 1 if hi - lo < 2.0 and max(abs(lo), abs(hi)) < 10.0 else 0
    if round(lo, nd) == round(hi, nd):
        return f"{lo:+.{nd}f} %"
    return f"{lo:+.{nd}f} % to {hi:+.{nd}f} %"


def _joints(js: list[int]) -> str:
    return ", ".join(str(j + 1) for j in js)


def gain_note(gains: list[float], sources: list[str], robot_type: str) -> list[str]:
    """Report lines comparing identified drive gains with the paper's (its UR10e only).

    Every number is computed from ``gains`` and :data:`~ursafe.workflows.paper.PAPER_GAINS`:
    the ratio per joint, the range over the joints the data determine and over all.
    Empty for another robot (the paper's gains are of its UR10e).
    """
    if robot_type != PAPER_ROBOT or len(gains) != len(PAPER_GAINS):
        return []
    ratio = [float(g) / p for g, p in zip(gains, PAPER_GAINS, strict=True)]
    data = [j for j, s in enumerate(sources) if s == "data"]
    other = [j for j in range(len(gains)) if j not in data]
    ranges = f"{_pct_range(ratio)} against the paper's"
    if data and other:
        why = {"prior": "from the prior", "fixed": "fixed by the user"}
        by_source: dict[str, list[int]] = {}
        for j in other:
            by_source.setdefault(sources[j], []).append(j)
        ranges += (
            f" ({_pct_range([ratio[j] for j in data])} on the joints the data determine,"
            f" {_joints(data)}; "
            + "; ".join(f"{why.get(src, src)}: {_joints(js)}" for src, js in by_source.items())
            + ")"
        )
    return [
        "",
        f"**Against the paper's drive gains** (Table 2, the authors' published model):"
        f" K / K_paper = {', '.join(f'{r:.3f}' for r in ratio)} (joints 1-{len(gains)}),"
        f" i.e. {ranges}. Torques are current times K, so every N·m figure of this report"
        " (the validation RMS, the identified J, fv, fc, f0) and of what uses this model"
        " (the observers' estimates and thresholds in N·m, contact forces in N) is K /"
        " K_paper times what the paper's gains give for the same currents; the currents"
        " (A) compare directly.",
    ]


def cond_note(cond: float) -> str:
    """The report's line on cond(W_b) of the identification run, computed from ``cond``."""
    return (
        f"cond(W_b) of the identification run: {cond:.2f}, {cond / PAPER_COND:.2f} times the"
        f" {PAPER_COND:.2f} the paper reports for its trajectory. Not the same quantity: this"
        " one is of the run's samples as identified (the filtered log, ursafe's QR choice of"
        " base columns, the friction columns included), the paper's of its trajectory with"
        " its authors' base columns; to compare trajectories, evaluate both with `ursafe"
        " trajectory show` (one base regressor, one grid). The larger it is, the more noise"
        " and model error in the torques are amplified into the base parameters (the bound"
        " on their relative error grows with it)."
    )


def _gains_section(
    res: IdentifyResult,
    models: dict[str, IdentifiedModel],
    dg: DriveGainResult,
    base: BaseModel,
    source: str,
) -> list[str]:
    """The report's title, the data and base parameters, and the drive-gain table
    with its notes and warnings."""
    n = len(res.gains)
    lines = [
        "# ursafe identify — summary",
        "",
        f"Data: **{source}**. Base parameters: {base.n_base} ({base.n_base_rigid} rigid body +"
        f" rotor, {base.n_base - base.n_base_rigid} friction; paper: 40 + friction).",
        cond_note(models["pc"].cond),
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
    lines += gain_note(
        [float(g) for g in dg.gains],
        list(dg.source) if dg.source else ["data"] * n,
        str(getattr(models["pc"], "robot_type", "")),
    )
    return lines


def _validation_section(res: IdentifyResult) -> list[str]:
    """The validation RMS of the torque and of the current prediction (with simulated
    data, the ratio over the simulator's true model)."""
    n = len(res.gains)
    lines = [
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
    # the true model's column: the run's own "truth" entry, else the floor (not both)
    columns = dict(res.rms_current)
    if floor and "truth" not in columns:
        columns["truth"] = list(floor)
    lines += [
        "",
        "## Validation RMS of current prediction (A)",
        "",
        "Measured current against the model's torque over its drive gain: a gain error"
        " cannot flatter the model here."
        + (" Ratio: over the simulator's true model on the same samples." if floor else ""),
        "",
        md_row(["joint", *columns.keys(), *(["ratio (main)"] if floor else [])]),
        md_row(["---"] * (1 + len(columns) + (1 if floor else 0))),
    ]
    models_a = [m for m in columns if m != "truth"]
    for j in range(n):
        cells = [j + 1, *[f"{v[j]:.4f}" for v in columns.values()]]
        if floor and models_a:
            main_v = columns.get("pc", columns[models_a[0]])[j]
            cells.append(f"{main_v / floor[j]:.3f}")
        lines.append(md_row(cells))
    return lines


def _parameters_section(
    res: IdentifyResult, pc: IdentifiedModel, dg: DriveGainResult, base: BaseModel
) -> list[str]:
    """The Coulomb transitions, the physically consistent estimate's drive and friction
    parameters and, with simulated data, its base parameters' error."""
    n = len(res.gains)
    lines: list[str] = []
    trans = pc.extra.get("friction_transition")
    if trans:
        lines += ["", "## Coulomb transition (identified, cross-validated)", ""]
        lines += [
            f"- joint {d['joint']}: {d['label']}" + (f" ({d['reason']})" if d.get("reason") else "")
            for d in trans["joints"]
        ]
        if any(d.get("resolved") is False for d in trans["joints"]):
            lines += [
                "",
                "A joint whose data do not resolve the transition (the widths within one"
                " standard error of the best score span a wide range) takes the fallback named"
                " above instead of the arg-min (docs/identification.md).",
            ]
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
    return lines


def identify_report(
    res: IdentifyResult,
    models: dict[str, IdentifiedModel],
    dg: DriveGainResult,
    base: BaseModel,
    source: str,
) -> str:
    """Markdown summary of an identification run (tables computed from the artefacts).

    Parameters
    ----------
    res : what the run wrote (validation RMS, timings, the simulator's truth)
    models : the identified models by name (``"pc"`` the main one)
    dg : the drive gains
    base : the base parameters
    source : where the data came from (``[identify] source``)

    Returns
    -------
    str
        The report (``report.md``).
    """
    lines = _gains_section(res, models, dg, base, source)
    lines += _validation_section(res)
    lines += _parameters_section(res, models["pc"], dg, base)
    from ursafe.estimation.friction_terms import report_lines

    lines += report_lines(models["pc"])
    lines += [
        "",
        "![validation](validation.png)",
        "",
        "Timings (s): " + ", ".join(f"{k} {v:.2f}" for k, v in res.timings.items()),
        "",
    ]
    return "\n".join(lines)
