"""Markdown summary of ``ursafe run``: the identification summary and the detection table."""

from __future__ import annotations

from typing import TYPE_CHECKING

from ursafe.workflows.common import md_row

if TYPE_CHECKING:
    from ursafe.workflows.identify import IdentifyResult
    from ursafe.workflows.run import DetectionResult


def run_report(ident: IdentifyResult, det: DetectionResult) -> str:
    """Markdown summary of ``ursafe run`` (identification summary + detection table)."""
    ident_md = (ident.outdir / "report.md").read_text(encoding="utf-8")
    ident_md = ident_md.replace("](validation.png)", "](identify/validation.png)")
    lines = [
        ident_md.replace("# ursafe identify — summary", "# ursafe run — summary"),
        "## Collision detection on simulated collisions",
        "",
        f"Thresholds from the collision-free run(s): `{det.thresholds_path.name}`;"
        " delays from the start of the ground-truth contact.",
        "",
        md_row(["run", "detector", "collisions", "detected", "missed", "false pos.", "delay (ms)"]),
        md_row(["---"] * 7),
    ]
    for r in det.summary:
        lines.append(
            md_row(
                [
                    r["run"],
                    r["detector"],
                    r["collisions"],
                    r["detected"],
                    r["missed"],
                    r["false_positives"],
                    ", ".join(f"{d:.0f}" for d in r["delay_ms"]) or "–",
                ]
            )
        )
    free = det.reports.get("free-check", {})
    n_free = len(free.get("combined", []))
    lines += [
        "",
        f"Collision-free check run (another noise seed): {n_free} event(s) (false positives).",
        "",
    ]
    loaded = det.reports.get("identify-loaded")
    if loaded is not None:
        p = loaded.get("payload") or {}
        drift = sum(len(d.get("findings", [])) for d in loaded.get("drift", []))
        lines += [
            f"The identification's payload run (identify/raw/loaded.h5, {p.get('mass', 0):.4g} kg "
            f"declared, another motion than the task): {len(loaded.get('combined', []))} "
            f"event(s), {drift} drift finding(s); warnings: "
            + ("; ".join(loaded.get("warnings", [])) or "none")
            + ".",
            "",
        ]
    for name in det.reports:
        if name not in ("free-check", "identify-loaded"):
            lines.append(f"![{name}](detect/{name}.png)")
    lines.append("")
    return "\n".join(lines)
