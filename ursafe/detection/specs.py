"""Detector specifications: ``NAME[:key=value,...][@static|@dynamic]`` and dual
detectors ``FAST,SLOW`` (paper §3.4).

A detector is an observer with a tuning, written ``NAME`` or
``NAME:key=value,key=value`` (e.g. ``ndob:beta=5``; list values in brackets,
``momentum:gain=[90,50,50,90,90,40]``). The spec string is the detector's label in
the thresholds file and in reports, so a fast and a slow tuning of the same
observer can run side by side (the paper's §3.4 suggestion). Parameters not given
come from the ``[observers.NAME]`` config table. The baseline of Eq. (38) is the
detector ``ur`` (needs ``current_target`` in every log). A suffix ``@dynamic`` (or
``@static``) chooses the detector's threshold kind (``momentum@dynamic``: bounds
growing with |qd| and |qdd|, :mod:`ursafe.detection.thresholds.dynamic`); without it the
kind of the thresholds file (``--threshold-kind``) applies.

A fast and a slow detector together (Haddadin et al. 2008, Li et al. 2019: a
band-pass and a low-pass signal) are written ``FAST,SLOW`` (:func:`parse_dual`);
each keeps its own thresholds and the dual detector ``FAST+SLOW`` fires at the
first detection of either (:func:`~ursafe.detection.events.combine_events`).
"""

from __future__ import annotations

import inspect
import json
from dataclasses import dataclass
from typing import Any

import numpy as np

from ursafe.detection.baseline import BASELINE_NAME
from ursafe.errors import InputError
from ursafe.observers import OBSERVERS
from ursafe.settings.choices import THRESHOLD_KINDS

__all__ = [
    "THRESHOLD_KINDS",
    "TUNING_KEYS",
    "DetectorSpec",
    "display_label",
    "parse_dual",
    "parse_spec",
]

#: Per observer, the parameters that are its tuning (the knob of the paper's figures):
#: a printed label always says them (:func:`display_label`).
TUNING_KEYS: dict[str, tuple[str, ...]] = {
    "ndob": ("beta",),
    "momentum": ("gain",),
    "sliding": ("S1",),
    "kalman": ("Q_tau",),
    "filtered": ("cutoff",),
    "bandpass": ("low", "high"),
}


@dataclass
class DetectorSpec:
    """A parsed detector spec: ``label`` (the spec string), observer ``name``,
    explicit parameter ``overrides``, threshold ``kind`` (None = the file's default)."""

    label: str
    name: str
    overrides: dict[str, Any]
    kind: str | None = None


def _split_top(s: str) -> list[str]:
    parts: list[str] = []
    depth = 0
    cur: list[str] = []
    for ch in s:
        if ch in "[(":
            depth += 1
        elif ch in "])":
            depth -= 1
        if ch == "," and depth == 0:
            parts.append("".join(cur))
            cur = []
        else:
            cur.append(ch)
    parts.append("".join(cur))
    return [p for p in (x.strip() for x in parts) if p]


def parse_spec(spec: str) -> DetectorSpec:
    """Parse ``NAME`` or ``NAME:key=value,...`` (values: JSON numbers/lists, else strings),
    optionally followed by ``@static`` or ``@dynamic`` (the threshold kind)."""
    spec = spec.strip()
    body, at, kind_text = spec.rpartition("@")
    kind: str | None = None
    if at:
        kind = kind_text.strip().lower()
        if kind not in THRESHOLD_KINDS:
            raise InputError(
                f"detector {spec!r}: unknown threshold kind {kind_text!r} after '@' "
                f"(choose {' or '.join(THRESHOLD_KINDS)})"
            )
    else:
        body = spec
    name, _, rest = body.partition(":")
    name = name.strip()
    if name != BASELINE_NAME and name not in OBSERVERS:
        raise InputError(
            f"unknown observer {name!r} in {spec!r}; choose one of: "
            f"{', '.join([*OBSERVERS, BASELINE_NAME])}"
        )
    overrides: dict[str, Any] = {}
    for item in _split_top(rest):
        key, eq, value = item.partition("=")
        if not eq or not key.strip():
            raise InputError(f"observer spec {spec!r}: expected key=value, got {item!r}")
        try:
            overrides[key.strip()] = json.loads(value)
        except json.JSONDecodeError:
            overrides[key.strip()] = value.strip()
    if name == BASELINE_NAME and overrides:
        raise InputError(f"the baseline detector {BASELINE_NAME!r} takes no parameters")
    return DetectorSpec(label=spec, name=name, overrides=overrides, kind=kind)


def parse_dual(text: str) -> list[str]:
    """Split a dual detector ``FAST,SLOW`` into its two detector specs.

    Commas inside brackets and commas followed by a ``key=value`` of the previous
    spec do not split: ``momentum:gain=[90,50,50,90,90,40],ndob:beta=5`` and
    ``bandpass:low=1,high=40,ndob:beta=5`` are two detectors each.
    """
    specs: list[str] = []
    for piece in _split_top(text):
        key = piece.split("=", 1)[0]
        if "=" in piece and ":" not in key and specs:
            specs[-1] += "," + piece  # a key=value of the previous spec
        else:
            specs.append(piece)
    if len(specs) != 2:
        raise InputError(
            f"dual detector {text!r}: expected FAST,SLOW (two detector specs), got {len(specs)}"
        )
    for sp in specs:
        parse_spec(sp)
    if specs[0] == specs[1]:
        raise InputError(f"dual detector {text!r}: the two detectors are the same")
    return specs


def _value_text(v: Any) -> str:
    """A parameter as a spec writes it: ``30``, ``0.01``, ``[90,50,50,90,90,40]``, ``lmi``."""
    if isinstance(v, list | tuple):
        items = [_value_text(x) for x in v]
        return items[0] if items and len(set(items)) == 1 else "[" + ",".join(items) + "]"
    if isinstance(v, bool) or not isinstance(v, int | float):
        return str(v)
    return f"{float(v):g}"


def _same(a: Any, b: Any) -> bool:
    try:
        x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        return bool(np.allclose(x, y, rtol=1e-12, atol=0.0))
    except (TypeError, ValueError):
        return bool(a == b)


def display_label(label: str, params: dict[str, Any] | None = None) -> str:
    """How a detector is printed: its label, and in brackets the parameters it ran with
    that the label does not say.

    The label (the key of the thresholds file and the reports, unchanged) names the
    parameters given in the spec; the others come from the config and are not visible
    in ``ndob``. Printed are the observer's tuning (:data:`TUNING_KEYS`, always) and any
    other parameter whose value differs from the observer's default (derived ones, such
    as the NDOB's computed ``xi`` and ``sigma2``, are not): ``ndob`` with the config's
    beta prints ``ndob (beta=30)``, ``ndob:beta=5`` prints as it is. A label that is not
    a detector spec (a dual ``FAST+SLOW``, ``combined``) or has no ``params`` is
    returned unchanged.
    """
    if not params:
        return label
    try:
        spec = parse_spec(label)
    except InputError:
        return label
    cls = OBSERVERS.get(spec.name)
    if cls is None:
        return label
    sig = inspect.signature(cls.__init__).parameters
    keys = TUNING_KEYS.get(spec.name, ())
    shown = []
    for k, v in params.items():
        if k in spec.overrides or k not in sig:
            continue
        default = sig[k].default
        if k in keys or (
            default is not inspect.Parameter.empty and default is not None and not _same(v, default)
        ):
            shown.append(f"{k}={_value_text(v)}")
    return f"{label} ({', '.join(shown)})" if shown else label
