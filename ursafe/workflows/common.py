"""Helpers shared by the workflows: input files, the data folder, Markdown cells.

Data folder
-----------
Relative log names of a config (``[identify]`` log entries, ``[reproduce]`` logs)
are looked up in the folder given as ``data_dir`` to the workflow. Without one, the
config's ``[identify] data_dir`` is used as a plain path; the library expands no
environment variable, so a value such as ``"$URSAFE_DATA"`` must be resolved by the
caller (the CLI does: ``--data``, or its ``URSAFE_DATA`` environment variable, or the
config's value with its variables expanded, see :func:`ursafe.cli.common.resolve_data_dir`).
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ursafe.config import TRAJECTORY_DIR
from ursafe.errors import InputError

if TYPE_CHECKING:
    from ursafe.experiment.log import Log
    from ursafe.settings.pipeline import IdentifySection


def resolve_path(path: str | Path, base_dir: Path | None = None) -> Path:
    """``path`` as given (``~`` expanded) if absolute or existing, else found in ``base_dir``
    or the committed trajectories folder; unchanged when found nowhere (the reader names it).
    """
    p = Path(path).expanduser()
    if not p.is_absolute() and not p.exists():
        for d in (base_dir, TRAJECTORY_DIR):
            if d is not None and (d / p).exists():
                return d / p
    return p


def data_folder(identify: IdentifySection, data_dir: str | Path | None = None) -> Path | None:
    """The folder relative log names refer to: ``data_dir``, else ``[identify] data_dir``.

    Raises
    ------
    InputError
        When only the config names the folder and its value is an environment variable
        (``$NAME``), which the library does not expand: pass the folder (``--data DIR``).
    """
    if data_dir is not None:
        return Path(data_dir).expanduser()
    value = identify.data_dir
    if value == "":
        return None
    if "$" in str(value):
        raise InputError(
            f"[identify] data_dir = {value!r} names an environment variable; give the folder"
            " of the recorded logs (ursafe ... --data DIR, or data_dir= in Python)"
        )
    return Path(str(value)).expanduser()


def load_log(path: Path, payload_mass: float) -> Log:
    """The recorded log at ``path``, in any format of
    :func:`~ursafe.experiment.importers.load_any_log`."""
    from ursafe.experiment.importers import load_any_log

    if not path.exists():
        raise InputError(f"{path}: log file not found (check [identify] and --data)")
    return load_any_log(path, payload_mass)[0]


def identify_row_window(log: Log, path: Path, spec: Any, name: str) -> Log:
    """The part of ``log`` in a 1-based inclusive row window of ``[identify.rows] name``
    (see :mod:`ursafe.experiment.rows`)."""
    from ursafe.experiment.rows import row_window

    return row_window(log, path, spec, f"[identify.rows] {name}")


def md_row(cells: Iterable[Any]) -> str:
    """One Markdown table row of ``cells``."""
    return "| " + " | ".join(str(c) for c in cells) + " |"


def fmt_value(x: float | None, digits: int = 3) -> str:
    """``x`` with ``digits`` decimals; an en dash when missing or not finite."""
    return "–" if x is None or not np.isfinite(x) else f"{x:.{digits}f}"
