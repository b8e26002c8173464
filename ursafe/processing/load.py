"""Read a log for a stage that needs processed signals, processing a raw one on the fly.

Every command that reads a processed log (``drive-gains``, ``estimate``, ``validate``,
``friction``) accepts what ``detect`` and ``thresholds`` accept: an ``ursafe-log/1``
HDF5 file (processed or raw), a headerless UR CSV log or an RTDE CSV recording. A raw
log is processed with the ``[processing]`` settings of the config (paper §2.1, step 5)
and the caller is told so: the result is then the same as ``ursafe import`` followed by
``ursafe process`` with that config.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import TYPE_CHECKING

from ursafe.experiment.importers import load_any_log
from ursafe.experiment.log import Log
from ursafe.processing.filtering import ProcessingConfig, Signals, process, signals

if TYPE_CHECKING:
    from ursafe.settings.pipeline import ProcessingSection


def is_processed(log: Log) -> bool:
    """True when ``log`` carries the processed signals (``qdd`` and the filtered ones)."""
    return "qdd" in log.extras


def load_processed(
    path: str | os.PathLike[str],
    processing: ProcessingSection | None = None,
    say: Callable[[str], None] | None = None,
    payload_mass: float = 0.0,
) -> Log:
    """The processed log of ``path``; a raw log (CSV, RTDE CSV, raw HDF5) is processed.

    Parameters
    ----------
    path : path-like
        HDF5 ``ursafe-log/1`` (processed or raw) or a UR CSV log.
    processing : ProcessingSection, optional
        The settings' ``[processing]`` section (None: its defaults, the paper's, §3.2).
    say : callable, optional
        Told, in one line, when the log was imported or processed here.
    payload_mass : float
        Payload of a CSV log [kg] (an HDF5 log carries its own).
    """
    log, notes = load_any_log(path, payload_mass)
    if is_processed(log):
        return log
    if say is not None:
        how = "imported and processed" if notes else "processed"
        say(
            f"{path}: a raw log, {how} here with the [processing] settings of the config"
            " (as `ursafe process` would)"
        )
    pcfg = ProcessingConfig.from_section(processing)
    return process(log, pcfg, where=str(path))


def load_signals(
    path: str | os.PathLike[str],
    processing: ProcessingSection | None = None,
    say: Callable[[str], None] | None = None,
    payload_mass: float = 0.0,
) -> Signals:
    """:func:`load_processed`, then the processed signals of the identification."""
    return signals(load_processed(path, processing, say, payload_mass), str(path))


def load_signals_rows(
    path: str | os.PathLike[str],
    pcfg: ProcessingConfig,
    rows: tuple[int, int] | None = None,
    say: Callable[[str], None] | None = None,
) -> Signals:
    """Processed signals of a CSV / raw HDF5 / processed HDF5 log, cut to a row window.

    CSV and raw HDF5 logs are processed with ``pcfg`` (``say`` is told so); with
    ``rows`` (1-based, inclusive: lines of a CSV file, or samples of an HDF5 log) the
    whole log is processed with its stand-still kept, then cut to the rows' time
    window, so the filters see the same data with and without a window.
    """
    import dataclasses
    from pathlib import Path

    import numpy as np

    from ursafe.errors import InputError
    from ursafe.experiment.log import read_log

    path = Path(path)
    if path.suffix.lower() == ".csv":
        from ursafe.experiment.importers import csv_row_times, import_csv

        log, _ = import_csv(path)
        window = csv_row_times(path, rows) if rows else None
    else:
        log = read_log(path)
        window = None
        if rows:
            if rows[1] > log.n_samples:
                raise InputError(f"{path}: --rows {rows[1]} beyond its {log.n_samples} samples")
            window = (float(log.t[rows[0] - 1]), float(log.t[rows[1] - 1]))
    if not is_processed(log):
        if say is not None:
            say(
                f"{path}: a raw log, processed here with the [processing] settings of the"
                " config (as `ursafe process` would)"
            )
        cfg = dataclasses.replace(pcfg, trim_rest=False) if window else pcfg
        log = process(log, cfg, where=str(path))
    if window:
        idx = np.flatnonzero((log.t >= window[0]) & (log.t <= window[1]))
        if idx.size < 10:
            raise InputError(f"{path}: only {idx.size} processed samples in rows {rows}")
        log = log.select(idx)
    return signals(log, str(path))
