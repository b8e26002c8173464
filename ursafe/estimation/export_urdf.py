"""Write an identified model back into its robot's URDF (`ursafe export-urdf`).

The physically consistent estimate (paper Eq. 8) of ``model.json`` replaces the
inertias of the model's URDF, whose link frames and joints are kept as they are:

* per moving link: ``<inertial>`` with the mass m, the centre of mass c = h / m and
  the inertia about the centre of mass I_c = I_o - m (c.c 1 - c c^T), in the link
  frame (the standard parameters of Eq. 3 are about the link-frame origin);
  the inertia the URDF had on fixed links merged into that link (flange, tool
  frames, locked branches) is part of the estimate, so their ``<inertial>`` go;
* per moving joint: ``<dynamics damping="fv" friction="fc"/>`` (viscous
  N*m*s/rad and Coulomb N*m friction, the URDF's own fields);
* per moving joint, the rotor inertia J where simulators read it: a
  ``<transmission>`` (``transmission_interface/SimpleTransmission``) whose
  ``<actuator>`` carries Drake's documented ``<drake:rotor_inertia value="J"/>`` and
  ``<drake:gear_ratio value="1"/>`` (J is already reflected to the joint: Drake's
  reflected inertia rotor_inertia x gear_ratio^2 is J);
* what URDF has no field for - the rotor inertia J (again), the friction offset f0, the
  drive gain K and its standard deviation, the Coulomb smoothing eps - goes into one
  ``<ursafe_drive joint=... rotor_inertia=... friction_offset=... drive_gain=.../>``
  element per joint, a child of ``<robot>`` that URDF parsers (urdfdom, Pinocchio)
  ignore; :func:`read_drive_extension` reads them back.

A plain URDF reader (urdfdom, Pinocchio's ``buildModelFromUrdf``) reads neither the
transmission's Drake tags nor ``<ursafe_drive>``: its mass matrix lacks J on the
diagonal (the wrists' diagonal is then a fraction of the robot's). :func:`load_pinocchio`
builds the Pinocchio model with ``model.armature`` = J, so its M(q) is ursafe's.

A model that is not physically consistent (OLS, WLS, or an SDP that failed) has no
such URDF and is refused with the reason.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ursafe.errors import InputError
from ursafe.model.symbolic import PARAMS_PER_LINK

#: the extension element for the drive values URDF has no field for
DRIVE_TAG = "ursafe_drive"
#: Drake's XML namespace (its URDF extension tags ``drake:...``)
DRAKE_NS = "http://drake.mit.edu"
#: the type of the transmissions written (one joint, one actuator)
TRANSMISSION_TYPE = "transmission_interface/SimpleTransmission"
#: tolerance of the physical-consistency check (smallest eigenvalue of Eq. 8)
CONSISTENCY_TOL = 0.0


@dataclass
class LinkInertial:
    """One link's inertial as written: mass, centre of mass, inertia about the centre."""

    link: str
    mass: float
    com: np.ndarray
    inertia_com: np.ndarray


@dataclass
class ExportResult:
    """What :func:`export_urdf` wrote."""

    output: Path
    source_urdf: Path
    links: list[LinkInertial]
    removed_inertials: list[str] = field(default_factory=list)
    drives: list[dict[str, float | str]] = field(default_factory=list)


def link_inertial(p10: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """(m, c, I_c) of ten standard parameters [Ixx Ixy Ixz Iyy Iyz Izz hx hy hz m] (Eq. 3)."""
    ixx, ixy, ixz, iyy, iyz, izz, hx, hy, hz, m = (float(v) for v in p10)
    c = np.array([hx, hy, hz]) / m
    i_o = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    i_c = i_o - m * (c @ c * np.eye(3) - np.outer(c, c))
    return m, c, i_c


def consistency_problems(pi: np.ndarray, n: int) -> list[str]:
    """Why ``pi`` cannot be a URDF: per link, a non-positive mass or an Eq. (8) matrix that is
    not positive semidefinite (inertia about the centre of mass not physical); J, fv, fc < 0."""
    from ursafe.estimation.consistency import pseudo_inertia

    out = []
    P = np.asarray(pi, dtype=float).reshape(n, PARAMS_PER_LINK)
    for i in range(n):
        m = P[i, 9]
        if not m > 0:
            out.append(f"link {i + 1}: mass {m:.6g} kg is not positive")
            continue
        e = float(np.linalg.eigvalsh(pseudo_inertia(P[i, :10])).min())
        if e < -CONSISTENCY_TOL * max(1.0, abs(m)):
            out.append(f"link {i + 1}: Eq. (8) pseudo-inertia has eigenvalue {e:.3g} < 0")
        for k, name in ((10, "rotor inertia J"), (11, "viscous friction fv"), (12, "Coulomb fc")):
            if P[i, k] < 0:
                out.append(f"link {i + 1}: {name} = {P[i, k]:.6g} < 0")
    return out


def _num(x: float) -> str:
    return repr(float(x))


def _set_inertial(link_el: ET.Element, m: float, c: np.ndarray, i_c: np.ndarray) -> None:
    for old in link_el.findall("inertial"):
        link_el.remove(old)
    inertial = ET.Element("inertial")
    inertial.text, inertial.tail = "\n      ", "\n  "
    org = ET.SubElement(inertial, "origin", xyz=" ".join(_num(v) for v in c), rpy="0 0 0")
    mass = ET.SubElement(inertial, "mass", value=_num(m))
    ine = ET.SubElement(
        inertial,
        "inertia",
        ixx=_num(i_c[0, 0]),
        ixy=_num(i_c[0, 1]),
        ixz=_num(i_c[0, 2]),
        iyy=_num(i_c[1, 1]),
        iyz=_num(i_c[1, 2]),
        izz=_num(i_c[2, 2]),
    )
    org.tail = mass.tail = "\n      "
    ine.tail = "\n    "
    # first child of the link, as URDF writers usually place it
    link_el.insert(0, inertial)
    if not link_el.text or not link_el.text.strip():
        link_el.text = "\n    "


def export_urdf(
    model_path: str | os.PathLike[str],
    output: str | os.PathLike[str],
    urdf: str | os.PathLike[str] | None = None,
) -> ExportResult:
    """Write the identified model of ``model_path`` into its URDF, saved as ``output``.

    Parameters
    ----------
    model_path : ``model.json`` (schema ``ursafe-model/1``) of a physically
        consistent estimate (``method = "pc"``)
    output : the URDF to write (atomically; never one of the inputs)
    urdf : the URDF to write into (default: the model's own, ``urdf`` of model.json);
        its chain must be the model's (same joints)

    Raises
    ------
    InputError
        The model is not physically consistent (the reason per link), its URDF is
        missing or has another chain, or ``output`` is one of the inputs.
    """
    from ursafe.estimation.model_file import load_model
    from ursafe.io import write_text
    from ursafe.model.robot import resolve_robot_path
    from ursafe.model.urdf import load_urdf

    mp = Path(model_path)
    model = load_model(mp)
    n = model.n
    if model.method in ("ols", "wls"):
        raise InputError(
            f"{mp}: a {model.method.upper()} estimate is not physically consistent (it is not"
            " constrained to positive masses and inertias): export the 'pc' model"
            " (ursafe estimate --method pc)"
        )
    problems = consistency_problems(model.pi, n)
    if problems:
        raise InputError(f"{mp}: not physically consistent: " + "; ".join(problems))
    src = Path(urdf) if urdf is not None else model.resolved_urdf()
    src = resolve_robot_path(src)
    out = Path(output)
    for p in (mp, src):
        if out.resolve() == Path(p).resolve():
            raise InputError(f"{out}: the output would overwrite the input {p}")
    chain = load_urdf(src, tip=model.tip)
    if chain.n != n:
        raise InputError(f"{src}: {chain.n} moving joints, the model {mp} has {n}")
    # load_urdf parsed it already; comments are kept (the file's own provenance notes)
    parser = ET.XMLParser(target=ET.TreeBuilder(insert_comments=True))
    root = ET.fromstring(src.read_bytes(), parser=parser)
    links = {el.get("name"): el for el in root.findall("link")}
    joints = {el.get("name"): el for el in root.findall("joint")}
    P = np.asarray(model.pi, dtype=float).reshape(n, PARAMS_PER_LINK)
    written: list[LinkInertial] = []
    moving_links = {j.child for j in chain.joints}
    removed = []
    for name, (owner, _R, _p) in chain.frames.items():
        if owner >= 1 and name not in moving_links and links[name].find("inertial") is not None:
            for old in links[name].findall("inertial"):
                links[name].remove(old)
            removed.append(name)
    drives: list[dict[str, float | str]] = []
    for i, j in enumerate(chain.joints):
        m, c, i_c = link_inertial(P[i, :10])
        _set_inertial(links[j.child], m, c, i_c)
        written.append(LinkInertial(j.child, m, c, i_c))
        jel = joints[j.name]
        for old in jel.findall("dynamics"):
            jel.remove(old)
        dyn = ET.SubElement(jel, "dynamics", damping=_num(P[i, 11]), friction=_num(P[i, 12]))
        dyn.tail = "\n  "
        drive: dict[str, float | str] = {
            "joint": j.name,
            "rotor_inertia": float(P[i, 10]),
            "friction_offset": float(P[i, 13]),
            "drive_gain": float(model.drive_gains[i]),
        }
        if model.drive_gains_std.size == n and np.isfinite(model.drive_gains_std[i]):
            drive["drive_gain_std"] = float(model.drive_gains_std[i])
        if model.friction_eps:
            drive["friction_eps"] = float(model.friction_eps)
        drives.append(drive)
    for old in root.findall(DRIVE_TAG):
        root.remove(old)
    _set_transmissions(root, [(j.name, float(P[i, 10])) for i, j in enumerate(chain.joints)])
    comment = ET.Comment(
        f" ursafe export-urdf: inertias (per moving link, about the centre of mass, link-frame"
        f" axes) and <dynamics damping=fv friction=fc> from the {model.method} estimate"
        f" {mp.name} (robot {model.robot_type!r}); <{DRIVE_TAG}>: rotor inertia J [kg m^2],"
        f" friction offset f0 [N m], drive gain K [N m/A], Coulomb smoothing eps [rad/s],"
        f" which URDF has no field for; J also in each joint's <transmission> as"
        f" drake:rotor_inertia (gear ratio 1: J is reflected to the joint already). A plain"
        f" URDF reader ignores both: its mass matrix lacks J (ursafe.estimation.export_urdf."
        f"load_pinocchio sets Pinocchio's armature). Link frames and joints are those of"
        f" {src.name}. "
    )
    comment.tail = "\n  "
    root.append(comment)
    for d in drives:
        el = ET.SubElement(
            root, DRIVE_TAG, {k: (v if isinstance(v, str) else _num(v)) for k, v in d.items()}
        )
        el.tail = "\n  "
    if len(root):
        root[-1].tail = "\n"
    ET.register_namespace("drake", DRAKE_NS)
    text = ET.tostring(root, encoding="unicode")
    write_text(out, '<?xml version="1.0"?>\n' + text + "\n")
    return ExportResult(out, src, written, removed, drives)


def _set_transmissions(root: ET.Element, rotors: list[tuple[str, float]]) -> None:
    """One ``<transmission>`` per ``(joint, J)`` with Drake's rotor-inertia tags.

    A transmission of the source URDF on one of these joints is replaced (its gear
    ratio and rotor inertia would contradict the estimate's J); others are kept.
    """
    names = {j for j, _ in rotors}
    for old in root.findall("transmission"):
        if {el.get("name") for el in old.findall("joint")} & names:
            root.remove(old)
    for joint, J in rotors:
        tr = ET.SubElement(root, "transmission", name=f"{joint}_trans")
        typ = ET.SubElement(tr, "type")
        typ.text = TRANSMISSION_TYPE
        jel = ET.SubElement(tr, "joint", name=joint)
        hw = ET.SubElement(jel, "hardwareInterface")
        hw.text = "hardware_interface/EffortJointInterface"
        act = ET.SubElement(tr, "actuator", name=f"{joint}_motor")
        red = ET.SubElement(act, "mechanicalReduction")
        red.text = "1"
        ET.SubElement(act, f"{{{DRAKE_NS}}}rotor_inertia", value=_num(J))
        ET.SubElement(act, f"{{{DRAKE_NS}}}gear_ratio", value="1.0")
        _indent(tr, 1)
        tr.tail = "\n  "


def _indent(el: ET.Element, level: int) -> None:
    """Two spaces per level, as the rest of the file."""
    pad = "\n" + "  " * (level + 1)
    if len(el):
        el.text = pad
        for child in el:
            _indent(child, level + 1)
            child.tail = pad
        el[-1].tail = "\n" + "  " * level


def reflected_rotor_inertia(path: str | os.PathLike[str]) -> dict[str, float]:
    """joint -> rotor inertia reflected to the joint [kg m^2] of an exported URDF.

    Read from each joint's ``<transmission>`` (Drake's ``drake:rotor_inertia`` x
    ``drake:gear_ratio``^2, gear ratio 1 when absent), else from ``<ursafe_drive
    rotor_inertia>``; a joint with neither is left out.
    """
    p = Path(path)
    try:
        root = ET.parse(p).getroot()
    except (ET.ParseError, FileNotFoundError) as exc:
        raise InputError(f"{p}: cannot read the URDF ({exc})") from None
    out = {
        j: d["rotor_inertia"] for j, d in read_drive_extension(p).items() if "rotor_inertia" in d
    }
    for tr in root.findall("transmission"):
        joints = [el.get("name") for el in tr.findall("joint")]
        acts = tr.findall("actuator")
        if len(joints) != 1 or len(acts) != 1 or not joints[0]:
            continue
        rotor = acts[0].find(f"{{{DRAKE_NS}}}rotor_inertia")
        if rotor is None:
            continue
        gear = acts[0].find(f"{{{DRAKE_NS}}}gear_ratio")
        try:
            J = float(rotor.get("value", ""))
            g = 1.0 if gear is None else float(gear.get("value", ""))
        except ValueError:
            raise InputError(
                f"{p}: <transmission> of joint {joints[0]!r}: drake:rotor_inertia or"
                " drake:gear_ratio has no numeric value"
            ) from None
        out[joints[0]] = J * g * g
    return out


def load_pinocchio(urdf_path: str | os.PathLike[str], continuous_as_revolute: bool = True) -> Any:
    """The Pinocchio model of an exported URDF, its rotor inertias as ``model.armature``.

    Pinocchio's URDF reader ignores ``<transmission>`` and ``<ursafe_drive>``, so a model
    built from the file alone has no rotor inertia: its mass matrix misses J on the
    diagonal. This builds the model and sets ``model.armature`` (added to the diagonal
    of M(q) by ``pinocchio.crba`` and to the torques by ``pinocchio.rnea``) from
    :func:`reflected_rotor_inertia`, so M(q) and the inverse dynamics are ursafe's.

    Parameters
    ----------
    urdf_path : a URDF written by :func:`export_urdf` (``ursafe export-urdf``).
    continuous_as_revolute : read ``continuous`` joints as ``revolute`` (default), so a
        configuration is one angle per joint as in ursafe (Pinocchio otherwise takes
        (cos, sin) per continuous joint).

    Returns
    -------
    pinocchio.Model
        Create its data with ``model.createData()``.

    Raises
    ------
    InputError
        Pinocchio is not installed, the file is not a URDF, or it has no rotor inertia
        for one of the model's joints (not a file of ``ursafe export-urdf``).
    """
    try:
        import pinocchio as pin
    except ImportError:
        raise InputError("load_pinocchio needs Pinocchio (pip install pin)") from None
    p = Path(urdf_path)
    rotors = reflected_rotor_inertia(p)
    text = p.read_text()
    if continuous_as_revolute:
        text = text.replace('type="continuous"', 'type="revolute"').replace(
            "type='continuous'", "type='revolute'"
        )
    model = pin.buildModelFromXML(text)
    armature = np.array(model.armature, dtype=float)
    missing = []
    for jid in range(1, model.njoints):
        name = str(model.names[jid])
        if name not in rotors:
            missing.append(name)
            continue
        joint = model.joints[jid]
        armature[joint.idx_v : joint.idx_v + joint.nv] = rotors[name]
    if missing:
        raise InputError(
            f"{p}: no rotor inertia for joint(s) {', '.join(missing)} (neither a"
            f" <transmission> with drake:rotor_inertia nor <{DRIVE_TAG}>): not a URDF of"
            " ursafe export-urdf"
        )
    model.armature = armature
    return model


def read_drive_extension(path: str | os.PathLike[str]) -> dict[str, dict[str, float]]:
    """The ``<ursafe_drive>`` values of an exported URDF: joint -> {name: value}."""
    p = Path(path)
    try:
        root = ET.parse(p).getroot()
    except (ET.ParseError, FileNotFoundError) as exc:
        raise InputError(f"{p}: cannot read the URDF ({exc})") from None
    out: dict[str, dict[str, float]] = {}
    for el in root.findall(DRIVE_TAG):
        joint = el.get("joint")
        if not joint:
            raise InputError(f"{p}: <{DRIVE_TAG}> without a joint attribute")
        try:
            out[joint] = {k: float(v) for k, v in el.attrib.items() if k != "joint"}
        except ValueError:
            msg = f"{p}: <{DRIVE_TAG} joint={joint!r}>: a value is not a number"
            raise InputError(msg) from None
    return out
