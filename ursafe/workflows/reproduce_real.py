"""`ursafe reproduce-real`: the road of :mod:`ursafe.workflows.reproduce` on the real
UR10e logs published with the paper (config ``configs/ur10e-real.toml``).

The logs carry no collision labels: a detection instant is the first sample at which
an estimate has been outside its static band for ``[detection] min_samples``
samples. Task-specific thresholds come from ``[reproduce] free``, global ones
(paper §3.4) from ``free`` + ``global_free``; the relative log names are looked up
in the ``data_dir`` argument (:func:`~ursafe.workflows.common.data_folder`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ursafe.errors import InputError
from ursafe.io import staged, write_json, write_text
from ursafe.settings import Settings, as_settings
from ursafe.workflows import reproduce_report as md
from ursafe.workflows.case_study import (
    ALL_SPECS,
    COLLISION_FIGURES,
    TABLE_DETECTORS,
    Crossings,
    collision_detections,
    detector_events,
    estimates,
    first_crossings,
    static_thresholds,
    thresholds_table,
)
from ursafe.workflows.common import data_folder, load_log, resolve_path
from ursafe.workflows.identify import run_identify
from ursafe.workflows.reproduce import ReproduceResult, observer_figures, table_3

if TYPE_CHECKING:
    from ursafe.experiment.log import Log
    from ursafe.observers import RobotDynamics
    from ursafe.workflows.identify import IdentifyResult

#: detectors of the linear / nonlinear friction comparison on the real logs
FRICTION_DETECTORS = ("momentum", "ndob:beta=30")


def friction_comparison(
    models: Sequence[tuple[str, tuple[RobotDynamics, np.ndarray]]],
    free: Sequence[tuple[str, Log]],
    hard: Log,
    settings: Settings,
) -> dict[tuple[str, str], tuple[np.ndarray, Crossings, int]]:
    """Task thresholds and first detections on ``hard`` of :data:`FRICTION_DETECTORS`
    with each ``(label, (model, gains))``: ``(band width, first detections, events)``."""
    res = {}
    for label, (mdl, k) in models:
        th = static_thresholds(mdl, k, free, list(FRICTION_DETECTORS), settings)
        est_all = estimates(
            mdl, k, hard, [s for s in FRICTION_DETECTORS if s in th], settings, "hard"
        )
        for spec, est in est_all.items():
            det = first_crossings(hard.t, est, th[spec], float(hard.t[0]), settings)
            width = np.asarray(th[spec].upper) - np.asarray(th[spec].lower)
            res[(spec, label)] = (width, det, len(detector_events(hard.t, est, th[spec], settings)))
    return res


def _figure_window(
    model: RobotDynamics,
    gains: np.ndarray,
    hard: Log,
    th_task: dict[str, Any],
    settings: Settings,
) -> tuple[tuple[float, float] | None, str]:
    """The window of Figures 3-6 around the first detection of the fast NDOB on the
    hard collision log (the paper zooms likewise) and how the figures name the log."""
    window, what = None, "real collision log"
    if "ndob:beta=30" in th_task:
        est = estimates(model, gains, hard, ["ndob:beta=30"], settings, "hard")["ndob:beta=30"]
        first = first_crossings(hard.t, est, th_task["ndob:beta=30"], float(hard.t[0]), settings)[1]
        if first is not None:
            window = (first - 1.0, first + 2.0)
            what = f"real collision log, around the first detection ({first:.3f} s)"
    return window, what


def _collision_tables(
    model: RobotDynamics,
    gains: np.ndarray,
    collisions: Sequence[tuple[str, Log, dict[str, Any], str]],
    settings: Settings,
    outdir: Path,
) -> tuple[dict[str, Any], list[str]]:
    """Tables 4-5 and Figures 7-8: the first detections per joint of every detector on
    each ``(kind, log, thresholds, name)`` collision log; the tables (for
    ``detection-tables.json``) and the report's lines."""
    tables = {}
    fig_lines = [
        "The real logs carry no collision labels: a detection instant is the first sample,"
        " in the log's own (controller) time base, at which a detector's estimate has been"
        f" outside its static band for {settings.detection.min_samples}"
        " consecutive samples. Task-specific thresholds come from the collision-free run of"
        " the same trajectory; the push log (robot holding a pose) uses global thresholds"
        " from every collision-free log, static poses included (paper §3.4).",
        "",
    ]
    for k, (kind, log, th, name) in enumerate(collisions):
        num = COLLISION_FIGURES[kind]
        fig = f"figure-{num}.png"
        rows = collision_detections(
            model,
            gains,
            log,
            th,
            settings,
            kind,
            float(log.t[0]),
            outdir / fig,
            f"Figure {num}: {name}",
        )
        tables[kind] = {lab: {"per_joint": v[0], "overall": v[1]} for lab, v in rows.items()}
        missing = [s for s in TABLE_DETECTORS if s not in rows]
        fig_lines += [
            f"### Table {4 + k}: first detection per joint (s, log time), `{name}`",
            "",
            *md.detection_table(rows, model.n, None),
            "",
            *(
                [
                    f"Not available on this log: {', '.join(missing)} (no target current, or no"
                    " collision-free log with target currents for its thresholds)."
                ]
                if missing
                else []
            ),
            "",
            *md.paper_times(kind, rows),
            "",
            f"![Figure {num}]({fig})",
            "",
        ]
    return tables, fig_lines


def _nonlinear_friction_lines(
    ident: IdentifyResult,
    eps: float | None,
    linear: tuple[RobotDynamics, np.ndarray],
    free: Sequence[tuple[str, Log]],
    hard: Log,
    settings: Settings,
    hard_name: str,
    progress: Callable[[str], None],
) -> list[str]:
    """The report's comparison of the identified model (``model.json``) and the nonlinear
    friction of the single-joint runs on the hard collision log, when this run
    identified one (an alternative of the identify report; else none)."""
    nl = next((m for k, m in ident.models.items() if k.endswith("nl-friction")), None)
    if nl is None:
        return []  # this run's own nonlinear friction only
    progress("[reproduce-real] observers with the nonlinear friction")
    nonlinear = (nl.dynamics(eps), nl.drive_gains)
    res = friction_comparison((("linear", linear), ("nonlinear", nonlinear)), free, hard, settings)
    return md.friction_lines(res, hard_name)


@staged
def reproduce_real(
    settings: Settings | Mapping[str, Any] | None,
    outdir: Path,
    progress: Callable[[str], None] = print,
    data_dir: str | Path | None = None,
) -> ReproduceResult:
    """The paper's road on the real UR10e logs.

    Parameters
    ----------
    settings : the typed config (``[identify]`` with the recorded logs, ``[reproduce]``:
        ``free``, ``global_free``, ``hard``, ``soft``); a merged config mapping (or
        None: the built-in config) is converted at once
        (:func:`~ursafe.settings.as_settings`).
    outdir : the output folder, replaced as a whole on success.
    progress : receives one line per stage.
    data_dir : the folder of the logs (default: ``[identify] data_dir``).
    """
    from ursafe.estimation.model_file import load_model, resolve_friction_eps

    settings = as_settings(settings)
    outdir = Path(outdir)
    folder = data_folder(settings.identify, data_dir)
    rp = settings.reproduce
    missing = [k for k in ("hard", "soft") if not getattr(rp, k)]
    if missing:  # before the identification, not after
        raise InputError(f"[reproduce] {' and '.join(missing)}: name the collision log(s)")
    ident = run_identify(settings, outdir / "identify", progress, data_dir=folder)
    mf = load_model(ident.model_path)
    eps = resolve_friction_eps(mf, settings)
    model, gains = mf.dynamics(eps), mf.drive_gains

    def load(name: str) -> Log:
        return load_log(resolve_path(name, folder), 0.0)

    free = [(f, load(f)) for f in rp.free]
    global_free = free + [(f, load(f)) for f in rp.global_free]
    progress("[reproduce-real] thresholds")
    th_task = static_thresholds(model, gains, free, ALL_SPECS, settings)
    th_glob = static_thresholds(model, gains, global_free, ALL_SPECS, settings)
    write_json(outdir / "thresholds-task.json", thresholds_table(th_task))
    write_json(outdir / "thresholds-global.json", thresholds_table(th_glob))
    hard = load(rp.hard)
    soft = load(rp.soft)
    window, what = _figure_window(model, gains, hard, th_task, settings)
    lines_obs = observer_figures(model, gains, hard, settings, outdir, what, None, window)
    tables, fig_lines = _collision_tables(
        model,
        gains,
        (("hard", hard, th_task, rp.hard), ("soft", soft, th_glob, rp.soft)),
        settings,
        outdir,
    )
    write_json(outdir / "detection-tables.json", tables)
    fig_lines += _nonlinear_friction_lines(
        ident, eps, (model, gains), free, hard, settings, rp.hard, progress
    )
    t3 = table_3(model, gains, hard, settings)
    t1, t2 = md.tables_1_2(ident.model_path)
    report = md.report(
        "real UR10e logs",
        ident,
        t1,
        t2,
        t3,
        lines_obs,
        fig_lines,
        "identify/validation.png",
        "identify/validation.png",
        command="ursafe reproduce-real",
    )
    report = report.replace(
        "### Figure 1: excitation trajectory\n\n![Figure 1](identify/validation.png)\n",
        md.REAL_FIGURE_1,
    )
    write_text(outdir / "report.md", report)
    return ReproduceResult(outdir, outdir / "report.md", tables)
