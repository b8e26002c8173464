"""Read a URDF into a serial chain of revolute joints.

Fixed joints are folded: those before the first revolute joint into its
placement, those after a moving link (flange, tool frames) into that link,
with any inertia they carry merged into the moving link. The result is
:class:`Chain`, the purely numerical description that the symbolic
derivation (:mod:`ursafe.model.symbolic`) consumes.
"""

from __future__ import annotations

import hashlib
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ursafe.errors import InputError


def rpy_to_matrix(rpy: np.ndarray) -> np.ndarray:
    """URDF fixed-axis roll-pitch-yaw: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


@dataclass
class Inertial:
    """Rigid-body inertia of one link in its own frame.

    Attributes
    ----------
    mass : float
    com : (3,) centre of mass in the link frame
    inertia_com : (3, 3) inertia tensor about the centre of mass, link-frame axes
    """

    mass: float
    com: np.ndarray
    inertia_com: np.ndarray

    @staticmethod
    def zero() -> Inertial:
        return Inertial(0.0, np.zeros(3), np.zeros((3, 3)))

    def about_origin(self) -> np.ndarray:
        """Inertia about the link-frame origin (parallel axis theorem)."""
        c = self.com
        return self.inertia_com + self.mass * (c @ c * np.eye(3) - np.outer(c, c))

    def params(self) -> np.ndarray:
        """The 10 inertial parameters [Ixx Ixy Ixz Iyy Iyz Izz hx hy hz m] (paper Eq. 3)."""
        io = self.about_origin()
        h = self.mass * self.com
        return np.array([io[0, 0], io[0, 1], io[0, 2], io[1, 1], io[1, 2], io[2, 2], *h, self.mass])

    def transformed(self, R: np.ndarray, p: np.ndarray) -> Inertial:
        """This body expressed in a parent frame where the body frame sits at (R, p)."""
        return Inertial(self.mass, R @ self.com + p, R @ self.inertia_com @ R.T)

    def __add__(self, other: Inertial) -> Inertial:
        m = self.mass + other.mass
        if m == 0.0:
            return Inertial.zero()
        c = (self.mass * self.com + other.mass * other.com) / m
        ia = Inertial(self.mass, self.com, self.inertia_com).about_origin()
        ib = Inertial(other.mass, other.com, other.inertia_com).about_origin()
        i_o = ia + ib
        i_c = i_o - m * (c @ c * np.eye(3) - np.outer(c, c))
        return Inertial(m, c, i_c)


@dataclass
class Joint:
    """One revolute joint of the serial chain.

    ``R``, ``p`` place the joint frame in the previous moving frame (for the first
    joint, in the base frame) at q = 0; the child link frame is the joint frame
    rotated by q about ``axis``.
    """

    name: str
    child: str
    R: np.ndarray
    p: np.ndarray
    axis: np.ndarray
    lower: float
    upper: float
    velocity: float
    effort: float


@dataclass
class Chain:
    """A serial chain of revolute joints read from a URDF."""

    name: str
    joints: list[Joint]
    inertials: list[Inertial]
    #: tool frame (e.g. tool0) in the last link frame
    tool_R: np.ndarray = field(default_factory=lambda: np.eye(3))
    tool_p: np.ndarray = field(default_factory=lambda: np.zeros(3))
    tool_name: str = ""
    source: str = ""
    sha256: str = ""

    @property
    def n(self) -> int:
        return len(self.joints)

    @property
    def joint_names(self) -> list[str]:
        return [j.name for j in self.joints]


def _floats(text: str | None, n: int, where: str, default: str) -> np.ndarray:
    raw = (text if text is not None else default).split()
    try:
        vals = np.array([float(v) for v in raw])
    except ValueError:
        raise InputError(f"{where}: not numbers: {text!r}") from None
    if vals.shape != (n,) or not np.all(np.isfinite(vals)):
        raise InputError(f"{where}: expected {n} finite numbers, got {text!r}")
    return vals


def _origin(el: ET.Element, where: str) -> tuple[np.ndarray, np.ndarray]:
    org = el.find("origin")
    if org is None:
        return np.eye(3), np.zeros(3)
    xyz = _floats(org.get("xyz"), 3, f"{where} <origin xyz>", "0 0 0")
    rpy = _floats(org.get("rpy"), 3, f"{where} <origin rpy>", "0 0 0")
    return rpy_to_matrix(rpy), xyz


def _attr_float(el: ET.Element, name: str, where: str, default: float | None = None) -> float:
    v = el.get(name)
    if v is None:
        if default is None:
            raise InputError(f"{where}: missing attribute {name!r}")
        return default
    try:
        x = float(v)
    except ValueError:
        raise InputError(f"{where}: attribute {name}={v!r} is not a number") from None
    if not np.isfinite(x):
        raise InputError(f"{where}: attribute {name}={v!r} is not finite")
    return x


def _inertial(link: ET.Element, where: str) -> Inertial | None:
    el = link.find("inertial")
    if el is None:
        return None
    R, p = _origin(el, f"{where} <inertial>")
    mass_el = el.find("mass")
    inertia_el = el.find("inertia")
    if mass_el is None:
        raise InputError(f"{where} <inertial>: missing <mass>")
    if inertia_el is None:
        raise InputError(f"{where} <inertial>: missing <inertia>")
    m = _attr_float(mass_el, "value", f"{where} <mass>")
    if m < 0:
        raise InputError(f"{where} <mass>: negative mass {m}")
    w = f"{where} <inertia>"
    ixx, ixy, ixz, iyy, iyz, izz = (
        _attr_float(inertia_el, k, w) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
    )
    tensor = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    return Inertial(m, p, R @ tensor @ R.T)


def load_urdf(path: str | os.PathLike[str]) -> Chain:
    """Parse a URDF file into a :class:`Chain`.

    Raises
    ------
    InputError
        If the file does not parse, or is not a serial chain of revolute and fixed
        joints, or a moving link lacks an ``<inertial>``; the message names the
        file and the element.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise InputError(f"{path}: URDF file not found") from None
    try:
        root = ET.fromstring(data)
    except ET.ParseError as exc:
        raise InputError(f"{path}: malformed URDF (XML error: {exc})") from None
    if root.tag != "robot":
        raise InputError(f"{path}: root element is <{root.tag}>, expected <robot>")
    try:
        chain = _build_chain(root)
    except InputError as exc:
        raise InputError(f"{path}: {exc}") from None
    chain.source = str(path)
    chain.sha256 = hashlib.sha256(data).hexdigest()
    return chain


def _build_chain(root: ET.Element) -> Chain:
    links = {}
    for el in root.findall("link"):
        name = el.get("name")
        if not name:
            raise InputError("a <link> has no name")
        if name in links:
            raise InputError(f"duplicate <link name={name!r}>")
        links[name] = el
    if not links:
        raise InputError("no <link> elements")
    joints_by_parent: dict[str, list[ET.Element]] = {}
    children = set()
    for el in root.findall("joint"):
        jname = el.get("name", "?")
        jtype = el.get("type")
        where = f"<joint name={jname!r}>"
        if jtype not in ("revolute", "continuous", "fixed"):
            raise InputError(f"{where}: type {jtype!r} is not supported (revolute or fixed only)")
        parent = el.find("parent")
        child = el.find("child")
        if parent is None or child is None or not parent.get("link") or not child.get("link"):
            raise InputError(f"{where}: missing <parent link> or <child link>")
        for lk in (parent.get("link"), child.get("link")):
            if lk not in links:
                raise InputError(f"{where}: refers to unknown link {lk!r}")
        if child.get("link") in children:
            raise InputError(f"{where}: link {child.get('link')!r} has two parents")
        children.add(child.get("link"))
        joints_by_parent.setdefault(parent.get("link"), []).append(el)
    roots = [name for name in links if name not in children]
    if len(roots) != 1:
        raise InputError(f"expected one root link, found {roots}")
    # walk the chain
    cur = roots[0]
    R_acc, p_acc = np.eye(3), np.zeros(3)  # pending fixed transform since the last moving frame
    joints: list[Joint] = []
    inertials: list[Inertial] = []
    tool_name = ""
    while True:
        outs = joints_by_parent.get(cur, [])
        if not outs:
            break
        if len(outs) > 1:
            names = [o.get("name") for o in outs]
            raise InputError(
                f"<link name={cur!r}> branches into joints {names}: not a serial chain"
            )
        el = outs[0]
        jname = el.get("name", "?")
        where = f"<joint name={jname!r}>"
        child = el.find("child").get("link")  # type: ignore[union-attr]
        R, p = _origin(el, where)
        Rj, pj = R_acc @ R, R_acc @ p + p_acc
        if el.get("type") == "fixed":
            R_acc, p_acc = Rj, pj
            inert = _inertial(links[child], f"<link name={child!r}>")
            if inert is not None and inert.mass > 0 and joints:
                inertials[-1] = inertials[-1] + inert.transformed(Rj, pj)
            tool_name = child
        else:
            axis = _floats(
                el.find("axis").get("xyz") if el.find("axis") is not None else None,
                3,
                f"{where} <axis xyz>",
                "1 0 0",
            )
            nrm = np.linalg.norm(axis)
            if nrm == 0:
                raise InputError(f"{where} <axis>: zero axis")
            axis = axis / nrm
            lim = el.find("limit")
            if el.get("type") == "revolute" and lim is None:
                raise InputError(f"{where}: revolute joint without <limit>")
            lw = f"{where} <limit>"
            lower = _attr_float(lim, "lower", lw, -np.inf) if lim is not None else -np.inf
            upper = _attr_float(lim, "upper", lw, np.inf) if lim is not None else np.inf
            vel = _attr_float(lim, "velocity", lw, np.inf) if lim is not None else np.inf
            eff = _attr_float(lim, "effort", lw, np.inf) if lim is not None else np.inf
            if lower > upper:
                raise InputError(f"{lw}: lower {lower} > upper {upper}")
            inert = _inertial(links[child], f"<link name={child!r}>")
            if inert is None:
                raise InputError(f"<link name={child!r}> (moved by {jname!r}) has no <inertial>")
            joints.append(Joint(jname, child, Rj, pj, axis, lower, upper, vel, eff))
            inertials.append(inert)
            R_acc, p_acc = np.eye(3), np.zeros(3)
            tool_name = child
        cur = child
    if not joints:
        raise InputError("no revolute joints: nothing to move")
    return Chain(
        name=root.get("name", "robot"),
        joints=joints,
        inertials=inertials,
        tool_R=R_acc,
        tool_p=p_acc,
        tool_name=tool_name,
    )
