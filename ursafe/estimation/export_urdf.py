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
* what URDF has no field for - the rotor inertia J, the friction offset f0, the
  drive gain K and its standard deviation, the Coulomb smoothing eps - goes into one
  ``<ursafe_drive joint=... rotor_inertia=... friction_offset=... drive_gain=.../>``
  element per joint, a child of ``<robot>`` that URDF parsers (urdfdom, Pinocchio)
  ignore; :func:`read_drive_extension` reads them back.

A model that is not physically consistent (OLS, WLS, or an SDP that failed) has no
such URDF and is refused with the reason.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ursafe.errors import InputError
from ursafe.model.symbolic import PARAMS_PER_LINK

#: the extension element for the drive values URDF has no field for
DRIVE_TAG = "ursafe_drive"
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
    comment = ET.Comment(
        f" ursafe export-urdf: inertias (per moving link, about the centre of mass, link-frame"
        f" axes) and <dynamics damping=fv friction=fc> from the {model.method} estimate"
        f" {mp.name} (robot {model.robot_type!r}); <{DRIVE_TAG}>: rotor inertia J [kg m^2],"
        f" friction offset f0 [N m], drive gain K [N m/A], Coulomb smoothing eps [rad/s],"
        f" which URDF has no field for. Link frames and joints are those of {src.name}. "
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
    text = ET.tostring(root, encoding="unicode")
    write_text(out, '<?xml version="1.0"?>\n' + text + "\n")
    return ExportResult(out, src, written, removed, drives)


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
