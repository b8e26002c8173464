"""The ``ursafe-log/1`` HDF5 log format: one reader, one writer, full validation.

Every later stage of the roadmap (processing, estimation, validation, observers,
detection) reads an experiment through :func:`read_log`; every producer
(the CSV importers, the simulator, the processing stage) writes through
:func:`write_log`. The format is documented in ``docs/log-format.md``.

A log holds, at ``N`` samples, the measured joint motion and the joint currents
from which the joint torques of the paper's Eq. (1) are reconstructed
(``tau = diag(K) current``, Eq. (9)). Validation on read and on write rejects,
with an :class:`~ursafe.errors.InputError` naming the file and the problem:
an unknown ``schema``, a missing dataset, a wrong shape, non-finite values and a
time vector that is not strictly increasing; an unreadable (truncated or
not-HDF5) file is reported the same way. Writes are atomic
(:func:`ursafe.io.atomic_path`): a failed or interrupted write leaves nothing.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from ursafe.errors import InputError
from ursafe.experiment.log_datasets import EXPANSION_FLOOR as EXPANSION_FLOOR
from ursafe.experiment.log_datasets import MAX_EXPANSION as MAX_EXPANSION
from ursafe.experiment.log_datasets import (
    MAX_READ_BYTES,
    LazyExtras,
    _attr_str,
    _attr_value,
    _human,
    check_declared,
)
from ursafe.io import atomic_path

#: The value of the root attribute ``schema``.
SCHEMA = "ursafe-log/1"
#: Number of joints of every log of this schema version.
N_JOINTS = 6

#: Required datasets: name -> trailing shape (``None`` = the time axis only).
REQUIRED: dict[str, tuple[int, ...]] = {
    "t": (),
    "q": (N_JOINTS,),
    "qd": (N_JOINTS,),
    "current": (N_JOINTS,),
}
#: Optional datasets with a fixed meaning (fields of :class:`Log`).
OPTIONAL: dict[str, tuple[int, ...]] = {
    "current_target": (N_JOINTS,),
    "torque_target": (N_JOINTS,),
    "torque": (N_JOINTS,),
    "tau_ext": (N_JOINTS,),
    "collision": (),
}
#: Plausibility limits ``|x| <= limit`` of every log reader (HDF5 and CSV alike): a
#: value beyond them is not a measurement (the real logs hold garbage such as 1e154).
#: Generous on purpose: they catch corruption, not a robot near its limits.
PLAUSIBLE_LIMITS: dict[str, float] = {
    "t": 1e10,  # s (controller time, or Unix time: ROS 2 bag stamps are ~1.7e9)
    "q": 4 * math.pi,  # rad (UR joints: +-2 pi)
    "qd": 20.0,  # rad/s (UR arms: <= pi)
    "qdd": 1000.0,  # rad/s^2
    "current": 100.0,  # A
    "current_target": 100.0,  # A
    "torque_target": 5000.0,  # N m (UR10e: <= 330)
    "torque": 5000.0,  # N m
    "tau_ext": 5000.0,  # N m
}
#: datasets checked against :data:`PLAUSIBLE_LIMITS` under another dataset's limit
PLAUSIBLE_ALIAS = {
    "qdd_true": "qdd",
    "qdd_ref": "qdd",
    "q_ref": "q",
    "qd_ref": "qd",
    "q_filtered": "q",
    "qd_filtered": "qd",
    "current_filtered": "current",
    "torque_filtered": "torque",
}


def _check_plausible(where: str, name: str, arr: np.ndarray) -> None:
    limit = PLAUSIBLE_LIMITS.get(PLAUSIBLE_ALIAS.get(name, name))
    if limit is None or arr.size == 0:
        return
    over = np.abs(arr) > limit
    if np.any(over):
        idx = tuple(int(i) for i in np.argwhere(over)[0])
        sample = idx[0]
        col = f", joint {idx[1] + 1}" if len(idx) > 1 else ""
        raise InputError(
            f"{where}: dataset '{name}' has an implausible value {float(arr[idx]):.6g} at "
            f"sample {sample}{col} (|{name}| <= {limit:g} expected; {int(over.sum())} such values)"
        )


#: Reserved names of :attr:`Log.extras` with a fixed shape, validated like the
#: datasets above (finite, ``N`` rows). ``extra`` is only checked for ``N`` rows.
RESERVED_EXTRAS: dict[str, tuple[int, ...]] = {
    "qdd": (N_JOINTS,),
    "qdd_true": (N_JOINTS,),
    "q_ref": (N_JOINTS,),
    "qd_ref": (N_JOINTS,),
    "qdd_ref": (N_JOINTS,),
    "q_filtered": (N_JOINTS,),
    "qd_filtered": (N_JOINTS,),
    "current_filtered": (N_JOINTS,),
    "torque_filtered": (N_JOINTS,),
}
#: Root attributes with a fixed meaning (fields of :class:`Log`).
CORE_ATTRS = ("schema", "robot", "payload_mass", "source")


@dataclasses.dataclass
class Log:
    """One experiment: ``N`` samples of joint motion and currents.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Time [s], strictly increasing, in the log's own time base (controller
        time for real UR logs: it does not start at 0).
    q, qd : ndarray, shape (N, 6)
        Joint positions [rad] and velocities [rad/s].
    current : ndarray, shape (N, 6)
        Measured joint (motor) currents [A]; ``diag(K) current`` is the joint
        torque of Eq. (1) for the drive gains ``K`` (paper Eq. 9, Table 2).
    current_target, torque_target, torque : ndarray, shape (N, 6), optional
        The controller's target current [A] and target torque [N m]; the
        measured joint torque [N m] of robots with torque sensors.
    tau_ext : ndarray, shape (N, 6), optional
        Ground-truth external joint torque [N m] (simulation only): the
        ``tau_ext`` of Eq. (1).
    collision : ndarray, shape (N,), uint8, optional
        Ground-truth collision label (simulation only): 1 while an external
        force acts, else 0.
    extras : dict of str to ndarray
        Every other dataset of the file (e.g. ``qdd``, ``qdd_true``, ``extra``,
        filtered signals); names may contain ``/`` for HDF5 groups.
    robot : str
        Robot name, e.g. ``"ur10e"``.
    payload_mass : float
        Payload on the flange [kg], 0.0 if none.
    source : str
        Free text: where the data comes from.
    attrs : dict of str to Any
        Every other root attribute (e.g. ``processed``, ``simulation``,
        ``collisions``: JSON strings); values must be str, int, float or bool.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    current: np.ndarray
    current_target: np.ndarray | None = None
    torque_target: np.ndarray | None = None
    torque: np.ndarray | None = None
    tau_ext: np.ndarray | None = None
    collision: np.ndarray | None = None
    extras: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)
    robot: str = "ur10e"
    payload_mass: float = 0.0
    source: str = ""
    attrs: dict[str, Any] = dataclasses.field(default_factory=dict)

    @property
    def n_samples(self) -> int:
        """Number of samples ``N``."""
        return int(np.shape(self.t)[0])

    @property
    def duration(self) -> float:
        """``t[-1] - t[0]`` [s]."""
        return float(self.t[-1] - self.t[0]) if self.n_samples else 0.0

    def datasets(self) -> dict[str, np.ndarray]:
        """All datasets of the log by file name (core, optional, then extras)."""
        out: dict[str, np.ndarray] = {}
        for name in (*REQUIRED, *OPTIONAL):
            value = getattr(self, name)
            if value is not None:
                out[name] = value
        out.update(self.extras)
        return out

    def select(self, index: slice | np.ndarray) -> Log:
        """A new log with the samples ``index`` (slice, mask or indices) of every
        per-sample dataset (extras with ``N`` rows included)."""
        n = self.n_samples
        fields: dict[str, Any] = {}
        for name in (*REQUIRED, *OPTIONAL):
            value = getattr(self, name)
            fields[name] = None if value is None else np.asarray(value)[index]
        extras = {
            k: (np.asarray(v)[index] if np.ndim(v) >= 1 and np.shape(v)[0] == n else v)
            for k, v in self.extras.items()
        }
        return Log(
            **fields,
            extras=extras,
            robot=self.robot,
            payload_mass=self.payload_mass,
            source=self.source,
            attrs=dict(self.attrs),
        )


# --------------------------------------------------------------------------- validation


def _check_array(
    where: str, name: str, value: Any, n: int | None, trailing: tuple[int, ...], finite: bool
) -> np.ndarray:
    arr = np.asarray(value)
    if arr.dtype.kind not in "biuf":
        raise InputError(f"{where}: dataset '{name}' is not numeric (dtype {arr.dtype})")
    expected = (n if n is not None else arr.shape[0] if arr.ndim else 0, *trailing)
    if arr.shape != expected:
        want = "(" + ", ".join(["N", *map(str, trailing)]) + (",)" if not trailing else ")")
        raise InputError(
            f"{where}: dataset '{name}' has shape {arr.shape}, expected {want}"
            + (f" with N = {n}" if n is not None else "")
        )
    if finite and arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise InputError(
            f"{where}: dataset '{name}' has non-finite values (first at index "
            f"{tuple(int(i) for i in bad)})"
        )
    return arr


def validate_log(log: Log, where: str = "log") -> Log:
    """Check a :class:`Log` against the ``ursafe-log/1`` rules; return a normalised copy.

    Float datasets become ``float64``, ``collision`` becomes ``uint8``.

    Parameters
    ----------
    log : Log
        The log to check.
    where : str
        Prefix of error messages (normally the file name).

    Returns
    -------
    Log
        A copy with normalised dtypes.

    Raises
    ------
    InputError
        On a wrong shape, a non-numeric or non-finite dataset, a time vector
        that is not strictly increasing, a bad ``collision`` label or a bad
        attribute.
    """
    t = _check_array(where, "t", log.t, None, (), True)
    if t.ndim != 1:
        raise InputError(f"{where}: dataset 't' must be 1-D, got shape {t.shape}")
    n = t.shape[0]
    if n < 1:
        raise InputError(f"{where}: the log has no samples")
    t = t.astype(np.float64)
    _check_plausible(where, "t", t)
    dt = np.diff(t)
    if np.any(dt <= 0):
        i = int(np.argmax(dt <= 0))
        raise InputError(
            f"{where}: time 't' is not strictly increasing "
            f"(t[{i}] = {float(t[i])!r}, t[{i + 1}] = {float(t[i + 1])!r})"
        )
    fields: dict[str, Any] = {"t": t}
    for name, trailing in {**REQUIRED, **OPTIONAL}.items():
        if name == "t":
            continue
        value = getattr(log, name)
        if value is None:
            if name in REQUIRED:
                raise InputError(f"{where}: missing dataset '{name}'")
            fields[name] = None
            continue
        arr = _check_array(where, name, value, n, trailing, True)
        if name == "collision":
            if arr.dtype.kind == "f" and np.any(arr != np.round(arr)):
                raise InputError(f"{where}: dataset 'collision' must hold integer labels")
            if np.any(arr < 0) or np.any(arr > 255):
                raise InputError(f"{where}: dataset 'collision' labels must be in 0..255")
            fields[name] = arr.astype(np.uint8)
        else:
            _check_plausible(where, name, arr)
            fields[name] = arr.astype(np.float64)
    extras: dict[str, np.ndarray] = {}
    for name, value in log.extras.items():
        if not isinstance(name, str) or not name or name.startswith("/"):
            raise InputError(f"{where}: bad extra dataset name {name!r}")
        if name in REQUIRED or name in OPTIONAL:
            raise InputError(f"{where}: extra dataset '{name}' shadows a core dataset")
        if name in RESERVED_EXTRAS:
            arr = _check_array(where, name, value, n, RESERVED_EXTRAS[name], True)
            _check_plausible(where, name, arr)
            extras[name] = arr.astype(np.float64)
        elif name == "extra":
            arr = np.asarray(value)
            if arr.ndim != 2 or arr.shape[0] != n:
                raise InputError(
                    f"{where}: dataset 'extra' has shape {arr.shape}, expected (N, k) with N = {n}"
                )
            extras[name] = arr
        else:
            extras[name] = np.asarray(value)
    robot = str(log.robot)
    source = str(log.source)
    try:
        payload = float(log.payload_mass)
    except (TypeError, ValueError):
        raise InputError(
            f"{where}: attribute 'payload_mass' is not a number ({log.payload_mass!r})"
        ) from None
    if not np.isfinite(payload) or payload < 0:
        raise InputError(
            f"{where}: attribute 'payload_mass' must be finite and >= 0, got {payload}"
        )
    attrs: dict[str, Any] = {}
    for key, value in log.attrs.items():
        if key in CORE_ATTRS:
            raise InputError(f"{where}: attribute '{key}' must be set as a Log field")
        if isinstance(value, np.generic):
            value = value.item()
        if not isinstance(value, str | int | float | bool):
            raise InputError(
                f"{where}: attribute '{key}' must be str, int, float or bool "
                f"(use json.dumps for structures), got {type(value).__name__}"
            )
        attrs[key] = value
    return Log(
        **fields, extras=extras, robot=robot, payload_mass=payload, source=source, attrs=attrs
    )


# --------------------------------------------------------------------------- write


def write_log(path: str | os.PathLike[str], log: Log) -> None:
    """Validate ``log`` and write it to ``path`` atomically as ``ursafe-log/1``.

    Parameters
    ----------
    path : path-like
        Output HDF5 file (replaced if it exists, only once fully written).
    log : Log
        The log to write.

    Raises
    ------
    InputError
        If ``log`` breaks the format (nothing is written then).
    """
    p = Path(path)
    clean = validate_log(log, where=f"cannot write {p}")
    with atomic_path(p) as tmp:
        with h5py.File(tmp, "w") as f:
            f.attrs["schema"] = SCHEMA
            f.attrs["robot"] = clean.robot
            f.attrs["payload_mass"] = float(clean.payload_mass)
            f.attrs["source"] = clean.source
            for key, value in clean.attrs.items():
                f.attrs[key] = value
            for name, value in clean.datasets().items():
                arr = np.asarray(value)
                if arr.dtype.kind == "U":  # HDF5 has no fixed-width unicode: store UTF-8
                    arr = np.char.encode(arr, "utf-8")
                try:
                    f.create_dataset(name, data=arr)
                except TypeError:
                    raise InputError(
                        f"cannot write {p}: dataset '{name}' has an unsupported type ({arr.dtype})"
                    ) from None


# --------------------------------------------------------------------------- read


def _check_layout(where: str, name: str, ds: h5py.Dataset, n: int | None) -> None:
    """Shape and dtype of a dataset with a fixed meaning, from the file's declaration."""
    if ds.dtype.kind not in "biuf":
        raise InputError(f"{where}: dataset '{name}' is not numeric (dtype {ds.dtype})")
    shape = tuple(int(d) for d in (ds.shape or ()))
    trailing = {**REQUIRED, **OPTIONAL, **RESERVED_EXTRAS}.get(name)
    if name == "extra":
        if len(shape) != 2 or (n is not None and shape[0] != n):
            raise InputError(
                f"{where}: dataset 'extra' has shape {shape}, expected (N, k) with N = {n}"
            )
        return
    if trailing is None:
        return
    if name == "t":
        if len(shape) != 1:
            raise InputError(f"{where}: dataset 't' must be 1-D, got shape {shape}")
        return
    if shape != (n, *trailing):
        want = "(" + ", ".join(["N", *map(str, trailing)]) + (",)" if not trailing else ")")
        raise InputError(
            f"{where}: dataset '{name}' has shape {shape}, expected {want} with N = {n}"
        )


#: datasets read at once by :func:`read_log` (the others on first use, see :class:`LazyExtras`)
EAGER = (*REQUIRED, *OPTIONAL, *RESERVED_EXTRAS)


def read_log(path: str | os.PathLike[str]) -> Log:
    """Read and validate an ``ursafe-log/1`` file, bounded by design.

    Root attributes other than ``schema`` are optional on read (files from
    other tools are read as they are): ``robot`` defaults to ``"unknown"``,
    ``payload_mass`` to 0.0, ``source`` to ``""``.

    Before anything is read, every dataset's declared shape and dtype are checked
    (:func:`check_declared`: at most :data:`MAX_READ_BYTES` in all, at most
    :data:`MAX_EXPANSION` times its bytes in the file, stored in the file itself; the
    datasets with a fixed meaning: numeric, ``N`` rows as ``t``). Only the datasets
    with a fixed meaning (:data:`EAGER`) are read here; every other one (``extra``,
    vendor datasets) when first used (:class:`LazyExtras`).

    Parameters
    ----------
    path : path-like
        The HDF5 file.

    Returns
    -------
    Log
        The validated log (float64 datasets, uint8 ``collision``).

    Raises
    ------
    InputError
        File missing, not HDF5 or truncated; schema missing or unknown; a
        required dataset missing; wrong shape; a declared size beyond the caps;
        non-finite values; time not strictly increasing.
    """
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: log file not found")
    if p.is_dir():
        raise InputError(f"{p}: is a directory, not a log file")
    where = str(p)
    lazy: list[str] = []
    try:
        st = p.stat()
        with h5py.File(p, "r") as f:
            schema = f.attrs.get("schema")
            if schema is None:
                raise InputError(f"{p}: no 'schema' attribute (expected '{SCHEMA}')")
            schema = _attr_str(schema)
            if schema != SCHEMA:
                raise InputError(f"{p}: unknown schema '{schema}' (expected '{SCHEMA}')")
            found: dict[str, h5py.Dataset] = {}

            def visit(name: str, obj: Any) -> None:
                if isinstance(obj, h5py.Dataset):
                    found[name] = obj

            f.visititems(visit)
            for name in REQUIRED:
                if name not in found:
                    raise InputError(f"{p}: missing dataset '{name}'")
            _check_layout(where, "t", found["t"], None)
            total = check_declared(where, "t", found["t"])  # the time axis first: N
            n = int(found["t"].shape[0])
            for name, ds in found.items():
                if name == "t":
                    continue
                if name in EAGER or name == "extra":
                    _check_layout(where, name, ds, n)
                if name in EAGER:
                    total += check_declared(where, name, ds)
                else:  # checked when first used (LazyExtras)
                    lazy.append(name)
            if total > MAX_READ_BYTES:
                raise InputError(
                    f"{p}: its datasets declare {_human(total)} in all, more than a log may"
                    f" hold ({_human(MAX_READ_BYTES)}, ursafe.experiment.log.MAX_READ_BYTES);"
                    " not read (split the log)"
                )
            data = {name: ds[()] for name, ds in found.items() if name in EAGER}
            attrs = {k: f.attrs[k] for k in f.attrs}
    except InputError:
        raise
    except (OSError, KeyError, RuntimeError, ValueError, TypeError) as exc:
        raise InputError(f"{p}: not a readable HDF5 log (truncated or not HDF5: {exc})") from None
    except MemoryError:
        raise InputError(f"{p}: its datasets do not fit in memory; not read") from None
    fields: dict[str, Any] = {name: data.pop(name, None) for name in (*REQUIRED, *OPTIONAL)}
    try:
        payload = attrs.pop("payload_mass", 0.0)
        payload = float(np.asarray(payload).reshape(-1)[0]) if np.size(payload) else 0.0
    except (TypeError, ValueError):
        raise InputError(f"{p}: attribute 'payload_mass' is not a number") from None
    log = Log(
        **fields,
        extras=data,
        robot=_attr_str(attrs.pop("robot", "unknown")),
        payload_mass=payload,
        source=_attr_str(attrs.pop("source", "")),
        attrs={k: _attr_value(v) for k, v in attrs.items() if k != "schema"},
    )
    clean = validate_log(log, where=where)
    if lazy:
        extras = LazyExtras(p, lazy, (st.st_size, st.st_mtime_ns))
        for k, v in clean.extras.items():
            extras[k] = v
        clean.extras = extras
    return clean


def log_warnings(log: Log, where: str = "log") -> list[str]:
    """What looks wrong in a log that is still read (``warning: ...`` lines for stderr).

    * time that looks like milliseconds (median step of 0.5 "s" or more: no joint log
      is sampled below 2 Hz);
    * an empty robot name (``robot = ""``: the model's arm cannot be checked against it);
    * a recording still marked ``recording = "open"`` (its recorder did not close it:
      interrupted, or still running; the last samples may be missing).
    """
    out: list[str] = []
    if log.n_samples > 1:
        step = float(np.median(np.diff(log.t)))
        if step >= 0.5:
            out.append(
                f"warning: {where}: time 't' looks like milliseconds (median step {step:.4g}"
                f" 's', {1 / step:.3g} Hz); ursafe expects seconds (divide by 1000)"
            )
    if not str(log.robot).strip():
        out.append(
            f'warning: {where}: robot = "" names no arm: the model\'s robot cannot be'
            " checked against the log"
        )
    if str(log.attrs.get("recording", "")).strip().lower() == "open":
        out.append(
            f'warning: {where}: a recording still marked recording = "open" (its recorder'
            " did not close it: interrupted, or still running); its last samples may be"
            " missing"
        )
    return out


def calibration_warnings(log: Log, where: str = "log") -> list[str]:
    """Warnings for a log used as collision-free calibration data (``ursafe thresholds``):
    its own collision labels set (the thresholds would be fitted on the contacts)."""
    if log.collision is None or not np.any(log.collision):
        return []
    lab = np.flatnonzero(log.collision)
    return [
        f"warning: {where}: a collision-free calibration log whose own collision labels are"
        f" set ({lab.size} sample(s), from t = {float(log.t[lab[0]]):.3f} s to"
        f" {float(log.t[lab[-1]]):.3f} s): the thresholds are fitted on those contacts too"
    ]


def log_summary(log: Log) -> Mapping[str, Any]:
    """A short JSON-able description of a log (for CLI output)."""
    return {
        "samples": log.n_samples,
        "t_start": float(log.t[0]),
        "t_end": float(log.t[-1]),
        "duration": log.duration,
        "median_dt": float(np.median(np.diff(log.t))) if log.n_samples > 1 else None,
        "datasets": sorted(log.datasets()),
        "robot": log.robot,
        "payload_mass": log.payload_mass,
    }
