"""Checks of the drive-gain experiment's two logs before any gain is computed.

The payload experiment (paper Eq. 9-10) needs two runs of the same trajectory, one
without and one with a payload of known mass. A wrong pair does not fail, it gives
wrong gains: the same log twice (no payload signal at all), the two swapped (a payload
of negative mass: negative gains), a mass or centre of mass that is not the one the
loaded log records. Each of these is an :class:`~ursafe.errors.InputError` with one
line naming the files. (A pair whose mistake only the data show is caught later by
:func:`ursafe.estimation.gain_prior.check_against_prior`.)
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ursafe.errors import InputError

if TYPE_CHECKING:
    from ursafe.experiment.log import Log

#: tolerance of the mass comparison [kg] and of the centre of mass [m]
MASS_TOL = 1e-3
COM_TOL = 1e-3


def log_payload_com(log: Log) -> list[float] | None:
    """The centre of mass a log records (attribute ``payload_com``, or RTDE ``payload_cog``)."""
    attrs = getattr(log, "attrs", {}) or {}
    for key in ("payload_com", "payload_cog"):
        v = attrs.get(key)
        if v is None:
            continue
        try:
            val = json.loads(v) if isinstance(v, str) else v
            com = [float(x) for x in val]
        except (TypeError, ValueError):
            continue
        if len(com) == 3 and all(math.isfinite(x) for x in com):
            return com
    return None


def check_pair(
    unloaded: Any,
    loaded: Any,
    unloaded_name: str | os.PathLike[str],
    loaded_name: str | os.PathLike[str],
    payload_mass: float,
    payload_com: list[float] | None = None,
) -> list[float] | None:
    """Check the unloaded / loaded pair; return the payload's centre of mass to use.

    The centre of mass is the one given (``payload_com``) or, when none is, the one the
    loaded log records; a given one that contradicts the log's is an error.
    """
    un, ln = str(unloaded_name), str(loaded_name)
    pair = f"{un} / {ln}"
    try:
        same = Path(un).resolve() == Path(ln).resolve()
    except OSError:
        same = un == ln
    if same:
        raise InputError(f"drive gains: {un} is given as both the unloaded and the loaded log")
    if _same_data(unloaded, loaded):
        raise InputError(
            f"drive gains: {pair} hold identical data (the same log twice): no payload signal"
        )
    mu = float(getattr(unloaded, "payload_mass", 0.0) or 0.0)
    ml = float(getattr(loaded, "payload_mass", 0.0) or 0.0)
    if mu > 0 and ml <= 0:
        raise InputError(
            f"drive gains: {un} records a payload of {mu:g} kg and {ln} none: the unloaded"
            " and loaded logs are swapped"
        )
    if mu > 0:
        raise InputError(f"drive gains: the unloaded log {un} records a payload of {mu:g} kg")
    if ml > 0 and abs(ml - payload_mass) > MASS_TOL * max(1.0, payload_mass):
        raise InputError(
            f"drive gains: {ln} records a payload of {ml:g} kg, but the payload mass given"
            f" is {payload_mass:g} kg"
        )
    recorded = log_payload_com(loaded)
    if payload_com is None:
        return recorded
    com = [float(x) for x in payload_com]
    if recorded is not None and np.max(np.abs(np.subtract(com, recorded))) > COM_TOL:
        raise InputError(
            f"drive gains: {ln} records the payload's centre of mass at"
            f" {', '.join(f'{x:g}' for x in recorded)} m, but"
            f" {', '.join(f'{x:g}' for x in com)} m is given"
        )
    return com


def _same_data(a: Any, b: Any) -> bool:
    qa, qb = np.asarray(a.q), np.asarray(b.q)
    if qa.shape != qb.shape:
        return False
    ca, cb = np.asarray(a.current), np.asarray(b.current)
    return bool(np.array_equal(qa, qb) and np.array_equal(ca, cb))


def parse_com(text: str | None, where: str = "--payload-com") -> list[float] | None:
    """``"x,y,z"`` in m -> [x, y, z]; None or "" -> None."""
    if text is None or str(text).strip() == "":
        return None
    try:
        vals = [float(x) for x in str(text).split(",")]
    except ValueError:
        raise InputError(f"{where}: expected x,y,z in m, got {text!r}") from None
    if len(vals) != 3 or not all(math.isfinite(x) and abs(x) <= 2.0 for x in vals):
        raise InputError(f"{where}: expected 3 finite numbers within 2 m, got {text!r}")
    return vals


def parse_inertia(text: str | None, where: str = "--payload-inertia") -> np.ndarray | None:
    """``"Ixx,Iyy,Izz[,Ixy,Ixz,Iyz]"`` [kg m^2] about the centre of mass -> 3x3."""
    if text is None or str(text).strip() == "":
        return None
    try:
        v = [float(x) for x in str(text).split(",")]
    except ValueError:
        raise InputError(f"{where}: expected Ixx,Iyy,Izz[,Ixy,Ixz,Iyz], got {text!r}") from None
    if len(v) not in (3, 6) or not all(math.isfinite(x) for x in v):
        raise InputError(f"{where}: expected 3 or 6 numbers, got {text!r}")
    xy, xz, yz = v[3:] if len(v) == 6 else (0.0, 0.0, 0.0)
    inertia = np.array([[v[0], xy, xz], [xy, v[1], yz], [xz, yz, v[2]]])
    if np.min(np.linalg.eigvalsh(inertia)) < 0:
        raise InputError(f"{where}: the inertia {text!r} is not positive semi-definite")
    return inertia
