"""A recorded run of any kind -> :class:`~ursafe.experiment.log.Log`: what ``ursafe import`` does.

A UR CSV log (headerless 31/25/19 columns or RTDE with a header) goes to
:func:`~ursafe.experiment.importers.import_csv` with the config's plausibility
limits (``[import.limits]``); a ROS 2 bag (a folder, ``.db3`` or ``.mcap``) to
:func:`~ursafe.experiment.rosbag.import_bag` with the ``[ros]`` topic, joint order
and effort meaning, and the drive gains of Eq. (9) when the effort is a torque.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ursafe.errors import InputError

if TYPE_CHECKING:
    from ursafe.settings import Settings


def read_drive_gains(path: str | os.PathLike[str]) -> Any:
    """The ``drive_gains`` of a gains JSON (``ursafe drive-gains``) or a ``model.json``."""
    from ursafe.io import read_json

    d = read_json(Path(path), "drive-gains file")
    if not isinstance(d, dict) or "drive_gains" not in d:
        raise InputError(f"{path}: no 'drive_gains' in the file")
    return d["drive_gains"]


def import_recording(
    path: Path,
    settings: Settings,
    payload_mass: float = 0.0,
    *,
    effort: str | None = None,
    topic: str | None = None,
    drive_gains_path: Path | None = None,
) -> tuple[Any, Any]:
    """``(log, report)`` of a CSV log or a ROS 2 bag, with the settings' defaults.

    A CSV log is read with the ``[import.limits]`` of ``settings``, a bag with its
    ``[ros]`` section. ``effort``, ``topic`` (bags only; None: ``[ros] effort``,
    ``joint_states_topic``) and ``drive_gains_path`` (bags with ``effort="torque"``)
    override them.
    The report has ``lines()`` and ``to_dict()`` (skipped rows, samples kept).
    """
    from ursafe.experiment.rosbag import is_bag

    if is_bag(path) or path.is_dir():
        from ursafe.experiment.rosbag import import_bag

        ros = settings.ros
        gains = None if drive_gains_path is None else read_drive_gains(drive_gains_path)
        return import_bag(
            path,
            topic=topic or ros.joint_states_topic,
            joint_names=list(ros.joint_names) or None,
            effort=effort or ros.effort,
            drive_gains=gains,
            payload_mass=payload_mass,
        )
    from ursafe.experiment.importers import import_csv

    limits = settings.import_.limits.to_mapping()
    return import_csv(path, payload_mass=payload_mass, limits=limits)
