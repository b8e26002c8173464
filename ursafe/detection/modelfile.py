"""Reading the identified model (``model.json``) for the detection stage.

The identification stage writes ``model.json`` (schema ``ursafe-model/1``, parsed
and checked by :func:`ursafe.estimation.model_file.load_model`); the detection
stage needs only::

    {"pi": [84 standard parameters], "drive_gains": [6], "urdf": path or null,
     "friction_eps": null or eps, ...}

Other keys are ignored. A relative ``urdf`` is looked up next to ``model.json``,
then in the working directory, then in the project's ``configs/``; ``null`` means
the project's default URDF.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ursafe.errors import InputError, UrsafeError

__all__ = ["ModelFile", "load_identified_model", "model_dynamics", "read_model_file"]

SCHEMA = "ursafe-model/1"


@dataclass
class ModelFile:
    """The parts of ``model.json`` the detection stage uses."""

    path: Path
    pi: np.ndarray
    drive_gains: np.ndarray
    urdf: Path | None
    friction_eps: float | None
    #: nonlinear friction (the ``friction_model`` block), or None: linear friction of ``pi``
    friction_model: Any = None


def _resolve_urdf(value: Any, p: Path) -> Path | None:
    if value is None:
        return None
    if not isinstance(value, str | os.PathLike) or not str(value):
        raise InputError(f"{p}: 'urdf' must be a path or null, got {value!r}")
    u = Path(value)
    from ursafe.config import CONFIG_DIR

    if u.is_absolute():  # written on another machine: fall back to the project's copy
        candidates = [u, CONFIG_DIR / u.name]
    else:
        candidates = [p.parent / u, Path.cwd() / u, CONFIG_DIR / u, CONFIG_DIR / u.name]
    for c in candidates:
        if c.is_file():
            return c
    raise InputError(f"{p}: URDF {value!r} not found (looked in {', '.join(map(str, candidates))})")


def check_log_robot(model_path: str | os.PathLike[str], log: Any, where: str) -> None:
    """Refuse a log recorded on another robot type than the model's (both recorded).

    ``model.json`` and every ``ursafe-log/1`` file name their robot (``"ur10e"``...);
    replaying one robot's log through another robot's model gives plausible-looking
    nonsense, so it is an error (exit 4) naming both.
    """
    from ursafe.io import read_json

    d = read_json(model_path, "model file")
    mrobot = str(d.get("robot", "ur10e")) if isinstance(d, dict) else None
    lrobot = getattr(log, "robot", None)
    if mrobot and lrobot and str(lrobot).lower() != mrobot.lower():
        raise InputError(
            f"{where}: recorded on a {lrobot!r}, but the model {model_path} is of a {mrobot!r}; "
            "use the model of the robot the log was recorded on"
        )


def read_model_file(path: str | os.PathLike[str]) -> ModelFile:
    """Read and check ``model.json`` (no robot is loaded).

    Raises
    ------
    InputError
        Missing file, invalid JSON, unknown schema, missing or malformed ``pi`` /
        ``drive_gains`` (``pi`` must hold 14 values per drive gain), a non-positive
        drive gain, a bad ``friction_eps`` or a URDF that cannot be found.
    """
    from ursafe.estimation.friction import friction_model_of
    from ursafe.estimation.model_file import load_model

    p = Path(path)
    m = load_model(p)
    try:
        fm = friction_model_of(m)
    except InputError as exc:
        raise InputError(f"{p}: {exc}") from None
    return ModelFile(
        path=p,
        pi=m.pi,
        drive_gains=m.drive_gains,
        urdf=_resolve_urdf(m.urdf, p),
        friction_eps=m.friction_eps,
        friction_model=fm,
    )


def load_identified_model(path: str | os.PathLike[str]) -> tuple[Any, np.ndarray, np.ndarray]:
    """``model.json`` -> ``(robot, pi, drive_gains)``.

    ``robot`` is :func:`ursafe.model.load_robot` of the file's URDF (the project's
    default when ``urdf`` is null); ``pi`` (84,) and ``drive_gains`` (6,) as arrays.

    Raises
    ------
    InputError
        As :func:`read_model_file`, or when ``pi`` does not fit the robot.
    """
    mf = read_model_file(path)
    robot = _load_robot(mf)
    return robot, mf.pi, mf.drive_gains


def _load_robot(mf: ModelFile) -> Any:
    try:
        from ursafe.model import load_robot
    except ImportError as exc:  # pragma: no cover - the model stage is part of the package
        raise UrsafeError(f"the robot model (ursafe.model) is not available: {exc}") from None
    robot = load_robot(mf.urdf)
    if int(robot.n_params) != mf.pi.size or int(robot.n) != mf.drive_gains.size:
        raise InputError(
            f"{mf.path}: {mf.pi.size} parameters / {mf.drive_gains.size} gains do not fit "
            f"the robot of {mf.urdf or 'the default URDF'} ({robot.n_params} / {robot.n})"
        )
    return robot


def model_dynamics(
    path: str | os.PathLike[str], friction_eps: float | None = None
) -> tuple[Any, np.ndarray, ModelFile]:
    """``model.json`` -> ``(RobotDynamics, drive_gains, ModelFile)`` for the observers.

    ``friction_eps`` overrides the file's value (None: use the file's). A model with
    a ``friction_model`` block (``model-nl-friction.json`` of ``ursafe identify``)
    gives the observers its nonlinear friction instead of the linear one of ``pi``.
    """
    from ursafe.observers import RobotDynamics

    mf = read_model_file(path)
    robot = _load_robot(mf)
    eps = mf.friction_eps if friction_eps is None else friction_eps
    dyn = RobotDynamics(robot, mf.pi, friction_eps=eps, friction_model=mf.friction_model)
    return dyn, mf.drive_gains, mf


def resolve_friction_eps(
    model_path: str | os.PathLike[str], config: dict[str, Any] | None, cli: float | None = None
) -> float:
    """The Coulomb smoothing the observers use, in one place for every command.

    Precedence: ``cli`` (``--friction-eps``; 0 = sign) > ``model.json``'s
    ``friction_eps`` when > 0 (the model was identified with tanh(qd/eps)) >
    ``[observers] friction_eps`` of the config (the smoothing for models identified
    with sign(qd); 0 = sign). Returns 0.0 for sign(qd).
    """
    if cli is not None:
        if not np.isfinite(cli) or cli < 0:
            raise InputError(f"--friction-eps must be >= 0, got {cli}")
        return float(cli)
    eps = read_model_file(model_path).friction_eps
    if eps:
        return float(eps)
    cfg = (config or {}).get("observers", {}).get("friction_eps") or 0.0
    try:
        return float(cfg)
    except (TypeError, ValueError):
        raise InputError(f"config [observers] friction_eps = {cfg!r}: expected a number") from None
