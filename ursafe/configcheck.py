"""Validation of a user config, generated from the typed section classes.

A user config (``-c my.toml``) is merged over the built-in default; before any stage
runs, :func:`check_config` checks the user's file so that a wrong value is reported at
once, naming the file and ``[section] key``, instead of as a Python error deep in a
stage (or after minutes of simulation, with half the outputs written). Every rule
comes from a declaration made once elsewhere:

* **types, choices and ranges** from the fields of the section classes
  (:data:`ursafe.settings.SECTIONS`; :func:`ursafe.settings.setting` declares a key's
  type, default, choices and range);
* **unknown keys and sections** are errors with the closest known name (a typo such as
  ``[thresholds] marign`` would otherwise be ignored silently), except in sections that
  declare free keys (``OPEN``: per-source log names, fixed drive gains);
* **observer tables** ``[observers.NAME]`` against the observer class: its constructor
  parameters, and the constraints it declares (``positive``, ``nonnegative``,
  ``choices`` of :class:`ursafe.observers.Observer`); a number may also be a per-joint
  list.
"""

from __future__ import annotations

import difflib
import math
from typing import Any

from ursafe.errors import InputError

#: keys no longer in the default, accepted with the only value they may have
FIXED = {"model.gravity": ([0.0, 0.0, -9.81], "gravity is built into the generated model")}


def _check_observers(user: dict[str, Any], where: str) -> None:
    """Keys of ``[observers.NAME]`` tables against the observer's parameters and constraints."""
    import inspect

    from ursafe.observers import OBSERVERS
    from ursafe.settings.detection import ObserversSection

    defaults = ObserversSection()
    for name, table in (user.get("observers") or {}).items():
        if not isinstance(table, dict) or name not in OBSERVERS:
            continue  # not an observer table (checked as an ordinary key)
        cls = OBSERVERS[name]
        typical = defaults.table(name)
        allowed = list(inspect.signature(cls.__init__).parameters)[2:]  # after self, model
        for key, value in table.items():
            label = f"[observers.{name}] {key}"
            if key not in allowed:
                close = difflib.get_close_matches(key, allowed, n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                raise InputError(
                    f"{where}: unknown key {label}{hint}; the {name} observer takes "
                    + ", ".join(allowed)
                )
            if key in cls.choices and value not in cls.choices[key]:
                options = ", ".join(repr(c) for c in cls.choices[key])
                raise InputError(f"{where}: {label} = {value!r}: must be one of {options}")
            expected = _observer_type(value, typical.get(key))
            if expected is not None:
                raise InputError(f"{where}: {label} = {value!r}: expected {expected}")
            vals = value if isinstance(value, list) else [value]
            nums = [v for v in vals if isinstance(v, int | float) and not isinstance(v, bool)]
            if any(not math.isfinite(v) for v in nums):
                raise InputError(f"{where}: {label} = {value!r}: expected finite numbers")
            if key in cls.positive and any(v <= 0 for v in nums):
                raise InputError(f"{where}: {label} = {value!r}: expected > 0")
            if key in cls.nonnegative and any(v < 0 for v in nums):
                raise InputError(f"{where}: {label} = {value!r}: expected >= 0")


def _observer_type(value: Any, default: Any) -> str | None:
    """None if ``value`` may replace an observer parameter whose default is ``default``:
    an integer for an integer, a string for a string, else a number or a per-joint list
    of numbers (a parameter without a default in the config is checked by its class)."""

    def number(x: Any) -> bool:
        return isinstance(x, int | float) and not isinstance(x, bool)

    if default is None:
        return None
    if isinstance(default, bool):
        return None if isinstance(value, bool) else "true or false"
    if isinstance(default, int):
        return None if isinstance(value, int) and not isinstance(value, bool) else "an integer"
    if isinstance(default, str):
        return None if isinstance(value, str) else "a string"
    vals = value if isinstance(value, list) else [value]
    ok = vals and all(number(x) for x in vals)
    return None if ok else "a number or a list of numbers"


def check_config(user: dict[str, Any], where: str = "config") -> None:
    """Check a user config (see the module docstring).

    Raises
    ------
    InputError
        Naming ``where`` (the file) and ``[section] key`` of the first problem.
    """
    from ursafe.settings import Settings

    user = dict(user)
    model = user.get("model")
    if isinstance(model, dict) and "gravity" in model:
        allowed, why = FIXED["model.gravity"]
        if model["gravity"] != allowed:
            raise InputError(
                f"{where}: [model] gravity = {model['gravity']!r}: must be {allowed} ({why})"
            )
        user["model"] = {k: v for k, v in model.items() if k != "gravity"}
    Settings.check(user, where)
    _check_observers(user, where)
