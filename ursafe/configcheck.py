"""Validation of a user config against the built-in default (``configs/ur10e.toml``).

A user config (``-c my.toml``) is merged over the default; before any stage runs,
:func:`check_config` checks the user's file so that a wrong value is reported at
once, naming the file and ``[section] key``, instead of as a Python error deep in a
stage (or after minutes of simulation, with half the outputs written):

* **types** follow the default's value: a boolean must be ``true``/``false``, an
  integer an integer, a number a number (not a string, not a boolean), a string a
  string, a list a list of the same kind of element, a table a table. In the
  observer sections a number may also be a per-joint list and vice versa;
* **ranges and choices** of the keys in :data:`RULES` (a filter order >= 1, grid
  steps > 0, a method among the known ones, ...);
* **unknown keys and sections** are errors with the closest known name (a typo
  such as ``[thresholds] marign`` would otherwise be ignored silently), except in
  the tables listed in :data:`OPEN` whose keys are free (per-source log names,
  observer tuning parameters, fixed drive gains).
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Callable
from typing import Any

from ursafe.config import BUILTIN_ROBOTS
from ursafe.errors import InputError

#: tables whose keys are not fixed by the default (checked by their stage)
OPEN = {
    "identify",
    "identify.rows",
    "reproduce",
    "estimation.fixed_drive_gains",
    "observers.momentum",
    "observers.ndob",
    "observers.sliding",
    "observers.kalman",
    "observers.filtered",
    "observers.bandpass",
}
#: element type of lists that are empty in the default
LIST_OF = {"detection.dual": str, "evaluate.trajectories": str, "evaluate.dual": str}


def _choice(*names: str) -> tuple[Callable[[Any], bool], str]:
    return (lambda v: v in names), "one of " + ", ".join(repr(n) for n in names)


def _num(pred: Callable[[float], bool], text: str) -> tuple[Callable[[Any], bool], str]:
    def ok(v: Any) -> bool:
        vals = v if isinstance(v, list) else [v]
        return all(isinstance(x, int | float) and math.isfinite(x) and pred(x) for x in vals)

    return ok, text


POS = _num(lambda x: x > 0, "> 0")
NONNEG = _num(lambda x: x >= 0, ">= 0")
ATLEAST1 = _num(lambda x: x >= 1, ">= 1")
FRACTION = _num(lambda x: 0 <= x <= 1, "between 0 and 1")

#: range / choice of particular keys ("section.key")
RULES: dict[str, tuple[Callable[[Any], bool], str]] = {
    **{f"import.limits.{k}": POS for k in ("t", "q", "qd", "current", "current_target")},
    **{f"import.limits.{k}": POS for k in ("torque_target", "torque", "extra")},
    "model.base_samples": ATLEAST1,
    "model.base_seed": NONNEG,
    "model.robot": _choice(*BUILTIN_ROBOTS),
    "trajectory.harmonics": ATLEAST1,
    "trajectory.period": POS,
    "trajectory.objective": _choice("cond", "logdet"),
    "trajectory.seed": NONNEG,
    "trajectory.restarts": ATLEAST1,
    "trajectory.grid_dt": POS,
    "trajectory.hard_qdd_max": POS,
    "trajectory.constraint_dt": POS,
    "trajectory.check_dt": POS,
    "trajectory.margin": _num(lambda x: 0 <= x < 1, "in [0, 1)"),
    "trajectory.init_fill": _num(lambda x: 0 < x <= 1, "in (0, 1]"),
    "trajectory.maxiter": ATLEAST1,
    "trajectory.ftol": POS,
    "trajectory.max_refine": NONNEG,
    "trajectory.max_rounds": ATLEAST1,
    "trajectory.round_tol": NONNEG,
    "trajectory.workers": NONNEG,
    "trajectory.time_budget": NONNEG,
    "trajectory.sweep_harmonics": ATLEAST1,
    "trajectory.sweep_periods": POS,
    "trajectory.sweep_restarts": ATLEAST1,
    "trajectory.urscript_dt": POS,
    "trajectory.urscript_kp": NONNEG,
    "trajectory.movej_speed": POS,
    "trajectory.movej_acc": POS,
    "simulation.drive_gains": POS,
    "simulation.rotor_inertia": NONNEG,
    "simulation.viscous": NONNEG,
    "simulation.coulomb": NONNEG,
    "simulation.friction_eps": NONNEG,
    "simulation.integration_rate": POS,
    "simulation.integrator": _choice("semi-implicit", "rk4"),
    "simulation.log_rate": POS,
    "simulation.encoder_bits": ATLEAST1,
    "simulation.velocity_noise": NONNEG,
    "simulation.current_noise": NONNEG,
    "simulation.jitter_step": NONNEG,
    "simulation.jitter_probability": FRACTION,
    "simulation.payload_radius": NONNEG,
    "simulation.seed": NONNEG,
    "processing.order": _num(lambda x: 1 <= x <= 10, "between 1 and 10 (a Butterworth filter)"),
    "processing.velocity_cutoff": POS,
    "processing.current_cutoff": POS,
    "processing.trim_start": NONNEG,
    "processing.trim_end": NONNEG,
    "processing.rest_velocity": NONNEG,
    "processing.decimate": ATLEAST1,
    "estimation.method": _choice("ols", "wls", "pc"),
    "estimation.consistency": _choice("physical", "semi-physical"),
    "estimation.friction_eps": NONNEG,
    "estimation.friction_transition": _choice("auto", "fixed"),
    "estimation.drive_gain_prior.nominal": POS,
    "estimation.drive_gain_prior.rel_std": POS,
    "estimation.drive_gain_prior.drive_size": ATLEAST1,
    "estimation.drive_gain_prior.min_signal_ratio": POS,
    "estimation.regularization": NONNEG,
    "estimation.drive_gain_method": _choice("oe", "sdp", "ols", "tls"),
    "estimation.mass_bounds": NONNEG,
    "observers.friction_eps": NONNEG,
    "observers.ndob.gain": _choice("analytic", "lmi"),
    "observers.ndob.bound_samples": ATLEAST1,
    "observers.ndob.bound_seed": NONNEG,
    "thresholds.margin": NONNEG,
    "thresholds.abs_margin": NONNEG,
    "thresholds.noise_margin": NONNEG,
    "drift.time_constant": POS,
    "drift.update_period": POS,
    "drift.settle": NONNEG,
    "drift.hold": NONNEG,
    "drift.gate": NONNEG,
    "drift.max_rate": POS,
    "drift.prior_friction": POS,
    "drift.prior_mass": POS,
    "drift.report_friction": NONNEG,
    "drift.report_mass": NONNEG,
    "thresholds.warmup": NONNEG,
    "thresholds.kind": _choice("static", "dynamic"),
    "thresholds.qdd_cutoff": POS,
    "thresholds.block": NONNEG,
    "thresholds.false_alarm_bootstrap": NONNEG,
    "thresholds.false_alarm_seed": NONNEG,
    "thresholds.false_alarm_phases": ATLEAST1,
    "thresholds.false_alarm_method": _choice("auto", "combined", "union"),
    "isolation.z": POS,
    "isolation.weak_z": POS,
    "isolation.force_smooth": NONNEG,
    "isolation.signal": _choice("decoupled", "estimate"),
    "isolation.rate": POS,
    "isolation.force_beta": NONNEG,
    "isolation.contact_link": _num(lambda v: v in (1, 2, 3, 4, 5, 6, 7), "1..7"),
    "detection.merge_gap": NONNEG,
    "detection.warmup": NONNEG,
    "detection.min_samples": ATLEAST1,
    "detection.tolerance": NONNEG,
    "detection.min_coverage": _num(lambda x: 0 < x <= 1, "in (0, 1]"),
    "detection.max_gap_samples": ATLEAST1,
    "identify.source": _choice("simulate", "logs"),
    "identify.periods": ATLEAST1,
    "identify.slow_run": _num(lambda x: x == 0 or x >= 1, "0 (none) or a factor of at least 1"),
    "identify.payload_mass": POS,
    "run.check_seed": NONNEG,
    "run.free_runs": NONNEG,
    "reproduce.free_runs": NONNEG,
    "fleet.workers": NONNEG,
    "fleet.group_size": NONNEG,
    "fleet.connect_timeout": POS,
    "fleet.format": _choice("csv", "parquet"),
    "simulate_fleet.logs_per_robot": ATLEAST1,
    "simulate_fleet.duration": POS,
    "simulate_fleet.free_duration": POS,
    "simulate_fleet.collisions_per_log": NONNEG,
    "simulate_fleet.slot": POS,
    "simulate_fleet.hard_fraction": FRACTION,
    "simulate_fleet.hard_force": POS,
    "simulate_fleet.soft_force": POS,
    "simulate_fleet.links": _num(lambda x: 1 <= x <= 7, "in 1..7"),
    "simulate_fleet.perturbation": _num(lambda x: 0 <= x < 1, "in [0, 1)"),
    "simulate_fleet.model_error": NONNEG,
    "simulate_fleet.log_rate": NONNEG,
    "simulate_fleet.gap": NONNEG,
    "simulate_fleet.seed": NONNEG,
    "evaluate.collisions": ATLEAST1,
    "evaluate.seed": NONNEG,
    "evaluate.periods": ATLEAST1,
    "evaluate.hard_fraction": FRACTION,
    "evaluate.hard_force": POS,
    "evaluate.soft_force": POS,
    "evaluate.hard_duration": POS,
    "evaluate.soft_duration": POS,
    "evaluate.point_spread": NONNEG,
    "evaluate.start": NONNEG,
    "evaluate.slot": POS,
    "evaluate.recovery": NONNEG,
    "evaluate.free_runs": ATLEAST1,
    "evaluate.check_runs": NONNEG,
    "evaluate.thresholds": _choice("task", "global"),
    "evaluate.force_bins": ATLEAST1,
    "live.frequency": _num(lambda x: 0 < x <= 500, "in (0, 500] Hz"),
    "live.stall_timeout": POS,
    "live.client": _choice("ur_rtde", "socket"),
    "live.dashboard_port": _num(lambda x: 0 < x < 65536, "a TCP port"),
    "ros.effort": _choice("current", "torque"),
    "evaluate.block": NONNEG,
}


#: TOML value types in the order they must be tested (a bool is also an int)
_KINDS = ((bool, "bool"), (int, "int"), (float, "float"), (str, "str"), (list, "list"))


def _kind(v: Any) -> str:
    for t, name in _KINDS:
        if isinstance(v, t):
            return name
    return "table" if isinstance(v, dict) else type(v).__name__


_TEXT = {
    "bool": "true or false",
    "int": "an integer",
    "float": "a number",
    "str": "a string",
    "list": "a list",
    "table": "a table",
}


def _fits(value: Any, default: Any, name: str, loose: bool) -> str | None:
    """None if ``value`` may replace ``default``, else what was expected."""
    want, got = _kind(default), _kind(value)
    numeric = {"int", "float"}
    if got == "list" and want == "list" and _numbers(default) and not value:
        return "a non-empty list of numbers"
    floats = want == "float" or (
        want == "list" and _numbers(default) and _kind(default[0]) == "float"
    )
    if loose and floats:
        # observers: a number or a per-joint list of numbers
        vals = value if isinstance(value, list) else [value]
        if isinstance(value, list | int | float) and not isinstance(value, bool):
            if vals and all(_kind(x) in numeric for x in vals):
                return None
        return "a number or a list of numbers"
    if want == "float":
        return None if got in numeric else _TEXT["float"]
    if want == "list":
        if got != "list":
            return "a list"
        elem = LIST_OF.get(name)
        if default:
            kinds = {_kind(x) for x in default}
            if kinds <= numeric:
                want_e = "int" if kinds == {"int"} else "float"
                ok = all(
                    _kind(x) == "int" if want_e == "int" else _kind(x) in numeric for x in value
                )
                return None if ok else f"a list of {'integers' if want_e == 'int' else 'numbers'}"
            if kinds == {"str"}:
                elem = str
        if elem is str and not all(isinstance(x, str) for x in value):
            return "a list of strings"
        return None
    return None if got == want else _TEXT.get(want, want)


def _numbers(v: list) -> bool:
    return bool(v) and all(_kind(x) in ("int", "float") for x in v)


#: keys no longer in the default, accepted with the only value they may have
FIXED = {"model.gravity": ([0.0, 0.0, -9.81], "gravity is built into the generated model")}
#: keys that may also be given in another form than the default's
ALTERNATIVE = {"estimation.fixed_drive_gains": ("list", "a table { 1 = 10.0 } or ['1=10.0']")}


#: observer parameters that must be > 0 (gains, rates, variances, cut-offs); the
#: others of the observer classes must be finite or are checked by the class
OBSERVER_POSITIVE = {
    "momentum": {"gain"},
    "ndob": {"beta", "xi", "sigma2", "qd_max", "bound_samples"},
    "sliding": {"S1", "T1", "eps"},
    "kalman": {"Q_p", "Q_tau", "R_qd", "P0_tau"},
    "filtered": {"cutoff"},
    "bandpass": {"low", "high"},
}
OBSERVER_NONNEG = {"sliding": {"S2", "T2"}, "ndob": {"bound_seed"}}


def _check_observers(user: dict[str, Any], where: str) -> None:
    """Keys of ``[observers.NAME]`` tables against the observer's parameters, and their signs."""
    import inspect

    from ursafe.observers import OBSERVERS

    for name, table in (user.get("observers") or {}).items():
        if not isinstance(table, dict) or name not in OBSERVERS:
            continue  # not an observer table (checked as an ordinary key)
        allowed = [
            p
            for p in inspect.signature(OBSERVERS[name].__init__).parameters
            if p not in ("self", "model")
        ]
        for key, value in table.items():
            label = f"[observers.{name}] {key}"
            if key not in allowed:
                close = difflib.get_close_matches(key, allowed, n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                raise InputError(
                    f"{where}: unknown key {label}{hint}; the {name} observer takes "
                    + ", ".join(allowed)
                )
            vals = value if isinstance(value, list) else [value]
            nums = [v for v in vals if isinstance(v, int | float) and not isinstance(v, bool)]
            if any(not math.isfinite(v) for v in nums):
                raise InputError(f"{where}: {label} = {value!r}: expected finite numbers")
            if key in OBSERVER_POSITIVE.get(name, ()) and any(v <= 0 for v in nums):
                raise InputError(f"{where}: {label} = {value!r}: expected > 0")
            if key in OBSERVER_NONNEG.get(name, ()) and any(v < 0 for v in nums):
                raise InputError(f"{where}: {label} = {value!r}: expected >= 0")


def check_config(user: dict[str, Any], default: dict[str, Any], where: str) -> None:
    """Check a user config against the default (see the module docstring).

    Raises
    ------
    InputError
        Naming ``where`` (the file) and ``[section] key`` of the first problem.
    """
    _check_table(user, default, "", where)
    _check_observers(user, where)


def _check_table(user: dict[str, Any], default: dict[str, Any], prefix: str, where: str) -> None:
    for key, value in user.items():
        name = f"{prefix}.{key}" if prefix else key
        section, _, leaf = name.rpartition(".")
        label = f"[{section}] {leaf}" if section else f"[{key}]"
        if key not in default:
            if prefix in OPEN:
                continue
            if name in FIXED:
                allowed, why = FIXED[name]
                if value != allowed:
                    raise InputError(f"{where}: {label} = {value!r}: must be {allowed} ({why})")
                continue
            known = sorted(default)
            close = difflib.get_close_matches(key, known, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            what = f"key {label}" if section else f"section {label}"
            raise InputError(f"{where}: unknown {what}{hint}")
        dflt = default[key]
        alt = ALTERNATIVE.get(name)
        if alt is not None and _kind(value) == alt[0]:
            continue  # checked by the stage that reads it
        if isinstance(dflt, dict):
            if not isinstance(value, dict):
                raise InputError(f"{where}: [{name}] must be a table, got {value!r}")
            _check_table(value, dflt, name, where)
            continue
        loose = prefix.startswith("observers.")
        expected = _fits(value, dflt, name, loose)
        if expected is not None:
            raise InputError(f"{where}: {label} = {value!r}: expected {expected}")
        rule = RULES.get(name)
        if rule is not None and not rule[0](value):
            raise InputError(f"{where}: {label} = {value!r}: must be {rule[1]}")
