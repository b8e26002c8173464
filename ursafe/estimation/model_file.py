"""The identified model: ``model.json`` (named standard parameters, gains, base estimates).

Format ``ursafe-model/1`` (documented in docs/formats.md)::

    {"schema": "ursafe-model/1", "robot": "ur10e", "urdf": "...", "method": "pc",
     "pi": [84 standard parameters, paper Eq. 3 order],
     "drive_gains": [6], "drive_gains_std": [6],
     "links": [{"link": 1, "Ixx": .., ..., "m": ..}, ...],
     "rotor_inertia": [6], "friction": [{"fv":..,"fc":..,"f0":..}, ...],
     "base": {"seed": 0, "n_samples": 50, "idx_base": [...], "names": [...],
              "values": [...], "std": [...]},
     "cond": .., "friction_eps": null or eps, "consistency": [...], "provenance": {...}}
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ursafe.errors import InputError
from ursafe.io import read_json, write_json
from ursafe.model.symbolic import EXTRA_NAMES, PARAMS_PER_LINK, RIGID_NAMES

SCHEMA = "ursafe-model/1"


@dataclass
class IdentifiedModel:
    """An identified dynamic model (result of ``ursafe estimate``)."""

    pi: np.ndarray
    drive_gains: np.ndarray
    method: str
    drive_gains_std: np.ndarray = field(default_factory=lambda: np.zeros(0))
    pi_b: np.ndarray = field(default_factory=lambda: np.zeros(0))
    pi_b_std: np.ndarray = field(default_factory=lambda: np.zeros(0))
    base_seed: int = 0
    base_samples: int = 50
    idx_base: list[int] = field(default_factory=list)
    base_names: list[str] = field(default_factory=list)
    cond: float = float("nan")
    friction_eps: float | None = None
    urdf: str | None = None
    robot: str = "ur10e"
    consistency: list[dict] = field(default_factory=list)
    provenance: dict[str, Any] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def n(self) -> int:
        return len(self.drive_gains)

    def to_dict(self) -> dict[str, Any]:
        n = self.n
        links, fr = [], []
        for i in range(n):
            b = PARAMS_PER_LINK * i
            d = {"link": i + 1}
            d.update({k: float(self.pi[b + j]) for j, k in enumerate(RIGID_NAMES)})
            links.append(d)
            fr.append({k: float(self.pi[b + 11 + j]) for j, k in enumerate(EXTRA_NAMES[1:])})
        return {
            "schema": SCHEMA,
            "robot": self.robot,
            "urdf": self.urdf,
            "method": self.method,
            "pi": self.pi,
            "drive_gains": self.drive_gains,
            "drive_gains_std": self.drive_gains_std,
            "links": links,
            "rotor_inertia": [float(self.pi[PARAMS_PER_LINK * i + 10]) for i in range(n)],
            "friction": fr,
            "friction_eps": self.friction_eps,
            "base": {
                "seed": self.base_seed,
                "n_samples": self.base_samples,
                "idx_base": self.idx_base,
                "names": self.base_names,
                "values": self.pi_b,
                "std": self.pi_b_std,
            },
            "cond": self.cond,
            "consistency": self.consistency,
            "provenance": self.provenance,
            **({"extra": self.extra} if self.extra else {}),
        }

    def save(self, path: str | os.PathLike[str]) -> None:
        write_json(path, self.to_dict())


#: Estimation methods whose result is physically consistent by construction (Eq. 7-8
#: LMIs, J, fv, fc >= 0); a file claiming one of them is checked on reading.
CONSISTENT_METHODS = frozenset({"pc"})
#: Round-off allowed on those constraints (the SDP meets them to ~1e-9).
CONSISTENCY_TOL = 1e-6


#: Plausibility of a model file's numbers (units of Eq. 3: kg, kg m, kg m^2, N m s/rad,
#: N m; N m/A): far beyond any industrial arm, so they only catch corruption.
MAX_PARAM = 1e5
MAX_DRIVE_GAIN = 1e4


def load_model(path: str | os.PathLike[str]) -> IdentifiedModel:
    """Read ``model.json``; a missing key or a wrong shape is an :class:`InputError`."""
    p = Path(path)
    d = read_json(p, "model file")
    if not isinstance(d, dict):
        raise InputError(f"{p}: not a model file (expected a JSON object)")
    if d.get("schema", SCHEMA) != SCHEMA:
        raise InputError(f"{p}: unknown model schema {d.get('schema')!r} (expected {SCHEMA!r})")
    for key in ("pi", "drive_gains"):
        if key not in d:
            raise InputError(f"{p}: model file lacks {key!r}")
    try:
        pi = np.asarray(d["pi"], dtype=float)
        gains = np.asarray(d["drive_gains"], dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{p}: 'pi' and 'drive_gains' must be lists of numbers") from None
    if gains.ndim != 1 or pi.shape != (PARAMS_PER_LINK * gains.size,):
        raise InputError(
            f"{p}: 'pi' has shape {pi.shape}, expected ({PARAMS_PER_LINK * gains.size},)"
            f" for {gains.size} drive gains"
        )
    if not (np.all(np.isfinite(pi)) and np.all(np.isfinite(gains))):
        raise InputError(f"{p}: non-finite values in 'pi' or 'drive_gains'")
    big = np.flatnonzero(np.abs(pi) > MAX_PARAM)
    if big.size:
        k = int(big[0])
        raise InputError(
            f"{p}: parameter {k} (link {k // PARAMS_PER_LINK + 1}, entry "
            f"{k % PARAMS_PER_LINK + 1} of Eq. 3) is {pi[k]:.4g}, beyond +-{MAX_PARAM:g}: "
            "not a robot's parameter (an identification from corrupted data?)"
        )
    if np.any(gains > MAX_DRIVE_GAIN):
        raise InputError(
            f"{p}: drive gains {gains.tolist()} beyond {MAX_DRIVE_GAIN:g} N m/A are implausible"
        )
    if np.any(gains <= 0):
        raise InputError(f"{p}: drive gains must be > 0, got {gains.tolist()}")
    eps = d.get("friction_eps")
    if eps is not None:
        try:
            eps = float(eps)
        except (TypeError, ValueError):
            raise InputError(f"{p}: 'friction_eps' must be a number or null") from None
        if not np.isfinite(eps) or eps < 0:
            raise InputError(f"{p}: 'friction_eps' must be >= 0, got {eps}")
        eps = eps or None
    urdf = d.get("urdf")
    if urdf is not None and (not isinstance(urdf, str) or not urdf):
        raise InputError(f"{p}: 'urdf' must be a path or null, got {urdf!r}")
    method = str(d.get("method", "unknown"))
    if method.split("+")[0] in CONSISTENT_METHODS:
        from ursafe.estimation.consistency import consistency_report

        n = gains.size
        if pi.size == 14 * n:
            for r in consistency_report(pi, n):
                i = r["link"]
                bad = [f"{k} = {r[k]:.4g}" for k in ("J", "fv", "fc") if r[k] < -CONSISTENCY_TOL]
                kind = str((d.get("provenance") or {}).get("consistency") or "physical")
                eq, key = ("7", "min_eig_eq7") if kind == "semi-physical" else ("8", "min_eig_eq8")
                if r[key] < -CONSISTENCY_TOL:
                    bad.insert(0, f"an Eq. {eq} eigenvalue {r[key]:.4g}")
                if bad:
                    raise InputError(
                        f"{p}: method {method!r} promises physically consistent parameters, but "
                        f"link {i} has {', '.join(bad)} (a negative mass or inertia, or negative "
                        "friction): the file was altered or corrupted"
                    )
    base = d.get("base") or {}
    return IdentifiedModel(
        pi=pi,
        drive_gains=gains,
        method=method,
        drive_gains_std=np.asarray(d.get("drive_gains_std") or [], dtype=float),
        pi_b=np.asarray(base.get("values") or [], dtype=float),
        pi_b_std=np.asarray(base.get("std") or [], dtype=float),
        base_seed=int(base.get("seed", 0)),
        base_samples=int(base.get("n_samples", 50)),
        idx_base=list(base.get("idx_base") or []),
        base_names=list(base.get("names") or []),
        cond=float(d.get("cond") or float("nan")),
        friction_eps=eps,
        urdf=urdf,
        robot=str(d.get("robot", "ur10e")),
        consistency=list(d.get("consistency") or []),
        provenance=dict(d.get("provenance") or {}),
        extra=dict(d.get("extra") or {}),
    )
