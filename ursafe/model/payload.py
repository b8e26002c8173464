"""Payload on the flange as inertial parameters added to the last link."""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from numpy.typing import ArrayLike

from ursafe.errors import InputError
from ursafe.model.urdf import Inertial

if TYPE_CHECKING:
    from ursafe.model.robot import Robot

__all__ = [
    "Payload",
    "log_payload",
    "payload_attrs",
    "payload_params",
    "sample_payload",
    "with_payload",
]


def payload_params(
    mass: float,
    com: ArrayLike = (0.0, 0.0, 0.0),
    inertia_com: np.ndarray | None = None,
    tool_R: np.ndarray | None = None,
    tool_p: np.ndarray | None = None,
) -> np.ndarray:
    """Ten inertial parameters of a payload, in the last link's frame (paper Eq. 3 order).

    Parameters
    ----------
    mass : kg
    com : centre of mass in the tool frame (m)
    inertia_com : 3x3 inertia about the centre of mass, tool-frame axes (default: a point mass)
    tool_R, tool_p : the tool frame in the last link frame (default: identity, as for the
        UR10e's tool0 in wrist_3_link)

    Returns
    -------
    (10,) [Ixx Ixy Ixz Iyy Iyz Izz hx hy hz m] to add to the last link's parameters.
    """
    if not np.isfinite(mass) or mass < 0:
        raise ValueError(f"payload mass must be finite and >= 0, got {mass}")
    R = np.eye(3) if tool_R is None else np.asarray(tool_R, dtype=float)
    p = np.zeros(3) if tool_p is None else np.asarray(tool_p, dtype=float)
    inertia = np.zeros((3, 3)) if inertia_com is None else np.asarray(inertia_com, dtype=float)
    body = Inertial(float(mass), np.asarray(com, dtype=float), inertia)
    return body.transformed(R, p).params()


@dataclass(frozen=True)
class Payload:
    """A payload on the tool flange, as a UR controller declares it.

    Attributes
    ----------
    mass : float
        Mass [kg] (0 = no payload).
    com : ndarray (3,)
        Centre of mass in the tool frame (``tool0``, UR's ``payload_cog``) [m].
    inertia : ndarray (3, 3) or None
        Inertia about the centre of mass, tool-frame axes [kg m^2] (None: a point mass).
    source : str
        Where it was read: ``"log"``, ``"cli"``, ``"config"``, ``"rtde"``, ``"none"``.
    """

    mass: float = 0.0
    com: tuple[float, ...] = (0.0, 0.0, 0.0)
    inertia: Any = None
    source: str = "none"

    def __post_init__(self) -> None:
        m = float(self.mass)
        if not np.isfinite(m) or m < 0 or m > MAX_PAYLOAD_KG:
            raise InputError(
                f"payload ({self.source}): mass must be finite and in [0, {MAX_PAYLOAD_KG}] kg, "
                f"got {m:g}"
            )
        com = np.asarray(self.com, dtype=float).reshape(-1)
        if com.shape != (3,) or not np.all(np.isfinite(com)) or np.max(np.abs(com)) > MAX_COM_M:
            raise InputError(
                f"payload ({self.source}): centre of mass must be 3 finite values within "
                f"{MAX_COM_M} m of the flange, got {com.tolist()}"
            )
        object.__setattr__(self, "mass", m)
        object.__setattr__(self, "com", tuple(float(x) for x in com))
        if self.inertia is not None:
            inert = np.asarray(self.inertia, dtype=float)
            if inert.shape == (6,):  # UR's [Ixx, Iyy, Izz, Ixy, Ixz, Iyz]
                a = inert
                inert = np.array([[a[0], a[3], a[4]], [a[3], a[1], a[5]], [a[4], a[5], a[2]]])
            if inert.shape != (3, 3) or not np.all(np.isfinite(inert)):
                raise InputError(
                    f"payload ({self.source}): inertia must be 3x3 (or UR's 6 values "
                    f"Ixx Iyy Izz Ixy Ixz Iyz), got shape {inert.shape}"
                )
            inert = 0.5 * (inert + inert.T)
            if np.min(np.linalg.eigvalsh(inert)) < -1e-9:
                raise InputError(f"payload ({self.source}): inertia is not positive semi-definite")
            object.__setattr__(self, "inertia", tuple(tuple(float(x) for x in r) for r in inert))

    @property
    def is_none(self) -> bool:
        """True for no payload (mass 0)."""
        return self.mass == 0.0

    def params(
        self, tool_R: np.ndarray | None = None, tool_p: np.ndarray | None = None
    ) -> np.ndarray:
        """Its ten inertial parameters in the last link's frame (:func:`payload_params`)."""
        inertia = None if self.inertia is None else np.asarray(self.inertia)
        return payload_params(self.mass, self.com, inertia, tool_R, tool_p)

    def same_as(self, other: Payload, mass_tol: float = 0.05, com_tol: float = 0.005) -> bool:
        """Equal within ``mass_tol`` kg and ``com_tol`` m (what a controller rounds to)."""
        return abs(self.mass - other.mass) <= mass_tol and (
            self.mass == 0.0 or float(np.max(np.abs(np.subtract(self.com, other.com)))) <= com_tol
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form (``{"mass", "com", "inertia", "source"}``)."""
        return {
            "mass": self.mass,
            "com": list(self.com),
            "inertia": None if self.inertia is None else [list(r) for r in self.inertia],
            "source": self.source,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | None, source: str = "file") -> Payload:
        """Inverse of :meth:`to_dict` (None or ``{}``: no payload)."""
        if not d:
            return cls(source="none")
        return cls(
            float(d.get("mass", 0.0)),
            tuple(d.get("com") or (0.0, 0.0, 0.0)),
            d.get("inertia"),
            str(d.get("source", source)),
        )

    def describe(self) -> str:
        """One-line text, e.g. ``5 kg at (0.06, 0.04, 0.05) m``."""
        if self.is_none:
            return "no payload"
        c = ", ".join(f"{x:.3g}" for x in self.com)
        extra = ", with inertia" if self.inertia is not None else ""
        return f"{self.mass:.4g} kg at ({c}) m{extra}"


#: Largest payload mass accepted [kg] (the UR30's rated 30 kg with a margin).
MAX_PAYLOAD_KG = 50.0
#: Largest centre-of-mass offset from the flange accepted [m].
MAX_COM_M = 2.0


def _json_vector(value: Any, where: str, name: str) -> Any:
    if value is None:
        return None
    if isinstance(value, str):
        try:
            return json.loads(value)
        except ValueError:
            raise InputError(f"{where}: attribute {name!r} is not JSON ({value!r})") from None
    return np.asarray(value, dtype=float).tolist()


class DeclaresPayload(Protocol):
    """What :func:`log_payload` reads of a log: an :class:`~ursafe.experiment.log.Log`
    (declared here, as the model stage does not import the experiment stage)."""

    @property
    def payload_mass(self) -> float: ...
    @property
    def attrs(self) -> Mapping[str, Any]: ...


def log_payload(log: DeclaresPayload, where: str = "log") -> Payload:
    """The payload a log declares: ``payload_mass`` and the ``payload_com`` and
    ``payload_inertia`` attributes (docs/log-format.md).

    A log that declares no ``payload_com`` has its mass at the flange (the tool frame
    origin); one with mass 0 has no payload.
    """
    mass = float(getattr(log, "payload_mass", 0.0) or 0.0)
    attrs = getattr(log, "attrs", None) or {}
    com = _json_vector(attrs.get("payload_com"), where, "payload_com")
    inertia = _json_vector(attrs.get("payload_inertia"), where, "payload_inertia")
    try:
        return Payload(mass, tuple(com) if com is not None else (0.0, 0.0, 0.0), inertia, "log")
    except (TypeError, ValueError) as exc:
        raise InputError(f"{where}: payload attributes: {exc}") from None


def sample_payload(sample: Mapping[str, Any], source: str = "rtde") -> Payload | None:
    """The payload a controller sample reports (its ``payload_mass``, ``payload_com``,
    ``payload_inertia`` fields: RTDE's ``payload``, ``payload_cog``,
    ``payload_inertia``); None when it has none or an implausible one (an all-zero
    inertia is "not configured")."""
    mass = sample.get("payload_mass")
    try:
        if mass is None or not np.isfinite(float(mass)):
            return None
        com = sample.get("payload_com")
        inertia = sample.get("payload_inertia")
        if inertia is not None and not np.any(np.asarray(inertia, dtype=float)):
            inertia = None
        c = (0.0, 0.0, 0.0) if com is None else tuple(float(x) for x in np.asarray(com, float))
        return Payload(
            float(mass),
            c,
            None if inertia is None else np.asarray(inertia, dtype=float).tolist(),
            source,
        )
    except (InputError, TypeError, ValueError):
        return None


def payload_attrs(p: Payload) -> dict[str, str]:
    """The root attributes (besides ``payload_mass``) that declare ``p`` in a log."""
    if p.is_none:
        return {}
    out = {"payload_com": json.dumps(list(p.com))}
    if p.inertia is not None:
        out["payload_inertia"] = json.dumps([list(r) for r in p.inertia])
    return out


def with_payload(pi: np.ndarray, robot: Robot, payload: Payload) -> np.ndarray:
    """``pi`` with the payload's ten parameters added to the last link (paper Eq. 3)."""
    out = np.array(pi, dtype=float)
    if payload.is_none:
        return out
    per = out.size // int(robot.n)
    last = per * (int(robot.n) - 1)
    chain = getattr(robot, "chain", None)
    out[last : last + 10] += payload.params(
        getattr(chain, "tool_R", None), getattr(chain, "tool_p", None)
    )
    return out
