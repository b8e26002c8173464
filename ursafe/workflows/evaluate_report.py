"""The results of an ``ursafe evaluate`` campaign: statistics, ``summary.json``,
``report.md`` and the figures (detection rate and delay against force)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ursafe.detection.campaign_plan import CAMPAIGN_SCHEMA, CampaignSettings

__all__ = [
    "CampaignResult",
    "campaign_figure",
    "identification_stats",
    "plot_campaign",
    "report_markdown",
    "detector_stats",
    "write_campaign",
]


@dataclass
class CampaignResult:
    """Outcome of :func:`run_campaign`.

    Attributes
    ----------
    settings : the campaign settings. detection : the ``[detection]`` values used.
    labels : detector configurations (single detectors, then duals ``FAST+SLOW``).
    runs : the planned runs (dicts). collisions : one row per collision: its
        parameters, ``peak_tau_ext`` and ``delay`` (label -> s or None).
    false_positives : label -> ``{"free_run_events", "collision_run_events",
        "late_events", "hours", "per_hour"}``.
    stats : label -> summary (rates, delays, curves against force).
    timings : wall times [s].
    """

    settings: CampaignSettings
    detection: dict[str, Any]
    labels: list[str]
    runs: list[dict[str, Any]]
    collisions: list[dict[str, Any]]
    false_positives: dict[str, dict[str, Any]]
    stats: dict[str, dict[str, Any]]
    timings: dict[str, float]
    model: str = ""
    thresholds_files: list[str] = field(default_factory=list)
    false_alarm: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "schema": CAMPAIGN_SCHEMA,
            "model": self.model,
            "settings": self.settings.to_dict(),
            "detection": self.detection,
            "labels": self.labels,
            "stats": self.stats,
            "false_positives": self.false_positives,
            "collisions": self.collisions,
            "runs": self.runs,
            "thresholds_files": self.thresholds_files,
            "false_alarm": self.false_alarm,
            "timings": self.timings,
        }

    def table(self) -> list[dict[str, Any]]:
        """One row per detector configuration (the report's table)."""
        rows = []
        for lab in self.labels:
            s = self.stats[lab]
            fp = self.false_positives[lab]
            rows.append(
                {
                    "detector": lab,
                    "detected": f"{s['all']['detected']}/{s['all']['n']}",
                    "hard_rate": s["hard"]["rate"],
                    "soft_rate": s["soft"]["rate"],
                    "hard_delay_median_ms": s["hard"]["delay_median_ms"],
                    "hard_delay_mean_ms": s["hard"]["delay_mean_ms"],
                    "soft_delay_median_ms": s["soft"]["delay_median_ms"],
                    "soft_delay_mean_ms": s["soft"]["delay_mean_ms"],
                    "fp": fp["free_run_events"] + fp["collision_run_events"],
                    "fp_per_hour": fp["per_hour"],
                    "late": fp["late_events"],
                    "min_detected_force_hard": s["hard"].get("min_detected_force"),
                    "min_detected_force_soft": s["soft"].get("min_detected_force"),
                    "isolation_rate": s.get("identification", {}).get("isolation_rate"),
                    "soft_force_ratio_median": s.get("identification", {})
                    .get("force_soft", {})
                    .get("ratio_median"),
                }
            )
        return rows


def _ms(x: float | None) -> float | None:
    return None if x is None else round(1000.0 * x, 2)


def _delay_stats(delays: list[float]) -> dict[str, Any]:
    if not delays:
        return {"delay_mean_ms": None, "delay_median_ms": None, "delay_p90_ms": None,
                "delay_max_ms": None}  # fmt: skip
    d = np.asarray(delays)
    return {
        "delay_mean_ms": _ms(float(d.mean())),
        "delay_median_ms": _ms(float(np.median(d))),
        "delay_p90_ms": _ms(float(np.quantile(d, 0.9))),
        "delay_max_ms": _ms(float(d.max())),
    }


def detector_stats(
    rows: list[dict[str, Any]], label: str, settings: CampaignSettings
) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for kind in ("all", "hard", "soft"):
        sel = [r for r in rows if kind == "all" or r["kind"] == kind]
        delays = [r["delay"][label] for r in sel if r["delay"][label] is not None]
        n = len(sel)
        forces = [r["force"] for r in sel if r["delay"][label] is not None]
        entry: dict[str, Any] = {
            "n": n,
            "detected": len(delays),
            "min_detected_force": round(float(min(forces)), 3) if forces else None,
            "missed": n - len(delays),
            "rate": round(len(delays) / n, 4) if n else None,
            **_delay_stats(delays),
        }
        if kind != "all":
            lo, hi = settings.hard_force if kind == "hard" else settings.soft_force
            edges = np.geomspace(lo, hi, settings.force_bins + 1) if hi > lo else np.array([lo, hi])
            curve = []
            for a, b in zip(edges[:-1], edges[1:], strict=True):
                last = b == edges[-1]
                inb = [r for r in sel if a <= r["force"] < b or (last and r["force"] == b)]
                dl = [r["delay"][label] for r in inb if r["delay"][label] is not None]
                curve.append(
                    {
                        "force_lo": round(float(a), 3),
                        "force_hi": round(float(b), 3),
                        "force_center": round(float(np.sqrt(a * b)), 3),
                        "n": len(inb),
                        "detected": len(dl),
                        "rate": round(len(dl) / len(inb), 4) if inb else None,
                        **_delay_stats(dl),
                    }
                )
            entry["curve"] = curve
        out[kind] = entry
    return out


def identification_stats(rows: list[dict[str, Any]], label: str, n: int) -> dict[str, Any]:
    """Isolation accuracy (detected, not excluded), force ratios (est / true peak) of soft
    contacts on the last link or tool0 and, reported only, of hard ones."""
    det = [r for r in rows if r["delay"][label] is not None and "isolated_link" in r]
    excluded = [r for r in det if r["isolation_excluded"][label]]
    scored = [r for r in det if r["isolation_excluded"][label] is False]
    right = [r for r in scored if r["isolated_link"][label] == r["true_link"]]
    out: dict[str, Any] = {
        "isolation_scored": len(scored),
        "isolation_correct": len(right),
        "isolation_rate": round(len(right) / len(scored), 4) if scored else None,
        "isolation_excluded": len(excluded),
    }
    for kind in ("soft", "hard"):
        out[f"force_{kind}"] = _ratios(det, "force_estimate", label, kind, n)
        # the same events with the true contact point given; the true torque at the
        # assumed point (the point assumption's own error)
        out[f"force_{kind}_true_point"] = _ratios(det, "force_estimate_true_point", label, kind, n)
        out[f"force_{kind}_point_error"] = _ratios(det, "force_at_assumed_point", label, kind, n)
    return out


def _ratios(det: list[dict[str, Any]], key: str, label: str, kind: str, n: int) -> dict[str, Any]:
    """Ratios ``row[key][label] / force`` of the ``kind`` contacts on the last link or
    tool0: count, median, range, how many within 15 %."""
    a = np.asarray(
        [
            r[key][label] / r["force"]
            for r in det
            if r["kind"] == kind and r["true_link"] == n and (r.get(key) or {}).get(label)
        ]
    )
    return {
        "n": int(a.size),
        "ratio_median": round(float(np.median(a)), 4) if a.size else None,
        "ratio_min": round(float(a.min()), 4) if a.size else None,
        "ratio_max": round(float(a.max()), 4) if a.size else None,
        "within_15pct": int(np.sum(np.abs(a - 1) <= 0.15)) if a.size else 0,
    }


def _fmt(v: Any, nd: int = 0) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.{nd}f}"
    return str(v)


def report_markdown(res: CampaignResult) -> str:
    """The campaign's Markdown summary (table, false positives, figures)."""
    s = res.settings
    n_h = sum(1 for r in res.collisions if r["kind"] == "hard")
    any_fp = next(iter(res.false_positives.values()))
    lines = [
        "# ursafe evaluate — Monte Carlo detection statistics",
        "",
        f"{len(res.collisions)} simulated collisions ({n_h} hard, {len(res.collisions) - n_h} "
        f"soft; seed {s.seed}) on {len({r['trajectory'] for r in res.runs})} trajectories, "
        f"{sum(1 for r in res.runs if r['role'] == 'collision')} collision runs; thresholds "
        f"{s.thresholds}-specific from {s.free_runs} collision-free run(s) per trajectory; "
        f"false positives on {s.check_runs} more collision-free run(s) per trajectory and the "
        f"collision-free stretches of the collision runs ({any_fp['hours'] * 60:.1f} min in all).",
        "",
        "| detector | detected | hard rate | soft rate | hard delay median / mean (ms) "
        "| soft delay median / mean (ms) | false pos. | FP/h | late |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for row in res.table():
        lines.append(
            f"| {row['detector']} | {row['detected']} | {_fmt(row['hard_rate'], 3)} | "
            f"{_fmt(row['soft_rate'], 3)} | {_fmt(row['hard_delay_median_ms'])} / "
            f"{_fmt(row['hard_delay_mean_ms'])} | {_fmt(row['soft_delay_median_ms'])} / "
            f"{_fmt(row['soft_delay_mean_ms'])} | {row['fp']} | {_fmt(row['fp_per_hour'], 1)} | "
            f"{row['late']} |"
        )
    rule = (
        f"thresholds for a false-alarm rate of {s.false_alarm_rate} per detector"
        if str(s.false_alarm_rate).strip()
        else "thresholds by the paper's margin rule"
    )
    lines += [
        "",
        f"Smallest detected peak force [N] ({rule}):",
        "",
        "| detector | hard | soft |",
        "| --- | --- | --- |",
    ]
    for lab in res.labels:
        st = res.stats[lab]
        lines.append(
            f"| {lab} | {_fmt(st['hard']['min_detected_force'], 1)} | "
            f"{_fmt(st['soft']['min_detected_force'], 1)} |"
        )
    for g, per in res.false_alarm.items():
        for lab, fa in per.items():
            lo, hi = fa["ci90_per_hour"]
            lines.append(
                f"\n{g} / {lab}: expected {fa['expected_per_hour']:.3g} false alarms/h "
                f"(90 % interval {lo:.3g}–{hi:.3g}; {fa['n_blocks']} blocks of "
                f"{fa['block_s']:.3g} s)"
            )
    lines += [
        "",
        "## Isolation and contact force",
        "",
        "Isolated link (the last joint above z sigma at the event's peak) against the true "
        "contact link (tool0 = link 6), over detected collisions; *excluded*: the true "
        "external torque on the contact link's own joint stays below z sigma of that joint's "
        "residual noise (the link cannot be seen). Force: estimated peak / true peak for "
        "contacts on the last link or tool0, with the contact point assumed at the tool "
        "centre point ([isolation]), and with the true contact point given (*true point*); "
        "*point error*: the true external torque's force at the assumed point over the same "
        "window (what the point assumption alone does, up to 5 cm on a campaign contact). "
        "Hard contacts are too short for a first-order observer, their ratio is reported "
        "only.",
        "",
        "| detector | isolation right | rate | excluded | soft force ratio median (min–max) "
        "| soft within 15 % | soft, true point: within 15 % (min–max) "
        "| soft, point error: within 15 % (min–max) | hard force ratio median (min–max) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for lab in res.labels:
        idn = res.stats[lab].get("identification")
        if not idn:
            continue
        fs, fh = idn["force_soft"], idn["force_hard"]
        ft, fe = idn["force_soft_true_point"], idn["force_soft_point_error"]
        lines.append(
            f"| {lab} | {idn['isolation_correct']}/{idn['isolation_scored']} | "
            f"{_fmt(idn['isolation_rate'], 3)} | {idn['isolation_excluded']} | "
            f"{_fmt(fs['ratio_median'], 3)} ({_fmt(fs['ratio_min'], 2)}–"
            f"{_fmt(fs['ratio_max'], 2)}) | {fs['within_15pct']}/{fs['n']} | "
            f"{ft['within_15pct']}/{ft['n']} ({_fmt(ft['ratio_min'], 2)}–"
            f"{_fmt(ft['ratio_max'], 2)}) | "
            f"{fe['within_15pct']}/{fe['n']} ({_fmt(fe['ratio_min'], 2)}–"
            f"{_fmt(fe['ratio_max'], 2)}) | "
            f"{_fmt(fh['ratio_median'], 3)} ({_fmt(fh['ratio_min'], 2)}–"
            f"{_fmt(fh['ratio_max'], 2)}) |"
        )
    lines += [
        "",
        "Delays from the contact start to the causal detection instant "
        f"(debounce {res.detection['min_samples']} samples); *late*: events within "
        f"{s.recovery:g} s after the tolerance window of a contact's end (not counted as false "
        "positives).",
        "",
        "![detection rate](detection_rate.png)",
        "",
        "![delay](delay.png)",
        "",
        "Timings (s): " + ", ".join(f"{k} {v:.1f}" for k, v in res.timings.items()),
        "",
    ]
    return "\n".join(lines)


#: The campaign figures: file name, statistic of a force bin, y label.
CAMPAIGN_FIGURES = (
    ("detection_rate.png", "rate", "detection rate"),
    ("delay.png", "delay_median_ms", "median delay [ms]"),
)


def campaign_figure(res: CampaignResult, key: str, ylabel: str) -> Any:
    """One campaign figure: ``key`` of each force bin against force, hard and soft panels.

    Each detector in its colour of :func:`~ursafe.detection.plots.detector_colors` (the
    same as in the estimate figures), duals dashed. A matplotlib ``Figure`` with an Agg
    canvas, outside pyplot (nothing to close).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.ticker import NullLocator

    from ursafe.detection.plots import detector_colors

    colors = detector_colors(res.labels)
    fig = Figure(figsize=(10.0, 4.0))
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 2, squeeze=False)
    for ax, kind in zip(axes[0], ("hard", "soft"), strict=True):
        for lab in res.labels:
            curve = res.stats[lab][kind].get("curve", [])
            x = [c["force_center"] for c in curve if c[key] is not None]
            y = [c[key] for c in curve if c[key] is not None]
            if x:
                ls = "--" if "+" in lab else "-"
                ax.plot(x, y, marker="o", ms=3, ls=ls, color=colors[lab], label=lab)
        ax.set_xscale("log")
        centres = [c["force_center"] for c in res.stats[res.labels[0]][kind].get("curve", [])]
        if centres:  # one plain tick per force bin
            ax.xaxis.set_minor_locator(NullLocator())
            ax.set_xticks(centres, [f"{c:.0f}" for c in centres])
        ax.set_xlabel("peak force [N] (bin centres)")
        ax.set_ylabel(ylabel)
        n = res.stats[res.labels[0]][kind]["n"]
        ax.set_title(f"{kind} collisions (n = {n})")
        ax.grid(True, lw=0.3, which="both")
        if key == "rate":
            ax.set_ylim(-0.03, 1.03)
    axes[0, 1].legend(fontsize=7, loc="best")
    fig.tight_layout()
    return fig


def plot_campaign(res: CampaignResult, outdir: Path) -> list[Path]:
    """``detection_rate.png`` and ``delay.png``: curves against force, per kind."""
    from ursafe.io import atomic_path

    written = []
    for name, key, ylabel in CAMPAIGN_FIGURES:
        fig = campaign_figure(res, key, ylabel)
        path = outdir / name
        with atomic_path(path, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=120, format="png")
        written.append(path)
    return written


def write_campaign(res: CampaignResult, outdir: str | Path) -> dict[str, Path]:
    """Write ``summary.json``, ``report.md`` and the plots into ``outdir`` (atomically)."""
    from ursafe.io import write_json, write_text

    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"summary": out / "summary.json", "report": out / "report.md"}
    plots = plot_campaign(res, out)
    write_json(paths["summary"], res.to_dict())
    write_text(paths["report"], report_markdown(res))
    paths.update({p.stem: p for p in plots})
    return paths
