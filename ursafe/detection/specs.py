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
growing with |qd| and |qdd|, :mod:`ursafe.detection.dynamic`); without it the
kind of the thresholds file (``--threshold-kind``) applies.

A fast and a slow detector together (Haddadin et al. 2008, Li et al. 2019: a
band-pass and a low-pass signal) are written ``FAST,SLOW`` (:func:`parse_dual`);
each keeps its own thresholds and the dual detector ``FAST+SLOW`` fires at the
first detection of either (:func:`~ursafe.detection.events.combine_events`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

from ursafe.detection.baseline import BASELINE_NAME
from ursafe.errors import InputError
from ursafe.observers import OBSERVERS

__all__ = ["THRESHOLD_KINDS", "DetectorSpec", "parse_dual", "parse_spec"]

THRESHOLD_KINDS = ("static", "dynamic")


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
