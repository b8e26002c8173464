"""The text report of ``ursafe detect``: one summary per log, one line per collision.

Each function takes the report dictionary of
:meth:`~ursafe.detection.report.DetectionReport.to_dict` and returns the lines
``detect`` prints on stdout.
"""

from __future__ import annotations

from typing import Any


def force_text(e: dict[str, Any]) -> str:
    """The contact force of an event, or why there is none and what changes it."""
    f = e.get("force")
    if not f:
        return "no force (the model's kinematics do not match the log)"
    if f.get("peak") is None:
        return "no force (no sample of the event to solve)"
    if not f.get("valid"):
        why = f.get("note") or "the isolated link cannot carry the contact point"
        return f"no force: {why} ([isolation] contact_link, contact_point)"
    return f"|F| {f['peak']:.0f} N (cond {f['cond_at_peak']:.1f})"


def collision_line(e: dict[str, Any], report: dict[str, Any]) -> str:
    """One line per detected collision (a combined event): when, which detectors saw
    it, joints, contact link, the force or why there is none, and a flag when it
    starts at the end of the warm-up or covers the whole log (a changed condition
    rather than a contact, more likely)."""
    iso = e.get("isolation") or {}
    names = detector_names(report)
    dets = sorted({ev["observer"] for ev in report["events"]
                   if ev["t_start"] <= e["t_end"] and ev["t_end"] >= e["t_start"]})  # fmt: skip
    dets = [names.get(d, d) for d in dets]
    link = iso.get("link")
    alt = iso.get("alternatives") or []
    where = f"link {link if link is not None else '?'}" + (
        f" (or {'/'.join(map(str, alt))})" if alt else ""
    )
    line = (
        f"COLLISION at {e['t_start']:.3f} s ({', '.join(dets) or e['observer']}): joints "
        f"{','.join(map(str, e['joints']))}, contact on {where}, {force_text(e)}"
    )
    for note in iso.get("ambiguity", []):
        line += f"; {note}"
    cov = report.get("coverage") or {}
    t_eval = cov.get("t_evaluated_from")
    span = report["t_last"] - (t_eval if t_eval is not None else report["t_first"])
    if t_eval is not None and e["t_start"] - t_eval <= WARMUP_EDGE:
        line += (
            "; FLAG: starts at the end of the warm-up (a condition there from the start: "
            "payload, friction, model?)"
        )
    if span > 0 and (e["t_end"] - e["t_start"]) >= WHOLE_LOG * span:
        line += "; FLAG: covers the whole log (a changed condition rather than a contact?)"
    return line


#: An event starting within this time of the warm-up's end is flagged [s].
WARMUP_EDGE = 0.05
#: An event covering this share of the evaluated log is flagged.
WHOLE_LOG = 0.9


def detector_names(report: dict[str, Any]) -> dict[str, str]:
    """label -> how ``detect`` prints it (:func:`~ursafe.detection.specs.display_label`:
    the label, and the parameters it ran with that the label does not say)."""
    from ursafe.detection.specs import display_label

    return {
        lab: display_label(lab, d.get("params"))
        for lab, d in (report.get("detectors") or {}).items()
    }


def summary(report: dict[str, Any]) -> list[str]:
    """The lines `detect` prints for one log's report: samples, coverage, events per
    detector, each collision, drift findings, dual detectors, the Eq. 38 baseline and
    the ground truth."""
    names = detector_names(report)
    lines = [
        f"{report['log']}: {report['n_samples']} samples, "
        f"t = {report['t_first']:.3f} .. {report['t_last']:.3f} s"
    ]
    cov = report.get("coverage")
    if cov:
        from ursafe.detection.coverage import format_spans

        lines.append(
            f"  evaluated: {cov['n_evaluated']} samples from t = {cov['t_evaluated_from']:.3f} s "
            f"(after a {cov['warmup']:.3g} s warm-up), {100 * cov['fraction']:.1f} % coverage "
            f"of the whole log ({100 * cov.get('window_fraction', cov['fraction']):.1f} % after "
            "the warm-up)"
        )
        lines.append(f"  not evaluated: {format_spans(cov)}")
        for lab, f in (cov.get("per_detector_fraction") or {}).items():
            if f < cov["fraction"]:
                lines.append(f"  {names.get(lab, lab)}: {100 * f:.1f} % coverage of the whole log")
        for c in cov.get("unevaluated_collisions") or []:
            lines.append(
                f"  NOT EVALUATED: the labelled collision at t = {c['t_on']:.3f} .. "
                f"{c['t_off']:.3f} s lies in the {c['reason']} (exit 3)"
            )
    for lab, d in report["detectors"].items():
        lines.append(f"  {names[lab]}: {d['n_events']} event(s)")
    for e in report["events"]:
        joints = ",".join(map(str, e["joints"]))
        who = names.get(e["observer"], e["observer"])
        lines.append(
            f"    {who}: t = {e['t_start']:.3f} .. {e['t_end']:.3f} s, joints {joints}, "
            f"peak {e['peak']:.1f} N m (joint {e['peak_joint']})"
        )
    for e in report["combined"]:
        lines.append("  " + collision_line(e, report))
    fd = report["first_detection"]
    lines.append(f"  first detection: {'none' if fd is None else f'{fd:.3f} s'}")
    p = report.get("payload") or {}
    if p.get("mass"):
        com = ", ".join(f"{x:.3g}" for x in p.get("com") or (0, 0, 0))
        lines.append(f"  payload in the model: {p['mass']:.4g} kg at ({com}) m ({p.get('source')})")
    for d in report.get("drift") or []:
        who = names.get(d["detector"], d["detector"])
        for f in d.get("findings", []):
            lines.append(
                f"  DRIFT ({who}) from t = {f['t']:.3f} s, joint(s) "
                f"{','.join(map(str, f['joints']))}: {f['cause']} ({f['size']}); {f['action']}"
            )
    for lab, c in (report.get("combos") or {}).items():
        fdc = c["first_detection"]
        lines.append(
            f"  dual {lab}: {len(c['events'])} event(s), first "
            + ("none" if fdc is None else f"{fdc:.3f} s")
        )
    b = report.get("baseline")
    if b:
        if b["thresholded"]:
            lines.append(f"  baseline {b['label']} (Eq. 38): {len(b['events'])} event(s)")
            for e in b["events"]:
                lines.append(
                    f"    t = {e['t_start']:.3f} s, joints {','.join(map(str, e['joints']))}"
                )
        else:
            lines.append("  baseline (Eq. 38): no thresholds")
    gt = report.get("ground_truth")
    if gt:
        c = gt["combined"]
        delays = ", ".join(
            f"{r['delay'] * 1000:.0f} ms" if r["detected"] else "missed" for r in c["collisions"]
        )
        lines.append(
            f"  ground truth: {c['n_collisions']} collision(s), detected {c['n_detected']}, "
            f"missed {c['missed']}, false positives {c['false_positives']}"
            + (f"; delays {delays}" if delays else "")
        )
        for lab, cc in (gt.get("combos") or {}).items():
            d = ", ".join(
                f"{r['delay'] * 1000:.0f} ms" if r["detected"] else "missed"
                for r in cc["collisions"]
            )
            lines.append(
                f"  ground truth, dual {lab}: detected {cc['n_detected']}, missed {cc['missed']}, "
                f"false positives {cc['false_positives']}" + (f"; delays {d}" if d else "")
            )
    return lines
