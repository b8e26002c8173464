"""ROS 2 bags (rosbag2: sqlite3 ``.db3`` or MCAP) of UR's ROS 2 driver -> ``ursafe-log/1``.

UR's ROS 2 driver publishes ``sensor_msgs/msg/JointState`` on ``/joint_states``:
``name``, ``position`` [rad], ``velocity`` [rad/s] and ``effort`` -- the motor
currents [A] by default. A JointState carries no unit, so the importer reads
``effort`` as current unless told it is torque [N m] (``effort="torque"``: then
``torque`` holds it and ``current = torque / K`` needs the drive gains ``K``).
The joint order of the message is not the URDF's (the driver sorts names
alphabetically): columns are reordered by name into the robot's order
(``joint_names``, the ``[ros]`` config). Time is the message header's stamp
(``sec + nanosec 1e-9``), kept in its own time base; samples whose stamp does not
increase are dropped and counted.

Read with ``rosbags`` (pure Python, no ROS install; the optional extra
``ursafe[ros]``). A bag is a folder with ``metadata.yaml``, or one ``.db3`` /
``.mcap`` file.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ursafe.errors import InputError
from ursafe.experiment.log import Log, validate_log
from ursafe.settings.choices import ROS_EFFORTS

__all__ = ["BAG_SUFFIXES", "UR_JOINT_NAMES", "BagReport", "import_bag", "is_bag"]

#: The joint names of UR's ROS 2 description, in the robot's (URDF) order.
UR_JOINT_NAMES = [
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
]
#: File suffixes routed to the bag importer (``.bag`` only to say ROS 1 is not read).
BAG_SUFFIXES = (".db3", ".mcap", ".bag")

_HINT = "pip install 'ursafe[ros]'"


def is_bag(path: str | os.PathLike[str]) -> bool:
    """A rosbag2 folder (holds ``metadata.yaml``) or a bag file by its suffix."""
    p = Path(path)
    return (p.is_dir() and (p / "metadata.yaml").exists()) or p.suffix.lower() in BAG_SUFFIXES


@dataclass
class BagReport:
    """What the import kept: messages, samples, dropped stamps, the joint order found."""

    path: str
    topic: str
    storage: str
    messages: int = 0
    samples: int = 0
    dropped_stamps: int = 0
    effort: str = "current"
    message_joint_order: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)

    def lines(self) -> list[str]:
        out = [
            f"{self.path}: {self.messages} {self.topic} messages ({self.storage}), "
            f"{self.samples} samples kept; effort read as {self.effort}"
        ]
        if self.dropped_stamps:
            out.append(f"  {self.dropped_stamps} message(s) dropped: time stamp did not increase")
        return out


def _open(p: Path) -> Any:
    try:
        from rosbags.rosbag2 import Reader
    except ImportError:
        raise InputError(f"{p}: reading ROS 2 bags needs the rosbags package: {_HINT}") from None
    if not p.exists():
        raise InputError(f"{p}: bag not found")
    if p.is_file() and p.suffix.lower() not in (".db3", ".mcap"):
        raise InputError(
            f"{p}: unknown storage format {p.suffix!r} (a rosbag2 folder, .db3 or .mcap; "
            "ROS 1 .bag files are not read)"
        )
    if p.is_dir() and not (p / "metadata.yaml").exists():
        raise InputError(f"{p}: not a rosbag2 folder (no metadata.yaml)")
    try:
        reader = Reader(p)
        reader.open()
    except Exception as exc:  # noqa: BLE001 - rosbags raises several types; one line each
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(f"{p}: cannot read the bag ({msg})") from None
    return reader


def import_bag(
    path: str | os.PathLike[str],
    topic: str = "/joint_states",
    joint_names: list[str] | None = None,
    effort: str = "current",
    drive_gains: Any = None,
    robot: str = "ur10e",
    payload_mass: float = 0.0,
) -> tuple[Log, BagReport]:
    """Read ``topic`` (``sensor_msgs/msg/JointState``) of a ROS 2 bag as a :class:`Log`.

    Parameters
    ----------
    path : rosbag2 folder, ``.db3`` or ``.mcap``.
    topic : the JointState topic.
    joint_names : the robot's joints in its order (default :data:`UR_JOINT_NAMES`).
    effort : ``"current"`` (A, the UR driver's default) or ``"torque"`` (N m).
    drive_gains : (n,) K [N m/A], needed with ``effort="torque"``.
    robot, payload_mass : recorded in the log.

    Raises
    ------
    InputError
        Unreadable bag or unknown storage format, no such topic, a message lacking a
        joint or a field, fewer than 2 samples.
    """
    p = Path(path)
    names = list(joint_names or UR_JOINT_NAMES)
    if effort not in ROS_EFFORTS:
        raise InputError(f"effort must be 'current' or 'torque', got {effort!r}")
    K = None
    if effort == "torque":
        if drive_gains is None:
            raise InputError(f"{p}: effort read as torque needs the drive gains (--drive-gains)")
        K = np.asarray(drive_gains, dtype=float)
        if K.shape != (len(names),) or np.any(~np.isfinite(K)) or np.any(K <= 0):
            raise InputError(f"drive gains: expected {len(names)} positive values, got {K}")
    reader = _open(p)
    try:
        conns = [c for c in reader.connections if c.topic == topic]
        if not conns:
            have = sorted({c.topic for c in reader.connections})
            raise InputError(f"{p}: no {topic} topic (topics: {', '.join(have) or 'none'})")
        storage = p.suffix.lstrip(".") if p.is_file() else "rosbag2"
        report = BagReport(str(p), topic, storage, effort=effort)
        from rosbags.typesys import Stores, get_typestore

        store = get_typestore(Stores.LATEST)
        rows: list[tuple[float, np.ndarray, np.ndarray, np.ndarray]] = []
        order: list[int] | None = None
        last_names: list[str] | None = None
        for conn, _, raw in reader.messages(connections=conns):
            msg: Any = store.deserialize_cdr(raw, conn.msgtype)
            report.messages += 1
            mnames = list(msg.name)
            if mnames != last_names:
                missing = [n for n in names if n not in mnames]
                if missing:
                    raise InputError(
                        f"{p}: {topic} message {report.messages} lacks joint(s) "
                        f"{', '.join(missing)} (it has {', '.join(mnames) or 'none'})"
                    )
                order = [mnames.index(n) for n in names]
                last_names = mnames
                if not report.message_joint_order:
                    report.message_joint_order = mnames
            assert order is not None
            fields = []
            for fname in ("position", "velocity", "effort"):
                v = np.asarray(getattr(msg, fname), dtype=float)
                if v.shape != (len(mnames),):
                    raise InputError(
                        f"{p}: {topic} message {report.messages}: {fname} has {v.size} values "
                        f"for {len(mnames)} joints"
                    )
                fields.append(v[order])
            stamp = msg.header.stamp
            rows.append((stamp.sec + stamp.nanosec * 1e-9, fields[0], fields[1], fields[2]))
    finally:
        reader.close()
    if len(rows) < 2:
        raise InputError(f"{p}: {topic} has {len(rows)} message(s); a log needs at least 2")
    rows.sort(key=lambda r: r[0])
    t = np.array([r[0] for r in rows])
    keep = np.concatenate([[True], np.diff(t) > 0])
    report.dropped_stamps = int((~keep).sum())
    rows = [r for r, k in zip(rows, keep, strict=True) if k]
    t = t[keep]
    q = np.array([r[1] for r in rows])
    qd = np.array([r[2] for r in rows])
    eff = np.array([r[3] for r in rows])
    log = Log(
        t=t,
        q=q,
        qd=qd,
        current=eff if K is None else eff / K,
        torque=None if K is None else eff,
        robot=robot,
        payload_mass=payload_mass,
        source=f"ROS 2 bag {p.name} ({topic}, effort as {effort})",
    )
    report.samples = log.n_samples
    return validate_log(log, where=str(p)), report
