"""Recording a stream as an ``ursafe-log/1`` HDF5 file while it is received.

Unlike :func:`ursafe.experiment.log.write_log`, which writes a finished log
atomically, :class:`LogRecorder` appends samples to resizable datasets of the final
file and flushes it every ``flush_every`` seconds (default 1 s), so a crash loses
at most that much. The root attribute ``recording`` is ``"open"`` while it runs and
``"complete"`` once :meth:`LogRecorder.close` ran (Ctrl-C, end of the duration, a
lost connection: the file is complete and readable while the monitor waits to
reconnect, and :meth:`LogRecorder.reopen` appends to it afterwards); a file left
``"open"`` by a crash holds the samples of its last flush (HDF5 without SWMR cannot
promise more). Datasets: ``t`` (the controller's ``timestamp``), ``q``, ``qd``,
``current``, and when received ``current_target`` (RTDE ``target_current``) and
``torque_target`` (``target_moment``), so the Eq. (38) baseline runs on the
recording; extras ``robot_mode``, ``safety_mode`` and ``joint_control_output``; and
when the controller has them ``joint_temperature`` ((N, 6), deg C, RTDE
``joint_temperatures``) and the extras ``actual_current_window`` ((N, 6) A, UR's own
allowed deviation of the current from its target) and ``actual_current_as_torque``
((N, 6) N m, newer controllers). The payload the controller is configured with is stored as
the root attributes ``payload_mass``, ``payload_com`` and ``payload_inertia``
(:func:`ursafe.model.payload.payload_attrs`'s JSON form).
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from ursafe.errors import InputError
from ursafe.experiment.log import N_JOINTS, SCHEMA
from ursafe.live.rtde import OPTIONAL_FIELDS

__all__ = ["OPTIONAL_RECORDED", "RECORDED_FIELDS", "LogRecorder", "optional_fields"]

#: Dataset -> trailing shape of what a recorder may hold.
RECORDED_FIELDS: dict[str, tuple[int, ...]] = {
    "t": (),
    "q": (N_JOINTS,),
    "qd": (N_JOINTS,),
    "current": (N_JOINTS,),
    "current_target": (N_JOINTS,),
    "torque_target": (N_JOINTS,),
    "extra/robot_mode": (),
    "extra/safety_mode": (),
    "extra/joint_control_output": (N_JOINTS,),
    "joint_temperature": (N_JOINTS,),
    "extra/actual_current_window": (N_JOINTS,),
    "extra/actual_current_as_torque": (N_JOINTS,),
}

#: Fields recorded when the controller sends them (RTDE's setup reply says which:
#: :data:`~ursafe.live.rtde.OPTIONAL_FIELDS`); a sample without one records NaN.
OPTIONAL_RECORDED = tuple(OPTIONAL_FIELDS.values())


def optional_fields(first: dict[str, Any]) -> list[str]:
    """The :data:`OPTIONAL_RECORDED` fields the first sample holds (what to record)."""
    return [k for k in OPTIONAL_RECORDED if first.get(k) is not None]


class LogRecorder:
    """Append samples to an ``ursafe-log/1`` file (see the module docstring).

    Parameters
    ----------
    path : output file (replaced). fields : datasets to record (keys of
        :data:`RECORDED_FIELDS`; ``t, q, qd, current`` always). robot, payload_mass,
        source, attrs : root attributes. flush_every : seconds between flushes.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        fields: list[str] | None = None,
        robot: str = "ur10e",
        payload_mass: float = 0.0,
        source: str = "",
        attrs: dict[str, Any] | None = None,
        flush_every: float = 1.0,
    ) -> None:
        self.path = Path(path)
        names = ["t", "q", "qd", "current", *(fields or [])]
        self.fields = list(dict.fromkeys(names))
        bad = [f for f in self.fields if f not in RECORDED_FIELDS]
        if bad:
            raise InputError(f"recorder: unknown field(s) {bad}")
        if self.path.parent and not self.path.parent.is_dir():
            raise InputError(f"{self.path}: folder {self.path.parent} does not exist")
        try:
            self._f = h5py.File(self.path, "w")
        except OSError as exc:
            raise InputError(f"{self.path}: cannot create the recording ({exc})") from None
        f = self._f
        f.attrs["schema"] = SCHEMA
        f.attrs["robot"] = robot
        f.attrs["payload_mass"] = float(payload_mass)
        f.attrs["source"] = source
        f.attrs["recording"] = "open"
        for k, v in (attrs or {}).items():
            f.attrs[k] = v
        self._ds = {}
        for name in self.fields:
            shape = RECORDED_FIELDS[name]
            self._ds[name] = f.create_dataset(
                name, shape=(0, *shape), maxshape=(None, *shape), chunks=(512, *shape), dtype="f8"
            )
        self._buf: dict[str, list[Any]] = {k: [] for k in self.fields}
        self.n = 0
        self.flush_every = float(flush_every)
        self._last_flush = time.monotonic()
        self.closed = False

    def append(self, values: dict[str, Any]) -> None:
        """Add one sample: ``values[name]`` for every recorded field."""
        for k in self.fields:
            if k in OPTIONAL_RECORDED and values.get(k) is None:  # not sent (any more)
                self._buf[k].append(np.full(N_JOINTS, np.nan))
                continue
            self._buf[k].append(values[k])
        if time.monotonic() - self._last_flush >= self.flush_every:
            self.flush()

    def flush(self) -> None:
        """Write the buffered samples and flush the file to disk."""
        m = len(self._buf["t"])
        if m:
            for k, ds in self._ds.items():
                ds.resize(self.n + m, axis=0)
                ds[self.n :] = np.asarray(self._buf[k], dtype=float).reshape(m, *ds.shape[1:])
                self._buf[k] = []
            self.n += m
            self._f.attrs["n_samples"] = self.n
        self._f.flush()
        self._last_flush = time.monotonic()

    def reopen(self) -> None:
        """Open a closed recording again to append to it (after a reconnection)."""
        if not self.closed:
            return
        try:
            self._f = h5py.File(self.path, "a")
        except OSError as exc:
            raise InputError(f"{self.path}: cannot reopen the recording ({exc})") from None
        self._ds = {name: self._f[name] for name in self.fields}
        self._f.attrs["recording"] = "open"
        self.closed = False
        self._last_flush = time.monotonic()

    def close(self) -> None:
        """Flush, mark the file complete and close it (idempotent)."""
        if self.closed:
            return
        self.flush()
        self._f.attrs["recording"] = "complete"
        self._f.close()
        self.closed = True

    def __enter__(self) -> LogRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
