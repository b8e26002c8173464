"""The thresholds file (``ursafe-thresholds/1``, JSON): its one reader.

``{"schema", "model", "model_sha256", "friction_eps", "logs", "margin",
"abs_margin", "warmup", "detectors": {label: {"observer", "params", "lower",
"upper", "min", "max", "margin", "abs_margin", "n_samples"}}}`` -- ``params`` are
the observer's resolved parameters (e.g. the NDOB's computed xi and sigma2), so
``detect`` rebuilds exactly the observer the bounds were made with. Optional:
``"threshold_kind"``, ``"dual": [[FAST, SLOW], ...]``, and per detector
``"kind": "dynamic"`` with ``"dynamic": {"coef_upper", "coef_lower", "qdd_cutoff"}``
(its ``lower`` / ``upper`` are then the static bounds of the same data). A detector's
entry is read and written by :class:`~ursafe.detection.thresholds.bounds.Thresholds`
(``from_dict`` / ``to_dict``); the document is made by
:func:`~ursafe.detection.thresholds.fit.build_thresholds` and written with
:func:`ursafe.io.write_json`.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from ursafe.detection.baseline import BASELINE_NAME
from ursafe.detection.thresholds.bounds import Thresholds
from ursafe.errors import InputError
from ursafe.io import read_json
from ursafe.observers import OBSERVERS

__all__ = ["MAX_BOUND", "THRESHOLDS_SCHEMA", "parse_thresholds", "read_thresholds"]

THRESHOLDS_SCHEMA = "ursafe-thresholds/1"

#: The largest plausible threshold [N m] (UR arms' joint torques are below ~1000 N m):
#: a bound beyond it is a corrupt file, not a tuning.
MAX_BOUND = 1e4


def read_thresholds(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read and check a thresholds file; returns the document with
    ``detectors[label]`` replaced by :class:`Thresholds` objects."""
    p = Path(path)
    return parse_thresholds(read_json(p, "thresholds file"), p)


def parse_thresholds(d: Any, p: str | os.PathLike[str] = "thresholds") -> dict[str, Any]:
    """Check a thresholds document (as :func:`build_thresholds` returns it or a file holds
    it, ``p`` naming it in errors); ``detectors[label]`` become :class:`Thresholds`."""
    if not isinstance(d, dict) or d.get("schema") != THRESHOLDS_SCHEMA:
        raise InputError(f"{p}: not a thresholds file (schema {THRESHOLDS_SCHEMA!r} expected)")
    dets = d.get("detectors")
    if not isinstance(dets, dict) or not dets:
        raise InputError(f"{p}: no detectors in the thresholds file")
    fe = d.get("friction_eps")
    if fe is not None and (
        isinstance(fe, bool) or not isinstance(fe, int | float) or not np.isfinite(fe) or fe < 0
    ):
        raise InputError(f"{p}: 'friction_eps' must be a number >= 0 or null, got {fe!r}")
    parsed = {}
    for label, entry in dets.items():
        if not isinstance(entry, dict):
            raise InputError(f"{p}: detector {label!r} is not an object")
        th = Thresholds.from_dict(entry, where=f"{p}: detector {label!r}")
        lo, hi = np.asarray(th.lower, dtype=float), np.asarray(th.upper, dtype=float)
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise InputError(f"{p}: detector {label!r} has non-finite bounds")
        if np.any(np.abs(np.concatenate([lo, hi])) > MAX_BOUND):
            raise InputError(
                f"{p}: detector {label!r} has a bound beyond +-{MAX_BOUND:g} N m "
                f"(lower {lo.tolist()}, upper {hi.tolist()}): no estimate could cross it"
            )
        if np.any(lo >= hi):
            j = int(np.argmax(lo >= hi))
            raise InputError(
                f"{p}: detector {label!r} joint {j + 1}: lower bound {lo[j]:g} >= upper {hi[j]:g}"
            )
        name = entry.get("observer")
        if name != BASELINE_NAME and name not in OBSERVERS:
            raise InputError(f"{p}: detector {label!r} has unknown observer {name!r}")
        if not isinstance(entry.get("params", {}), dict):
            raise InputError(f"{p}: detector {label!r}: 'params' must be an object")
        parsed[label] = th
    dual = d.get("dual", [])
    if not isinstance(dual, list) or any(
        not isinstance(pair, list) or len(pair) != 2 or any(lab not in parsed for lab in pair)
        for pair in dual
    ):
        raise InputError(f"{p}: 'dual' must be a list of [FAST, SLOW] detector labels of the file")
    out = dict(d)
    out["detectors"] = parsed
    out["_path"] = str(p)
    return out
