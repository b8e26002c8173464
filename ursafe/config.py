"""Project paths and the built-in default configuration."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from ursafe.io import read_toml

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


def load_config(path: str | os.PathLike[str] | None = None) -> dict[str, Any]:
    """Load a TOML config, merged over the built-in default (``configs/ur10e.toml``).

    The user's file is checked first (:func:`ursafe.configcheck.check_config`): a
    value of the wrong type or out of range and an unknown key or section are an
    :class:`~ursafe.errors.InputError` naming the file and ``[section] key``.
    """
    from ursafe.configcheck import check_config

    base = read_toml(DEFAULT_CONFIG)
    if path is None:
        return base
    user = read_toml(path)
    check_config(user, base, str(path))
    return _merge(base, user)


def _merge(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    out = dict(a)
    for k, v in b.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = v
    return out


def get(section: dict[str, Any], key: str, kind: type, default: Any, where: str) -> Any:
    """``section[key]`` converted to ``kind`` (``default`` when absent); a value that does not
    convert is an :class:`~ursafe.errors.InputError` naming ``[where] key``."""
    from ursafe.errors import InputError

    if key not in section:
        return default
    value = section[key]
    try:
        if kind is bool:
            if not isinstance(value, bool):
                raise TypeError
            return value
        if isinstance(value, bool):
            raise TypeError
        if kind is int and not (isinstance(value, int) or float(value).is_integer()):
            raise ValueError
        return kind(value)
    except (TypeError, ValueError):
        raise InputError(f"config [{where}] {key} = {value!r}: expected {kind.__name__}") from None


def urdf_path(cfg: dict[str, Any]) -> Path:
    """The robot's URDF named by ``[model] urdf`` (default ``ur10e.urdf``).

    A relative path is looked up in the working directory, then in ``configs/``;
    a missing file is an :class:`~ursafe.errors.InputError`.
    """
    from ursafe.errors import InputError

    name = str(cfg.get("model", {}).get("urdf", "ur10e.urdf"))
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
