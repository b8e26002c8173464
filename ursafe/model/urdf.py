"""Read a URDF (a tree of links) into a serial chain of revolute joints.

The chain runs from the root link to a tip (the end of the only chain of moving
joints, or a link the user names). Fixed joints are folded: those before the first
revolute joint into its placement, the others (flange, tool frames, sensor frames,
leaf branches such as UR's ``base`` or ``world``) into the moving link that carries
them, with any inertia they hold merged into it and their frames kept by name. The result is
:class:`Chain`, the purely numerical description that the symbolic
derivation (:mod:`ursafe.model.symbolic`) consumes.
"""

from __future__ import annotations

import hashlib
import os
import xml.etree.ElementTree as ET
from collections.abc import Callable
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
    #: every link of the URDF: (moving link index 1..n, 0 = base; R, p in that link's frame)
    frames: dict[str, tuple[int, np.ndarray, np.ndarray]] = field(default_factory=dict)
    #: moving joints off the chain (a ``tip`` was chosen), locked at q = 0 and merged
    locked_joints: list[str] = field(default_factory=list)
    #: True when a ``tip`` other than the default chose the chain (it is part of the hash)
    tip_chosen: bool = False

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


def load_urdf(path: str | os.PathLike[str], tip: str | None = None) -> Chain:
    """Parse a URDF file into a :class:`Chain`.

    The URDF is a tree. The chain runs from its root link to a tip: by default the
    end of the only chain of moving (revolute, continuous) joints, or the link
    ``tip``. Fixed joints are merged into their parent link (their inertia added,
    their frames kept in :attr:`Chain.frames`); leaf branches without moving joints
    are folded the same way; moving joints off the chosen root-to-tip path (only
    when ``tip`` is given) are locked at q = 0 and folded likewise.

    Parameters
    ----------
    path : the URDF file
    tip : the link the chain ends at (it also becomes the tool frame); None: the
        default tip, with the tool frame ``tool0`` when the last moving link carries
        one, else the end of its single chain of fixed joints

    Raises
    ------
    InputError
        If the file does not parse, has two branches of moving joints (and no
        ``tip``), an unknown ``tip``, an unsupported joint type on the chain, or a
        moving link without any inertia; the message names the file and the element.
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
        chain = _chain_with_tip(root, tip)
    except InputError as exc:
        raise InputError(f"{path}: {exc}") from None
    chain.source = str(path)
    digest = hashlib.sha256(data)
    if chain.tip_chosen:  # another chain of the same file: another model
        digest.update(f"\0tip={tip}".encode())
    chain.sha256 = digest.hexdigest()
    return chain


def _chain_with_tip(root: ET.Element, tip: str | None) -> Chain:
    """The chain to ``tip``; the default chain (and hash) when ``tip`` is its tool frame."""
    if tip is None:
        return _build_chain(root, None)
    try:
        default = _build_chain(root, None)
    except InputError:
        default = None
    if default is not None and default.tool_name == tip:
        return default
    chain = _build_chain(root, tip)
    chain.tip_chosen = True
    return chain


MOVING = ("revolute", "continuous")
SUPPORTED = (*MOVING, "fixed")


def _child_of(el: ET.Element) -> str:
    """The child link of a joint element."""
    return str(el.find("child").get("link"))  # type: ignore[union-attr]


def _is_moving(el: ET.Element) -> bool:
    """True for a joint element that is not fixed."""
    return el.get("type") != "fixed"


@dataclass
class _Tree:
    """The URDF's kinematic tree: the link elements by name, every link's outgoing
    joints and its parent joint, and the root link."""

    links: dict[str, ET.Element]
    out_joints: dict[str, list[ET.Element]]
    parent_joint: dict[str, ET.Element]
    root_link: str


def _tree(root: ET.Element) -> _Tree:
    """The tree of the ``<robot>`` element (InputError for unnamed, duplicate or
    unknown links, a link with two parents or not exactly one root)."""
    links: dict[str, ET.Element] = {}
    for el in root.findall("link"):
        name = el.get("name")
        if not name:
            raise InputError("a <link> has no name")
        if name in links:
            raise InputError(f"duplicate <link name={name!r}>")
        links[name] = el
    if not links:
        raise InputError("no <link> elements")
    out_joints: dict[str, list[ET.Element]] = {}
    parent_joint: dict[str, ET.Element] = {}
    for el in root.findall("joint"):
        jname = el.get("name", "?")
        where = f"<joint name={jname!r}>"
        parent = el.find("parent")
        child_el = el.find("child")
        if parent is None or child_el is None or not parent.get("link") or not child_el.get("link"):
            raise InputError(f"{where}: missing <parent link> or <child link>")
        for lk in (parent.get("link"), child_el.get("link")):
            if lk not in links:
                raise InputError(f"{where}: refers to unknown link {lk!r}")
        c = str(child_el.get("link"))
        if c in parent_joint:
            raise InputError(f"{where}: link {c!r} has two parents")
        parent_joint[c] = el
        out_joints.setdefault(str(parent.get("link")), []).append(el)
    roots = [name for name in links if name not in parent_joint]
    if len(roots) != 1:
        raise InputError(f"expected one root link, found {roots}")
    return _Tree(links, out_joints, parent_joint, roots[0])


def _moving_below(tree: _Tree) -> dict[str, list[str]]:
    """Every link's moving joints in its subtree (filled deepest first, so deep trees
    do not hit the recursion limit)."""
    out_joints = tree.out_joints
    moving_below: dict[str, list[str]] = {}  # link -> moving joints in its subtree

    def collect(link: str) -> list[str]:
        if link not in moving_below:
            acc: list[str] = []
            for el in out_joints.get(link, []):
                if _is_moving(el):
                    acc.append(el.get("name", "?"))
                acc += collect(_child_of(el))
            moving_below[link] = acc
        return moving_below[link]

    stack, seen = [tree.root_link], set()
    while stack:  # iterative post-order fill (deep trees do not hit the recursion limit)
        lk = stack.pop()
        if lk in seen:
            continue
        seen.add(lk)
        stack += [_child_of(el) for el in out_joints.get(lk, [])]
    for lk in sorted(seen, key=lambda n: -_depth(n, tree.parent_joint)):
        collect(lk)
    return moving_below


@dataclass
class _Placed:
    """The tree walked: the moving joints of the path in chain order with their links'
    inertials (the fixed links below merged in), every link's frame ``(owner, R, p)``,
    the locked (moving, off the path) joints and each moving joint's child link."""

    joints: list[Joint]
    inertials: list[Inertial]
    frames: dict[str, tuple[int, np.ndarray, np.ndarray]]
    locked: list[str]
    path_children: dict[int, str]


def _place(tree: _Tree, path: list[ET.Element]) -> _Placed:
    """Walk the tree; every link is placed in its owner: the last moving link on the
    path above it (0 = the base)."""
    links, out_joints, root_link = tree.links, tree.out_joints, tree.root_link
    on_path = {id(el) for el in path}
    joints: list[Joint] = []
    inertials: list[Inertial] = []
    frames: dict[str, tuple[int, np.ndarray, np.ndarray]] = {root_link: (0, np.eye(3), np.zeros(3))}
    locked: list[str] = []
    todo: list[tuple[str, int, np.ndarray, np.ndarray]] = [(root_link, 0, np.eye(3), np.zeros(3))]
    path_children: dict[int, str] = {}
    while todo:
        link, owner, Rl, pl = todo.pop()
        for el in out_joints.get(link, []):
            jname = el.get("name", "?")
            where = f"<joint name={jname!r}>"
            jtype = el.get("type")
            child = _child_of(el)
            R, p = _origin(el, where)
            Rj, pj = Rl @ R, Rl @ p + pl
            if id(el) in on_path and _is_moving(el):
                if jtype not in MOVING:
                    raise InputError(
                        f"{where}: type {jtype!r} is not supported (revolute or fixed only)"
                    )
                joints.append(_moving_joint(el, jname, child, Rj, pj, where))
                inertials.append(
                    _inertial(links[child], f"<link name={child!r}>") or Inertial.zero()
                )
                path_children[len(joints)] = child
                frames[child] = (len(joints), np.eye(3), np.zeros(3))
                todo.append((child, len(joints), np.eye(3), np.zeros(3)))
                continue
            if jtype not in SUPPORTED:
                raise InputError(
                    f"{where}: type {jtype!r} is not supported (revolute or fixed only)"
                )
            if _is_moving(el):
                locked.append(jname)
            frames[child] = (owner, Rj, pj)
            inert = _inertial(links[child], f"<link name={child!r}>")
            if inert is not None and inert.mass > 0 and owner > 0:
                inertials[owner - 1] = inertials[owner - 1] + inert.transformed(Rj, pj)
            todo.append((child, owner, Rj, pj))
    return _Placed(joints, inertials, frames, locked, path_children)


def _check_inertials(placed: _Placed, links: dict[str, ET.Element]) -> None:
    """InputError for a chain without moving joints or a moved link without
    ``<inertial>`` (nor a fixed link with mass below it)."""
    if not placed.joints:
        raise InputError("no revolute joints: nothing to move")
    for i, inert in enumerate(placed.inertials):
        if inert.mass == 0.0 and not np.any(inert.inertia_com):
            lk = placed.path_children[i + 1]
            el = links[lk]
            if el.find("inertial") is None:
                raise InputError(
                    f"<link name={lk!r}> (moved by {placed.joints[i].name!r}) has no <inertial>"
                )


def _build_chain(root: ET.Element, tip: str | None = None) -> Chain:
    """The chain of ``root`` from its root link to ``tip`` (None: the default tool,
    :func:`_default_tool`)."""
    tree = _tree(root)
    moving_below = _moving_below(tree)
    path = _path_to_tip(
        tree.root_link,
        tip,
        tree.links,
        tree.out_joints,
        tree.parent_joint,
        moving_below,
        _child_of,
    )
    placed = _place(tree, path)
    # the path is walked depth-first, so joints come out in chain order
    _check_inertials(placed, tree.links)
    frames = placed.frames
    tool_name = tip if tip is not None else _default_tool(path, frames, tree.out_joints, _child_of)
    _, tool_R, tool_p = frames[tool_name]
    return Chain(
        name=root.get("name", "robot"),
        joints=placed.joints,
        inertials=placed.inertials,
        tool_R=tool_R,
        tool_p=tool_p,
        tool_name=tool_name,
        frames=frames,
        locked_joints=placed.locked,
    )


def _depth(link: str, parent_joint: dict[str, ET.Element]) -> int:
    d = 0
    while link in parent_joint and d <= len(parent_joint):
        link = str(parent_joint[link].find("parent").get("link"))  # type: ignore[union-attr]
        d += 1
    return d


def _path_to_tip(
    root_link: str,
    tip: str | None,
    links: dict[str, ET.Element],
    out_joints: dict[str, list[ET.Element]],
    parent_joint: dict[str, ET.Element],
    moving_below: dict[str, list[str]],
    child_of: Callable[[ET.Element], str],
) -> list[ET.Element]:
    """The joints from the root to the tip link, in order."""
    path: list[ET.Element] = []
    if tip is not None:
        if tip not in links:
            raise InputError(f"tip link {tip!r} is not a link of this URDF")
        lk = tip
        while lk in parent_joint:
            el = parent_joint[lk]
            path.append(el)
            lk = str(el.find("parent").get("link"))  # type: ignore[union-attr]
        return path[::-1]
    cur = root_link
    while True:
        branches = [
            el
            for el in out_joints.get(cur, [])
            if el.get("type") != "fixed" or moving_below[child_of(el)]
        ]
        if not branches:
            return path
        if len(branches) > 1:
            desc = []
            for el in branches:
                own = [el.get("name", "?")] if el.get("type") != "fixed" else []
                desc.append(
                    f"{el.get('name')!r} (moving joints {own + moving_below[child_of(el)]})"
                )
            raise InputError(
                f"<link name={cur!r}> branches into two chains of moving joints: "
                + " and ".join(desc)
                + "; choose the chain's end link with --tip LINK ([model] tip)"
            )
        path.append(branches[0])
        cur = child_of(branches[0])


def _default_tool(
    path: list[ET.Element],
    frames: dict[str, tuple[int, np.ndarray, np.ndarray]],
    out_joints: dict[str, list[ET.Element]],
    child_of: Callable[[ET.Element], str],
) -> str:
    """tool0 on the last moving link, else the end of its single fixed chain, else the link."""
    last = child_of(path[-1])
    n = frames[last][0]
    if "tool0" in frames and frames["tool0"][0] == n:
        return "tool0"
    cur = last
    while True:
        outs = out_joints.get(cur, [])
        if len(outs) != 1 or outs[0].get("type") != "fixed":
            return cur
        cur = child_of(outs[0])


def _moving_joint(
    el: ET.Element, jname: str, child: str, Rj: np.ndarray, pj: np.ndarray, where: str
) -> Joint:
    axis = _floats(
        el.find("axis").get("xyz") if el.find("axis") is not None else None,  # type: ignore[union-attr]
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
    return Joint(jname, child, Rj, pj, axis, lower, upper, vel, eff)
