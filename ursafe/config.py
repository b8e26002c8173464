"""Project paths and the built-in default configuration."""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ursafe.io import read_toml

if TYPE_CHECKING:
    from ursafe.settings import Settings
    from ursafe.settings.pipeline import ModelSection

PACKAGE_DIR = Path(__file__).resolve().parent
PROJECT_DIR = PACKAGE_DIR.parent
#: The project's configuration folder (URDF, TOML configs).
CONFIG_DIR = PROJECT_DIR / "configs"
#: The project's UR10e URDF.
DEFAULT_URDF = CONFIG_DIR / "ur10e.urdf"
#: The built-in default config (the simulated UR10e).
DEFAULT_CONFIG = CONFIG_DIR / "ur10e.toml"
#: The project's trajectories folder.
TRAJECTORY_DIR = PROJECT_DIR / "trajectories"
#: The built-in robots: ``configs/<name>.urdf`` (and, except the default UR10e, the
#: robot's default settings ``configs/<name>.toml`` merged over ``ur10e.toml``).
BUILTIN_ROBOTS = ("ur3e", "ur5e", "ur10e", "ur16e", "ur20", "ur30")
DEFAULT_ROBOT = "ur10e"


def robot_urdf(name: str) -> Path:
    """The URDF of the built-in robot ``name`` (:data:`BUILTIN_ROBOTS`)."""
    from ursafe.errors import InputError

    key = str(name).strip().lower()
    if key not in BUILTIN_ROBOTS:
        raise InputError(
            f"unknown robot {name!r}: built-in robots are {', '.join(BUILTIN_ROBOTS)}"
            " (another robot: [model] urdf = its URDF file)"
        )
    return CONFIG_DIR / f"{key}.urdf"


def load_config(
    path: str | os.PathLike[str] | None = None, robot: str | None = None
) -> dict[str, Any]:
    """Load a TOML config, merged over the built-in default (``configs/ur10e.toml``).

    The robot (``robot``, e.g. from ``--robot``; else the user's ``[model] robot``;
    else the UR10e) selects its default settings: ``configs/<robot>.toml`` is merged
    over the built-in default before the user's file. ``robot`` given explicitly
    also overrides a ``[model] urdf`` of the user's file (the command line wins).

    The user's file is checked first (:func:`ursafe.configcheck.check_config`): a
    value of the wrong type or out of range and an unknown key or section are an
    :class:`~ursafe.errors.InputError` naming the file and ``[section] key``.
    """
    from ursafe.configcheck import check_config

    base = read_toml(DEFAULT_CONFIG)
    user: dict[str, Any] = {}
    if path is not None:
        user = read_toml(path)
        check_config(user, str(path))
    name = robot or user.get("model", {}).get("robot") or base["model"].get("robot")
    name = str(name or DEFAULT_ROBOT).strip().lower()
    robot_urdf(name)  # a known robot
    cfg = base
    overlay = CONFIG_DIR / f"{name}.toml"
    if name != DEFAULT_ROBOT and overlay.is_file():
        cfg = _merge(cfg, read_toml(overlay))
    cfg = _merge(cfg, user)
    cfg["model"] = dict(cfg.get("model", {}), robot=name)
    if robot is not None:
        cfg["model"]["urdf"] = ""
    return cfg


def _merge(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    out = dict(a)
    for k, v in b.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = v
    return out


def _model_keys(cfg: Settings | ModelSection | Mapping[str, Any]) -> tuple[str, str, str]:
    """``(robot, urdf, tip)`` of ``[model]``: of :class:`~ursafe.settings.Settings`, its
    :class:`~ursafe.settings.pipeline.ModelSection` or a loaded config mapping."""
    from ursafe.settings import Settings
    from ursafe.settings.pipeline import ModelSection

    if isinstance(cfg, Settings):
        cfg = cfg.model
    if isinstance(cfg, ModelSection):
        return cfg.robot, cfg.urdf, cfg.tip
    mcfg = cfg.get("model", {})
    return (
        str(mcfg.get("robot") or DEFAULT_ROBOT),
        str(mcfg.get("urdf") or ""),
        str(mcfg.get("tip") or ""),
    )


def urdf_path(cfg: Settings | ModelSection | Mapping[str, Any]) -> Path:
    """The robot's URDF: ``[model] urdf`` if set, else the built-in ``[model] robot``'s.

    This is the one resolver every command uses (``--robot ARM`` and ``[model] robot``
    select a built-in arm, ``[model] urdf`` any other robot's file). A relative path
    is looked up in the working directory, then in ``configs/``; a missing file is an
    :class:`~ursafe.errors.InputError`.

    Parameters
    ----------
    cfg : Settings, ModelSection or mapping
        The settings, their ``[model]`` section, or a loaded config mapping
        (:func:`load_config`).
    """
    from ursafe.errors import InputError

    robot, name, _tip = _model_keys(cfg)
    if not name:
        return robot_urdf(robot or DEFAULT_ROBOT)
    p = Path(os.path.expandvars(os.path.expanduser(name)))
    candidates = [p] if p.is_absolute() else [Path.cwd() / p, CONFIG_DIR / p]
    for c in candidates:
        if c.is_file():
            return c
    raise InputError(
        f"config [model] urdf = {name!r}: not found (looked in "
        + ", ".join(str(c) for c in candidates)
        + ")"
    )


def model_tip(cfg: Settings | ModelSection | Mapping[str, Any]) -> str | None:
    """``[model] tip``: the link the chain ends at (None: the URDF's default tip).

    ``cfg``: the settings, their ``[model]`` section or a loaded config mapping.
    """
    return _model_keys(cfg)[2] or None


def number_pair(value: Any, where: str, positive: bool = True) -> tuple[float, float]:
    """A ``[min, max]`` range from a config (``where`` names the key in errors).

    Raises
    ------
    InputError
        Not two finite numbers with ``min <= max`` (and ``min > 0`` when ``positive``).
    """
    from ursafe.errors import InputError

    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise InputError(f"{where}: expected [min, max], got {value!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi and (lo > 0 or not positive)):
        bound = "0 < min <= max" if positive else "min <= max"
        raise InputError(f"{where}: expected {bound}, got {value!r}")
    return lo, hi
