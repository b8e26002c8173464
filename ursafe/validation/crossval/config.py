"""The cross-validation of an ``[identify] source = "logs"`` config (``ursafe crossval``).

From the identification config (``configs/ur10e-real.toml``): the drive-gain pair
(``unloaded``, ``loaded``, ``payload_mass``), the validation run(s) with their
``[identify.rows]`` window, the single-joint runs (``jointwise``, for the nonlinear
friction) and the identification runs: every log of the data folder's
``identification/`` (or the runs given), each whole, except the config's own
identification run, which keeps its ``[identify.rows]`` window. The reference is the
published model of :mod:`ursafe.validation.published`.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ursafe.errors import InputError
from ursafe.progress import Steps
from ursafe.settings import Settings, as_settings
from ursafe.validation.crossval import (
    CrossValidation,
    CrossValSettings,
    identification_fit,
    leave_one_run_out,
    pair_drive_gains,
    process_logs,
)

if TYPE_CHECKING:
    from ursafe.experiment.log import Log
    from ursafe.settings.pipeline import IdentifySection

#: the stages of :func:`crossval_from_config`
STAGES = [
    "drive gains from the unloaded / loaded pair",
    "loading the identification, validation and single-joint runs",
    "leave-one-run-out folds",
]


def _entries(ident: IdentifySection, name: str) -> list[str]:
    v = getattr(ident, name)
    if not v:
        raise InputError(f"[identify] config: log {name!r} not given")
    return [str(x) for x in (v if isinstance(v, tuple) else [v])]


def _path(entry: str, data_dir: Path) -> Path:
    p = Path(os.path.expandvars(os.path.expanduser(entry)))
    return p if p.is_absolute() else data_dir / p


def _load(path: Path, payload: float = 0.0, rows: Any = None, where: str = "") -> Log:
    from ursafe.experiment.importers import load_any_log
    from ursafe.experiment.rows import row_window

    if not path.is_file():
        raise InputError(f"{path}: log file not found (check [identify] or --data)")
    log = load_any_log(path, payload)[0]
    return row_window(log, path, rows, f"[identify.rows] {where}") if rows is not None else log


def default_runs(data_dir: Path) -> list[Path]:
    """Every CSV or HDF5 log in ``DATA/identification/``, sorted by name."""
    d = data_dir / "identification"
    if not d.is_dir():
        raise InputError(f"{d}: no identification/ folder in the data folder (--data)")
    runs = sorted(p for p in d.iterdir() if p.suffix.lower() in (".csv", ".h5", ".hdf5"))
    if len(runs) < 2:
        raise InputError(f"{d}: leave-one-run-out needs at least 2 runs, found {len(runs)}")
    return runs


def crossval_from_config(
    settings: Settings | Mapping[str, Any],
    reference_dir: str | os.PathLike[str],
    data_dir: str | os.PathLike[str] | None,
    runs: Sequence[str | os.PathLike[str]] | None = None,
    target: float = 0.8,
    progress: Callable[[str], None] = print,
) -> tuple[CrossValidation, dict[str, Any]]:
    """Leave-one-run-out on the config's recorded logs against the published model.

    ``data_dir`` is the folder the config's relative log names refer to (the CLI's
    ``--data``; no environment variable is read here).
    Returns the :class:`CrossValidation` and a dict of what it was computed from
    (files, row windows, the drive gains' source) for the report.
    """
    from ursafe.model import load_robot_config
    from ursafe.validation.published import load_published

    cfg = as_settings(settings)
    ident = cfg.identify
    if ident.source != "logs":
        raise InputError('[identify] source must be "logs" for the cross-validation')
    if data_dir is None:
        raise InputError("the folder of the recorded logs is not given (--data / URSAFE_DATA)")
    data_dir = Path(data_dir)
    if not data_dir.is_dir():
        raise InputError(f"{data_dir}: data folder not found (--data / URSAFE_DATA)")
    rows = ident.rows
    cv_settings = CrossValSettings.from_config(cfg, target)
    published = load_published(reference_dir)  # fail early, before minutes of work
    robot = load_robot_config(cfg)
    base = robot.base(cv_settings.base_seed, cv_settings.base_samples)
    payload = ident.payload_mass
    steps = Steps(STAGES, progress, "crossval ")
    steps.next(STAGES[0])
    (un,), (ld,) = _entries(ident, "unloaded"), _entries(ident, "loaded")
    pu, pl = _path(un, data_dir), _path(ld, data_dir)
    com = ident.payload_com or None
    dg = pair_drive_gains(
        robot,
        base,
        _load(pu),
        _load(pl, payload),
        payload,
        cv_settings,
        (str(pu), str(pl)),
        [float(x) for x in com] if com else None,
        progress,
    )
    steps.next(STAGES[1])
    own = _entries(ident, "identification")
    own_path = _path(own[0], data_dir).resolve() if len(own) == 1 else None
    run_paths = [Path(r) for r in runs] if runs else default_runs(data_dir)
    run_logs, windows = {}, {}
    for p in run_paths:
        p = p if p.is_absolute() or p.exists() else data_dir / p
        w = rows.get("identification") if own_path and p.resolve() == own_path else None
        run_logs[p.name] = _load(p, 0.0, w, "identification")
        windows[p.name] = w
    val = _entries(ident, "validation")
    val_logs = {}
    for v in val:
        p = _path(v, data_dir)
        w = rows.get("validation") if len(val) == 1 else None
        val_logs[p.name] = _load(p, 0.0, w, "validation")
        windows[p.name] = w
    jw = {}
    for j in ident.jointwise:
        p = _path(str(j), data_dir)
        jw[p.name] = _load(p)
    jsig = process_logs(jw, cv_settings) if jw else None
    steps.next(STAGES[2], f"({len(run_logs)} folds)")
    cv = leave_one_run_out(
        robot,
        run_logs,
        val_logs,
        dg.gains,
        (published.robot, published.model),
        cv_settings,
        fit=identification_fit(jsig),
        progress=progress,
    )
    info = {
        "data_dir": str(data_dir),
        "rows": {k: list(w) if w is not None else None for k, w in windows.items()},
        "drive_gain_pair": [str(pu), str(pl)],
        "payload_mass": payload,
        "drive_gains_source": list(dg.source),
        "jointwise": list(jw),
        "reference": str(Path(reference_dir)),
    }
    return cv, info
