"""Row windows of a log: the part of a recording a stage should use.

The paper's authors cut their logs by line numbers of the CSV files (the motion
without the stand-still before and after it). ``[identify.rows]`` in the config,
``ursafe import --rows`` and ``ursafe process --rows`` take the same 1-based inclusive
window ``[FIRST, LAST]``, so the step-by-step route gives the same data as
``ursafe identify``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from ursafe.errors import InputError
from ursafe.experiment.importers import csv_has_header, csv_row_times
from ursafe.experiment.log import Log


def parse_rows(text: str, where: str = "--rows") -> tuple[int, int]:
    """``"FIRST,LAST"`` (or ``FIRST:LAST``) as two integers; an :class:`InputError` otherwise."""
    parts = text.replace(":", ",").split(",")
    try:
        a, b = (int(x) for x in parts)
    except ValueError:
        raise InputError(f"{where} = {text!r}: expected FIRST,LAST (1-based, inclusive)") from None
    return a, b


def row_window(log: Log, path: str | os.PathLike[str], spec: Any, where: str) -> Log:
    """The part of ``log`` in a 1-based inclusive row window ``[a, b]``.

    For a headerless UR CSV log the rows are lines of the file (as the paper's
    authors counted them; dirty lines the importer skipped included), converted to
    their time stamps; for an HDF5 log or a CSV with a header (RTDE) they are samples.
    """
    path = Path(path)
    try:
        a, b = (int(x) for x in spec)
    except (TypeError, ValueError):
        raise InputError(f"{where} = {spec!r}: expected [FIRST, LAST]") from None
    if path.suffix.lower() == ".csv" and not csv_has_header(path):
        if not 1 <= a < b:
            raise InputError(f"{where} = {spec!r}: need 1 <= FIRST < LAST")
        t0, t1 = csv_row_times(path, (a, b))
        idx = np.flatnonzero((log.t >= t0) & (log.t <= t1))
        if idx.size < 2:
            raise InputError(
                f"{where} = {spec!r}: {path} has {idx.size} valid samples"
                f" between the time stamps of those lines ({t0} .. {t1} s)"
            )
        return log.select(idx)
    if not 1 <= a < b <= log.n_samples:
        raise InputError(f"{where} = {spec!r}: outside 1..{log.n_samples}")
    return log.select(slice(a - 1, b))
