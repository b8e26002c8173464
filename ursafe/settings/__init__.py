"""Typed settings: one frozen dataclass per config section (:mod:`ursafe.settings.core`).

``load_settings(path, robot)`` reads a user's TOML merged over the built-in default
(:func:`ursafe.config.load_config`) and returns :class:`Settings`; every stage takes its
section from it. The sections, their defaults, choices and ranges are in
:mod:`ursafe.settings.pipeline`, :mod:`ursafe.settings.detection` and
:mod:`ursafe.settings.runs`; the JSON Schema of the config is
:func:`ursafe.settings.schema.config_schema`.
"""

from __future__ import annotations

import os
from typing import Any

from ursafe.settings.core import Section, Spec, fields_of, setting
from ursafe.settings.root import SECTIONS, Settings

__all__ = [
    "SECTIONS",
    "Section",
    "Settings",
    "Spec",
    "as_settings",
    "fields_of",
    "load_settings",
    "setting",
]


def load_settings(path: str | os.PathLike[str] | None = None, robot: str | None = None) -> Settings:
    """:class:`Settings` of a user config (or the built-in default), merged and checked."""
    from ursafe.config import load_config

    return Settings.from_config(load_config(path, robot), str(path or "config"))


def as_settings(cfg: Any) -> Settings:
    """A :class:`Settings` as is; a merged config mapping (or None: the default) converted.

    The public entry points that also accept a mapping (for scripts) call this first:
    below them, only typed settings are passed.
    """
    if isinstance(cfg, Settings):
        return cfg
    if cfg is None:
        return load_settings()
    return Settings.from_config(cfg)
